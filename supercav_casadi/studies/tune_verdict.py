"""The verdict of the actuator bisection (``supercav tune --minimise``), one code for the search
(:func:`.tune_actuator.min_actuator`) and for ``supercav report`` of its store
(:func:`.tune_report.actuator_summary`), so the report recomputes from the rows what the search
decided:

* a step (one limit) **holds** when all its ``runs`` rows are in and the lower end of the 95 %
  Wilson interval of its success count is at least the required probability;
* the bracket of a set of steps is (highest failing limit below the lowest holding one, lowest
  holding limit]; None at an end no complete step gives.
"""

from __future__ import annotations

from typing import Iterable, Sequence

from .stats import wilson_interval

__all__ = ["step_verdict", "bracket_of"]


def step_verdict(step: int, value: float, rows: Sequence[dict], runs: int, success: float) -> dict:
    """One step's record from its rows (each with ``passed`` and optional ``reasons``).

    Parameters
    ----------
    step : int, the step's index (its rows are ``step x runs + sample`` in the store)
    value : float, the limit the step flew (its file unit, deg)
    rows : the step's rows found so far (at most ``runs``)
    runs : int, the rows a complete step has
    success : float, the required lower end of the 95 % Wilson interval

    Returns
    -------
    dict with ``step``, ``value``, ``passed`` (the success count), ``runs`` (the rows found),
    ``ci95_wilson`` ([low, high] of the success probability), ``holds`` (complete and
    low >= ``success``) and ``reasons`` (why the failed runs failed: reason -> count).
    """
    passed = sum(bool(r["passed"]) for r in rows)
    w = wilson_interval(passed, len(rows))
    return {"step": step, "value": value, "passed": passed, "runs": len(rows), "ci95_wilson": list(w),
            "holds": len(rows) == runs and w[0] >= success, "reasons": _reasons(rows)}


def bracket_of(steps: Iterable[dict]) -> list:
    """``[highest failing limit below the lowest holding one, lowest holding limit]`` of the
    complete steps (a step without ``complete`` is complete); None where no step gives an end."""
    done = [s for s in steps if s.get("complete", True)]
    holds = [s["value"] for s in done if s["holds"]]
    hi = min(holds) if holds else None
    lo = max((s["value"] for s in done if not s["holds"] and (hi is None or s["value"] < hi)), default=None)
    return [lo, hi]


def _reasons(rows: Iterable[dict]) -> dict:
    """Reason -> number of rows failed for it, sorted by reason."""
    out: dict[str, int] = {}
    for r in rows:
        for why in (r.get("reasons") or []):
            out[why] = out.get(why, 0) + 1
    return dict(sorted(out.items()))
