"""Benchmark (not a test): runs per second of the Section 4.3 path on the nominal and the
parametric loop side by side, converged and real-time-iteration allocation
(:func:`bench_runs`, ``runs`` of ``supercav bench --json``).

A run here is what a study's worker does for one row: the initial state, the 21,000 steps,
the result and its summary (and, on the parametric loop, the pass/fail row of
:meth:`.robustness.RobustnessWorker.one`). One process, so the figures are those of one
core; a study on ``w`` free cores runs about ``w`` times as many (``robustness`` of the
bench measures the whole study on the machine's workers).
"""

from __future__ import annotations

import tempfile
import time

import numpy as np

from ..model import VehicleModel
from ..simulation.closed_loop import ClosedLoop
from ..simulation.runner import FastRunner, SimOptions, simulate
from ..simulation.scenario import load_scenario
from . import robustness as rb
from .bench_batch import _machine
from .options import RunOptions
from .sampling import sample
from .uncertainty import load_uncertainty

__all__ = ["bench_runs"]


def _loops(model, sc, unc, rti_iters, build_dir) -> dict:
    """name -> one run's callable ``(i, sample) -> None`` for every loop of the bench."""
    cl = ClosedLoop(model, sc)
    fr = FastRunner(cl, chunk=1000, compiled=True, build_dir=build_dir)

    def nominal(i, _):
        simulate(model, sc.with_(seed=i), SimOptions(backend="fast"), closed_loop=cl, runner=fr)

    out = {"nominal": nominal}
    for r in (0, *rti_iters):
        w = rb.RobustnessWorker(model, sc, unc, False, build_dir, rti_iter=r)
        out["parametric" if r == 0 else f"parametric_rti{r}"] = (lambda w: lambda i, v: w.one(i, i, v))(w)
    return out


def bench_runs(model: VehicleModel, opts: RunOptions | None = None, runs: int = 6, repeats: int = 3,
               rti_iters=(1,)) -> dict:
    """Runs per second of one process on the Section 4.3 path (21 s, 21,000 steps of 1 ms),
    each loop on the same ``runs`` samples of the shipped uncertainty file (model mismatch;
    the nominal loop flies the nominal vehicle with the same noise seeds), ``repeats`` rounds,
    the loops interleaved run by run so that a change of the machine's load hits all alike.

    Keys: ``maneuver``, ``runs``, ``repeats``, ``loops``: per loop (``nominal``, ``parametric``
    (free parameters = the uncertainty file's, converged allocation) and ``parametric_rtiN`` for
    each N of ``rti_iters`` (N SQP iterations a step)): ``runs_per_s`` (1 / the median wall time
    of a run), ``cpu_runs_per_s`` (1 / the median CPU time: what a free core gives),
    ``run_ms`` (the median wall time), ``cpu_us_per_step``; ``ratio_parametric_over_nominal``
    (of the CPU medians); ``machine`` (the load average before and after).

    ``opts``: ``build_dir`` (default a temporary folder), ``progress``.
    """
    opts = opts or RunOptions()
    if not (isinstance(runs, int) and runs >= 1 and isinstance(repeats, int) and repeats >= 1):
        raise ValueError(f"runs and repeats must be integers >= 1, got {runs!r}, {repeats!r}")
    tmp = None if opts.build_dir else tempfile.TemporaryDirectory(prefix="supercav-bench-runs-")
    build_dir = opts.build_dir or tmp.name
    before = _machine()["load_average_1_5_15"]
    unc = load_uncertainty(params=model.params)
    sc = rb.robustness_scenario(model, load_scenario(), "path")
    loops = _loops(model, sc, unc, tuple(rti_iters), build_dir)
    S = sample(unc, runs, seed=1)
    wall = {k: [] for k in loops}
    cpu = {k: [] for k in loops}
    for rep in range(repeats):
        for i, v in enumerate(S):
            for k, one in loops.items():
                t0, c0 = time.perf_counter(), time.process_time()
                one(i, v)
                cpu[k].append(time.process_time() - c0)
                wall[k].append(time.perf_counter() - t0)
        opts.say(f"runs per second: round {rep + 1}/{repeats}")
    res = {}
    for k in loops:
        w, c = float(np.median(wall[k])), float(np.median(cpu[k]))
        res[k] = {"runs_per_s": 1.0 / w, "cpu_runs_per_s": 1.0 / c, "run_ms": w * 1e3,
                  "cpu_us_per_step": c * 1e6 / sc.n_steps}
    if tmp is not None:
        tmp.cleanup()
    return {"maneuver": "Section 4.3 path, model mismatch, models/uncertainty/yang2023.toml", "runs": runs,
            "repeats": repeats, "steps_per_run": sc.n_steps, "loops": res,
            "ratio_parametric_over_nominal": res["parametric"]["cpu_us_per_step"] / res["nominal"]["cpu_us_per_step"],
            "machine": {"load_average_before": before, "load_average_after": _machine()["load_average_1_5_15"]}}
