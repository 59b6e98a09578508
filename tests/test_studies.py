"""Tests of the study drivers and their run folders (``supercav_casadi.studies``: circle, montecarlo, engine)
and of the ``supercav simulate`` / ``montecarlo`` commands.

Short runs (1 s of simulated time) on the compiled fast path; one build folder
for the whole session (libraries are cached by a hash of their code).
"""

from __future__ import annotations

import csv
import json
import math
import shutil

import numpy as np
import pytest

from supercav_casadi.cli import main
from supercav_casadi.layout import DEFLECTIONS, STATE
from supercav_casadi.params import MODELS_DIR
from supercav_casadi.simulation.closed_loop import LOG
from supercav_casadi.simulation.runner import SimOptions, simulate
from supercav_casadi.simulation.scenario import load_scenario
from supercav_casadi.studies import circle as circle_study, engine, montecarlo as mc_study, runfolder as rf
from supercav_casadi.studies.options import RunOptions
from supercav_casadi.studies.store import read_study

HAVE_CC = (shutil.which("gcc") or shutil.which("cc")) is not None
pytestmark = pytest.mark.skipif(not HAVE_CC, reason="the studies run the compiled fast path: needs gcc or cc on PATH")

DEG = math.pi / 180.0
SUMMARY_KEYS = ("max_cross_track_m", "rmse_cross_track_m", "final_yaw_rate_deg_s", "max_abs_roll_rate_deg_s",
                "planing_time_fraction", "allocation_failures", "max_allocation_residual", "sim_time_s",
                "wall_time_s")
MC_KEYS = ("runs", "mean_max_cross_track_m", "mean_rmse_cross_track_m", "wall_time_s")
SECTION43 = str(MODELS_DIR / "paths" / "section43.toml")




@pytest.fixture(scope="module")
def circle_run(model, build_dir):
    sc = load_scenario(controller="rbfnn", yaw_rate=20 * DEG, duration=1.0)
    return sc, simulate(model, sc, SimOptions(backend="fast", build_dir=build_dir))


def mc_scenario(duration=1.0):
    """The Section 4.3 scenario of ``supercav montecarlo``, shortened."""
    return load_scenario(guidance="los", path_file=SECTION43, duration=duration, disturbance="dq1",
                         noise_q=0.25 * DEG)


# ----------------------------------------------------------------- write_run
def test_write_run_folder(tmp_path, model, circle_run):
    sc, res = circle_run
    out = rf.write_run(tmp_path / "run", model, sc, res, figures=False)
    assert out == tmp_path / "run"
    assert sorted(p.name for p in out.iterdir()) == ["config.json", "summary.json", "timeseries.csv",
                                                     "timeseries.npz"]

    cfg = json.loads((out / "config.json").read_text())
    assert cfg["vehicle"]["V"] == model.params.V
    assert cfg["vehicle"]["m0"] == model.params.m0
    assert cfg["scenario"]["controller"] == "rbfnn"
    assert cfg["scenario"]["yaw_rate"] == pytest.approx(20 * DEG)
    assert cfg["scenario"]["smc"]["C_psi"] == 10.0
    assert cfg["scenario"]["rbf"]["gamma_q"] == 0.04
    assert cfg["state_layout"] == list(STATE.names)
    assert cfg["deflection_layout"] == list(DEFLECTIONS.names)
    assert cfg["log_layout"] == list(LOG.names)
    assert "casadi" in cfg and "package" in cfg

    d = np.load(out / "timeseries.npz")
    for k in ("t", "x", "delta", "adaptive", "log"):
        np.testing.assert_array_equal(d[k], getattr(res, k), err_msg=k)
    assert list(d["state_names"]) == list(STATE.names)
    assert list(d["deflection_names"]) == list(DEFLECTIONS.names)
    assert list(d["log_names"]) == list(LOG.names)

    with (out / "timeseries.csv").open() as fh:
        rows = list(csv.reader(fh))
    header = ["t"] + list(STATE.names) + list(DEFLECTIONS.names) + list(LOG.names)
    assert rows[0] == header
    body = np.array(rows[1:], float)
    n = sc.n_steps
    assert body.shape == (n, len(header))  # one row per step
    np.testing.assert_allclose(body[:, 0], res.t[:n], rtol=0, atol=1e-9)
    xs = slice(1, 1 + STATE.size)
    ds = slice(xs.stop, xs.stop + 6)
    np.testing.assert_allclose(body[:, xs], res.x[:n], rtol=1e-8, atol=1e-12)
    # the deflections of a row are those applied over the step that starts at its time
    np.testing.assert_allclose(body[:, ds], res.delta[1:n + 1], rtol=1e-8, atol=1e-12)
    np.testing.assert_allclose(body[:, ds.stop:], res.log, rtol=1e-8, atol=1e-12)

    summ = json.loads((out / "summary.json").read_text())
    for k in SUMMARY_KEYS:
        assert k in summ, k
    assert summ["sim_time_s"] == pytest.approx(1.0)
    assert summ["allocation_failures"] == 0
    assert summ["final_yaw_rate_deg_s"] == pytest.approx(res.summary["final_yaw_rate_deg_s"])


