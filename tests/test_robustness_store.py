"""Robustness studies, continued: the store and the batch executor (the same rows wherever the
runs ran) and the bound on the kept series.

Split from tests/test_robustness.py (model mismatch, the uncertainty file, the sampler, the
statistics, a small study, the command line) and beside tests/test_robustness_report.py (degenerate studies, the report's table),
so that pytest-xdist's ``--dist loadfile`` can spread the three files over the workers.
"""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

from supercav_casadi.layout import STATE
from supercav_casadi.simulation.closed_loop import ClosedLoop
from supercav_casadi.simulation.scenario import load_scenario
from supercav_casadi.studies import robustness as rb, robustness_report, uncertainty
from supercav_casadi.studies.engine import WALL_TIME
from supercav_casadi.studies.options import RunOptions
from supercav_casadi.studies.store import ROWS, read_study

# the store and criteria tests were measured on the paper's network (its runs of 1 s of the path
# fail a 1.5 m limit; rbfnn_robust, the path default, passes them all)
PAPER = "rbfnn"

needs_cc = pytest.mark.skipif(not (shutil.which("gcc") or shutil.which("cc")),
                              reason="the compiled fast path needs a C compiler (gcc or cc) on PATH")


def _no_wall(rows):
    return [{k: v for k, v in r.items() if k != "wall_time_s"} for r in rows]


# =================================================================== the store and the batch executor
@needs_cc
def test_same_rows_on_local_processes_and_a_dask_cluster_of_2_and_report_reads_the_store(model, tmp_path, build_dir,
                                                                                           capsys):
    """The study's rows are bit-identical wherever the runs ran (the wall time is the one column that
    varies); the series kept follow --keep-series; ``supercav report DIR`` recomputes the study's
    success probability and drivers from the stored rows."""
    pytest.importorskip("distributed")  # part of the test extra: CI has it
    from supercav_casadi.cli import main

    base = ["robustness", "--runs", "4", "--duration", "1", "--seed", "5", "--no-figures", "--json",
            "--build-dir", str(build_dir), "--max-cross-track", "0.4"]
    got = {}
    for name, extra in {"processes": ["--workers", "2"], "local2": ["--scheduler", "local:2"],
                        "none": ["--workers", "1", "--keep-series", "none"]}.items():
        out = tmp_path / name
        assert main(base + ["--out", str(out), *extra]) == 0, name
        summ = json.loads(capsys.readouterr().out)
        st = read_study(out)
        rows = {i: {k: v for k, v in r.items() if k != "wall_time_s"} for i, r in st.rows.items()}
        got[name] = (rows, sorted(st.series_ids), summ)
    ref_rows, ref_series, ref_summ = got["processes"]
    assert sorted(ref_rows) == [0, 1, 2, 3] and len({r["max_cross_track_m"] for r in ref_rows.values()}) == 4
    failed = [i for i, r in ref_rows.items() if not r["passed"]]
    assert 0 < len(failed) < 4, "the 0.4 m criterion must split the runs (1 s of the path: 0.25 to 0.55 m)"
    assert ref_series == sorted({0, *failed})  # first,failed
    assert got["local2"][0] == ref_rows and got["local2"][1] == ref_series
    assert got["none"][0] == ref_rows and got["none"][1] == []
    for name, (_, _, summ) in got.items():
        assert summ["success_probability"] == (4 - len(failed)) / 4, name
        assert summ["drivers"] == ref_summ["drivers"], name
    assert main(["report", str(tmp_path / "local2"), "--json"]) == 0
    rep = json.loads(capsys.readouterr().out)
    assert rep["study"] == "robustness" and rep["rows"] == 4 and rep["series"] == len(ref_series)
    s = rep["summary"]
    assert s["success_probability"] == got["local2"][2]["success_probability"]
    assert s["ci95_wilson"] == got["local2"][2]["ci95_wilson"] and s["drivers"] == got["local2"][2]["drivers"]
    assert s["complete"] and s["kept_series"] == ref_series
    # the kept series is the run's: the max cross-track computed from it is the row's
    d = read_study(tmp_path / "local2").series(failed[-1])
    assert d["t"][-1] == pytest.approx(1.0)
    sc = rb.robustness_scenario(model, load_scenario(), "path", controller=PAPER, duration=1.0)
    ct = ClosedLoop(model, sc).path_for(sc).distance_to(d["x"][:, STATE.index("x_E")], d["x"][:, STATE.index("z_E")])
    assert float(np.max(ct)) == ref_rows[failed[-1]]["max_cross_track_m"]


