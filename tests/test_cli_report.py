"""``supercav report DIR`` on every kind of study folder, and the wall time of a study run again.

A batch study's ``wall_time_s`` is its total over every call that ran
something into its folder (``engine.WallClock``, kept in
``wall_time.json``), beside ``wall_time_this_call_s`` and ``runs_this_call``:
running a finished study again leaves it as it was; extending a study adds
the time of the new runs; a call stopped by Ctrl-C counts. No wall-clock
value is asserted, only how the recorded values add up.

Short studies whose compiled loops the other test files build too (the same
durations, yaw rates and build folder): circle 0.2 s, sweep 0.5 s (rbfnn 10
and 20, pid 20 deg/s), Monte Carlo 0.3 s, robustness circle 1 s.
"""

from __future__ import annotations

import json
import math
import shutil

import pytest

from supercav_casadi.cli import main
from supercav_casadi.studies import engine, envelope as env, presets, runfolder as rf, summary as summary_mod
from supercav_casadi.studies import sweep as sweep_study
from supercav_casadi.studies.options import RunOptions
from supercav_casadi.studies.store import StudyStore

from helpers import FULL_TESTS

HAVE_CC = (shutil.which("gcc") or shutil.which("cc")) is not None
needs_cc = pytest.mark.skipif(not HAVE_CC, reason="the studies run the compiled fast path: needs gcc or cc")


def _bd(build_dir):
    return ["--build-dir", str(build_dir)]


def batch_args(kind, out, build_dir, runs=2):
    """The CLI of a tiny batch study of ``kind`` into ``out``."""
    o = ["--out", str(out)]
    return {
        "montecarlo": ["montecarlo", "--runs", str(runs), "--workers", "1", "--duration", "0.3", "--no-figures"]
        + o + _bd(build_dir),
        "robustness": ["robustness", "--maneuver", "circle", "--yaw-rate", "20", "--duration", "1", "--runs",
                       str(runs), "--workers", "1", "--no-figures"] + o + _bd(build_dir),
        "sweep": ["sweep", "--yaw-rates", "10", "20", "--pid-rates", "20", "--duration", "0.5", "--workers", "1",
                  "--no-figures"] + o + _bd(build_dir),
        "envelope": ["envelope", "--workers", "1"] + o,
    }[kind]


# the envelope's first and last value of every axis (6 points of the default 33: every axis, both
# ends of each; the full grid under SUPERCAV_FULL_TESTS=1): the CLI reads ENVELOPE_AXES when it runs
ENVELOPE_AXES = env.ENVELOPE_AXES if FULL_TESTS else {a: [v[0], v[-1]] for a, v in env.ENVELOPE_AXES.items()}
RUNS = {"montecarlo": 2, "robustness": 2, "sweep": 3, "envelope": sum(len(v) for v in ENVELOPE_AXES.values())}


@pytest.fixture(autouse=True)
def _envelope_axes(monkeypatch):
    monkeypatch.setattr(env, "ENVELOPE_AXES", ENVELOPE_AXES)


def _stored(kind, out) -> dict:
    """The wall-time keys the study wrote for its users: summary.json, envelope.json, or the sweep's record."""
    f = {"montecarlo": "summary.json", "robustness": "summary.json", "envelope": "envelope.json",
         "sweep": engine.WALL_TIME}[kind]
    d = json.loads((out / f).read_text())
    if kind == "sweep":
        return engine.study_wall_time(out)
    return {k: d[k] for k in ("wall_time_s", "wall_time_this_call_s", "runs_this_call")}


