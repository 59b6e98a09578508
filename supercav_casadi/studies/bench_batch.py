"""Benchmarks (not tests) of the batch studies: where a Monte Carlo run's time goes, the
Section 4.3 Monte Carlo on local processes and on Dask LocalClusters of 1 and 2 workers
(:func:`bench_batch`, ``batch`` of ``supercav bench --json``), and a robustness study of the
path (:func:`bench_robustness`)."""

from __future__ import annotations

import os
import platform
import shutil
import tempfile
import time
from pathlib import Path

import numpy as np

from ..model import VehicleModel
from ..simulation.closed_loop import ClosedLoop
from ..simulation.runner import FastRunner, _noise, SimOptions, simulate
from ..simulation.scenario import load_scenario
from . import robustness as rb
from .montecarlo import montecarlo
from .options import RunOptions
from .presets import montecarlo_scenario
from .runfolder import manifest, run_arrays
from .sampling import sample
from .store import StudyStore
from .uncertainty import load_uncertainty

__all__ = ["bench_batch", "bench_robustness"]


def _cpu_s() -> float:
    """CPU seconds of this process and of its children reaped so far (user + system)."""
    # deferred: POSIX only; the package imports on Windows
    import resource

    a, b = resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(resource.RUSAGE_CHILDREN)
    return a.ru_utime + a.ru_stime + b.ru_utime + b.ru_stime


def _machine() -> dict:
    load = os.getloadavg() if hasattr(os, "getloadavg") else (float("nan"),) * 3
    return {"cpus": os.cpu_count(), "processor": platform.processor() or platform.machine(),
            "python": platform.python_version(), "load_average_1_5_15": [round(v, 2) for v in load]}


def bench_batch(model: VehicleModel, opts: RunOptions | None = None, montecarlo_runs: int = 50,
                dask_runs: int = 200, repeats: int = 3, dask_repeats: int = 3) -> dict:
    """The batch path of the studies, under ``res["batch"]`` of ``supercav bench --json``:

    * ``montecarlo_wall_s``: wall time of the Section 4.3 Monte Carlo of
      ``montecarlo_runs`` runs (50 by default; ``opts.workers`` local processes,
      default the number of CPUs, the default store keeping the first
      series, no figures, the loop compiled beforehand), median of
      ``repeats``; ``montecarlo_wall_each_s`` all of them;
      ``montecarlo_cpu_s`` its CPU seconds (this process and the workers);
    * ``profile``: where a run's time goes, measured in this process:
      ``worker_build_s`` (closed loop and runner of one worker, library cached),
      ``initial_state_ms`` (the straight-flight trim, its solver built), ``simulate_s`` (one whole
      run: chunks, conversion, summary), ``row_append_ms`` and
      ``series_append_s`` (the store writing a row, and a kept series);
    * ``dask_local_1_s``, ``dask_local_2_s``: the same study of ``dask_runs``
      runs on a Dask LocalCluster of 1 and of 2 workers (cluster start
      included), medians of ``dask_repeats`` (1 and 2 alternate; every wall
      time in ``dask_local_N_runs_s``), their CPU seconds ``dask_local_N_cpu_s``,
      ``dask_speedup_2_over_1`` (the ratio of the medians) and
      ``dask_speedups_2_over_1`` (of each pair); absent when Dask is missing;
    * ``machine``: CPUs, processor, and the load average when the bench started
      (the numbers are wall times: other work on the machine slows them).

    ``opts.build_dir``: where the loop compiles (default a temporary folder); ``opts.progress``.
    """
    opts = opts or RunOptions(workers=None)
    tmp = tempfile.TemporaryDirectory(prefix="supercav-bench-batch-")
    opts = opts.with_(build_dir=opts.build_dir or Path(tmp.name) / "build")
    out = {"machine": _machine(), "montecarlo_runs": montecarlo_runs, "dask_runs": dask_runs}
    scm = montecarlo_scenario(load_scenario(), model.params.V)
    t0 = time.perf_counter()
    cl = ClosedLoop(model, scm)
    fr = FastRunner(cl, chunk=1000, compiled=True, build_dir=opts.build_dir)
    out["compile_s"] = time.perf_counter() - t0
    out["profile"] = prof = _profile(model, scm, cl, fr, repeats, Path(tmp.name), opts)
    opts.say(f"batch: one run {prof['simulate_s']:.3f} s, a kept series {prof['series_append_s']:.2f} s")
    if montecarlo_runs > 0:
        out |= _montecarlo_walls(model, scm, montecarlo_runs, repeats, Path(tmp.name), opts)
    try:
        # deferred: an optional extra (the cluster extra); only whether Dask is there
        import distributed  # noqa: F401
    except ImportError:
        dask_runs = 0
        out["dask"] = "not installed"
    if dask_runs > 0:
        out |= _dask_walls(model, scm, dask_runs, dask_repeats, Path(tmp.name), opts)
    out["machine_after"] = _machine()["load_average_1_5_15"]
    tmp.cleanup()
    return out