def test_write_run_extra_and_overwrite(tmp_path, model, circle_run):
    sc, res = circle_run
    out = tmp_path / "run"
    rf.write_run(out, model, sc, res, figures=False, extra={"note": "first", "v": np.float64(2.0)})
    rf.write_run(out, model, sc, res, figures=False, extra={"note": "second"})
    cfg = json.loads((out / "config.json").read_text())
    assert cfg["extra"] == {"note": "second"}
    assert not list(out.glob("*.tmp"))


# ----------------------------------------------------------------- CLI simulate
def test_cli_simulate_circle_json(tmp_path, capsys, build_dir):
    out = tmp_path / "circle"
    rc = main(["simulate", "circle", "--yaw-rate", "20", "--duration", "1", "--out", str(out), "--json",
               "--no-figures", "--build-dir", str(build_dir)])
    captured = capsys.readouterr()
    assert rc == 0, captured.err
    summ = json.loads(captured.out)
    for k in SUMMARY_KEYS:
        assert k in summ, k
    assert summ["sim_time_s"] == pytest.approx(1.0)
    assert summ["controller"] == "rbfnn"
    assert summ["yaw_rate_command_deg_s"] == pytest.approx(20.0)
    assert summ["stopped"] == ""
    assert (out / "summary.json").exists() and (out / "timeseries.csv").exists()
    assert not list(out.glob("*.png"))
    assert json.loads((out / "summary.json").read_text())["max_cross_track_m"] == summ["max_cross_track_m"]


def test_cli_simulate_bad_duration_exits_2(tmp_path, capsys):
    rc = main(["simulate", "circle", "--yaw-rate", "20", "--duration", "-1", "--out", str(tmp_path / "x"),
               "--json", "--no-figures"])
    assert rc == 2
    assert "--duration" in capsys.readouterr().err


# ----------------------------------------------------------------- disturbed circle (the sweep: test_sweep_store.py)
def test_disturbed_circle_writes_every_controller(tmp_path, model, build_dir):
    """The paper's two (rbfnn, smc) and, beside them, rbfnn_robust."""
    sc = load_scenario(yaw_rate=30 * DEG, duration=1.0)
    r = circle_study.disturbed_circle(model, sc, RunOptions(tmp_path / "dc", build_dir=build_dir, figures=False))
    assert set(r["results"]) == {"rbfnn", "smc", "rbfnn_robust"}
    for ctrl in ("rbfnn", "smc", "rbfnn_robust"):
        assert r["results"][ctrl].summary["disturbance"] == "paper"
        assert (tmp_path / "dc" / ctrl / "summary.json").exists()
    summ = json.loads((tmp_path / "dc" / "summary.json").read_text())
    assert summ["paper"] == {"rbfnn_max_deviation_m": 1.4310, "smc_max_deviation_m": 10.9948}
    assert summ["rbfnn"]["max_cross_track_m"] == r["results"]["rbfnn"].summary["max_cross_track_m"]


# ----------------------------------------------------------------- Monte Carlo
def _store_lines(out):
    return (out / "rows.jsonl").read_text().splitlines()


def _no_wall(row):
    return {k: v for k, v in row.items() if k != "wall_time_s"}