def test_report_recomputes_from_the_rows_not_the_summary(tmp_path):
    """A robustness folder whose summary.json is gone (a study killed before its end): report still
    gives the success probability of the rows the store holds."""
    from supercav_casadi.studies.summary import study_summary

    model_rows = []
    unc = uncertainty.load_uncertainty()
    for i, ok in enumerate([True, False, True]):
        model_rows.append({"run": i, "seed": i, "params": dict(zip(unc.names, [float(i)] * len(unc.names))),
                           "passed": ok, "reasons": [] if ok else ["cross-track 9.000 m > 3 m"], "stopped": "",
                           "error": "", "max_cross_track_m": 1.0 if ok else 9.0, "wall_time_s": 0.1})
    from supercav_casadi.studies import runfolder as rf
    from supercav_casadi.studies.store import StudyStore

    man = rf.manifest("robustness", {"runs": 5, "criteria": rf.jsonable(unc.criteria),
                                     "uncertainty": {"distributions": rf.jsonable(list(unc.parameters))}})
    with StudyStore.open(tmp_path / "s", man) as st:
        for r in model_rows:
            st.append(r["run"], robustness_report.store_row(r))
    assert robustness_report.read_robustness(tmp_path / "s")["rows"] == model_rows  # reasons and params back as written
    s = study_summary(tmp_path / "s")["summary"]
    assert s["runs"] == 3 and s["passed"] == 2 and s["success_probability"] == 2 / 3
    assert s["failure_reasons"] == {"cross_track": 1} and not s["complete"]
    assert s == s | robustness_report.report(model_rows, unc, unc.criteria)


# =================================================================== the bound on the kept series
def _tight(unc, ct=1.5):
    """The file's criteria with a cross-track limit that fails runs of 1 s of the path (1.07 to 2.43 m)."""
    import dataclasses

    return dataclasses.replace(unc.criteria, max_cross_track_m=ct)


@needs_cc
def test_the_failed_runs_kept_are_the_smallest_ids_on_any_number_of_workers(model, tmp_path, build_dir):
    """8 runs, 4 or more failing, at most 3 series: run 0 and the 2 failed runs with the smallest ids,
    the same ids and the same arrays on 1 and 2 workers; each kept series is its run's (a metric
    recomputed from it is the row's); a failed run not kept never sent its series."""
    unc = uncertainty.load_uncertainty()
    sc = rb.robustness_scenario(model, load_scenario(), "path", controller=PAPER, duration=1.0)
    got = {}
    for w in (1, 2):
        out = tmp_path / f"w{w}"
        s = rb.robustness(model, sc, RunOptions(out, workers=w, build_dir=build_dir, max_series=3, figures=False),
                          rb.RobustnessStudy(unc, runs=8, seed=5, criteria=_tight(unc)))
        got[w] = (s, read_study(out))
    s, st = got[1]
    failed = sorted(i for i, r in st.rows.items() if not r["passed"])
    assert len([i for i in failed if i != 0]) >= 3, f"the bound must bind: failed {failed}"
    want = [0] + [i for i in failed if i != 0][:2]
    assert s["kept_series"] == want and s["max_series"] == 3 and s["keep_series"] == "first,failed"
    assert got[2][0]["kept_series"] == want and sorted(got[2][1].series_ids) == want
    assert sorted(p.name for p in (tmp_path / "w2" / "series").iterdir()) == [f"run_{i:06d}.npz" for i in want]
    for i in want:
        a, b = st.series(i), got[2][1].series(i)
        assert set(a) == set(b) and all(a[k].dtype == b[k].dtype and a[k].tobytes() == b[k].tobytes() for k in a)
        ct = ClosedLoop(model, sc).path_for(sc).distance_to(a["x"][:, STATE.index("x_E")],
                                                             a["x"][:, STATE.index("z_E")])
        assert float(np.max(ct)) == st.rows[i]["max_cross_track_m"]
    # the rows are the same wherever they ran: only which series are kept depends on the bound
    assert _no_wall(list(st.rows[i] for i in range(8))) == _no_wall(list(got[2][1].rows[i] for i in range(8)))


