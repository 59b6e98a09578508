"""Benchmarks (not tests): allocation paths side by side on the same cases.

Medians and percentiles over repeated solves, in one run, on the same cases:

* ``ipopt``: the Ipopt allocator with JIT-compiled expressions, from Python;
* ``casadi_sqp_vm``: the CasADi ``sqpmethod``/``qrqp`` graph the compiled
  closed loop embeds today (:func:`sqp_solve_function`), in CasADi's VM;
* ``generated_c_python``: the reentrant C allocator called through ctypes;
* ``generated_c_loop``: the same library in a pure C loop (``test_alloc``):
  reachable cases, saturated targets (2x to 1000x beyond reach) and absurd
  but finite inputs in every position (per input the fastest of 5 calls),
  and allocation inputs recorded from closed-loop runs (the 20 deg/s circle
  spin-up and the disturbed circle), in the converged and the
  real-time-iteration mode side by side (all calls, and per case the fastest
  of the repeats).
"""

from __future__ import annotations

import json
import subprocess
import tempfile
import time
from pathlib import Path

import numpy as np

from ..allocation.ipopt_allocator import IpoptAllocator
from ..codegen.allocator import RTI_ITER, GeneratedAllocator, build_allocator, generate_allocator, random_cases
from ..model import VehicleModel

__all__ = ["bench_allocation", "bench_closed_loop", "bench_batch", "bench_robustness"]

# The parametric loop of the closed-loop benchmark: the free parameters of a robustness study
# and the theta it runs after the nominal one (all inside the 20 deg/s envelope).
PARAMETRIC_FREE = ("m0", "sigma", "C_x0", "delta_r_max", "dist_amplitude", "noise_q")
PARAMETRIC_SAMPLES = ({"m0": 25.0, "sigma": 0.031}, {"C_x0": 0.85, "delta_r_max": 0.40}, {"noise_q": 0.004})


def _stats(times_s) -> dict:
    a = np.asarray(times_s) * 1e6
    return {"median_us": float(np.median(a)), "p99_us": float(np.percentile(a, 99)),
            "p999_us": float(np.percentile(a, 99.9)), "max_us": float(np.max(a)), "n": int(a.size)}