def test_montecarlo_resumes_only_the_missing_run(tmp_path, model, build_dir):
    out = tmp_path / "mc"
    sc = mc_scenario()
    s1 = mc_study.montecarlo(model, sc, RunOptions(out, workers=2, build_dir=build_dir, figures=False), runs=3)
    assert s1["runs"] == 3 and s1["complete"] and not s1["interrupted"]
    first = read_study(out).rows
    assert list(sorted(first)) == [0, 1, 2] and [first[i]["run"] for i in range(3)] == [0, 1, 2]
    for row in first.values():
        assert row["sim_time_s"] == pytest.approx(1.0) and row["stopped"] == ""
        assert row["guidance"] == "los" and row["disturbance"] == "dq1"
    # different seeds, different noise, different runs
    assert len({row["max_cross_track_m"] for row in first.values()}) == 3
    assert s1["kept_series"] == [0]  # the default: the first run and the failed ones (none)
    assert sorted(p.name for p in (out / "series").iterdir()) == ["run_000000.npz"]

    # a study killed after runs 0 and 2: run 1's line never came
    lines = _store_lines(out)
    keep = [ln for ln in lines if json.loads(ln)["id"] != 1]
    (out / "rows.jsonl").write_text("\n".join(keep) + "\n")
    s2 = mc_study.montecarlo(model, sc, RunOptions(out, workers=1, build_dir=build_dir, figures=False), runs=3)
    assert s2["runs"] == 3 and s2["complete"]
    after = _store_lines(out)
    assert after[:2] == keep  # runs 0 and 2 were not redone (their lines are untouched)
    assert len(after) == 3 and json.loads(after[2])["id"] == 1
    redone = read_study(out).rows[1]
    assert _no_wall(redone) == _no_wall(first[1])  # the same seed gives the same run, exactly
    assert s2["mean_max_cross_track_m"] == pytest.approx(s1["mean_max_cross_track_m"], rel=1e-12)
    assert s2["mean_rmse_cross_track_m"] == pytest.approx(s1["mean_rmse_cross_track_m"], rel=1e-12)
    summ = json.loads((out / "summary.json").read_text())
    assert summ["runs"] == 3
    with (out / "montecarlo.csv").open() as fh:
        assert [int(r["run"]) for r in csv.DictReader(fh)] == [0, 1, 2]


def test_montecarlo_keeps_finished_runs_when_extended(tmp_path, model, build_dir):
    """An interrupted study (2 of 4 done) computes only the 2 missing runs."""
    out = tmp_path / "mc"
    sc = mc_scenario()
    s1 = mc_study.montecarlo(model, sc, RunOptions(out, workers=1, build_dir=build_dir, figures=False), runs=2)
    assert s1["runs"] == 2
    before = _store_lines(out)
    s2 = mc_study.montecarlo(model, sc, RunOptions(out, workers=2, build_dir=build_dir, figures=False), runs=4)
    after = _store_lines(out)
    assert s2["runs"] == 4 and s2["runs_requested"] == 4 and s2["complete"]
    assert after[:2] == before and sorted(json.loads(ln)["id"] for ln in after[2:]) == [2, 3]


def test_montecarlo_keep_series_and_the_figures_from_the_kept_series(tmp_path, model, build_dir):
    out = tmp_path / "mc"
    s = mc_study.montecarlo(model, mc_scenario(0.5),
                            RunOptions(out, workers=1, build_dir=build_dir, keep="all", figures=True), runs=3)
    assert s["kept_series"] == [0, 1, 2]
    st = read_study(out)
    for i in range(3):
        d = st.series(i)
        assert set(d) >= {"t", "x", "delta", "adaptive", "log"}
        assert d["x"].dtype == np.float64 and len(d["t"]) == 501
    # the kept series is the run: its metric recomputed from the series is the row's
    x = st.series(2)["x"]
    assert float(np.degrees(np.max(np.abs(x[:, STATE.index("p")])))) == st.rows[2]["max_abs_roll_rate_deg_s"]
    assert sorted(p.name for p in out.glob("mc_*.png")) == sorted(
        ["mc_paths.png", "mc_errors.png", "mc_actuators.png", "mc_fin_efficiency.png", "mc_velocities.png",
         "mc_disturbance.png", "mc_sliding_surface.png"])
    out2 = tmp_path / "none"
    s = mc_study.montecarlo(model, mc_scenario(0.5),
                            RunOptions(out2, workers=1, build_dir=build_dir, keep="none", figures=True), runs=2)
    assert s["kept_series"] == [] and not list((out2 / "series").iterdir()) and not list(out2.glob("*.png"))
    assert [_no_wall(r) for r in read_study(out2).rows.values()] == [_no_wall(st.rows[i]) for i in (0, 1)]


