"""The batch executor: local processes and Dask give the same rows; a lost worker or a
killed study loses no finished run and doubles none."""

from __future__ import annotations

import http.server
import json
import os
import signal
import socketserver
import subprocess
import sys
import threading
import time

import pytest

from supercav_casadi.cli import main
from supercav_casadi.studies import batch, dask_probe, engine, montecarlo as mc_study, summary as summary_mod, sweep as sweep_study
from supercav_casadi.studies.options import RunOptions
from supercav_casadi.studies.store import StudyStore, read_study

from test_studies import mc_scenario

distributed = pytest.importorskip("distributed")  # part of the test extra: CI has it


def _rows(out):
    return {i: {k: v for k, v in r.items() if k != "wall_time_s"} for i, r in read_study(out).rows.items()}


def test_the_same_study_on_local_processes_and_dask_clusters_of_1_and_2(tmp_path, model, build_dir):
    """Rows equal exactly (every metric, bit for bit; the wall time is the one column that varies)."""
    sc = mc_scenario(0.5)
    got = {}
    for name, kw in {"inline": dict(workers=1), "processes": dict(workers=2),
                     "local1": dict(scheduler="local:1"), "local2": dict(scheduler="local:2")}.items():
        s = mc_study.montecarlo(model, sc, RunOptions(tmp_path / name, build_dir=build_dir, figures=False, **kw),
                                runs=4)
        assert s["complete"], name
        got[name] = (_rows(tmp_path / name), s["mean_max_cross_track_m"], s["std_rmse_cross_track_m"])
        assert read_study(tmp_path / name).series_ids == [0]
    ref = got.pop("inline")
    assert len(ref[0]) == 4 and len({r["max_cross_track_m"] for r in ref[0].values()}) == 4
    for name, g in got.items():
        assert g == ref, name


def test_a_killed_dask_worker_loses_no_run_and_doubles_none(tmp_path, model, build_dir):
    """One of two worker processes is killed (SIGKILL) after the first result: the nanny restarts it,
    Dask reruns its tasks, and every run is stored exactly once (the store refuses a second row)."""
    cluster = distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None,
                                       silence_logs=50)
    try:
        with distributed.Client(cluster) as client:
            pids = sorted(client.run(os.getpid).values())
        assert len(pids) == 2
        runs = 12
        sc = mc_scenario(1.5)
        out = tmp_path / "mc"
        killed = []
        man = engine._manifest("montecarlo-kill-test", model, sc)
        st = StudyStore.open(out, man)
        mw = mc_study.MonteCarloWorker(model, sc, 1000, keep="first,failed",
                                         library=batch.LibraryBlob(_library(model, sc, build_dir)))

        def on_result(i, res):
            row, series = res
            st.append(i, row, series)
            if not killed:
                os.kill(pids[0], signal.SIGKILL)
                killed.append(pids[0])
        batch.run_batch([(i, (i, i)) for i in range(runs)], mw, on_result, scheduler=cluster.scheduler_address)
        st.close()
        assert killed
        with distributed.Client(cluster) as client:
            assert pids[0] not in client.run(os.getpid).values()  # the kill took: another process now
        lines = (out / "rows.jsonl").read_text().splitlines()
        assert sorted(json.loads(ln)["id"] for ln in lines) == list(range(runs))
        ref = tmp_path / "ref"
        mc_study.montecarlo(model, sc, RunOptions(ref, workers=1, build_dir=build_dir, figures=False), runs=runs)
        assert _rows(out) == _rows(ref)  # the rerun tasks gave the same rows
    finally:
        cluster.close()


def _library(model, sc, build_dir):
    from supercav_casadi.simulation.closed_loop import ClosedLoop
    from supercav_casadi.simulation.runner import FastRunner

    return FastRunner(ClosedLoop(model, sc), chunk=1000, compiled=True, build_dir=build_dir).library


