"""Benchmark (not a test) of the closed loop: the cost of one 1 ms control step on the Ipopt
path and on the compiled fast path with each allocator back-end and the parametric loop, side
by side on the same maneuver, and the wall time of the Section 4.3 Monte Carlo
(:func:`bench_closed_loop`, ``closed_loop`` of ``supercav bench --json``)."""

from __future__ import annotations

import math
import shutil
import tempfile
import time
from pathlib import Path

import numpy as np

from ..allocation.c_sources import RTI_ITER
from ..model import VehicleModel
from ..simulation.closed_loop import ClosedLoop
from ..simulation.runner import FastRunner, SimOptions, simulate
from ..simulation.scenario import load_scenario
from .montecarlo import montecarlo
from .options import RunOptions
from .presets import montecarlo_scenario

__all__ = ["PARAMETRIC_FREE", "PARAMETRIC_SAMPLES", "bench_closed_loop"]

# The parametric loop of the closed-loop benchmark: the free parameters of a robustness study
# and the p_free it runs after the nominal one (all inside the 20 deg/s envelope).
PARAMETRIC_FREE = ("m0", "sigma", "C_x0", "delta_r_max", "dist_amplitude", "noise_q")
PARAMETRIC_SAMPLES = ({"m0": 25.0, "sigma": 0.031}, {"C_x0": 0.85, "delta_r_max": 0.40}, {"noise_q": 0.004})


def bench_closed_loop(model: VehicleModel, opts: RunOptions | None = None, repeats: int = 5, ipopt_steps: int = 300,
                      fast_seconds: float = 10.0, montecarlo_runs: int = 50) -> dict:
    """Closed-loop cost per 1 ms control step, both paths, on the same maneuver
    (circle at 20 deg/s, RBFNN-SMC), medians over ``repeats`` runs; beside the
    nominal fast path the parametric one (the loop built with
    ``free=PARAMETRIC_FREE``, one library): ``fast_parametric_us_per_step`` at the
    nominal p_free (``ratio_parametric_over_fast``) and
    ``fast_parametric_samples_us_per_step`` cycling through ``PARAMETRIC_SAMPLES``;
    and the wall time of the Section 4.3 Monte Carlo on the fast path.

    ``opts``: ``workers`` of the Monte Carlo (default the number of CPUs), ``build_dir``
    (default a temporary folder), ``progress``."""
    opts = opts or RunOptions(workers=None)
    tmp = None
    if opts.build_dir is None:
        tmp = tempfile.TemporaryDirectory(prefix="supercav-bench-cl-")
        opts = opts.with_(build_dir=tmp.name)
    sc = load_scenario(yaw_rate=math.radians(20.0))
    out = {"maneuver": "circle 20 deg/s, rbfnn, dt = 1 ms"}
    out["ipopt_us_per_step"] = _ipopt_per_step(model, sc.with_(duration=ipopt_steps * sc.dt), repeats, opts)
    out |= _fast_per_step(model, sc.with_(duration=fast_seconds), repeats, opts)
    out["ratio_ipopt_over_fast"] = out["ipopt_us_per_step"]["median"] / out["fast_us_per_step"]["median"]
    if montecarlo_runs > 0:
        out["montecarlo"] = _montecarlo_wall(model, montecarlo_scenario(sc, model.params.V), montecarlo_runs, opts)
    if tmp is not None:
        tmp.cleanup()
    return out


def _ipopt_per_step(model: VehicleModel, scs, repeats: int, opts: RunOptions) -> dict:
    """The Ipopt path: Python steps pre -> Ipopt -> post [us per step]."""
    cl = ClosedLoop(model, scs)
    per = []
    for r in range(repeats):
        res = simulate(model, scs, SimOptions(backend="ipopt"), closed_loop=cl)
        per.append(res.summary["wall_time_s"] / scs.n_steps)
        opts.say(f"closed loop, ipopt path: repeat {r + 1}/{repeats}")
    return {"median": float(np.median(per)) * 1e6, "min": float(np.min(per)) * 1e6, "steps": scs.n_steps}


