"""Supercavity shape and axis shift, paper eqs. (3)-(7).

Units SI. ``x`` [m] is the distance behind the cavitator along the cavity
axis. The closure model (3) is symmetric about the mid-section x = L_c/2, so it
is written with ``|1 - 2x/L_c|`` and holds on 0 <= x <= L_c (the fins and the
transom lie beyond L_c/2).

Axis shift, eq. (7), horizontal plane (yaw rate q [rad/s], cavitator flow
angle beta_c [rad]). It is the position of the cavity axis relative to the
straight line through the cavitator along its velocity, measured along +Z_b:

* term 1, ``(V/q)(sqrt(1 - (q x/V)^2) - 1)``: the cavitator's own arc, which
  curves towards the centre of the turn (-Z_b for q > 0). Written here as
  ``-(q x^2/V) / (1 + sqrt(1 - (q x/V)^2))``, identical for q != 0 and smooth
  through q = 0.
* term 2, ``(1 + sigma)/3 * q x^2/V``: the drift of the cavity sections towards
  the outside of the turn.
* term 3, ``R_n C_x0 (1 + sigma)(0.23 - 0.5 sigma + x/L_c) sin(2 beta_c)``: the
  deflection of the cavity by the cavitator lift; it points opposite to the
  lift on the cavitator (see :mod:`supercav_casadi.physics.memory` for the 3-D
  form used).
"""

from __future__ import annotations

import casadi as ca

from ..params import VehicleParams
from . import _num

__all__ = [
    "drag_coefficient",
    "cavity_length",
    "cavity_max_radius",
    "correction_k",
    "cavity_radius",
    "cavity_slope",
    "arc_offset",
    "drift_coefficient",
    "lift_shift_coefficient",
    "axis_shift_paper",
]


def drag_coefficient(p: VehicleParams) -> float:
    """Cavitator drag coefficient ``C_x = C_x0 (1 + sigma)`` [-] (Section 2.4)."""
    return p.C_x0 * (1.0 + p.sigma)


def correction_k(p: VehicleParams) -> float:
    """``k = (1 + 50 sigma)/(1 + 56.2 sigma)`` [-], eq. (6)."""
    return (1.0 + 50.0 * p.sigma) / (1.0 + 56.2 * p.sigma)


def cavity_length(p: VehicleParams) -> float:
    """Cavity length ``L_c = (2 R_n/sigma) sqrt(C_x0 (1+sigma) ln(1/sigma))`` [m], eq. (4)."""
    return 2.0 * p.R_n / p.sigma * _num.sqrt(p.C_x0 * (1.0 + p.sigma) * _num.log(1.0 / p.sigma))


def cavity_max_radius(p: VehicleParams) -> float:
    """Maximum cavity radius ``R_c = R_n sqrt(C_x/(k sigma))`` [m], eq. (5)."""
    return p.R_n * _num.sqrt(drag_coefficient(p) / (correction_k(p) * p.sigma))


def cavity_radius(x, p: VehicleParams):
    """Cavity radius R(x) [m] at distance x [m] behind the cavitator, eq. (3).

    Works on floats and CasADi symbols. Valid for 0 <= x <= L_c; R(0) = R_n,
    R(L_c/2) = R_c, R(L_c) = R_n.
    """
    L_c = cavity_length(p)
    R_c = cavity_max_radius(p)
    a = 1.0 - (p.R_n / R_c) ** 2
    xi = ca.fabs(1.0 - 2.0 * x / L_c)
    return R_c * ca.sqrt(1.0 - a * xi ** (2.0 / p.eta))


def cavity_slope(x: float, p: VehicleParams) -> float:
    """dR/dx [-] at a station x (float) behind the cavitator (an expression if p holds symbols).

    Negative in the closing half (x > L_c/2). ``-V dR/dx`` is the contraction
    rate ``R_dot_c`` of eq. (9).
    """
    L_c = cavity_length(p)
    R_c = cavity_max_radius(p)
    a = 1.0 - (p.R_n / R_c) ** 2
    e = 2.0 / p.eta
    s = 1.0 - 2.0 * x / L_c
    xi = _num.fabs(s)
    R = R_c * _num.sqrt(1.0 - a * xi**e)
    # d(xi)/dx = -2/L_c * sign(s)
    dxi = -2.0 / L_c * _num.sign(s)
    return R_c**2 * (-a * e * xi ** (e - 1.0) * dxi) / (2.0 * R)


def arc_offset(rate, x, V):
    """Term 1 of eq. (7) [m]: the cavitator arc at distance x, smooth in rate.

    ``-(rate x^2/V) / (1 + sqrt(1 - (rate x/V)^2))``; equals
    ``(V/rate)(sqrt(1 - (rate x/V)^2) - 1)`` for rate != 0 and 0 at rate = 0.
    Positive towards the side the rotation vector crosses X into; for the yaw
    rate q about Y_b the result is along +Z_b (negative = towards the centre
    of a q > 0 turn). The square root's argument is floored at 1e-4 so the
    expression stays finite (that floor is reached only for turn radii below
    1.0 x, far outside the vehicle's envelope).
    """
    a = rate * x / V
    return -(rate * x * x / V) / (1.0 + ca.sqrt(ca.fmax(1.0 - a * a, 1e-4)))


def drift_coefficient(p: VehicleParams) -> float:
    """Coefficient ``(1 + sigma)/3`` of term 2 of eq. (7) [-]."""
    return (1.0 + p.sigma) / 3.0


def lift_shift_coefficient(x, p: VehicleParams):
    """``R_n C_x0 (1 + sigma)(0.23 - 0.5 sigma + x/L_c)`` [m], term 3 of eq. (7)."""
    return p.R_n * p.C_x0 * (1.0 + p.sigma) * (0.23 - 0.5 * p.sigma + x / cavity_length(p))


def axis_shift_paper(q, beta_c, x, p: VehicleParams):
    """Eq. (7) as printed (smooth through q = 0) [m], horizontal plane.

    Kept as the reference the 3-D implementation is tested against.
    """
    return (
        arc_offset(q, x, p.V)
        + drift_coefficient(p) * q * x * x / p.V
        + lift_shift_coefficient(x, p) * ca.sin(2.0 * beta_c)
    )
