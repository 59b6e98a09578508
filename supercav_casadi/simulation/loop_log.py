"""The named rows the closed loop logs and hands between its parts.

:data:`LOG` is one row per step (``SimResult.log``): what the control law
asked for, what the actuators achieved, the allocation's diagnostics, the
planing, fin and propulsion quantities of the model, the true and estimated
disturbances, the sliding surfaces and the guidance reference. The smaller
layouts are its blocks that the controller part computes and hands the plant
part (:data:`ALLOC_DIAG`, :data:`DESIRED`, :data:`ESTIMATE`, :data:`SURFACES`,
:data:`REFERENCE`) and the closed-loop state's block of applied deflections
(:data:`APPLIED`). Units SI, angles in radians.
"""

from __future__ import annotations

from ..layout import DEFLECTIONS, Composite, Layout

__all__ = ["LOG", "ALLOC_DIAG", "APPLIED", "DESIRED", "ESTIMATE", "SURFACES", "REFERENCE"]


def _layout(name, *entries):
    """Layout from (name, unit, doc) triples."""
    return Layout(name, *(tuple(col) for col in zip(*entries)))


ALLOC_DIAG = _layout("alloc_diag", ("alloc_stationarity", "1", "allocation KKT stationarity"),
                     ("alloc_residual", "1", "max scaled allocation residual"),
                     ("alloc_ok", "1", "allocation converged (1/0)"))
APPLIED = Layout("applied", tuple(f"applied_{n}" for n in DEFLECTIONS.names), DEFLECTIONS.units,
                 tuple(f"applied over the last step: {d}" for d in DEFLECTIONS.doc))
_FORCES = (("F_h", "N"), ("M_h", "N m"), ("F_L", "N"), ("M_L", "N m"))
DESIRED = _layout("desired", *((f"{n}_d", u, f"desired {n}") for n, u in _FORCES))
ESTIMATE = _layout("estimate", ("D_w_hat", "m/s^2", "estimated D_w"), ("D_q_hat", "rad/s^2", "estimated D_q"))
SURFACES = _layout("surfaces", ("S_psi", "rad/s", "yaw sliding surface"), ("e_w", "m/s", "sway error"),
                   ("e_q", "rad/s", "yaw-rate error"))
REFERENCE = _layout("reference", ("psi_d", "rad", "desired yaw"), ("psi_d_dot", "rad/s", "desired yaw rate"),
                    ("cross_track", "m", "guidance cross-track error (LOS)"),
                    ("segment", "1", "path segment index"))

LOG = Composite(
    "log",
    desired=DESIRED,
    achieved=_layout("achieved", *((n, u, f"achieved {n}") for n, u in _FORCES)),
    roll=_layout("roll", ("roll_moment", "N m", "actuator roll moment")),
    alloc=ALLOC_DIAG,
    planing=_layout("planing", ("planing_force", "N", "planing force magnitude"),
                    ("h_p", "m", "planing immersion"), ("transom_clearance", "m", "transom clearance")),
    fin_efficiency=_layout("fin_efficiency", *((f"n_{f}", "1", f"efficiency {f}") for f in ("r1", "r2", "e3", "e4"))),
    fin_offset=_layout("fin_offset", ("Delta_y", "m", "centre-line offset y at fins"),
                       ("Delta_z", "m", "centre-line offset z at fins")),
    propulsion=_layout("propulsion", ("thrust", "N", "thrust"), ("mass", "kg", "mass")),
    disturbance=_layout("disturbance", ("D_w", "m/s^2", "true D_w"), ("D_q", "rad/s^2", "true D_q")),
    estimate=ESTIMATE,
    surfaces=SURFACES,
    reference=REFERENCE,
)
"""Per-step quantities at the step start (``SimResult.log``), in blocks."""