def bench_allocation(model: VehicleModel, n_cases: int = 200, repeats: int = 5, seed: int = 0,
                     out_dir: str | Path | None = None, compiled_ipopt: bool = True, progress=None,
                     search: int = 100_000) -> dict:
    """Time the three allocation paths on the same ``n_cases`` random reachable cases.

    ``search``: inputs of the seeded adversarial random search for the C's worst case
    (``search_alloc``, absurd finite inputs, fastest of 3 calls each; 0: none), reported
    as ``generated_c_adversarial``: the worst time and work found against the coded bounds.
    """
    tmp = None
    if out_dir is None:
        tmp = tempfile.TemporaryDirectory(prefix="supercav-bench-")
        out_dir = tmp.name
    out = Path(out_dir)
    t0 = time.perf_counter()
    generate_allocator(model, out, n_cases=n_cases, seed=seed)
    build_allocator(out)
    t_gen = time.perf_counter() - t0
    gen = GeneratedAllocator(out)
    t0 = time.perf_counter()
    ipopt = IpoptAllocator(model, compiled=compiled_ipopt)
    t_ipopt_build = time.perf_counter() - t0
    xs, taus, prevs = random_cases(model, n_cases, seed)

    def run(alloc, label):
        times, fails = [], 0
        for r in range(repeats):
            for x, t, d0 in zip(xs, taus, prevs):
                t1 = time.perf_counter()
                res = alloc.solve(x, t, d0)
                times.append(time.perf_counter() - t1)
                fails += 0 if res.success else 1
            if progress:
                progress(f"{label}: repeat {r + 1}/{repeats}")
        return times, fails

    t_ip, f_ip = run(ipopt, "ipopt")
    t_gp, f_gp = run(gen, "generated C via ctypes")
    # the sqpmethod graph of the closed loop, reachable and saturated targets
    import casadi as ca

    from ..allocation.problem import AllocationProblem
    from ..allocation.sqp_allocator import sqp_solve_function

    pr = AllocationProblem(model)
    old = sqp_solve_function(pr)
    sat = [np.where(np.arange(4) % 2 == k % 2, 1.0, -1.0) * (2.0, 10.0, 100.0, 1000.0)[k % 4] * pr.scales
           for k in range(n_cases)]
    t_old, t_old_sat, t_new_sat = [], [], []
    for r in range(repeats):
        for x, t, d0, ts in zip(xs, taus, prevs, sat):
            for target, bucket in ((t, t_old), (ts, t_old_sat)):
                P = ca.DM(pr.pack(x, target, d0))
                t1 = time.perf_counter()
                old(ca.DM(np.clip(d0, pr.lbx, pr.ubx)), P)
                bucket.append(time.perf_counter() - t1)
            t1 = time.perf_counter()
            gen.solve_raw(x, ts, d0)
            t_new_sat.append(time.perf_counter() - t1)
        if progress:
            progress(f"casadi sqp (VM): repeat {r + 1}/{repeats}")
    proc = subprocess.run([str(out / "test_alloc"), str(max(repeats, 5))], capture_output=True, text=True)
    c_loop = json.loads(proc.stdout.strip().splitlines()[-1])
    adversarial = None
    if search:
        if progress:
            progress(f"adversarial search: {search} absurd inputs (search_alloc)")
        sp = subprocess.run([str(out / "search_alloc"), str(search), str(seed), "3"], capture_output=True, text=True)
        adversarial = json.loads(sp.stdout.strip().splitlines()[-1]) | {"check_exit_code": sp.returncode}
    ip, gp = _stats(t_ip), _stats(t_gp)
    gp["failures"], ip["failures"] = f_gp, f_ip
    result = {
        "cases": n_cases,
        "repeats": repeats,
        "ipopt": ip | {"compiled": compiled_ipopt, "build_s": t_ipopt_build},
        "casadi_sqp_vm": _stats(t_old),
        "casadi_sqp_vm_saturated": _stats(t_old_sat),
        "generated_c_python": gp,
        "generated_c_python_saturated": _stats(t_new_sat),
        "generated_c_loop": {"median_us": c_loop["median_us"], "p99_us": c_loop["p99_us"],
                             "n": c_loop["solves_timed"], "check_exit_code": proc.returncode,
                             "max_delta_err_rad": c_loop["max_delta_err_rad"]},
        "generated_c_loop_reachable": c_loop["reachable"],
        "generated_c_loop_saturated": c_loop["saturated"],
        "generated_c_loop_absurd": c_loop["absurd"] | {"max_iterations": c_loop["absurd_max_iterations"]},
        # closed-loop cases (CL_SCENARIOS): converged mode and real-time iteration side by side
        "generated_c_loop_closed_loop": c_loop.get("closed_loop"),
        # the worst case under a seeded adversarial search, against the coded work bounds
        "generated_c_adversarial": adversarial,
        "ratio_ipopt_over_c_python": ip["median_us"] / gp["median_us"],
        "ratio_ipopt_over_c_loop": ip["median_us"] / c_loop["median_us"],
        "codegen_and_build_s": t_gen,
    }
    if tmp is not None:
        tmp.cleanup()
    return result


