"""The integration error of a run: the fixed-step RK4 against a variable-step reference.

The same closed loop (controller, allocation, 1 ms control step, delay buffer)
is run twice, its plant advanced over each control step by the fixed-step
``rk`` plugin (the fast path) and by CVODES at abstol 1e-16, reltol 1e-10
(:mod:`~supercav_casadi.simulation.plant_step`). Everything but the
integration is the same, so the difference of the two trajectories is the
integration error of the fast path's numbers (plus the reference's own, some
orders of magnitude smaller). With ``substeps=2`` (h = 0.5 ms, the control
step unchanged) the error of a smooth run falls 16-fold (fourth order); across
a planing contact (a force that switches on with the immersion, paper eq. 26)
the rate is not smooth and the order is lower.

``scripts/integration_error.py`` writes the table of docs/control.md.
"""

from __future__ import annotations

import math

import numpy as np

from ..layout import STATE
from ..model import VehicleModel
from ..simulation.runner import SimResult, SimOptions, simulate
from ..simulation.scenario import Scenario

__all__ = ["integration_error", "position_error"]

_POSITION = [STATE.index(n) for n in ("x_E", "y_E", "z_E")]


def position_error(a: SimResult, b: SimResult) -> np.ndarray:
    """|r_a - r_b| [m] at every common sample (the earth-frame position, eq. 1)."""
    n = min(len(a.t), len(b.t))
    return np.linalg.norm(a.x[:n, _POSITION] - b.x[:n, _POSITION], axis=1)


def integration_error(model: VehicleModel, scenario: Scenario, reference: str = "cvodes", substeps=(1, 2),
                      build_dir=None) -> dict:
    """The error of the fixed-step runs of ``scenario`` (``substeps`` RK4 steps per control step) against
    ``reference`` (``"cvodes"`` or ``"idas"``).

    Returns a dict: ``reference`` (the run of the reference), ``runs`` (substeps ->
    SimResult) and ``rows`` (substeps -> ``max_position_error_m``, the time of
    the largest, ``max_q_error_deg_s``, ``max_p_error_deg_s`` (yaw and roll rate)
    and ``max_cross_track_difference_m``, the study's headline metric's change).
    """
    ref = simulate(model, scenario.with_(integrator=reference), SimOptions(backend="fast-vm"))
    runs, rows = {}, {}
    iq, ip = STATE.index("q"), STATE.index("p")
    for n in substeps:
        r = simulate(model, scenario.with_(integrator="rk", substeps=int(n)),
                     SimOptions(backend="fast", build_dir=build_dir))
        e = position_error(r, ref)
        m = min(len(r.t), len(ref.t))
        runs[n] = r
        rows[n] = {
            "max_position_error_m": float(np.max(e)),
            "at_s": float(r.t[int(np.argmax(e))]),
            "max_q_error_deg_s": float(np.degrees(np.max(np.abs(r.x[:m, iq] - ref.x[:m, iq])))),
            "max_p_error_deg_s": float(np.degrees(np.max(np.abs(r.x[:m, ip] - ref.x[:m, ip])))),
            "max_cross_track_difference_m": float(abs(r.summary["max_cross_track_m"]
                                                      - ref.summary["max_cross_track_m"])),
            "stopped": r.stopped or ref.stopped,
        }
    return {"reference": ref, "runs": runs, "rows": rows,
            "ratio": (rows[substeps[0]]["max_position_error_m"] / rows[substeps[1]]["max_position_error_m"]
                      if len(substeps) > 1 and rows[substeps[1]]["max_position_error_m"] > 0 else math.nan)}