def test_a_task_that_raises_is_reported_not_fatal_and_dask_is_optional(monkeypatch):
    seen, errors = {}, {}
    batch.run_batch([(i, i) for i in range(3)], _failing_worker, seen.__setitem__, workers=1,
                    on_error=errors.__setitem__)
    assert seen == {0: 0, 2: 4} and list(errors) == [1] and "ValueError: odd one 1" in errors[1]
    with pytest.raises(RuntimeError, match="task 1 failed: ValueError: odd one"):
        batch.run_batch([(i, i) for i in range(3)], _failing_worker, lambda *a: None, workers=1)
    for bad in ("local:0", "local:x", "nowhere"):
        with pytest.raises(ValueError, match="--scheduler"):
            batch.check_scheduler(bad)
    monkeypatch.setitem(sys.modules, "distributed", None)  # as if Dask were not installed
    with pytest.raises(ValueError, match=r"--scheduler needs Dask: pip install 'supercav_casadi\[cluster\]'"):
        batch.check_scheduler("local:2")


def _failing_worker():
    def one(task):
        if task == 1:
            raise ValueError("odd one 1")
        return task * task
    return one


_BATCH_COMMANDS = {"montecarlo": ["--runs", "2"], "robustness": ["--runs", "2"], "sweep": [], "envelope": []}


@pytest.mark.parametrize("command", sorted(_BATCH_COMMANDS))
def test_cli_scheduler_without_dask_is_one_line_exit_2_before_any_work(tmp_path, capsys, monkeypatch, command):
    """Refused before the --out folder is made: a refused command leaves nothing behind."""
    monkeypatch.setitem(sys.modules, "distributed", None)
    cache = tmp_path / "cache"
    monkeypatch.setenv("SUPERCAV_CACHE", str(cache))
    out = tmp_path / "study"
    rc = main([command, *_BATCH_COMMANDS[command], "--out", str(out), "--scheduler", "local:2"])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) == 1 and "needs Dask" in err[0]
    assert not list(cache.rglob("*.so")) and not out.exists()


@pytest.mark.parametrize("command", ["robustness", "montecarlo"])
def test_cli_local_cluster_larger_than_the_machine_is_refused_before_any_work(tmp_path, capsys, monkeypatch,
                                                                               command):
    monkeypatch.setattr(batch, "_cpu_count", lambda: 2)
    out = tmp_path / "study"
    rc = main([command, *_BATCH_COMMANDS[command], "--out", str(out), "--scheduler", "local:64"])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) == 1 and "--scheduler local:64" in err[0] and "2 CPU" in err[0]
    assert not out.exists()
    assert batch.parse_scheduler("local:2") == ("local", 2)


class _QuietHTTP(http.server.SimpleHTTPRequestHandler):
    def log_message(self, *args):  # the server's own log lines would mix with the CLI's stderr
        pass


class _Garbage(socketserver.BaseRequestHandler):
    """What a proxy in the way says: an HTTP error, then the connection closes."""

    def handle(self):
        self.request.sendall(b"HTTP/1.1 400 Bad Request\r\nContent-Length: 0\r\n\r\n")


@pytest.mark.parametrize("server", ["http", "garbage"])
def test_cli_scheduler_address_that_is_not_dask_is_one_line_exit_2_in_bounded_time(tmp_path, capsys, monkeypatch,
                                                                                    server):
    """An HTTP server accepts the connection and waits for a request line (Dask's client then hung past its
    own 20 s timeout); a proxy's "400" was read as a frame length (a 3 EiB allocation traceback)."""
    handler = _QuietHTTP if server == "http" else _Garbage
    srv = socketserver.ThreadingTCPServer(("127.0.0.1", 0), handler)
    srv.daemon_threads = True
    threading.Thread(target=srv.serve_forever, daemon=True).start()
    monkeypatch.setattr(dask_probe, "CONNECT_TIMEOUT_S", 2.0)
    address = f"tcp://127.0.0.1:{srv.server_address[1]}"
    out = tmp_path / "study"
    try:
        t0 = time.monotonic()
        rc = main(["robustness", "--runs", "3", "--maneuver", "circle", "--duration", "0.5", "--out", str(out),
                   "--scheduler", address])
        elapsed = time.monotonic() - t0
    finally:
        srv.shutdown()
        srv.server_close()
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) == 1 and f"--scheduler {address}: not a Dask scheduler" in err[0]
    assert elapsed < 30.0  # our 2 s deadline plus slack, not a hang (Dask's own timeout did not hold)
    assert not out.exists()


