"""The Section 4.1 sweep as a study store: rows, series, resume, failed cases, read-back.

Short turns (0.5 s, the cases rbfnn 10 and 20 deg/s and pid 20 deg/s, as in
tests/test_batch.py, so the compiled loops come from the session's build
folder). A failed case is made by replacing the one simulation call of the
sweep (``sweep_study._run`` in this process; forked workers inherit it).
"""

from __future__ import annotations

import csv
import json
import math
import shutil

import numpy as np
import pytest

from supercav_casadi.cli import main
from supercav_casadi.simulation.runner import SimOptions, simulate
from supercav_casadi.simulation.scenario import load_scenario
from supercav_casadi.studies import engine, runfolder as rf, sweep as sweep_study
from supercav_casadi.studies.options import RunOptions
from supercav_casadi.studies.store import read_study

HAVE_CC = (shutil.which("gcc") or shutil.which("cc")) is not None
pytestmark = pytest.mark.skipif(not HAVE_CC, reason="the sweep runs the compiled fast path: needs gcc or cc")

YAW, PID = (10, 20), (20,)
IDS = ["rbfnn_10", "rbfnn_20", "pid_20"]


def _sc():
    return load_scenario(duration=0.5)


def _sweep(model, out, build_dir, **kw):
    return sweep_study.sweep(model, _sc(), RunOptions(out, build_dir=build_dir, figures=False, **kw),
                             yaw_rates_deg=YAW, pid_rates_deg=PID)


def _ids(out):
    return [json.loads(ln)["id"] for ln in (out / "rows.jsonl").read_text().splitlines()]


_REAL_RUN = sweep_study._run


class _Counting:
    """``sweep_study._run`` counting its cases, failing the cases in ``fail`` with RuntimeError."""

    def __init__(self, fail=(), message="solver diverged"):
        self.calls, self.fail, self.message = [], set(fail), message
        self.real = _REAL_RUN

    def __call__(self, model, sc, *a, **kw):
        case = f"{sc.controller}_{math.degrees(sc.yaw_rate):g}"
        self.calls.append(case)
        if case in self.fail:
            raise RuntimeError(self.message)
        return self.real(model, sc, *a, **kw)


@pytest.fixture(scope="module")
def reference(model, build_dir, tmp_path_factory):
    """One uninterrupted sweep: the rows every other test compares with."""
    out = tmp_path_factory.mktemp("sweep_ref") / "sweep"
    r = _sweep(model, out, build_dir)
    return out, r


def _no_wall(rows):
    return [{k: v for k, v in r.items() if k != "wall_time_s"} for r in rows]


def test_the_sweep_folder_is_a_store_with_one_row_and_series_per_case(reference, model, build_dir):
    out, r = reference
    assert _ids(out) == IDS
    assert sorted(p.name for p in (out / "series").iterdir()) == sorted(f"run_{i}.npz" for i in IDS)
    assert not any(p.is_dir() for p in out.iterdir() if p.name != "series")  # no per-case run folders
    assert [(row["controller"], row["yaw_rate_deg_s"]) for row in r["rows"]] == [("rbfnn", 10), ("rbfnn", 20),
                                                                                ("pid", 20)]
    # exact read-back: the store, sweep.json, the API and the report give the rows written
    st = read_study(out)
    assert [st.rows[i] for i in IDS] == r["rows"]
    assert json.loads((out / "sweep.json").read_text()) == r["rows"]
    with (out / "sweep.csv").open() as fh:
        table = list(csv.DictReader(fh))
    assert [t["controller"] for t in table] == ["rbfnn", "rbfnn", "pid"]
    assert [float(t["final_yaw_rate_deg_s"]) for t in table] == [row["final_yaw_rate_deg_s"] for row in r["rows"]]
    back = sweep_study.read_sweep(out)
    assert back["rows"] == r["rows"] and back["complete"] and back["kept_series"] == IDS
    assert list(back["results"]) == ["10 deg/s", "20 deg/s"] and list(back["pid"]) == ["20 deg/s"]
    # the kept series is the run, bit for bit
    direct = simulate(model, _sc().with_(yaw_rate=math.radians(20), disturbance="none"),
                      SimOptions(build_dir=build_dir))
    for name in ("t", "x", "delta", "adaptive", "log"):
        assert np.array_equal(getattr(back["results"]["20 deg/s"], name), getattr(direct, name)), name
    assert {k: v for k, v in direct.summary.items() if k != "wall_time_s"} == {
        k: v for k, v in r["rows"][1].items() if k not in ("wall_time_s", "yaw_rate_deg_s")}


