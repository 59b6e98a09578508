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

import casadi as ca
import numpy as np

from ..allocation.ipopt_allocator import IpoptAllocator
from ..allocation.c_solver import GeneratedAllocator
from ..allocation.problem import AllocationProblem
from ..allocation.sqp_allocator import sqp_solve_function
from ..codegen.allocator import AllocatorTuning, build_allocator, generate_allocator, random_cases
from ..model import VehicleModel

__all__ = ["bench_allocation"]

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
    generate_allocator(model, out, n_cases=n_cases, tuning=AllocatorTuning(seed=seed))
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
    t_old, t_old_sat, t_new_sat = _sqp_vm_times(model, gen, xs, taus, prevs, repeats, progress)
    c_loop, loop_rc, adversarial = _c_programs(out, repeats, search, seed, progress)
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
                             "n": c_loop["solves_timed"], "check_exit_code": loop_rc,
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


def _sqp_vm_times(model: VehicleModel, gen: GeneratedAllocator, xs, taus, prevs, repeats: int, progress) -> tuple:
    """The sqpmethod graph of the closed loop in CasADi's VM on the reachable and on saturated
    targets (2x to 1000x beyond reach, alternating signs), and the C on the saturated ones [s]."""
    pr = AllocationProblem(model)
    old = sqp_solve_function(pr)
    n_cases = len(xs)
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
    return t_old, t_old_sat, t_new_sat


def _c_programs(out: Path, repeats: int, search: int, seed: int, progress) -> tuple:
    """The generated C's own timing loop (``test_alloc``) and, with ``search``, its seeded
    adversarial search (``search_alloc``): ``(loop result, loop exit code, search result or None)``."""
    proc = subprocess.run([str(out / "test_alloc"), str(max(repeats, 5))], capture_output=True, text=True)
    c_loop = json.loads(proc.stdout.strip().splitlines()[-1])
    adversarial = None
    if search:
        if progress:
            progress(f"adversarial search: {search} absurd inputs (search_alloc)")
        sp = subprocess.run([str(out / "search_alloc"), str(search), str(seed), "3"], capture_output=True, text=True)
        adversarial = json.loads(sp.stdout.strip().splitlines()[-1]) | {"check_exit_code": sp.returncode}
    return c_loop, proc.returncode, adversarial
