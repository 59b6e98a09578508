"""One definition of each event of a run: allocation failure, saturation, planing, loss of control.

The summaries (:func:`~.runner.summarize`), the study reports
(``supercav reproduce``'s report.md, ``supercav robustness``, ``supercav report``)
and the figures (:mod:`supercav_casadi.plotting`) all read the events from
here, so a time or a count is the same number wherever it is shown.

Allocation, per step of the LOG (:data:`~.closed_loop.LOG`, one row per 1 ms
step, the allocation of that step):

* **failed** (:func:`allocation_failed`): no answer to trust. The C solver
  returned ``NOT_CONVERGED`` or ``INVALID_INPUT`` (``alloc_ok`` = 0: its KKT
  conditions do not hold at the returned point), or the residual is not a
  finite number. The deflections applied are then not the solution of
  anything.
* **saturated** (:func:`allocation_saturated`): a saturated best fit. The
  solver converged (``CONVERGED`` or ``CLIPPED``, ``alloc_ok`` = 1: the KKT
  conditions hold, so the deflections are the weighted least-squares optimum
  with some fins at their bounds, docs/allocation.md), but the desired forces
  are out of reach: the scaled residual exceeds ``REACH_TOL`` (1e-4: 0.27 N,
  0.49 N m). The vehicle gets the most it can; it is not a failure.
* **unmet** (:func:`allocation_unmet`): either of the two: the fins did not
  deliver what the controller asked. This was the only notion before the two
  were told apart (the strict criteria of the robustness study still count it).

A **saturation episode** (:func:`episodes`) is a maximal run of consecutive
unmet steps (a failed step inside a saturation does not end it: the fins
deliver less than asked either way); its length is steps x dt.

A **bridged saturation episode** (:func:`bridged`, ``longest_bridged_saturation_s``)
joins saturation episodes separated by fewer met steps than
:data:`SATURATION_BRIDGE_S` (10 ms): from the first unmet step to the last,
the short gaps included. A fin chattering on and off its stop a few ms at a
time is saturated all along (see :data:`SATURATION_BRIDGE_S`); the criterion
``max_saturation_episode_s`` judges this length.

**Planing** (:func:`planing_flags`): a step whose transom immersion h_p > 0
(the afterbody touches the cavity wall; eqs. (12)-(14)).

**Loss of control** (:func:`loss_of_control_index`): a state that blows up
(non-finite, or a body rate beyond :data:`LOSS_OF_CONTROL_RATE_RAD_S`) or a
run stopped early, dated at the first unmet step after which most steps up
to the blow-up are unmet (the fins lost the vehicle there), else at the
blow-up itself; :func:`loss_time` is that state's time.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..allocation.problem import REACH_TOL
from ..layout import STATE
from .closed_loop import LOG

__all__ = ["REACH_TOL", "LOSS_OF_CONTROL_RATE_RAD_S", "SATURATION_BRIDGE_S", "Episodes", "allocation_failed",
           "allocation_saturated", "allocation_unmet", "episodes", "bridged", "planing_flags", "loss_of_control_index", "loss_time",
           "run_events", "EVENT_KEYS", "events_text", "events_over_runs", "events_over_runs_text"]

# Loss of control: a body rate beyond this (172 deg/s, 4x the largest turn rate) means the
# vehicle is lost, although the runner's VALIDITY lets the model run up to 10 rad/s. It stays
# apart from VALIDITY because it dates the loss: with 10 rad/s the sweep's PID runs at 30 and
# 35 deg/s (stopped by VALIDITY's immersion and sway limits) would be dated at their stop
# instead of where their allocation stopped meeting its target for good.
LOSS_OF_CONTROL_RATE_RAD_S = 3.0

# The shortest run of met steps that ends a saturation episode [s]. A shorter gap is one the
# fins cannot answer: a fin servo of about 20 Hz (125 rad/s, 8 ms) and the fastest yaw loop any
# design may have (models/design/bounds.toml's BANDWIDTH bound, gains <= 100 1/s: 10 ms) need
# longer than 10 ms to move off the stop and give back any of the moment lost; the model's
# deflections are instantaneous, so without the bridge a demand dithering at the limit (1-6 ms
# on, 1-3 ms off) would count as hundreds of short episodes, none of which the real fin would
# leave its stop for. It is the hardware's and the loop's time scale, not a mission's choice,
# hence a constant and not a criterion of the uncertainty file.
SATURATION_BRIDGE_S = 0.010


def _alloc_columns(log):
    log = np.asarray(log, float)
    if not len(log):
        return np.zeros(0), np.zeros(0)
    return log[:, LOG.index("alloc_ok")], log[:, LOG.index("alloc_residual")]


def allocation_failed(log: np.ndarray) -> np.ndarray:
    """Per-step failed allocations (N,) of a LOG array (N, len(LOG)): not converged
    (``alloc_ok`` < 0.5: status ``NOT_CONVERGED`` or ``INVALID_INPUT``) or a residual that is
    not finite. A saturated best fit is not a failure (:func:`allocation_saturated`)."""
    ok, r = _alloc_columns(log)
    return (ok < 0.5) | ~np.isfinite(r)


def allocation_saturated(log: np.ndarray) -> np.ndarray:
    """Per-step saturated best fits (N,): converged (KKT conditions met, ``alloc_ok`` = 1) with a
    finite scaled residual above ``REACH_TOL``: the fins at their bounds, the least-squares optimum."""
    ok, r = _alloc_columns(log)
    with np.errstate(invalid="ignore"):
        return (ok >= 0.5) & np.isfinite(r) & (r > REACH_TOL)


def allocation_unmet(log: np.ndarray) -> np.ndarray:
    """Per-step targets not met (N,): a failed allocation or a saturated best fit."""
    return allocation_failed(log) | allocation_saturated(log)


@dataclass(frozen=True)
class Episodes:
    """Maximal runs of consecutive flagged steps.

    Attributes
    ----------
    count : int, number of episodes
    longest_s : float, duration of the longest [s] (0 when there is none)
    total_s : float, summed duration [s]
    longest_start_s : float or None, start time of the longest [s]
    """

    count: int
    longest_s: float
    total_s: float
    longest_start_s: float | None = None


def episodes(flags, dt: float, t0: float = 0.0) -> Episodes:
    """The :class:`Episodes` of a per-step bool series ``flags`` of steps of ``dt`` seconds
    (step k starts at ``t0 + k dt``)."""
    f = np.asarray(flags, bool).astype(np.int8)
    if not f.any():
        return Episodes(0, 0.0, 0.0, None)
    d = np.diff(np.r_[0, f, 0])
    starts, ends = np.nonzero(d == 1)[0], np.nonzero(d == -1)[0]
    lengths = ends - starts
    i = int(np.argmax(lengths))
    return Episodes(int(len(starts)), float(lengths[i] * dt), float(lengths.sum() * dt),
                    float(t0 + starts[i] * dt))


def bridged(flags, dt: float, gap_s: float = SATURATION_BRIDGE_S) -> np.ndarray:
    """``flags`` (a per-step bool series of steps of ``dt`` seconds) with every gap of unflagged steps
    shorter than ``gap_s`` between two flagged steps filled in; a gap of ``gap_s`` or more, and the
    unflagged steps before the first and after the last flagged step, stay. The :func:`episodes` of
    the result are the bridged episodes (:data:`SATURATION_BRIDGE_S`)."""
    f = np.asarray(flags, bool).copy()
    if not f.any() or not gap_s > 0.0:
        return f
    d = np.diff(np.r_[0, f.astype(np.int8), 0])
    starts, ends = np.nonzero(d == 1)[0], np.nonzero(d == -1)[0]
    # a gap of n steps lasts n dt; the small tolerance counts a gap of exactly gap_s as one that ends
    short = (starts[1:] - ends[:-1]) * dt < gap_s * (1.0 - 1e-9)
    for a, b in zip(ends[:-1][short], starts[1:][short]):
        f[a:b] = True
    return f


def planing_flags(log: np.ndarray) -> np.ndarray:
    """Per-step planing (N,): the transom immersed (h_p > 0)."""
    log = np.asarray(log, float)
    if not len(log):
        return np.zeros(0, bool)
    return log[:, LOG.index("h_p")] > 0.0


def loss_of_control_index(x: np.ndarray, unmet: np.ndarray, stopped: str = "") -> int | None:
    """Index (into the states ``x``) where the vehicle is lost, or None.

    A run is lost when its state later blows up (non-finite, or a body rate
    beyond :data:`LOSS_OF_CONTROL_RATE_RAD_S`) or it was stopped early; the loss
    is dated at the first unmet allocation step after which most steps up to
    the blow-up are unmet (otherwise at the blow-up itself).

    Parameters
    ----------
    x : (N+1, 12) plant states
    unmet : (N,) bool, :func:`allocation_unmet` of the run's log
    stopped : str, why the run ended early ("" if it did not)
    """
    x = np.asarray(x, float)
    if len(x) == 0:
        return None
    rates = x[:, STATE.slice("p", "r")]
    bad = ~np.all(np.isfinite(x), axis=1) | np.any(
        np.abs(np.nan_to_num(rates, nan=np.inf)) > LOSS_OF_CONTROL_RATE_RAD_S, axis=1)
    if bad.any():
        kb = int(np.argmax(bad))
    elif stopped:
        kb = len(x) - 1
    else:
        return None
    fail = np.asarray(unmet, bool)[: max(kb, 0)]
    if len(fail) and fail.any():
        cnt = np.cumsum(fail[::-1])[::-1]  # unmet steps in [k, kb)
        frac = cnt / (len(fail) - np.arange(len(fail)))
        cand = np.nonzero(fail & (frac > 0.5))[0]
        if len(cand):
            return int(cand[0])
    return kb


def loss_time(t, index: int | None) -> float | None:
    """The time [s] of the state where control was lost (:func:`loss_of_control_index`), or None."""
    if index is None:
        return None
    t = np.asarray(t, float)
    return float(t[min(int(index), len(t) - 1)])


#: The event keys of a run's summary (:func:`run_events`), in the order the reports show them.
EVENT_KEYS = ("planing_time_s", "planing_episodes", "max_planing_force_N", "max_planing_force_t_s",
              "saturated_steps", "saturation_episodes", "longest_saturation_s", "saturation_time_s",
              "longest_bridged_saturation_s", "allocation_failures", "loss_of_control_s")


def run_events(t, x, log, stopped: str = "", loss_index: int | None = None) -> dict:
    """The events of one run for its summary (:data:`EVENT_KEYS`; times in s, force in N).

    ``loss_index``: the run's :func:`loss_of_control_index` if already computed.
    """
    t = np.asarray(t, float)
    log = np.asarray(log, float)
    dt = float(t[1] - t[0]) if len(t) > 1 else 0.0
    n = len(log)
    unmet, failed = allocation_unmet(log), allocation_failed(log)
    sat = episodes(unmet, dt)
    sat_bridged = episodes(bridged(unmet, dt), dt)
    plan = planing_flags(log)
    pe = episodes(plan, dt)
    if loss_index is None:
        loss_index = loss_of_control_index(x, unmet, stopped)
    force = log[:, LOG.index("planing_force")] if n else np.zeros(0)
    kmax = int(np.nanargmax(force)) if n and np.isfinite(force).any() else None
    return {
        "planing_time_s": pe.total_s, "planing_episodes": pe.count,
        "max_planing_force_N": float(force[kmax]) if kmax is not None else float("nan"),
        "max_planing_force_t_s": float(t[kmax]) if kmax is not None and force[kmax] > 0 else None,
        "saturated_steps": int(np.sum(allocation_saturated(log))),
        "saturation_episodes": sat.count, "longest_saturation_s": sat.longest_s, "saturation_time_s": sat.total_s,
        "longest_bridged_saturation_s": sat_bridged.longest_s,
        "allocation_failures": int(np.sum(failed)),
        "loss_of_control_s": loss_time(t, loss_index) if len(t) else None,
    }


def _g(v, fmt):
    return "n/a" if v is None or (isinstance(v, float) and not math.isfinite(v)) else format(v, fmt)


def _bridged_text(s: dict) -> str:
    b = s.get("longest_bridged_saturation_s")
    if b is None or not b > s.get("longest_saturation_s", 0.0):
        return ""
    return f", longest bridged across gaps under {SATURATION_BRIDGE_S * 1e3:.0f} ms {b * 1e3:.0f} ms"


def events_text(s: dict) -> str:
    """Every event of a run's summary in one phrase (planing, saturation, failures, loss, and
    ``estimator_collapses`` where the summary has it): the reports' wording, one place."""
    parts = []
    if s.get("planing_time_s"):
        at = s.get("max_planing_force_t_s")
        parts.append(f"planing {s['planing_time_s'] * 1e3:.0f} ms in {s.get('planing_episodes', 'n/a')} episode(s), "
                     f"peak {_g(s.get('max_planing_force_N'), '.0f')} N" + (f" at {at:.3f} s" if at is not None else ""))
    elif "planing_time_s" in s:
        parts.append("no planing")
    if s.get("saturation_episodes"):
        parts.append(f"{s['saturation_episodes']} saturation episode(s) ({s.get('saturated_steps', 'n/a')} saturated "
                     f"steps), longest {s['longest_saturation_s'] * 1e3:.0f} ms, total "
                     f"{s['saturation_time_s'] * 1e3:.0f} ms"
                     + _bridged_text(s))
    elif "saturation_episodes" in s:
        parts.append("no saturation")
    if "allocation_failures" in s:
        parts.append(f"{s['allocation_failures']} failed allocation(s)")
    if s.get("estimator_collapses") is not None:
        parts.append(f"{s['estimator_collapses']} estimator collapse(s)")
    if s.get("loss_of_control_s") is not None:
        parts.append(f"lost at {s['loss_of_control_s']:.3f} s")
    if s.get("stopped"):
        parts.append(f"stopped: {str(s['stopped']).split(': ', 1)[-1]}")
    return "; ".join(parts)


