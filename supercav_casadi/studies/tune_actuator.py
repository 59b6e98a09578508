"""The smallest actuator for a mission (``supercav tune --minimise delta_r_max``): the smallest
deflection limit at which the scenario's controller (the gains fixed, e.g. a tuned scenario
file) holds the mission with a required success probability, by bisection over the limit.

* Each step runs the same ``runs`` samples of the uncertainty (seed ``seed_a``, noise seeds
  ``seed_a + i``; common random numbers between the steps, so the success count changes only
  with the limit) with the design limit in the plant and the controller alike, replacing the
  uncertainty file's sampled limit.
* A limit **holds** when the lower end of the 95 % Wilson interval of its success probability is
  at least ``success`` (default 0.95). With N runs all passing the lower end is N/(N + z^2)
  (z = 1.96), so N >= 73 is needed at all; the default N = 120 holds with one failure
  (0.954) and not with two (0.941).
* The bracket: the bounds' high end must hold (else the mission cannot be flown within the
  bounds: said so) and the low end must not (else the minimum is at or below it). Each step
  halves the bracket until it is narrower than ``tol`` or ``max_steps`` steps are run. The
  minimum limit lies in (highest failing, lowest holding]: reported with the Wilson interval at
  both ends.
* Every run is a row of ``actuator/`` (id ``step x runs + sample``); the bisection is a
  deterministic function of the stored rows, so a resumed search replays it.
* Beside it, the steady-state answer of ``supercav calibrate``
  (:func:`.calibrate.calibrate`): the limit whose maximum steady yaw rate is the path's largest
  commanded yaw rate (V x the largest arc curvature).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from ..guidance.path import load_path
from . import runfolder as rf
from .calibrate import calibrate
from .engine import STORE_LAYOUT, study_config
from .sampling import sample
from .store import StudyStore
from .tune_verdict import bracket_of, step_verdict

__all__ = ["ACTUATOR_RUNS", "Search", "min_actuator", "path_yaw_rate_deg", "steady_limit"]

ACTUATOR_RUNS = 120


@dataclass(frozen=True)
class Search:
    """How the bisection runs.

    Attributes
    ----------
    runs : int, runs at each limit (the same samples and noise seeds at every limit)
    success : float, the required lower end of the 95 % Wilson interval
    tol : float, stop once the bracket is narrower (the limit's file unit, deg)
    max_steps : int, at most this many limits tried, the two ends included
    """

    runs: int = ACTUATOR_RUNS
    success: float = 0.95
    tol: float = 0.5
    max_steps: int = 8


def path_yaw_rate_deg(scenario, speed: float) -> float | None:
    """The largest yaw rate the scenario's path commands [deg/s] (V x max |curvature|); None without a path."""
    if not scenario.path_file:
        return None
    kappa = max(abs(s.curvature) for s in load_path(scenario.path_file).segments)
    return math.degrees(speed * kappa) if kappa > 0 else None


def steady_limit(params, name: str, target_deg_s: float) -> dict:
    """``supercav calibrate NAME --target-yaw-rate TARGET``'s answer for the same vehicle."""
    d = calibrate(params, name, target_deg_s)
    return {"target_yaw_rate_deg_s": target_deg_s, "value": d["value_shown"], "calibrate": d}


def min_actuator(runner, search: Search, seed_a: int, out, opts, retune=None) -> dict:
    """The bisection (module docstring) of the runner's limit; its record.

    ``retune``: None (the runner's one design variable is the limit; the scenario's gains), or a
    :class:`.tune_retune.Retuner` (the runner's design variables are the gains, then the limit):
    ``retune(step, value)`` gives the step's design, the gains tuned at that limit, and its record.
    """
    name = runner.space.names[-1]
    if retune is None and runner.space.dim != 1:
        raise ValueError(f"min_actuator: one design variable (the limit) without retune, got "
                         f"{list(runner.space.names)}")
    extra = {"retune": retune.config} if retune is not None else {}
    runs, success, tol, max_steps = search.runs, search.success, search.tol, search.max_steps
    lo, hi = runner.space.low[-1], runner.space.high[-1]
    samples = sample(runner.sampled, runs, seed_a, "lhs")
    seeds = [seed_a + i for i in range(runs)]
    cfg = study_config(runner.model, runner.scenario.with_(seed=seed_a), runs=runs, variable=name, low=lo, high=hi,
                       success=success, tol=tol, max_steps=max_steps, uncertainty_sha256=runner.unc.digest,
                       controller_knows_vehicle=bool(runner.known), layout=STORE_LAYOUT, **extra)
    store = StudyStore.open(out, rf.manifest("tune-actuator", cfg), fresh=opts.fresh,
                            valid_id=lambda i: isinstance(i, int) and 0 <= i < max_steps * runs,
                            progress=opts.progress)
    steps = []
    try:
        def judge(value: float) -> bool:
            k = len(steps)
            design, tuned = retune(k, value) if retune is not None else ([value], None)
            rows = runner.run(store, f"actuator step {k} ({name} = {value:.4g})",
                              runner.tasks(k * runs, samples, seeds, design), runs)
            s = step_verdict(k, value, [rows[k * runs + i] for i in range(runs)], runs, success)
            steps.append(s | ({"retune": tuned} if tuned is not None else {}))
            opts.say(f"tune: {name} = {value:.4g}: {s['passed']}/{runs} pass, Wilson lower {s['ci95_wilson'][0]:.3f} "
                     f"({'holds' if s['holds'] else 'does not hold'})")
            return s["holds"]

        if not judge(hi):
            verdict = "not within the bounds: the high end does not hold"
        elif judge(lo):
            verdict = "at or below the low end"
        else:
            a, b = lo, hi  # a fails, b holds
            while b - a > tol and len(steps) < max_steps:
                m = 0.5 * (a + b)
                a, b = (a, m) if judge(m) else (m, b)
            verdict = "bracketed"
    finally:
        store.close()
    # the report's code (tune_report.actuator_summary): [hi, None], [None, lo] or the bisection's [a, b]
    bracket = bracket_of(steps)
    at = {s["value"]: s for s in steps}
    return {"variable": name, "unit": runner.unc.parameters[runner.unc.names.index(name)].unit,
            "success_required": success, "runs_per_step": runs, "seed": seed_a, "tol": tol, "verdict": verdict,
            "bracket": bracket, "minimum": bracket[1], "steps": steps,
            "failing_end": at.get(bracket[0]), "holding_end": at.get(bracket[1]), "retuned": retune is not None}

