"""The registry of disturbance histories D_w(t), D_q(t) (paper Sections 4.2, 4.3).

Every kind a scenario may name is registered here once: the scenario check
(:data:`DISTURBANCES`), the command line's choices and the closed loop's
expression (:func:`disturbance_expr`) all read this one table.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import casadi as ca

__all__ = ["Disturbance", "REGISTRY", "DISTURBANCES", "disturbance_expr"]


@dataclass(frozen=True)
class Disturbance:
    """One kind of disturbance.

    Attributes
    ----------
    name : str
        The name a scenario gives (``Scenario.disturbance``).
    doc : str
        What it is and where the paper gives it.
    expr : callable
        ``expr(t) -> (D_w, D_q)``, the paper's printed numbers at time t (CasADi
        symbol or number); their units are chosen by ``disturbance_units``.
    """

    name: str
    doc: str
    expr: Callable


REGISTRY: dict[str, Disturbance] = {d.name: d for d in (
    Disturbance("none", "no disturbance", lambda t: (0.0 * t, 0.0 * t)),
    Disturbance("paper", "D_q = D_w = 6 sin(0.3 t) (Section 4.2)",
                lambda t: (6.0 * ca.sin(0.3 * t), 6.0 * ca.sin(0.3 * t))),
    Disturbance("dq1", "D_w = 0, D_q = 3 + 5 sin(0.2 t) + 10 cos(0.2 t) (Section 4.3)",
                lambda t: (0.0 * t, 3.0 + 5.0 * ca.sin(0.2 * t) + 10.0 * ca.cos(0.2 * t))),
)}

DISTURBANCES: tuple[str, ...] = tuple(REGISTRY)
"""The names of every registered disturbance (the scenario check and the CLI's choices)."""


def disturbance_expr(kind: str, t, units: str = "acceleration", m=1.0, J_yy=1.0):
    """(D_w, D_q) at time t (paper Sections 4.2, 4.3).

    ``units = "acceleration"``: the printed numbers are m/s^2 and rad/s^2, as
    eqs. (42)-(43) add them to w-dot and q-dot. ``"force"``: they are a force
    [N] and a moment [N m], divided here by m(t) and J_yy.
    """
    if kind not in REGISTRY:
        raise ValueError(f"unknown disturbance {kind!r}; known: {DISTURBANCES}")
    D_w, D_q = REGISTRY[kind].expr(t)
    if units == "force":
        return D_w / m, D_q / J_yy
    if units != "acceleration":
        raise ValueError(f"disturbance units must be 'acceleration' or 'force', got {units!r}")
    return D_w, D_q