def test_report_of_a_sweep_folder_gives_the_stored_rows(reference, capsys):
    out, r = reference
    assert main(["report", str(out), "--json"]) == 0
    d = json.loads(capsys.readouterr().out)
    assert d["study"] == "sweep" and d["rows"] == 3 and d["series"] == 3
    assert d["summary"]["rows"] == r["rows"] and d["summary"]["complete"] is True
    assert main(["report", str(out)]) == 0
    text = capsys.readouterr().out
    assert "pid       20 deg/s: final" in text and "incomplete" not in text


def test_an_interrupted_sweep_resumes_without_redoing_a_finished_case(reference, model, build_dir, tmp_path,
                                                                      monkeypatch):
    out = tmp_path / "sweep"

    def stop_at_the_second_case(msg):
        if msg.startswith("sweep rbfnn 20 deg/s: building"):
            raise KeyboardInterrupt

    with pytest.raises(engine.StudyInterrupted, match="1 finished cases kept"):
        _sweep(model, out, build_dir, progress=stop_at_the_second_case)
    assert _ids(out) == ["rbfnn_10"]
    assert len(json.loads((out / "sweep.json").read_text())) == 1  # the tables of what was kept
    before = (out / "rows.jsonl").read_bytes()
    kept = (out / "series" / "run_rbfnn_10.npz").stat().st_mtime_ns
    count = _Counting()
    monkeypatch.setattr(sweep_study, "_run", count)
    said = []
    r = _sweep(model, out, build_dir, progress=said.append)
    assert count.calls == ["rbfnn_20", "pid_20"]  # only the missing cases ran
    assert "sweep: resuming, 1 of 3 cases already done" in said
    assert (out / "rows.jsonl").read_bytes().startswith(before) and _ids(out) == IDS
    assert (out / "series" / "run_rbfnn_10.npz").stat().st_mtime_ns == kept
    assert _no_wall(r["rows"]) == _no_wall(reference[1]["rows"])
    count.calls.clear()
    _sweep(model, out, build_dir)  # complete: nothing runs again
    assert count.calls == [] and _ids(out) == IDS


def test_a_failed_case_is_recorded_the_others_complete_and_a_repeated_error_is_not_retried(
        reference, model, build_dir, tmp_path, monkeypatch):
    out = tmp_path / "sweep"
    count = _Counting(fail={"rbfnn_20"})
    monkeypatch.setattr(sweep_study, "_run", count)
    r = _sweep(model, out, build_dir)
    assert count.calls == IDS
    rows = {row["controller"] + "_" + format(row["yaw_rate_deg_s"], "g"): row for row in r["rows"]}
    assert rows["rbfnn_20"] == {"controller": "rbfnn", "yaw_rate_deg_s": 20, "error": "RuntimeError: solver diverged",
                                "attempts": 1, "error_repeated": False}
    assert _no_wall([rows["rbfnn_10"], rows["pid_20"]]) == _no_wall([reference[1]["rows"][0], reference[1]["rows"][2]])
    assert sorted(p.name for p in (out / "series").iterdir()) == ["run_pid_20.npz", "run_rbfnn_10.npz"]
    back = sweep_study.read_sweep(out, series=False)
    assert back["failed_cases"] == ["rbfnn_20"] and not back["complete"]
    # run again: only the failed case is retried; the same error twice makes it deterministic
    count.calls.clear()
    r = _sweep(model, out, build_dir)
    assert count.calls == ["rbfnn_20"]
    assert r["rows"][1] == {"controller": "rbfnn", "yaw_rate_deg_s": 20, "error": "RuntimeError: solver diverged",
                            "attempts": 2, "error_repeated": True}
    count.calls.clear()
    _sweep(model, out, build_dir)
    assert count.calls == []  # not retried forever
    assert json.loads((out / "sweep.json").read_text())[1]["attempts"] == 2


def test_a_transient_failure_is_repaired_by_running_again(reference, model, build_dir, tmp_path, monkeypatch):
    out = tmp_path / "sweep"
    monkeypatch.setattr(sweep_study, "_run", _Counting(fail={"pid_20"}, message="No space left on device"))
    _sweep(model, out, build_dir)
    assert sweep_study.read_sweep(out, series=False)["failed_cases"] == ["pid_20"]
    count = _Counting()  # the disk has room again
    monkeypatch.setattr(sweep_study, "_run", count)
    r = _sweep(model, out, build_dir)
    assert count.calls == ["pid_20"]
    assert _no_wall(r["rows"]) == _no_wall(reference[1]["rows"])
    st = read_study(out)
    assert list(st.rows) == IDS and st.series_ids == IDS  # the retried row reads back at its case's place
    assert [st.rows[i] for i in IDS] == r["rows"] == json.loads((out / "sweep.json").read_text())


