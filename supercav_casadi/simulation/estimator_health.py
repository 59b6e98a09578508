"""Health of a run's disturbance estimate and yaw-rate tracking (summary diagnostics).

Two numbers a reviewer needs before trusting a path run of an adaptive
controller (docs/control.md, "Estimator collapse"):

* :func:`estimator_collapses`: the number of times an estimate D-hat (D_q or
  D_w) lost more than half its magnitude within ``window_s`` (20 ms), and
  stayed below that half for the next 20 ms, while the applied disturbance
  was steady and large enough to matter (at least the floor). A disturbance estimate that tracks a slowly
  varying disturbance has no reason to move that fast; the paper's network
  does when its input leaves every receptive field.
* :func:`yaw_rate_overshoot`: the peak yaw-rate overshoot on each arc of a
  path (``q`` beyond the rate the arc needs, V |kappa|, in the turn's
  direction), and for a circle over the commanded rate after the initial
  transient.
"""

from __future__ import annotations

import math

import numpy as np

__all__ = ["COLLAPSE_WINDOW_S", "COLLAPSE_DROP", "COLLAPSE_FLOOR", "CIRCLE_TRANSIENT_S", "estimator_collapses",
           "collapse_times", "yaw_rate_overshoot", "health_summary",
           "health_totals"]

COLLAPSE_WINDOW_S = 0.020
"""Window of a collapse [s]: the drop must happen within it."""
COLLAPSE_DROP = 0.5
"""A collapse: |D-hat| falls below this fraction of its largest value in the window."""
COLLAPSE_FLOOR = 0.2
"""The floor of a collapse [rad/s^2 for D_q, m/s^2 for D_w]: the estimate before the drop
*and* the applied disturbance at it must both be at least this large and at least this
fraction of the run's largest true |D|. The wandering of an estimate about 0 is not a
collapse, and neither is an estimate returning to a true disturbance below the floor (a
D-hat_w settling after a transient to the zero D_w of the Section 4.3 path): a collapse
is the loss of the compensation of a disturbance that is there. Scale: 0.2 rad/s^2 is
13 % of the Section 4.2 D_q amplitude (6 N m / J_yy, J_yy ~ 4 kg m^2, force reading) and
6 % of the Section 4.3 D_q1 (about 3.4 rad/s^2); 0.2 m/s^2 is 77 % of the Section 4.2 D_w
amplitude (6 N / 23.15 kg = 0.26 m/s^2), so of D_w only a loss near its crests counts.
An estimate of pure model error (the true D zero) cannot collapse by this definition."""
STEADY_FRACTION = 0.1
"""The applied disturbance is steady when it changed over the window by at most this
fraction of its magnitude (or of the floor)."""
CIRCLE_TRANSIENT_S = 3.0
"""A circle's initial transient [s] (the heading reference filter, 3 rad/s critically
damped, settles within ~2 s), excluded from its overshoot."""


def collapse_times(t, d_hat, d_true, window_s: float = COLLAPSE_WINDOW_S, drop: float = COLLAPSE_DROP,
                   floor: float = COLLAPSE_FLOOR) -> np.ndarray:
    """Times [s] at which collapses of the estimate ``d_hat`` begin.

    With n the steps in ``window_s``, step k is in a collapse when

    * ``max |d_hat[k..k+n]| < drop * max |d_hat[k-n..k]|``: within the window
      the estimate fell below half its level and stayed there for the next
      window (a loss, not one sample of noise: the paper's network flickers
      between 0 and its level from one millisecond to the next, which counts
      once, not at every flicker);
    * that level ``max |d_hat[k-n..k]|`` and the applied ``|d_true[k]|`` are both
      at least ``floor`` and at least ``floor * max |d_true|``
      (:data:`COLLAPSE_FLOOR`): a fall towards a true disturbance below the floor is
      a correction of the estimate, not a loss of compensation;
    * the applied disturbance is steady: ``|d_true[k] - d_true[k-n]| <=
      STEADY_FRACTION * max(|d_true[k-n]|, floor)``.

    Consecutive steps in a collapse are one collapse, dated at its first step.

    Parameters
    ----------
    t : (N,) times [s], uniformly spaced
    d_hat, d_true : (N,) the estimate and the applied disturbance (same unit)
    """
    t, d_hat, d_true = (np.asarray(a, float).ravel() for a in (t, d_hat, d_true))
    if len(t) < 2:
        return np.zeros(0)
    n = max(1, int(round(window_s / float(t[1] - t[0]))))
    if len(t) <= 2 * n:
        return np.zeros(0)
    a = np.abs(np.nan_to_num(d_hat))
    peak = np.lib.stride_tricks.sliding_window_view(a, n + 1).max(axis=1)  # peak[j] = max a[j..j+n]
    k = np.arange(n, len(a) - n)
    level, after = peak[k - n], peak[k]
    big = max(floor, floor * float(np.max(np.abs(np.nan_to_num(d_true)))))
    steady = np.abs(d_true[k] - d_true[k - n]) <= STEADY_FRACTION * np.maximum(np.abs(d_true[k - n]), floor)
    there = np.abs(d_true[k]) >= big
    flag = (after < drop * level) & (level >= big) & there & steady
    starts = np.flatnonzero(flag & ~np.concatenate([[False], flag[:-1]]))
    return t[k[starts]]