def _profile(model, scm, cl, fr, repeats: int, tmp: Path, opts: RunOptions) -> dict:
    """Where one Monte Carlo run's time goes, in this process (:func:`bench_batch`'s ``profile``)."""
    t0 = time.perf_counter()
    cl2 = ClosedLoop(model, scm)
    FastRunner(cl2, chunk=1000, compiled=True, build_dir=opts.build_dir)
    prof = {"worker_build_s": time.perf_counter() - t0}
    cl.initial_state(yaw_rate=scm.yaw_rate)  # the first call builds the trim's solver
    t0 = time.perf_counter()
    for _ in range(repeats):
        cl.straight_trim.clear()  # the trim's solve, as a loop's first run pays it
        cl.initial_state(yaw_rate=scm.yaw_rate)
    prof["initial_state_ms"] = (time.perf_counter() - t0) / repeats * 1e3
    sims = []
    for r in range(repeats):
        t0 = time.perf_counter()
        res = simulate(model, scm.with_(seed=r), SimOptions(backend="fast"), closed_loop=cl, runner=fr)
        sims.append(time.perf_counter() - t0)
    prof["simulate_s"] = float(np.median(sims))
    with StudyStore.open(tmp / "store", manifest("bench", {})) as st:
        row = {"run": 0, "seed": 0} | res.summary
        t0 = time.perf_counter()
        for i in range(100):
            st.append(i, row)
        prof["row_append_ms"] = (time.perf_counter() - t0) / 100 * 1e3
        t0 = time.perf_counter()
        st.append(100, row, run_arrays(res))
        prof["series_append_s"] = time.perf_counter() - t0
    return prof


def _montecarlo_walls(model, scm, runs: int, repeats: int, tmp: Path, opts: RunOptions) -> dict:
    """The Monte Carlo of ``runs`` runs on local processes, ``repeats`` times: wall and CPU seconds."""
    walls, cpus = [], []
    for r in range(repeats):
        d = tmp / f"mc{r}"
        t0, c0 = time.perf_counter(), _cpu_s()
        summ = montecarlo(model, scm, opts.with_(out=d, figures=False, progress=None), runs=runs)
        walls.append(time.perf_counter() - t0)
        cpus.append(_cpu_s() - c0)
        shutil.rmtree(d, ignore_errors=True)
        opts.say(f"batch: Monte Carlo of {runs} runs in {walls[-1]:.1f} s ({r + 1}/{repeats})")
    # CPU seconds of the study (parent and workers): what it costs when the cores are not shared
    return {"montecarlo_wall_s": float(np.median(walls)), "montecarlo_wall_each_s": walls,
            "montecarlo_cpu_s": float(np.median(cpus)), "montecarlo_workers": summ["workers"]}


def _dask_walls(model, scm, runs: int, repeats: int, tmp: Path, opts: RunOptions) -> dict:
    """The Monte Carlo of ``runs`` runs on Dask LocalClusters of 1 and 2 workers, alternating
    so that a change of the machine's load hits both alike."""
    walls = {1: [], 2: []}
    cpus = {1: [], 2: []}
    for r in range(repeats):
        for n in (1, 2):
            d = tmp / f"dask{n}"
            t0, c0 = time.perf_counter(), _cpu_s()
            montecarlo(model, scm, opts.with_(out=d, workers=None, figures=False, progress=None,
                                              scheduler=f"local:{n}"), runs=runs)
            walls[n].append(time.perf_counter() - t0)
            cpus[n].append(_cpu_s() - c0)
            shutil.rmtree(d, ignore_errors=True)
            opts.say(f"batch: {runs} runs on a LocalCluster of {n}: {walls[n][-1]:.1f} s ({r + 1}/{repeats})")
    out = {}
    for n in (1, 2):
        out[f"dask_local_{n}_s"] = float(np.median(walls[n]))
        out[f"dask_local_{n}_runs_s"] = walls[n]
        out[f"dask_local_{n}_cpu_s"] = float(np.median(cpus[n]))
    out["dask_speedup_2_over_1"] = out["dask_local_1_s"] / out["dask_local_2_s"]
    out["dask_speedups_2_over_1"] = [a / b for a, b in zip(walls[1], walls[2])]
    out["dask_repeats"] = repeats
    return out