def bench_closed_loop(model: VehicleModel, repeats: int = 5, ipopt_steps: int = 300, fast_seconds: float = 10.0,
                      montecarlo_runs: int = 50, workers: int | None = None, build_dir=None, progress=None) -> dict:
    """Closed-loop cost per 1 ms control step, both paths, on the same maneuver
    (circle at 20 deg/s, RBFNN-SMC), medians over ``repeats`` runs; beside the
    nominal fast path the parametric one (the loop built with
    ``free=PARAMETRIC_FREE``, one library): ``fast_parametric_us_per_step`` at the
    nominal theta (``ratio_parametric_over_fast``) and
    ``fast_parametric_samples_us_per_step`` cycling through ``PARAMETRIC_SAMPLES``;
    and the wall time of the Section 4.3 Monte Carlo on the fast path."""
    import math
    import shutil
    import tempfile

    from ..simulation.closed_loop import ClosedLoop
    from ..simulation.runner import FastRunner, simulate
    from ..simulation.scenario import load_scenario
    from .presets import montecarlo_scenario
    from .montecarlo import montecarlo

    tmp = None
    if build_dir is None:
        tmp = tempfile.TemporaryDirectory(prefix="supercav-bench-cl-")
        build_dir = tmp.name
    sc = load_scenario(yaw_rate=math.radians(20.0))
    out = {"maneuver": "circle 20 deg/s, rbfnn, dt = 1 ms"}
    # Ipopt path: Python steps pre -> Ipopt -> post
    scs = sc.with_(duration=ipopt_steps * sc.dt)
    cl = ClosedLoop(model, scs)
    per = []
    for r in range(repeats):
        res = simulate(model, scs, path="ipopt", closed_loop=cl)
        per.append(res.summary["wall_time_s"] / scs.n_steps)
        if progress:
            progress(f"closed loop, ipopt path: repeat {r + 1}/{repeats}")
    out["ipopt_us_per_step"] = {"median": float(np.median(per)) * 1e6, "min": float(np.min(per)) * 1e6,
                                "steps": scs.n_steps}
    # fast path: compiled mapaccum chunks with the generated SQP allocator; beside it the
    # parametric loop (free parameters theta as run-time inputs, one build for every theta),
    # repeats interleaved so that both see the same machine load
    scf = sc.with_(duration=fast_seconds)
    cl = ClosedLoop(model, scf)
    t0 = time.perf_counter()
    fr = FastRunner(cl, chunk=1000, compiled=True, build_dir=build_dir)
    build_s = time.perf_counter() - t0
    clp = ClosedLoop(model, scf, free=PARAMETRIC_FREE)
    t0 = time.perf_counter()
    frp = FastRunner(clp, chunk=1000, compiled=True, build_dir=build_dir)
    build_p = time.perf_counter() - t0
    # per repeat: the nominal loop; the parametric loop at the nominal theta (the same
    # trajectory to round-off: the pure cost of theta as an input); and at one of a study's
    # samples (another vehicle, the same library: its SQP may iterate more or less)
    nominal_theta = clp.theta_for()
    samples = [clp.theta_for(v) for v in PARAMETRIC_SAMPLES]
    # the nominal loop's allocation variants (issue 10): the C solver's real-time mode and
    # CasADi's sqpmethod graph (the loop before), each timed by wall and by CPU time
    variants = {"rti": ClosedLoop(model, scf, rti_iter=RTI_ITER), "sqpmethod": ClosedLoop(model, scf, allocator="sqpmethod")}
    runners = {k: FastRunner(v, chunk=1000, compiled=True, build_dir=build_dir) for k, v in variants.items()}
    per_v = {k: [] for k in ("converged", *variants)}
    cpu_v = {k: [] for k in per_v}
    runs_v = {}
    all_loops = {"converged": (cl, fr), **{k: (variants[k], runners[k]) for k in variants}}
    xc0s = {k: v[0].initial_state(yaw_rate=scf.yaw_rate) for k, v in all_loops.items()}
    steps_t, steps_noise = np.arange(scf.n_steps) * scf.dt, np.zeros(scf.n_steps)

    def cpu_steps(k):
        """CPU time of the steps alone (runner.run: no trim, no summary), per step."""
        c0 = time.process_time()
        all_loops[k][1].run(xc0s[k], steps_t, steps_noise)
        return (time.process_time() - c0) / scf.n_steps
    per, per_p, per_s = [], [], []
    for r in range(repeats):
        res = simulate(model, scf, path="fast", closed_loop=cl, runner=fr)
        cpu_v["converged"].append(cpu_steps("converged"))
        per.append(res.summary["wall_time_s"] / scf.n_steps)
        per_v["converged"].append(per[-1])
        runs_v["converged"] = res
        for k in variants:
            rv = simulate(model, scf, path="fast", closed_loop=variants[k], runner=runners[k])
            cpu_v[k].append(cpu_steps(k))
            per_v[k].append(rv.summary["wall_time_s"] / scf.n_steps)
            runs_v[k] = rv
        res = simulate(model, scf, path="fast", closed_loop=clp, runner=frp, theta=nominal_theta)
        per_p.append(res.summary["wall_time_s"] / scf.n_steps)
        res = simulate(model, scf, path="fast", closed_loop=clp, runner=frp, theta=samples[r % len(samples)])
        per_s.append(res.summary["wall_time_s"] / scf.n_steps)
        if progress:
            progress(f"closed loop, fast path (nominal and parametric): repeat {r + 1}/{repeats}")

    def us(v):
        return {"median": float(np.median(v)) * 1e6, "min": float(np.min(v)) * 1e6, "steps": scf.n_steps}

    out["fast_us_per_step"] = us(per) | {"codegen_and_compile_s": build_s}
    # side by side: the C allocator converged (the default), real time, and sqpmethod; the
    # CPU time of the steps alone beside the wall time (the machine may be shared)
    ref = runs_v["converged"]
    out["fast_allocators_us_per_step"] = {
        k: us(per_v[k]) | {"cpu_median": float(np.median(cpu_v[k])) * 1e6,
                           "max_delta_diff_vs_converged_rad": float(np.max(np.abs(runs_v[k].delta - ref.delta))),
                           "max_state_diff_vs_converged": float(np.max(np.abs(runs_v[k].x - ref.x)))}
        for k in per_v}
    out["fast_allocators_us_per_step"]["rti"]["rti_iter"] = RTI_ITER
    out["fast_parametric_us_per_step"] = us(per_p) | {"codegen_and_compile_s": build_p, "free": list(PARAMETRIC_FREE),
                                                      "theta": "nominal"}
    out["fast_parametric_samples_us_per_step"] = us(per_s) | {"samples": [dict(v) for v in PARAMETRIC_SAMPLES]}
    out["ratio_parametric_over_fast"] = out["fast_parametric_us_per_step"]["median"] / out["fast_us_per_step"]["median"]
    # per run, outside the steps: the initial state at theta (the straight-flight trim, an Ipopt solve)
    setup = []
    for th in [nominal_theta, *samples] * max(1, repeats):
        t0 = time.perf_counter()
        clp.initial_state(theta=th)
        setup.append(time.perf_counter() - t0)
    out["parametric_initial_state_ms"] = {"median": float(np.median(setup)) * 1e3, "n": len(setup)}
    out["ratio_ipopt_over_fast"] = out["ipopt_us_per_step"]["median"] / out["fast_us_per_step"]["median"]
    if montecarlo_runs > 0:
        scm = montecarlo_scenario(sc, model.params.V)
        mc_dir = Path(tempfile.mkdtemp(prefix="supercav-bench-mc-"))
        # compile outside the timed region, as a user's second run would find it
        FastRunner(ClosedLoop(model, scm), chunk=1000, compiled=True, build_dir=build_dir)
        t0 = time.perf_counter()
        summ = montecarlo(model, scm, mc_dir, runs=montecarlo_runs, workers=workers, figures=False,
                          build_dir=build_dir)
        out["montecarlo"] = {"runs": summ["runs"], "workers": summ["workers"],
                             "wall_time_s": time.perf_counter() - t0,
                             "mean_max_cross_track_m": summ["mean_max_cross_track_m"],
                             "mean_rmse_cross_track_m": summ["mean_rmse_cross_track_m"]}
        shutil.rmtree(mc_dir, ignore_errors=True)
    if tmp is not None:
        tmp.cleanup()
    return out