def _fast_per_step(model: VehicleModel, scf, repeats: int, opts: RunOptions) -> dict:
    """The fast path: compiled chunks (the C step loop) with the generated SQP allocator; beside it the
    parametric loop (free parameters p_free as run-time inputs, one build for every p_free) and
    the allocation variants, repeats interleaved so that all see the same machine load."""
    build_dir = opts.build_dir
    cl = ClosedLoop(model, scf)
    t0 = time.perf_counter()
    fr = FastRunner(cl, chunk=1000, compiled=True, build_dir=build_dir)
    build_s = time.perf_counter() - t0
    clp = ClosedLoop(model, scf, free=PARAMETRIC_FREE)
    t0 = time.perf_counter()
    frp = FastRunner(clp, chunk=1000, compiled=True, build_dir=build_dir)
    build_p = time.perf_counter() - t0
    # per repeat: the nominal loop; the parametric loop at the nominal p_free (the same
    # trajectory to round-off: the pure cost of p_free as an input); and at one of a study's
    # samples (another vehicle, the same library: its SQP may iterate more or less)
    nominal_p_free = clp.p_free_for()
    samples = [clp.p_free_for(v) for v in PARAMETRIC_SAMPLES]
    # the nominal loop's allocation variants: the C solver's real-time mode and CasADi's
    # sqpmethod graph (the loop before), each timed by wall and by CPU time
    variants = {"rti": ClosedLoop(model, scf, rti_iter=RTI_ITER),
                "sqpmethod": ClosedLoop(model, scf, allocator="sqpmethod")}
    loops = {"converged": (cl, fr)} | {k: (v, FastRunner(v, chunk=1000, compiled=True, build_dir=build_dir))
                                       for k, v in variants.items()}
    t = _time_fast(model, scf, repeats, loops, clp, frp, [nominal_p_free, *samples], opts)
    per_v, cpu_v, runs_v = t["wall"], t["cpu"], t["runs"]

    def us(v):
        return {"median": float(np.median(v)) * 1e6, "min": float(np.min(v)) * 1e6, "steps": scf.n_steps}

    out = {"fast_us_per_step": us(per_v["converged"]) | {"codegen_and_compile_s": build_s}}
    # side by side: the C allocator converged (the default), real time, and sqpmethod; the
    # CPU time of the steps alone beside the wall time (the machine may be shared)
    ref = runs_v["converged"]
    out["fast_allocators_us_per_step"] = {
        k: us(per_v[k]) | {"cpu_median": float(np.median(cpu_v[k])) * 1e6,
                           "max_delta_diff_vs_converged_rad": float(np.max(np.abs(runs_v[k].delta - ref.delta))),
                           "max_state_diff_vs_converged": float(np.max(np.abs(runs_v[k].x - ref.x)))}
        for k in per_v}
    out["fast_allocators_us_per_step"]["rti"]["rti_iter"] = RTI_ITER
    out["fast_parametric_us_per_step"] = us(t["nominal"]) | {"codegen_and_compile_s": build_p,
                                                             "free": list(PARAMETRIC_FREE), "theta": "nominal"}
    out["fast_parametric_samples_us_per_step"] = us(t["samples"]) | {"samples": [dict(v) for v in PARAMETRIC_SAMPLES]}
    out["ratio_parametric_over_fast"] = out["fast_parametric_us_per_step"]["median"] / out["fast_us_per_step"]["median"]
    # per run, outside the steps: the initial state at p_free (the straight-flight trim, an Ipopt solve)
    setup = []
    for th in [nominal_p_free, *samples] * max(1, repeats):
        clp.straight_trim.clear()  # each run of a study is a new vehicle: the trim's solve included
        t0 = time.perf_counter()
        clp.initial_state(p_free=th)
        setup.append(time.perf_counter() - t0)
    out["parametric_initial_state_ms"] = {"median": float(np.median(setup)) * 1e3, "n": len(setup)}
    return out


def _time_fast(model, scf, repeats: int, loops: dict, clp, frp, p_free_list: list, opts: RunOptions) -> dict:
    """The repeats of :func:`_fast_per_step`: per loop of ``loops`` (name: (loop, runner)) the wall
    and CPU time per step and its last run; the parametric loop at ``p_free_list[0]`` (nominal) and
    cycling through the others."""
    xc0s = {k: v[0].initial_state(yaw_rate=scf.yaw_rate) for k, v in loops.items()}
    steps_t, steps_noise = np.arange(scf.n_steps) * scf.dt, np.zeros(scf.n_steps)

    def cpu_steps(k):
        """CPU time of the steps alone (runner.run: no trim, no summary), per step."""
        c0 = time.process_time()
        loops[k][1].run(xc0s[k], steps_t, steps_noise)
        return (time.process_time() - c0) / scf.n_steps
    wall, cpu, runs = {k: [] for k in loops}, {k: [] for k in loops}, {}
    nominal, samples = [], []
    for r in range(repeats):
        for k, (cl, fr) in loops.items():
            res = simulate(model, scf, SimOptions(backend="fast"), closed_loop=cl, runner=fr)
            cpu[k].append(cpu_steps(k))
            wall[k].append(res.summary["wall_time_s"] / scf.n_steps)
            runs[k] = res
        res = simulate(model, scf, SimOptions(backend="fast"), closed_loop=clp, runner=frp, p_free=p_free_list[0])
        nominal.append(res.summary["wall_time_s"] / scf.n_steps)
        res = simulate(model, scf, SimOptions(backend="fast"), closed_loop=clp, runner=frp,
                       p_free=p_free_list[1:][r % (len(p_free_list) - 1)])
        samples.append(res.summary["wall_time_s"] / scf.n_steps)
        opts.say(f"closed loop, fast path (nominal and parametric): repeat {r + 1}/{repeats}")
    return {"wall": wall, "cpu": cpu, "runs": runs, "nominal": nominal, "samples": samples}


def _montecarlo_wall(model: VehicleModel, scm, runs: int, opts: RunOptions) -> dict:
    """The wall time of the Section 4.3 Monte Carlo on ``opts.workers``, the loop compiled
    outside the timed region, as a user's second run would find it."""
    mc_dir = Path(tempfile.mkdtemp(prefix="supercav-bench-mc-"))
    FastRunner(ClosedLoop(model, scm), chunk=1000, compiled=True, build_dir=opts.build_dir)
    t0 = time.perf_counter()
    summ = montecarlo(model, scm, opts.with_(out=mc_dir, figures=False, progress=None), runs=runs)
    res = {"runs": summ["runs"], "workers": summ["workers"], "wall_time_s": time.perf_counter() - t0,
           "mean_max_cross_track_m": summ["mean_max_cross_track_m"],
           "mean_rmse_cross_track_m": summ["mean_rmse_cross_track_m"]}
    shutil.rmtree(mc_dir, ignore_errors=True)
    return res