def estimator_collapses(t, d_hat, d_true, **kw) -> int:
    """The number of collapses of ``d_hat`` (:func:`collapse_times`)."""
    return int(len(collapse_times(t, d_hat, d_true, **kw)))


def yaw_rate_overshoot(t, q, segment, psi_d_dot, path=None, speed: float | None = None,
                       yaw_rate: float | None = None) -> list:
    """Peak yaw-rate overshoot [deg/s] on each arc (a path) or of the circle.

    Path (``path`` and ``speed`` given): for each arc segment the guidance
    was on (``segment`` the logged index), ``max(s q) - V |kappa|`` over its
    steps, ``s`` the sign of the commanded rate ``psi_d_dot`` on the arc (the
    turn's direction). Circle (``yaw_rate`` given): ``max(s q) - |yaw_rate|``
    after :data:`CIRCLE_TRANSIENT_S`. An arc never reached gives None.
    ``t``, ``q`` [rad/s], ``segment``, ``psi_d_dot`` [rad/s]: per step, (N,).
    """
    t, q, seg, rd = (np.asarray(a, float).ravel()[: len(np.ravel(t))] for a in (t, q, segment, psi_d_dot))
    out = []
    if yaw_rate is not None:
        keep = t >= CIRCLE_TRANSIENT_S
        if keep.any():
            s = 1.0 if yaw_rate >= 0 else -1.0
            out.append(math.degrees(float(np.max(s * q[keep])) - abs(yaw_rate)))
        else:
            out.append(None)
        return out
    for i, sg in enumerate(path.segments):
        if sg.curvature == 0.0:
            continue
        on = np.rint(seg) == i
        if not on.any():
            out.append(None)
            continue
        s = 1.0 if np.median(rd[on]) >= 0 else -1.0
        out.append(math.degrees(float(np.max(s * q[on])) - speed * abs(sg.curvature)))
    return out


def health_summary(t, q, log_cols: dict, guidance: str, path=None, speed=None, yaw_rate=None) -> dict:
    """The summary entries of a run: ``estimator_collapses`` (D_q and D_w together),
    ``estimator_collapses_q``, ``estimator_collapses_w``, ``first_collapse_s`` (or None),
    ``max_yaw_rate_overshoot_deg_s`` and ``yaw_rate_overshoot_arc<j>_deg_s`` for each arc j = 1, 2, ...
    of the path (one for a circle), None for an arc never reached.

    ``log_cols``: per-step arrays ``D_q_hat``, ``D_q``, ``D_w_hat``, ``D_w``,
    ``segment``, ``psi_d_dot``; ``t``, ``q`` the step-start times and yaw
    rates (the states before each logged step).
    """
    c = log_cols
    tq = collapse_times(t, c["D_q_hat"], c["D_q"])
    tw = collapse_times(t, c["D_w_hat"], c["D_w"])
    if guidance == "los":
        ov = yaw_rate_overshoot(t, q, c["segment"], c["psi_d_dot"], path=path, speed=speed)
    else:
        ov = yaw_rate_overshoot(t, q, c["segment"], c["psi_d_dot"], yaw_rate=yaw_rate)
    first = np.concatenate([tq, tw])
    out = {
        "estimator_collapses": int(len(tq) + len(tw)),
        "estimator_collapses_q": int(len(tq)),
        "estimator_collapses_w": int(len(tw)),
        "first_collapse_s": float(first.min()) if len(first) else None,
        "max_yaw_rate_overshoot_deg_s": float(max(v for v in ov if v is not None)) if any(
            v is not None for v in ov) else None,
    }
    # a study's row holds scalars: one key per arc (1, 2, ... in path order; None if never reached)
    return out | {f"yaw_rate_overshoot_arc{j}_deg_s": v for j, v in enumerate(ov, 1)}


def health_totals(rows: list[dict]) -> dict:
    """A batch study's totals of :func:`health_summary` over its rows: ``estimator_collapses``
    (sum), ``max_estimator_collapses`` (largest of one run), ``runs_with_collapses``,
    ``max_yaw_rate_overshoot_deg_s`` (largest over the runs). Rows without the keys
    (written before they existed) are left out."""
    have = [r for r in rows if "estimator_collapses" in r]
    n = [int(r["estimator_collapses"]) for r in have]
    ov = [r["max_yaw_rate_overshoot_deg_s"] for r in have
          if r.get("max_yaw_rate_overshoot_deg_s") is not None and math.isfinite(r["max_yaw_rate_overshoot_deg_s"])]
    return {
        "estimator_collapses": int(sum(n)),
        "max_estimator_collapses": int(max(n)) if n else 0,
        "runs_with_collapses": int(sum(v > 0 for v in n)),
        "max_yaw_rate_overshoot_deg_s": float(max(ov)) if ov else None,
    }
