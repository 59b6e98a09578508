"""Roll restriction over the zero-order hold: ``roll_hold_study``.

Runs the 20 deg/s circle spin-up and the disturbed circle at the maximum yaw
rate (Section 4.2's maneuver; the catalogue's ``circle_20`` and ``disturbed_circle``) twice, the allocation solved at the sampling
instant (``ClosedLoop(roll_hold="sample")``) and at
the state predicted to the middle of the control interval (``"mid"``, the
default), and writes the roll-rate figures and a summary.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from ..layout import STATE
from ..model import VehicleModel
from ..simulation.closed_loop import LOG, ClosedLoop
from ..simulation.maneuvers import load_maneuvers
from ..simulation.runner import SimOptions, simulate
from ..simulation.scenario import Scenario, load_scenario
from .runfolder import write_json

__all__ = ["roll_hold_study", "MANEUVERS", "TARGETS_DEG_S"]

#: output key (in roll_hold.json and the figures' names) -> its maneuver in the catalogue
#: (:mod:`supercav_casadi.simulation.maneuvers`, ``models/maneuvers.toml``)
MANEUVERS = {"circle20": "circle_20", "disturbed_circle": "disturbed_circle"}
#: the targets for the peak roll rate [deg/s]
TARGETS_DEG_S = {"circle20": 0.1, "disturbed_circle": 0.5}


def roll_hold_study(model: VehicleModel, out, duration: float | None = None, maneuvers=tuple(MANEUVERS),
                    scenario: Scenario | None = None, build_dir=None, figures: bool = True) -> dict:
    """Peak roll rates with the allocation at the sampling instant and at mid-interval.

    Returns ``{maneuver: {"sample": {...}, "mid": {...}, "target_deg_s": ...}}`` with, per
    variant, the peak and final roll rate [deg/s], the final roll angle [deg] and the
    largest roll moment of the actuators over the last 0.5 s [N m] (the paper's
    equality in the steady state); also written to ``out/roll_hold.json``. ``maneuvers``: output
    keys of :data:`MANEUVERS`; ``duration`` [s]: each run's (None: the catalogue entry's, 3 s).
    """
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    base = scenario or load_scenario()
    ip, iphi = STATE.index("p"), STATE.index("phi")
    summary = {}
    for name in maneuvers:
        sc = load_maneuvers()[MANEUVERS[name]].scenario(model, base, duration=duration)
        y = sc.yaw_rate
        runs, row = {}, {"yaw_rate_deg_s": math.degrees(y), "target_deg_s": TARGETS_DEG_S[name]}
        for hold in ("sample", "mid"):
            res = simulate(model, sc, SimOptions(build_dir=build_dir),
                           closed_loop=ClosedLoop(model, sc, roll_hold=hold))
            p = np.degrees(res.x[:, ip])
            tail = res.t[:-1] >= res.t[-1] - 0.5
            runs[f"roll_hold={hold}"] = res
            row[hold] = {"peak_roll_rate_deg_s": float(np.max(np.abs(p))), "final_roll_rate_deg_s": float(p[-1]),
                         "final_roll_deg": float(np.degrees(res.x[-1, iphi])),
                         "tail_max_abs_roll_moment_Nm": float(np.max(np.abs(res.log[tail, LOG.index("roll_moment")]))),
                         "stopped": res.stopped}
        if figures:
            # deferred: matplotlib only when figures are drawn
            from ..plotting.roll_hold import plot_roll_hold

            plot_roll_hold(runs, out / f"roll_rate_{name}.png",
                           f"{name.replace('_', ' ')} at {math.degrees(y):.0f} deg/s: roll rate, allocation at the "
                           "sampling instant vs at mid-interval", TARGETS_DEG_S[name])
        summary[name] = row
    write_json(out / "roll_hold.json", summary)
    return summary