def events_over_runs(summaries: list[dict]) -> dict:
    """The events of many runs (their summaries or rows): how many planed and the peak force, the
    saturation episodes in all and the longest, the failed allocations in all, the runs lost, and
    the estimator collapses in all where the runs count them (else None)."""
    def vals(k):
        return [s[k] for s in summaries if isinstance(s.get(k), (int, float)) and math.isfinite(s[k])]

    coll = vals("estimator_collapses")
    return {"runs": len(summaries), "planing_runs": sum(1 for s in summaries if (s.get("planing_time_s") or 0) > 0),
            "max_planing_force_N": max(vals("max_planing_force_N"), default=None),
            "saturation_episodes": int(sum(vals("saturation_episodes"))),
            "longest_saturation_s": max(vals("longest_saturation_s"), default=None),
            "allocation_failures": int(sum(vals("allocation_failures"))),
            "lost_runs": sum(1 for s in summaries if s.get("loss_of_control_s") is not None),
            "estimator_collapses": int(sum(coll)) if coll else None}


def events_over_runs_text(e: dict) -> str:
    """:func:`events_over_runs` in one phrase, the reports' wording."""
    parts = [f"{e['planing_runs']} of {e['runs']} runs plane" + (f" (peak {e['max_planing_force_N']:.0f} N)"
                                                                  if e["planing_runs"] else ""),
             f"{e['saturation_episodes']} saturation episode(s)" + (
                 f", longest {e['longest_saturation_s'] * 1e3:.0f} ms" if e["saturation_episodes"] else ""),
             f"{e['allocation_failures']} failed allocation(s)", f"{e['lost_runs']} run(s) lost"]
    if e.get("estimator_collapses") is not None:
        parts.append(f"{e['estimator_collapses']} estimator collapse(s)")
    return "; ".join(parts)
