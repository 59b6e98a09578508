"""How far a study row moves when the allocation runs in real-time iteration instead of converged.

``RobustnessWorker(..., rti_iter=n)`` (n >= 1) allocates with n SQP iterations a step, warm
started from the last step's deflections, instead of iterating to convergence
(docs/allocation.md). The loop then flies a slightly different trajectory. Measured on 100 runs
of the Section 4.3 path (``scripts/rti_rows.py 50 0`` and ``50 50``: samples 0-99 of the
1000-sample Latin hypercube of seed 0 of the shipped uncertainty file, model mismatch, the same
seeds in both modes; 2-core Xeon VM):

* the trajectory metrics move little: max cross-track by at most 0.106 m (1 iteration) and
  0.115 m (2), median 7e-5 m, the worst at the run with the largest excursion (0.88 m
  converged); RMSE of the cross-track by 0.012 / 0.013 m; planing fraction by 6e-4.
  :data:`RTI_ROW_TOLERANCE` bounds these, rounded up;
* the allocation's own counts are not comparable: a real-time step is judged by its KKT
  residuals at physical tolerances (:mod:`supercav_casadi.allocation.rti_verdict`: the roll
  equality and the force/moment targets within ``REACH_TOL``, 0.27 N and 0.49 N m, or a
  stationary best fit), yet ``allocation_failures`` counts 13 to 3,975 steps a run (median
  1,732 of 21,000 with 1 iteration; 149 to 1,124, median 752, with 2; with the solver's own
  KKT tolerance it counted most steps): the desired moments jump by a few N m every step with
  the sensor noise, and one or two iterations from the last step's deflections leave residuals
  up to 1e-2 of the scales where the converged allocation meets every target. So every run's
  verdict under the shipped criteria (``max_allocation_failures`` = 0) is fail: 1 of 100
  verdicts agree (the run that fails converged too, on planing); without the allocation
  criterion all 100 agree. These are :data:`RTI_NOT_COMPARABLE`.

So real-time iteration is for evaluations that read the trajectory metrics (a tuning study's
training cost on cross-track); a study's pass/fail verdict, every stored summary and the
regression reference use the converged allocation (``rti_iter=0``, the default).
:func:`row_differences` compares two lists of rows metric by metric; :func:`within_tolerance`
says which metrics exceed the tolerance.
"""

from __future__ import annotations

import math

__all__ = ["RTI_ROW_TOLERANCE", "RTI_NOT_COMPARABLE", "row_differences", "within_tolerance"]

#: Largest difference of a trajectory metric between real-time (1 or 2 iterations) and converged
#: allocation, in the metric's unit: the measured maxima above, rounded up.
RTI_ROW_TOLERANCE = {
    "max_cross_track_m": 0.15,
    "rmse_cross_track_m": 0.02,
    "planing_time_fraction": 0.001,
}

#: Row entries that real-time iteration changes by construction (the solver's convergence status).
RTI_NOT_COMPARABLE = ("allocation_failures", "saturated_steps", "saturation_episodes", "longest_saturation_s",
                      "saturation_time_s", "longest_bridged_saturation_s", "passed")


def row_differences(a: list[dict], b: list[dict]) -> dict:
    """Per metric of :data:`RTI_ROW_TOLERANCE` and ``passed``: the largest ``|a - b|`` over rows
    paired by ``run`` (``passed``: the fraction of runs whose verdicts differ). ValueError unless
    both lists hold the same runs. A metric NaN in one row and not the other counts as infinite."""
    ia, ib = {r["run"]: r for r in a}, {r["run"]: r for r in b}
    if set(ia) != set(ib) or not ia:
        raise ValueError(f"the rows must be of the same runs, got {sorted(ia)} and {sorted(ib)}")
    out = {}
    for k in (*RTI_ROW_TOLERANCE, "passed"):
        if k == "passed":
            out[k] = sum(ia[i]["passed"] != ib[i]["passed"] for i in ia) / len(ia)
            continue
        worst = 0.0
        for i in ia:
            x, y = float(ia[i][k]), float(ib[i][k])
            d = 0.0 if (math.isnan(x) and math.isnan(y)) else abs(x - y)
            worst = max(worst, math.inf if math.isnan(d) else d)
        out[k] = worst
    return out


def within_tolerance(diffs: dict, tolerance: dict | None = None) -> list[str]:
    """The metrics of ``tolerance`` (default :data:`RTI_ROW_TOLERANCE`) whose ``diffs``
    (:func:`row_differences`) exceed it; empty when every one is within."""
    tol = RTI_ROW_TOLERANCE if tolerance is None else tolerance
    return [k for k in tol if not diffs[k] <= tol[k]]