def _start_and_signal(cmd, stderr, marker, sig):
    """Start ``cmd`` in its own process group, wait for ``marker`` on its stderr, send ``sig`` to the group."""
    p = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=open(stderr, "w"), start_new_session=True)
    t0 = time.monotonic()
    while marker not in stderr.read_text():
        assert p.poll() is None and time.monotonic() - t0 < 120, stderr.read_text()
        time.sleep(0.05)
    os.killpg(p.pid, sig)
    return p


def test_a_killed_study_resumes_without_losing_or_doubling_a_run(tmp_path, build_dir):
    """SIGKILL of the whole study (parent and workers) after some runs; the same command finishes it."""
    out = tmp_path / "mc"
    cmd = [sys.executable, "-m", "supercav_casadi", "montecarlo", "--runs", "10", "--workers", "2", "--duration",
           "3", "--no-figures", "--out", str(out), "--build-dir", str(build_dir)]
    p = _start_and_signal(cmd, tmp_path / "stderr.txt", "[3/10]", signal.SIGKILL)
    p.wait(timeout=60)
    before = (out / "rows.jsonl").read_text()
    done = [json.loads(ln)["id"] for ln in before.splitlines(keepends=True) if ln.endswith("\n")]
    assert 3 <= len(done) < 10 and len(set(done)) == len(done)
    r = subprocess.run(cmd + ["--json"], capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    assert f"resuming, {len(done)} of 10 runs already done" in r.stderr
    after = (out / "rows.jsonl").read_text()
    whole = before[: before.rfind("\n") + 1]
    assert after.startswith(whole)  # the finished runs' rows are untouched
    ids = [json.loads(ln)["id"] for ln in after.splitlines()]
    assert sorted(ids) == list(range(10))
    assert json.loads(r.stdout)["runs"] == 10


def test_sweep_and_envelope_give_the_same_rows_on_every_executor(tmp_path, model, build_dir):
    from supercav_casadi.simulation.scenario import load_scenario
    from supercav_casadi.studies.envelope import envelope

    sc = load_scenario(duration=0.5)
    got = {}
    for name, kw in {"inline": dict(), "processes": dict(workers=2), "local2": dict(scheduler="local:2")}.items():
        r = sweep_study.sweep(model, sc, RunOptions(tmp_path / name, build_dir=build_dir, figures=False, **kw),
                              yaw_rates_deg=(10, 20), pid_rates_deg=(20,))
        got[name] = [{k: v for k, v in row.items() if k != "wall_time_s"} for row in r["rows"]]
        assert [(row["controller"], row["yaw_rate_deg_s"]) for row in r["rows"]] == [
            ("rbfnn", 10), ("rbfnn", 20), ("pid", 20)], name
        assert sorted(read_study(tmp_path / name).series_ids) == ["pid_20", "rbfnn_10", "rbfnn_20"], name
    assert got["processes"] == got["inline"] and got["local2"] == got["inline"]
    rep = summary_mod.study_summary(tmp_path / "local2")  # supercav report of a sweep: its rows
    assert rep["study"] == "sweep" and [r["controller"] for r in rep["summary"]["rows"]] == ["rbfnn", "rbfnn", "pid"]
    axes = {"fin_limit_deg": [15.0, 25.0], "sigma": [0.026, 0.030]}
    ref = envelope(model.params, axes)
    assert envelope(model.params, axes, RunOptions(workers=2)) == ref
    assert envelope(model.params, axes, RunOptions(scheduler="local:2")) == ref
    assert ref[0]["max_yaw_rate_deg_s"] < ref[1]["max_yaw_rate_deg_s"]  # a larger fin limit turns harder


def test_ctrl_c_on_a_local_dask_cluster_is_one_line_and_keeps_finished_runs(tmp_path, build_dir):
    """SIGINT to the process group (what a terminal sends): the workers ignore it, the client stops the
    cluster and ends with one line, exit 130; the rows written are whole and resume."""
    out = tmp_path / "mc"
    cmd = [sys.executable, "-m", "supercav_casadi", "montecarlo", "--runs", "30", "--duration", "3", "--no-figures",
           "--scheduler", "local:2", "--out", str(out), "--build-dir", str(build_dir)]
    p = _start_and_signal(cmd, tmp_path / "stderr.txt", "[2/30]", signal.SIGINT)
    assert p.wait(timeout=120) == 130
    text = (tmp_path / "stderr.txt").read_text()
    assert "Traceback" not in text and "KeyboardInterrupt" not in text, text
    assert text.strip().splitlines()[-1].startswith("supercav: montecarlo interrupted;")
    n = len(read_study(out).rows)
    assert 2 <= n < 30


UNGUARDED = """
import functools, operator, sys
from supercav_casadi.studies import batch
print("script body", file=sys.stderr)
seen = {}
batch.run_batch([(i, complex(i, 1)) for i in range(6)], functools.partial(operator.attrgetter, "real"),
                seen.__setitem__, scheduler="local:2")
print(sorted(seen.items()))
print(__file__ == SCRIPT, file=sys.stderr)
"""


def test_a_script_without_a_main_guard_runs_a_local_dask_cluster(tmp_path):
    """Spawned Dask workers would re-import an unguarded script and start it again ("Nanny failed to
    start"); the executor keeps the script out of them, runs it once, and gives ``__file__`` back."""
    script = tmp_path / "study.py"
    script.write_text(f"SCRIPT = {str(script)!r}\n" + UNGUARDED)
    p = subprocess.run([sys.executable, str(script)], capture_output=True, text=True, timeout=180, cwd=tmp_path)
    assert p.returncode == 0, p.stderr[-2000:]
    assert p.stdout.strip() == str([(i, float(i)) for i in range(6)])
    err = p.stderr.splitlines()
    assert err.count("script body") == 1 and err[-1] == "True", p.stderr[-2000:]


def test_bench_batch_names_its_monte_carlo_by_what_it_ran(model, build_dir):
    """`bench --montecarlo-runs 4` reported "montecarlo_50_s", which read as the 50-run target met: the keys
    say wall time and CPU of `montecarlo_runs` runs, which stands beside them, and the text says the count."""
    from supercav_casadi.cli.text import bench_text
    from supercav_casadi.studies.bench_batch import bench_batch

    b = bench_batch(model, RunOptions(workers=1, build_dir=build_dir), montecarlo_runs=2, dask_runs=0, repeats=1)
    assert b["montecarlo_runs"] == 2 and b["montecarlo_workers"] == 1
    assert not [k for k in b if "50" in k]
    assert b["montecarlo_wall_s"] == b["montecarlo_wall_each_s"][0] > 0 and b["montecarlo_cpu_s"] > 0
    alloc = {k: {"median_us": 1.0, "p99_us": 1.0} for k in ("ipopt", "generated_c_python", "generated_c_loop")}
    alloc |= {"cases": 1, "repeats": 1, "ratio_ipopt_over_c_python": 1.0, "ratio_ipopt_over_c_loop": 1.0}
    text = bench_text({"allocation": alloc, "batch": b}, 1)
    assert f"Monte Carlo of 2 runs: {b['montecarlo_wall_s']:.1f} s (median)" in text