def test_montecarlo_refuses_a_folder_of_the_per_run_file_layout(tmp_path, model, build_dir):
    """A folder written before the store (its manifest lacks the store layout) is refused, not mixed."""
    from supercav_casadi.studies import runfolder as rf

    out = tmp_path / "mc"
    sc = mc_scenario().with_(seed=0)
    old = engine._manifest("montecarlo", model, sc)
    rf.prepare_study_folder(out, old)
    (out / "runs").mkdir()
    with pytest.raises(rf.ManifestMismatch, match="layout"):
        mc_study.montecarlo(model, mc_scenario(), RunOptions(out, workers=1, build_dir=build_dir, figures=False),
                            runs=1)


def test_montecarlo_records_each_runs_seed(tmp_path, model, build_dir):
    out = tmp_path / "mc"
    mc_study.montecarlo(model, mc_scenario(), RunOptions(out, workers=1, build_dir=build_dir, figures=False), runs=2,
                        seed=10)
    rows = read_study(out).rows
    assert [rows[i]["seed"] for i in range(2)] == [10, 11]


def test_cli_montecarlo_json_and_report(tmp_path, capsys, build_dir):
    out = tmp_path / "mc"
    rc = main(["montecarlo", "--runs", "2", "--workers", "1", "--duration", "1", "--out", str(out), "--json",
               "--no-figures", "--build-dir", str(build_dir)])
    captured = capsys.readouterr()
    assert rc == 0, captured.err
    summ = json.loads(captured.out)
    for k in MC_KEYS:
        assert k in summ, k
    assert summ["runs"] == 2 and summ["complete"]
    assert math.isfinite(summ["mean_max_cross_track_m"]) and summ["mean_max_cross_track_m"] >= 0
    assert summ["mean_rmse_cross_track_m"] <= summ["mean_max_cross_track_m"]
    assert summ["path_length_m"] == pytest.approx(1575.0)
    assert summ["paper"] == {"mean_max_cross_track_m": 2.1938, "mean_rmse_cross_track_m": 1.0635}
    rows = read_study(out).rows
    assert summ["mean_max_cross_track_m"] == pytest.approx(np.mean([r["max_cross_track_m"] for r in rows.values()]))
    # supercav report: the same summary, its statistics recomputed from the store's rows
    (out / "summary.json").write_text(json.dumps(summ | {"mean_max_cross_track_m": 99.0}))
    assert main(["report", str(out), "--json"]) == 0
    rep = json.loads(capsys.readouterr().out)
    assert rep["study"] == "montecarlo" and rep["rows"] == 2 and rep["series"] == 1
    for k, v in summ.items():
        assert rep["summary"][k] == v, k
    assert main(["report", str(out)]) == 0
    text = capsys.readouterr().out
    assert "montecarlo study" in text and f"{summ['mean_max_cross_track_m']:.4f}" in text
    assert main(["report", str(tmp_path)]) == 2
    assert "not a study folder" in capsys.readouterr().err


def test_cli_montecarlo_bad_runs_exits_2(tmp_path, capsys):
    rc = main(["montecarlo", "--runs", "0", "--out", str(tmp_path / "mc"), "--json", "--no-figures"])
    assert rc == 2
    assert "--runs" in capsys.readouterr().err


def test_read_run_returns_what_write_run_wrote(tmp_path, model, circle_run):
    from supercav_casadi.studies.runfolder import read_run

    sc, res = circle_run
    out = rf.write_run(tmp_path / "run", model, sc, res, figures=False)
    back = read_run(out)
    for k in ("t", "x", "delta", "adaptive", "log"):
        np.testing.assert_array_equal(getattr(back, k), getattr(res, k), err_msg=k)
    assert back.summary["max_cross_track_m"] == res.summary["max_cross_track_m"]
    (out / "timeseries.npz").write_bytes(b"PK\x03\x04 truncated")
    with pytest.raises(ValueError, match="damaged"):
        read_run(out)
