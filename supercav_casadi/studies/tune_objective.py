"""The objective of ``supercav tune``: a risk measure of one per-run metric over a sample, with
failed runs counted through a stated surrogate so that minimising the risk respects the criteria.

* The metric of run i is ``m_i`` (a :data:`~.robustness_report.METRICS` column, default the
  maximum cross-track [m]).
* A run that did not pass the criteria (any reason: cross-track, planing, a failed allocation,
  a long saturation, left the model's validity, refused) counts as ``max(m_i, penalty)``; a run
  with no number (refused, or stopped before the metric exists) counts as ``penalty``. The
  default penalty is twice the criteria's cross-track limit (6 m for the shipped 3 m): above
  every passing run (those are <= the limit), so one more failure always costs more than any
  gain on the passing runs' tail within a tail of a few runs.
* The risk is the CVaR at level ``alpha`` (default 0.9): the mean of the worst
  ``ceil((1 - alpha) n)`` surrogate values of the n runs (the discrete upper-tail
  conditional value at risk, Rockafellar & Uryasev 2002; at alpha = 0.9 and n = 200 the
  mean of the worst 20). ``alpha = 0`` is the mean; a tail of one run is the maximum.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

__all__ = ["Objective", "cvar", "surrogate", "default_penalty", "fitness"]


@dataclass(frozen=True)
class Objective:
    """The risk a design is judged by: the CVaR at ``alpha`` of ``metric``, a failed run counted as
    at least ``penalty`` (module docstring)."""

    metric: str = "max_cross_track_m"
    alpha: float = 0.9
    penalty: float = 6.0


def cvar(values, alpha: float) -> float:
    """The mean of the worst ``ceil((1 - alpha) n)`` of ``values`` (at least one)."""
    v = np.sort(np.asarray(values, float))[::-1]
    if v.size == 0:
        raise ValueError("cvar: no values")
    if not 0.0 <= alpha < 1.0:
        raise ValueError(f"cvar: alpha must be in [0, 1), got {alpha!r}")
    k = max(1, int(math.ceil((1.0 - alpha) * v.size - 1e-9)))
    return float(np.mean(v[:k]))


def default_penalty(metric: str, criteria) -> float:
    """Twice the criteria's cross-track limit for the cross-track metrics; other metrics need
    an explicit ``--failure-value`` (their scale is not the criteria's)."""
    if metric in ("max_cross_track_m", "rmse_cross_track_m"):
        return 2.0 * float(criteria.max_cross_track_m)
    raise ValueError(f"--metric {metric}: give the value a failed run counts as (--failure-value); "
                     "the default (twice the cross-track limit) is only for the cross-track metrics")


def surrogate(row: dict, metric: str, penalty: float) -> float:
    """The value a run counts as (module docstring)."""
    v = row.get(metric)
    v = math.nan if v is None else float(v)
    if row.get("passed"):
        return v if math.isfinite(v) else penalty
    return max(v, penalty) if math.isfinite(v) else penalty


def fitness(rows, metric: str, alpha: float, penalty: float) -> dict:
    """The objective of one design over its runs: ``{"fitness" (the CVaR of the surrogate),
    "passed", "runs", "median" (of the surrogate)}``."""
    s = [surrogate(r, metric, penalty) for r in rows]
    return {"fitness": cvar(s, alpha), "passed": int(sum(bool(r.get("passed")) for r in rows)), "runs": len(s),
            "median": float(np.median(s))}