def _cpu_s() -> float:
    """CPU seconds of this process and of its children reaped so far (user + system)."""
    import resource

    a, b = resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(resource.RUSAGE_CHILDREN)
    return a.ru_utime + a.ru_stime + b.ru_utime + b.ru_stime


def _machine() -> dict:
    import os
    import platform

    load = os.getloadavg() if hasattr(os, "getloadavg") else (float("nan"),) * 3
    return {"cpus": os.cpu_count(), "processor": platform.processor() or platform.machine(),
            "python": platform.python_version(), "load_average_1_5_15": [round(v, 2) for v in load]}


def bench_batch(model: VehicleModel, montecarlo_runs: int = 50, dask_runs: int = 200, workers: int | None = None,
                repeats: int = 3, build_dir=None, progress=None, dask_repeats: int = 3) -> dict:
    """The batch path of the studies (issue 9 item 6), under ``res["batch"]`` of ``supercav bench --json``:

    * ``montecarlo_wall_s``: wall time of the Section 4.3 Monte Carlo of
      ``montecarlo_runs`` runs (50 by default: the issue's target is for 50;
      ``workers`` local processes, the default store keeping the first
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
    """
    import shutil

    from ..simulation.closed_loop import ClosedLoop
    from ..simulation.runner import FastRunner, simulate
    from ..simulation.scenario import load_scenario
    from .presets import montecarlo_scenario
    from .runfolder import manifest, run_arrays
    from .montecarlo import montecarlo
    from .store import StudyStore

    tmp = tempfile.TemporaryDirectory(prefix="supercav-bench-batch-")
    build_dir = build_dir or Path(tmp.name) / "build"
    out = {"machine": _machine(), "montecarlo_runs": montecarlo_runs, "dask_runs": dask_runs}
    scm = montecarlo_scenario(load_scenario(), model.params.V)
    t0 = time.perf_counter()
    cl = ClosedLoop(model, scm)
    fr = FastRunner(cl, chunk=1000, compiled=True, build_dir=build_dir)
    out["compile_s"] = time.perf_counter() - t0
    # per-run profile, in this process
    t0 = time.perf_counter()
    cl2 = ClosedLoop(model, scm)
    FastRunner(cl2, chunk=1000, compiled=True, build_dir=build_dir)
    prof = {"worker_build_s": time.perf_counter() - t0}
    cl.initial_state(yaw_rate=scm.yaw_rate)  # the first call builds the trim's solver
    t0 = time.perf_counter()
    for _ in range(repeats):
        cl.initial_state(yaw_rate=scm.yaw_rate)
    prof["initial_state_ms"] = (time.perf_counter() - t0) / repeats * 1e3
    sims = []
    for r in range(repeats):
        t0 = time.perf_counter()
        res = simulate(model, scm.with_(seed=r), path="fast", closed_loop=cl, runner=fr)
        sims.append(time.perf_counter() - t0)
    prof["simulate_s"] = float(np.median(sims))
    with StudyStore.open(Path(tmp.name) / "store", manifest("bench", {})) as st:
        row = {"run": 0, "seed": 0} | res.summary
        t0 = time.perf_counter()
        for i in range(100):
            st.append(i, row)
        prof["row_append_ms"] = (time.perf_counter() - t0) / 100 * 1e3
        t0 = time.perf_counter()
        st.append(100, row, run_arrays(res))
        prof["series_append_s"] = time.perf_counter() - t0
    out["profile"] = prof
    if progress:
        progress(f"batch: one run {prof['simulate_s']:.3f} s, a kept series {prof['series_append_s']:.2f} s")
    if montecarlo_runs > 0:
        walls, cpus = [], []
        for r in range(repeats):
            d = Path(tmp.name) / f"mc{r}"
            t0, c0 = time.perf_counter(), _cpu_s()
            summ = montecarlo(model, scm, d, runs=montecarlo_runs, workers=workers, figures=False,
                              build_dir=build_dir)
            walls.append(time.perf_counter() - t0)
            cpus.append(_cpu_s() - c0)
            shutil.rmtree(d, ignore_errors=True)
            if progress:
                progress(f"batch: Monte Carlo of {montecarlo_runs} runs in {walls[-1]:.1f} s ({r + 1}/{repeats})")
        out["montecarlo_wall_s"] = float(np.median(walls))  # for montecarlo_runs runs, beside it
        out["montecarlo_wall_each_s"] = walls
        # CPU seconds of the study (parent and workers): what it costs when the cores are not shared
        out["montecarlo_cpu_s"] = float(np.median(cpus))
        out["montecarlo_workers"] = summ["workers"]
    try:
        import distributed  # noqa: F401
    except ImportError:
        dask_runs = 0
        out["dask"] = "not installed"
    if dask_runs > 0:
        # 1 and 2 workers alternate, so that a change of the machine's load hits both alike
        walls = {1: [], 2: []}
        cpus = {1: [], 2: []}
        for r in range(dask_repeats):
            for n in (1, 2):
                d = Path(tmp.name) / f"dask{n}"
                t0, c0 = time.perf_counter(), _cpu_s()
                montecarlo(model, scm, d, runs=dask_runs, figures=False, build_dir=build_dir,
                           scheduler=f"local:{n}")
                walls[n].append(time.perf_counter() - t0)
                cpus[n].append(_cpu_s() - c0)
                shutil.rmtree(d, ignore_errors=True)
                if progress:
                    progress(f"batch: {dask_runs} runs on a LocalCluster of {n}: {walls[n][-1]:.1f} s "
                             f"({r + 1}/{dask_repeats})")
        for n in (1, 2):
            out[f"dask_local_{n}_s"] = float(np.median(walls[n]))
            out[f"dask_local_{n}_runs_s"] = walls[n]
            out[f"dask_local_{n}_cpu_s"] = float(np.median(cpus[n]))
        out["dask_speedup_2_over_1"] = out["dask_local_1_s"] / out["dask_local_2_s"]
        out["dask_speedups_2_over_1"] = [a / b for a, b in zip(walls[1], walls[2])]
        out["dask_repeats"] = dask_repeats
    out["machine_after"] = _machine()["load_average_1_5_15"]
    tmp.cleanup()
    return out