# ----------------------------------------------------------------- wall time over calls
@needs_cc
@pytest.mark.parametrize("kind", ["montecarlo", "robustness", "sweep", "envelope"])
def test_running_a_finished_study_again_keeps_its_wall_time(kind, tmp_path, capsys, build_dir):
    out = tmp_path / kind
    args = batch_args(kind, out, build_dir)
    assert main(args) == 0
    first = _stored(kind, out)
    assert first["runs_this_call"] == RUNS[kind]
    assert first["wall_time_s"] == first["wall_time_this_call_s"] > 0
    capsys.readouterr()
    assert main(args) == 0  # the same command again: nothing to run
    text = capsys.readouterr().out
    again = _stored(kind, out)
    assert again["wall_time_s"] == first["wall_time_s"], "a re-run must not overwrite the study's wall time"
    assert again["runs_this_call"] == 0 and again["wall_time_this_call_s"] == 0.0
    assert f"wall time {first['wall_time_s']:.1f} s" in text, text
    rep = summary_mod.study_summary(out)["summary"]
    assert rep["wall_time_s"] == first["wall_time_s"] and rep["runs_this_call"] == 0
    assert main(["report", str(out)]) == 0
    text = capsys.readouterr().out
    # robustness: its report's layout is another helper's; the total in either form
    assert f"wall time {first['wall_time_s']:.1f} s" in text or f"{first['wall_time_s']:.6g}" in text, text


@needs_cc
def test_an_extended_montecarlo_adds_the_time_of_its_new_runs(tmp_path, capsys, build_dir):
    out = tmp_path / "mc"
    assert main(batch_args("montecarlo", out, build_dir, runs=2) + ["--json"]) == 0
    first = json.loads(capsys.readouterr().out)
    assert main(batch_args("montecarlo", out, build_dir, runs=3) + ["--json"]) == 0
    ext = json.loads(capsys.readouterr().out)
    assert ext["runs"] == 3 and ext["runs_this_call"] == 1
    assert 0 < ext["wall_time_this_call_s"] < ext["wall_time_s"]
    assert ext["wall_time_s"] == pytest.approx(first["wall_time_s"] + ext["wall_time_this_call_s"], rel=1e-12)
    assert main(batch_args("montecarlo", out, build_dir, runs=3)) == 0
    text = capsys.readouterr().out
    assert f"wall time {ext['wall_time_s']:.1f} s in all (this call: nothing left to run)" in text, text
    assert main(["report", str(out)]) == 0
    assert f"wall time {ext['wall_time_s']:.1f} s in all (the last call: nothing left to run)" in \
        capsys.readouterr().out


@needs_cc
def test_a_sweep_stopped_by_ctrl_c_keeps_the_time_of_its_finished_cases(model, tmp_path, build_dir, monkeypatch):
    from supercav_casadi.simulation.scenario import load_scenario

    real = sweep_study._run

    def stop_at_the_second(model_, sc, *a, **kw):
        if math.degrees(sc.yaw_rate) > 15 and sc.controller != "pid":
            raise KeyboardInterrupt
        return real(model_, sc, *a, **kw)

    out = tmp_path / "sweep"
    kw = dict(yaw_rates_deg=(10, 20), pid_rates_deg=(20,))
    opts = RunOptions(out, figures=False, build_dir=build_dir)
    monkeypatch.setattr(sweep_study, "_run", stop_at_the_second)
    with pytest.raises(engine.StudyInterrupted):
        sweep_study.sweep(model, load_scenario(duration=0.5), opts, **kw)
    cut = engine.study_wall_time(out)
    assert cut["runs_this_call"] == 1 and cut["wall_time_s"] == cut["wall_time_this_call_s"] > 0
    monkeypatch.setattr(sweep_study, "_run", real)
    r = sweep_study.sweep(model, load_scenario(duration=0.5), opts, **kw)
    assert r["runs_this_call"] == 2 and r["wall_time_s"] == pytest.approx(
        cut["wall_time_s"] + r["wall_time_this_call_s"], rel=1e-12)
    assert engine.study_wall_time(out)["wall_time_calls"] == 2


def test_a_folder_of_an_older_version_starts_from_its_summary(tmp_path):
    """A study folder written before wall_time.json existed: its summary's wall time is the start."""
    (tmp_path / "summary.json").write_text(json.dumps({"wall_time_s": 11.23}))
    clock = engine.WallClock(tmp_path)
    assert clock.record(0) == {"wall_time_s": 11.23, "wall_time_this_call_s": 0.0, "runs_this_call": 0}
    assert json.loads((tmp_path / engine.WALL_TIME).read_text())["wall_time_s"] == 11.23