def test_the_same_rows_with_one_and_two_workers(reference, model, build_dir, tmp_path):
    r = _sweep(model, tmp_path / "w2", build_dir, workers=2)
    assert _no_wall(r["rows"]) == _no_wall(reference[1]["rows"])
    assert sorted(_ids(tmp_path / "w2")) == sorted(IDS)  # in the order they finished
    st = read_study(tmp_path / "w2")
    for cid in IDS:
        a, b = st.series(cid), read_study(reference[0]).series(cid)
        assert all(np.array_equal(a[k], b[k]) for k in ("t", "x", "delta", "adaptive", "log")), cid


def test_keep_series_policy_and_figures_from_the_store(model, build_dir, tmp_path):
    out = tmp_path / "first"
    r = sweep_study.sweep(model, _sc(), RunOptions(out, build_dir=build_dir, keep="first", figures=True),
                          yaw_rates_deg=YAW, pid_rates_deg=PID)
    assert read_study(out).series_ids == ["rbfnn_10"]
    assert list(r["results"]) == ["10 deg/s"] and r["pid"] == {}
    assert (out / "sweep_positions.png").stat().st_size > 0 and not (out / "pid_velocities.png").exists()
    with pytest.raises(ValueError, match="--keep-series"):
        _sweep(model, tmp_path / "bad", build_dir, keep="some")


def test_a_folder_of_another_configuration_or_layout_is_refused(reference, model, build_dir, tmp_path):
    out, _ = reference
    with pytest.raises(rf.ManifestMismatch, match="yaw_rates_deg"):
        sweep_study.sweep(model, _sc(), RunOptions(out, build_dir=build_dir, figures=False), yaw_rates_deg=(10, 30),
                          pid_rates_deg=PID)
    old = tmp_path / "old"  # a sweep folder of the per-case layout (no "layout" in its manifest)
    man = json.loads((out / "manifest.json").read_text())
    del man["config"]["layout"]
    man["hash"] = "of-the-per-case-layout"
    old.mkdir()
    (old / "manifest.json").write_text(json.dumps(man))
    with pytest.raises(rf.ManifestMismatch, match="layout"):
        _sweep(model, old, build_dir)
    with pytest.raises(ValueError, match="asked twice"):
        sweep_study.sweep(model, _sc(), RunOptions(tmp_path / "dup", figures=False), yaw_rates_deg=(20, 20.0),
                          pid_rates_deg=())


def test_a_killed_sweep_command_resumes_from_its_finished_cases(tmp_path, build_dir):
    """SIGKILL of ``supercav sweep`` while it compiles its second case (15 deg/s: a loop no other test
    builds, so the kill lands before that case ends); the same command runs only the two missing cases."""
    import os
    import signal
    import subprocess
    import sys
    import time

    out = tmp_path / "sweep"
    cmd = [sys.executable, "-m", "supercav_casadi", "sweep", "--yaw-rates", "10", "15", "--pid-rates", "20",
           "--duration", "0.5", "--no-figures", "--out", str(out), "--build-dir", str(build_dir)]
    err = tmp_path / "stderr.txt"
    p = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=open(err, "w"), start_new_session=True)
    t0 = time.monotonic()
    while "sweep rbfnn 15 deg/s: building" not in err.read_text():
        assert p.poll() is None and time.monotonic() - t0 < 120, err.read_text()
        time.sleep(0.05)
    os.killpg(p.pid, signal.SIGKILL)
    p.wait(timeout=60)
    before = (out / "rows.jsonl").read_bytes()
    assert _ids(out) == ["rbfnn_10"]
    r = subprocess.run(cmd + ["--json"], capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    assert "sweep: resuming, 1 of 3 cases already done" in r.stderr
    assert "sweep rbfnn 10 deg/s: building" not in r.stderr  # the finished case is not run again
    assert (out / "rows.jsonl").read_bytes().startswith(before) and _ids(out) == ["rbfnn_10", "rbfnn_15", "pid_20"]
    assert json.loads(r.stdout) == json.loads((out / "sweep.json").read_text()) == [
        read_study(out).rows[i] for i in ("rbfnn_10", "rbfnn_15", "pid_20")]