@needs_cc
def test_a_rerun_that_gives_another_row_is_a_loud_error(model, tmp_path, build_dir):
    """The failed runs are re-run for their series; a row that differs from the stored one stops the
    study naming the run (here the stored row is tampered with), and no series is added."""
    from supercav_casadi.studies.records import line
    from supercav_casadi.studies.store import SeriesMismatch

    unc = uncertainty.load_uncertainty()
    sc = rb.robustness_scenario(model, load_scenario(), "path", controller=PAPER, duration=1.0)
    out = tmp_path / "s"
    study = rb.RobustnessStudy(unc, runs=4, seed=5, criteria=_tight(unc))
    opts = RunOptions(out, workers=1, figures=False, build_dir=build_dir)
    s = rb.robustness(model, sc, opts.with_(keep="first"), study)
    assert s["kept_series"] == [0] and any(not r["passed"] for i, r in read_study(out).rows.items() if i)
    st = read_study(out)
    bad = min(i for i, r in st.rows.items() if not r["passed"] and i != 0)
    lines = (out / ROWS).read_text().splitlines(keepends=True)
    k = next(n for n, ln in enumerate(lines) if json.loads(ln)["id"] == bad)
    rec = json.loads(lines[k])
    del rec["sha256"]
    rec["row"]["max_cross_track_m"] += 1e-9
    lines[k] = line(rec).decode()  # with its checksum made anew: else the line is set aside and the run redone
    (out / ROWS).write_text("".join(lines))
    with pytest.raises(SeriesMismatch, match=f"run {bad} re-run for its series gave another row .*max_cross_track_m"):
        rb.robustness(model, sc, opts, study)  # the default first,failed: re-runs run `bad`
    assert read_study(out).series_ids == [0] and not (out / "series" / f"run_{bad:06d}.npz").exists()