# ----------------------------------------------------------------- report: refusals and order
def test_report_of_a_path_that_does_not_exist_or_a_file(tmp_path, capsys):
    assert main(["report", str(tmp_path / "nowhere")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "does not exist" in err[0] and "nowhere" in err[0], err
    (tmp_path / "f.txt").write_text("x")
    assert main(["report", str(tmp_path / "f.txt")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "is a file" in err[0], err
    assert main(["report", str(tmp_path)]) == 2  # an existing folder of no study
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "not a study folder" in err[0], err


def test_envelope_points_are_reported_in_axis_order_whatever_their_arrival(tmp_path, capsys, model):
    """On several workers the points reach the store in arrival order (17.5 before 15); the report
    and envelope() list them in the axes' order, as the CSV."""
    axes = {"fin_limit_deg": [15.0, 17.5, 20.0], "sigma": [0.026, 0.028]}
    man = rf.manifest("envelope", {"model": engine.model_config(model)})
    tasks = [(f"{a}-{k}", a, v) for a, vs in axes.items() for k, v in enumerate(vs)]
    with StudyStore.open(tmp_path, man) as st:
        for rid, a, v in reversed(tasks):  # the worst arrival order
            st.append(rid, {"axis": a, "value": v, "max_yaw_rate_deg_s": 20.0 + v, "turn_radius_m": 1.0,
                            "binding": "", "status": "Solve_Succeeded"})
    assert env.envelope_order([t[0] for t in reversed(tasks)], axes) == [t[0] for t in tasks]
    rep = summary_mod.study_summary(tmp_path)
    assert [(r["axis"], r["value"]) for r in rep["summary"]["rows"]] == [(a, v) for _, a, v in tasks]
    # resumed with every point stored: envelope() returns them in the axes' order too (its JSON and CSV)
    rows = env.envelope(model.params, axes, RunOptions(tmp_path), manifest=man)
    assert [(r["axis"], r["value"]) for r in rows] == [(a, v) for _, a, v in tasks]
    assert main(["report", str(tmp_path)]) == 0
    lines = [ln.split()[:2] for ln in capsys.readouterr().out.splitlines()[1:] if ln.startswith("    ") and ":" in ln
             and "wall time" not in ln]
    assert lines == [[a, f"{v:g}:"] for _, a, v in tasks]


# ----------------------------------------------------------------- report on every kind of folder
def _circle(tmp_path, build_dir, monkeypatch):
    out = tmp_path / "circle"
    assert main(["simulate", "circle", "--yaw-rate", "10", "--duration", "0.2", "--no-figures", "--out", str(out)]
                + _bd(build_dir)) == 0
    s = json.loads((out / "summary.json").read_text())
    return out, [f"{s['max_cross_track_m']:.6g}"]


def _disturbed(tmp_path, build_dir, monkeypatch):
    out = tmp_path / "dc"
    assert main(["simulate", "disturbed-circle", "--yaw-rate", "30", "--duration", "1", "--no-figures", "--out",
                 str(out)] + _bd(build_dir)) == 0
    s = json.loads((out / "summary.json").read_text())
    return out, [f"{s['rbfnn']['max_cross_track_m']:.6g}", f"{s['smc']['max_cross_track_m']:.6g}"]


def _batch(kind):
    def make(tmp_path, build_dir, monkeypatch):
        out = tmp_path / kind
        assert main(batch_args(kind, out, build_dir)) == 0
        if kind == "montecarlo":
            s = json.loads((out / "summary.json").read_text())
            return out, [f"{s['mean_max_cross_track_m']:.4f}"]
        if kind == "robustness":
            p = json.loads((out / "summary.json").read_text())["success_probability"]
            return out, [("success", p)]
        if kind == "sweep":
            rows = json.loads((out / "sweep.json").read_text())
            return out, [f"{r['final_yaw_rate_deg_s']:.3f}" for r in rows]
        rows = json.loads((out / "envelope.json").read_text())["rows"]
        return out, [f"{rows[0]['max_yaw_rate_deg_s']:.2f}", f"{rows[-1]['max_yaw_rate_deg_s']:.2f}"]
    return make


def _reproduce(tmp_path, build_dir, monkeypatch):
    """``supercav reproduce`` with its studies shortened (0.3 s, one yaw rate each, 2 Monte Carlo runs)
    and its figures made but not rendered (not rendered: below). The report shows every row of its
    table; report.md links the figures of every study."""
    from matplotlib.figure import Figure

    from supercav_casadi.studies import reproduce as rp

    # every study makes its figures from its data (axes, lines, labels: what can fail on a study's
    # numbers) and names its files; the pixels are not drawn: about half of the test's time went to
    # tight_layout and Agg rendering, which test_plotting.py does for every kind of figure
    monkeypatch.setattr(Figure, "tight_layout", lambda self, *a, **k: None)
    monkeypatch.setattr(Figure, "savefig", lambda self, fname, *a, **k: open(fname, "wb").close())
    real_sweep = sweep_study.sweep
    monkeypatch.setattr(rp, "SWEEP_DURATION_S", 0.5)
    monkeypatch.setattr(rp, "disturbed_scenario",
                        lambda base, y, duration=None: presets.disturbed_scenario(base, y, 1.0))
    monkeypatch.setattr(rp, "montecarlo_scenario", lambda base, v: presets.montecarlo_scenario(base, v, duration=0.3))
    monkeypatch.setattr(rp, "sweep", lambda *a, **kw: real_sweep(*a, yaw_rates_deg=(20,), pid_rates_deg=(20,),
                                                                 **kw))
    out = tmp_path / "repro"
    assert main(["reproduce", "--runs", "2", "--workers", "1", "--out", str(out)] + _bd(build_dir)) == 0
    table = json.loads((out / "report.json").read_text())["table"]
    mc = [r["ours"] for r in table if "mean max cross-track" in r["quantity"]]
    assert len(mc) == 1
    md = (out / "report.md").read_text()
    for sub in ("sweep", "disturbed_circle", "montecarlo", f"montecarlo_{presets.PATH_CONTROLLER}"):
        pngs = sorted((out / sub).rglob("*.png"))
        assert pngs, sub
        assert all(f"]({p.relative_to(out).as_posix()})" in md for p in pngs), sub
    return out, mc + ["report.md"] + [f"{r['quantity']}: {r['ours']} (paper: {r['paper']})" for r in table]


KINDS = {"circle": _circle, "disturbed-circle": _disturbed, "sweep": _batch("sweep"),
         "montecarlo": _batch("montecarlo"), "robustness": _batch("robustness"), "envelope": _batch("envelope"),
         "reproduce": _reproduce}


@needs_cc
@pytest.mark.parametrize("kind", list(KINDS))
def test_report_shows_the_stored_numbers_of_every_kind_of_folder(kind, tmp_path, capsys, build_dir, monkeypatch):
    out, expected = KINDS[kind](tmp_path, build_dir, monkeypatch)
    capsys.readouterr()
    assert main(["report", str(out)]) == 0
    text = capsys.readouterr().out
    for e in expected:
        if isinstance(e, tuple):  # robustness: its text is another helper's; the probability in some format
            word, p = e
            line = [ln for ln in text.splitlines() if word in ln]
            assert line and any(f"{p:{f}}" in line[0] for f in (".6g", ".3f", ".2f", ".4f")), text
        else:
            assert e in text, (e, text)
    assert main(["report", str(out), "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["study"] == ("circle" if kind == "circle" else kind)


@needs_cc
def test_report_on_one_run_of_a_disturbed_circle_points_to_its_study(tmp_path, capsys, build_dir):
    out, _ = _disturbed(tmp_path, build_dir, None)
    capsys.readouterr()
    assert main(["report", str(out / "rbfnn")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and f"supercav report {out}" in err[0], err