def bench_robustness(model: VehicleModel, runs: int = 1000, workers: int | None = None, profile_runs: int = 5,
                     build_dir=None, progress=None) -> dict:
    """Wall time of a ``runs``-run robustness study of the Section 4.3 path (issue 9's
    target: 1000 runs in at most 3 minutes on 2 cores), the loop compiled beforehand
    as a user's second study finds it, and where one run's time goes (median over
    ``profile_runs`` samples on one process).

    Keys: ``runs``, ``workers``, ``wall_time_s`` (the study as a user runs it: sampling, runs,
    rows, report, the default series policy, ``keep_series`` and ``max_series``: the series of
    run 0 and of the failed runs with the smallest ids, re-run for them once every row is in;
    no figures), ``runs_per_s``, ``success_probability``, ``ci95_wilson``; ``store_bytes`` (the
    study folder's bytes), ``store_bytes_per_run``, ``kept_series`` (how many);
    ``per_run_ms``: ``initial_state`` (straight-flight trim at theta and buffer fill),
    ``steps`` (the compiled chunks and the validity check), ``rest`` (noise, result,
    summary, pass/fail), ``total``; ``us_per_step`` (steps / number of steps).
    """
    import shutil
    import tempfile

    from ..simulation.runner import _noise
    from ..simulation.scenario import load_scenario
    from . import robustness as rb
    from .sampling import sample
    from .uncertainty import load_uncertainty

    tmp = None
    if build_dir is None:
        tmp = tempfile.TemporaryDirectory(prefix="supercav-bench-rb-")
        build_dir = tmp.name
    unc = load_uncertainty(params=model.params)
    sc = rb.robustness_scenario(model, load_scenario(), "path")
    w = rb.RobustnessWorker(model, sc, unc, unc.criteria, False, build_dir)  # compiles (cached by hash)
    S = sample(unc, max(profile_runs, 1), seed=1)
    parts = {"initial_state": [], "steps": [], "total": []}
    n = sc.n_steps
    times = np.arange(n) * sc.dt
    for i, v in enumerate(S):
        t0 = time.perf_counter()
        w.one(i, i, v)
        parts["total"].append(time.perf_counter() - t0)
        th = w.cl.theta_for(unc.theta(v), sc)
        t0 = time.perf_counter()
        xc0 = w.cl.initial_state(theta=th)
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
    summ = rb.robustness(model, sc, out_dir, unc, runs=runs, seed=0, workers=workers, figures=False,
                         build_dir=build_dir)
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