def bench_robustness(model: VehicleModel, opts: RunOptions | None = None, runs: int = 1000,
                     profile_runs: int = 5) -> dict:
    """Wall time of a ``runs``-run robustness study of the Section 4.3 path (the
    target: 1000 runs in at most 3 minutes on 2 cores), the loop compiled beforehand
    as a user's second study finds it, and where one run's time goes (median over
    ``profile_runs`` samples on one process).

    Keys: ``runs``, ``workers``, ``wall_time_s`` (the study as a user runs it: sampling, runs,
    rows, report, the default series policy, ``keep_series`` and ``max_series``: the series of
    run 0 and of the failed runs with the smallest ids, re-run for them once every row is in;
    no figures), ``runs_per_s``, ``success_probability``, ``ci95_wilson``; ``store_bytes`` (the
    study folder's bytes), ``store_bytes_per_run``, ``kept_series`` (how many);
    ``per_run_ms``: ``initial_state`` (straight-flight trim at p_free and buffer fill),
    ``steps`` (the compiled chunks and the validity check), ``rest`` (noise, result,
    summary, pass/fail), ``total``; ``us_per_step`` (steps / number of steps).

    ``opts``: ``workers`` of the study (default the number of CPUs), ``build_dir`` (default a
    temporary folder), ``progress``.
    """
    opts = opts or RunOptions(workers=None)
    build_dir, workers, progress = opts.build_dir, opts.workers, opts.progress
    tmp = None
    if build_dir is None:
        tmp = tempfile.TemporaryDirectory(prefix="supercav-bench-rb-")
        build_dir = tmp.name
    unc = load_uncertainty(params=model.params)
    sc = rb.robustness_scenario(model, load_scenario(), "path")
    w = rb.RobustnessWorker(model, sc, unc, False, build_dir)  # compiles (cached by hash)
    S = sample(unc, max(profile_runs, 1), seed=1)
    parts = {"initial_state": [], "steps": [], "total": []}
    n = sc.n_steps
    times = np.arange(n) * sc.dt
    for i, v in enumerate(S):
        w.cl.straight_trim.clear()  # every sample of a study is a new vehicle: time the trim's solve
        t0 = time.perf_counter()
        w.one(i, i, v)
        parts["total"].append(time.perf_counter() - t0)
        th = w.cl.p_free_for(unc.p_free(v), sc)
        w.cl.straight_trim.clear()
        t0 = time.perf_counter()
        xc0 = w.cl.initial_state(p_free=th)
        parts["initial_state"].append(time.perf_counter() - t0)
        noise = _noise(sc.with_(seed=i), n, standard=w.cl.noise_scaled)
        t0 = time.perf_counter()
        w.runner.run(xc0, times, noise)
        parts["steps"].append(time.perf_counter() - t0)
    med = {k: float(np.median(v)) * 1e3 for k, v in parts.items()}
    med["rest"] = med["total"] - med["initial_state"] - med["steps"]
    if progress:
        progress(f"robustness bench: one run {med['total']:.0f} ms; now {runs} runs")
    out_dir = Path(tempfile.mkdtemp(prefix="supercav-bench-rbstudy-"))
    t0 = time.perf_counter()
    summ = rb.robustness(model, sc, RunOptions(out_dir, workers=workers, figures=False, build_dir=build_dir),
                         rb.RobustnessStudy(unc, runs=runs, seed=0))
    wall = time.perf_counter() - t0
    store_bytes = sum(f.stat().st_size for f in out_dir.rglob("*") if f.is_file())
    shutil.rmtree(out_dir, ignore_errors=True)
    if tmp is not None:
        tmp.cleanup()
    return {"maneuver": "Section 4.3 path, model mismatch, models/uncertainty/yang2023.toml", "runs": summ["runs"],
            "workers": summ["workers"], "wall_time_s": wall, "runs_per_s": summ["runs"] / wall,
            "success_probability": summ["success_probability"], "ci95_wilson": summ["ci95_wilson"],
            "per_run_ms": med, "us_per_step": med["steps"] * 1e3 / n, "steps_per_run": n,
            "keep_series": summ["keep_series"], "max_series": summ["max_series"],
            "kept_series": len(summ["kept_series"]), "store_bytes": store_bytes,
            "store_bytes_per_run": store_bytes / max(1, summ["runs"])}