@needs_cc
def test_killed_while_rerunning_for_the_series_resumes_with_none_lost_or_doubled(model, tmp_path, build_dir):
    """12 runs that all fail (a 0.5 m criterion), every series kept (--max-series 12): the study is
    SIGKILLed once the re-runs have added a series; the same command again re-runs only the series
    not recorded, and the folder equals an uninterrupted study's."""
    out = tmp_path / "killed"
    cmd = [sys.executable, "-m", "supercav_casadi", "robustness", "--controller", PAPER, "--runs", "12", "--duration", "2",
           "--seed", "3", "--workers", "1", "--max-cross-track", "0.5", "--max-series", "12", "--out", str(out),
           "--build-dir", str(build_dir), "--no-figures"]
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)
    rows_path = out / ROWS
    t0 = time.monotonic()
    while time.monotonic() - t0 < 240 and proc.poll() is None:
        if rows_path.exists() and '"kind":"series"' in rows_path.read_text():
            break
        time.sleep(0.01)
    os.killpg(proc.pid, signal.SIGKILL)
    proc.wait()
    st = read_study(out)
    assert sorted(st.rows) == list(range(12)) and not any(r["passed"] for r in st.rows.values())
    assert 2 <= len(st.series_ids) < 12, f"the kill must come during the re-runs: {st.series_ids}"
    before = {i: st.series(i) for i in st.series_ids}
    r = subprocess.run(cmd + ["--json"], capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr[-2000:]
    assert "resuming, 12 of 12 runs already done" in r.stderr
    assert f"{12 - len(before)} run(s) run again for the series kept" in r.stderr
    recs = [json.loads(line) for line in rows_path.read_text().splitlines()]
    rows = [x["id"] for x in recs if "row" in x]
    added = [x["id"] for x in recs if x.get("kind") == "series"]
    assert sorted(rows) == list(range(12))  # no run lost or doubled
    assert sorted(added + [x["id"] for x in recs if "row" in x and x["series"]]) == list(range(12))  # each once
    assert json.loads(r.stdout)["kept_series"] == list(range(12))
    back = read_study(out)
    ref = tmp_path / "whole"
    unc = uncertainty.load_uncertainty()
    rb.robustness(model, rb.robustness_scenario(model, load_scenario(), "path", controller=PAPER, duration=2.0),
                  RunOptions(ref, workers=1, build_dir=build_dir, max_series=12, figures=False),
                  rb.RobustnessStudy(unc, runs=12, seed=3, criteria=_tight(unc, 0.5)))
    whole = read_study(ref)
    assert _no_wall([back.rows[i] for i in range(12)]) == _no_wall([whole.rows[i] for i in range(12)])
    for i in range(12):
        a, b = back.series(i), whole.series(i)
        assert all(a[k].tobytes() == b[k].tobytes() for k in b), i
        if i in before:  # kept as they were before the kill
            assert all(a[k].tobytes() == before[i][k].tobytes() for k in a), i


@needs_cc
def test_bytes_per_run_of_the_default_policy_meet_the_10000_run_target(model, tmp_path, build_dir):
    """A short robustness study (6 runs of 1 s of the path, a tight criterion failing some) with the
    default --keep-series first,failed --max-series 10, measured and scaled to 10,000 runs of the
    21 s Section 4.3 path (21,001 steps): rows and series per step as measured, the number of series
    the default plan keeps at the shipped file's failure fraction (125 of 200 runs of the 21 s path
    failed, seed 0) and at the worst case (every run fails). Target: <= 200 MB."""
    from supercav_casadi.studies import runfolder as rf
    from supercav_casadi.studies.series import SeriesPlan
    from supercav_casadi.studies.store import SERIES

    unc = uncertainty.load_uncertainty()
    sc = rb.robustness_scenario(model, load_scenario(), "path", controller=PAPER, duration=1.0)
    out = tmp_path / "s"
    runs = 6
    s = rb.robustness(model, sc, RunOptions(out, workers=1, build_dir=build_dir, figures=False),
                      rb.RobustnessStudy(unc, runs=runs, seed=5, criteria=_tight(unc)))
    st = read_study(out)
    failed = [i for i, r in st.rows.items() if not r["passed"]]
    assert 0 < len(failed) < runs
    assert s["kept_series"] == SeriesPlan().chosen(runs, failed) == sorted({0, *failed})  # the default plan, applied
    recs = (out / ROWS).read_bytes().splitlines(keepends=True)
    row_bytes = sum(len(x) for x in recs if b'"row"' in x) / runs
    series_rec = max(len(x) for x in recs if b'"kind":"series"' in x)
    steps = len(st.series(0)["t"])
    per_step = np.mean([p.stat().st_size for p in (out / SERIES).iterdir()]) / steps
    fixed = sum((out / f).stat().st_size for f in (rf.MANIFEST, "summary.json", "report.md", WALL_TIME))
    assert row_bytes < 1500, row_bytes  # about 0.7 kB
    assert 300 < per_step < 600, per_step  # 70 float64 a step of noisy numbers: hardly compressed
    for frac in (0.625, 1.0):
        n_failed = int(frac * 10_000)
        n_series = len(SeriesPlan().chosen(10_000, range(10_000 - n_failed, 10_000)))
        big = fixed + 10_000 * row_bytes + n_series * (per_step * 21_001 + series_rec)
        assert n_series == 10 and big <= 200e6, (frac, n_series, big)
    for f in out.iterdir():  # the folder holds the store, the summary and its report only (no figures asked)
        assert f.name in {rf.MANIFEST, ROWS, SERIES, "summary.json", "report.md", WALL_TIME}, f.name


@needs_cc
def test_bench_robustness_runs_the_default_series_policy_and_reports_the_folder_size(model, build_dir):
    """``supercav bench``'s robustness study is the user's default (first,failed within 10 series), not a
    lighter special case, and says how large its folder was (2 runs of the 21 s path: one or two series
    of about 10 MB and two rows)."""
    from supercav_casadi.studies.bench_batch import bench_robustness

    b = bench_robustness(model, RunOptions(workers=1, build_dir=build_dir), runs=2, profile_runs=1)
    assert (b["keep_series"], b["max_series"]) == ("first,failed", 10)
    assert 1 <= b["kept_series"] <= 2 and b["runs"] == 2
    assert b["kept_series"] * 1e6 < b["store_bytes"] < b["kept_series"] * 15e6 + 1e5
    assert b["store_bytes_per_run"] == b["store_bytes"] / 2


def test_the_table_of_a_study_where_every_run_failed(tmp_path):
    """Every run failed: no failure-rate spread to rank by (None in the report); the table says
    'undefined' instead of failing on it, and names the series kept."""
    from supercav_casadi.studies import texts

    unc = uncertainty.load_uncertainty()
    rows = [{"run": i, "seed": i, "params": dict(zip(unc.names, [float(i)] * len(unc.names))), "passed": False,
             "reasons": ["cross-track 9.000 m > 3 m"], "stopped": "", "error": "", "max_cross_track_m": 9.0 + i}
            for i in range(6)]
    summ = robustness_report.report(rows, unc, unc.criteria)
    assert all(d["failure_rate_range"] is None and d["failure_rate_by_quintile"] == [1.0] * 5 for d in summ["drivers"])
    summ |= {"maneuver": "path", "controller_knows_vehicle": False, "wall_time_s": 1.0, "workers": 1,
             "kept_series": [0, 1, 2], "keep_series": "first,failed", "max_series": 3}
    t = texts.robustness_text(summ, tmp_path)
    assert "0/6 runs pass" in t and "quintiles undefined (1.00 1.00 1.00 1.00 1.00)" in t
    assert "kept series: 3 (--keep-series first,failed --max-series 3): runs 0 1 2" in t
