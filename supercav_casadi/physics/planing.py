"""Planing force at the transom with the cavity memory, paper eqs. (8)-(14).

Units SI. Geometry in the earth frame, force and moment in the body frame.

The transom (planing point ``r_p = [x_p, 0, 0]``, x_p = -11/28 L_b) meets the
cavity section laid by the cavitator tau = L_b/V earlier. From the record of
that time (:data:`~supercav_casadi.layout.MEMORY`: position ``c``, axis
direction ``e``, hydrodynamic shift ``s``):

    d      = P_t - (c + s)              transom centre relative to the section centre
    d_perp = d - (d.e) e                offset in the section plane (3-D form of D_2 + D_3 + R of eqs. 8, 10)
    delta  = |d_perp|,   n = d_perp/delta
    h_p    = max(delta - (R_cp - R_b), 0)                              (8)
    alpha_p = asin(-X_b.n) + atan(-R'(L_b))                            (9)

``R_cp = R(L_b)`` is the radius of the section (its age is tau, so by the
independence principle its radius is that at x = V tau = L_b), and
``-V R'(L_b) = R_dot_c`` the contraction rate of eq. (9): the wall closes in
behind the transom, so a body aligned with the section still meets it at the
angle ``atan(-R')``. The force (13),

    F_p = rho pi V_t^2 R_b^2 sin(alpha) cos(alpha)
          (1 - ((R_cp - R_b)/(h_p + R_cp - R_b))^2) (R_b + h_p)/(R_b + 2 h_p),

with ``alpha = max(alpha_p, 0)`` (a wall that opens away from the body cannot
pull it), acts on the body cross-section towards the cavity axis:
``F_p^b = -F_p (0, n_y^b, n_z^b)``. Moment ``M_p = r_p x F_p`` (14). F_p is
zero with the transom inside the cavity and continuous at contact.
"""

from __future__ import annotations

import math

import casadi as ca

from ..params import VehicleParams
from . import _num
from .cavity import cavity_radius, cavity_slope

__all__ = ["transom_geometry", "planing_force", "planing_clearance"]

_EPS_NORM = 1e-9  # [m] keeps |d_perp| and its derivative finite at d_perp = 0


def planing_clearance(p: VehicleParams) -> float:
    """Radial gap ``R_cp - R_b`` [m] between transom and a coaxial section."""
    return _num.value(cavity_radius(p.L_b, p)) - p.R_b


def transom_geometry(pos_E, R_bE, memory, p: VehicleParams):
    """Offset, immersion depth and immersion angle at the transom.

    Returns
    -------
    dict with ``delta`` [m] (radial offset from the section centre), ``n_E``
    (unit offset direction, earth), ``h_p`` [m], ``alpha_p`` [rad],
    ``clearance`` [m] (R_cp - R_b - delta, > 0 inside the cavity).
    """
    c = memory[0:3]
    e = memory[3:6]
    s = memory[6:9]
    P_t = pos_E + ca.mtimes(R_bE, ca.DM([p.x_p, 0.0, 0.0]))
    d = P_t - (c + s)
    d_perp = d - ca.dot(d, e) * e
    delta = ca.sqrt(ca.dot(d_perp, d_perp) + _EPS_NORM**2)
    n_E = d_perp / delta
    gap = planing_clearance(p)
    h_p = ca.fmax(delta - gap, 0.0)
    x_axis_E = R_bE[:, 0]
    s_body = ca.fmin(ca.fmax(-ca.dot(x_axis_E, n_E), -0.999), 0.999)
    wall = _num.atan(-cavity_slope(p.L_b, p))
    alpha_p = ca.asin(s_body) + wall
    return {"delta": delta, "n_E": n_E, "h_p": h_p, "alpha_p": alpha_p, "clearance": gap - delta}


def planing_force(R_bE, speed, geom, p: VehicleParams):
    """Planing force and moment, body frame [N], [N m], eqs. (13)-(14)."""
    gap = planing_clearance(p)
    h = geom["h_p"]
    alpha = ca.fmax(geom["alpha_p"], 0.0)
    mag = (
        p.rho * math.pi * speed**2 * p.R_b**2 * ca.sin(alpha) * ca.cos(alpha)
        * (1.0 - (gap / (h + gap)) ** 2)
        * (p.R_b + h) / (p.R_b + 2.0 * h)
    )
    n_b = ca.mtimes(R_bE.T, geom["n_E"])
    F_p = -mag * ca.vertcat(0.0, n_b[1], n_b[2])
    M_p = ca.cross(ca.DM([p.x_p, 0.0, 0.0]), F_p)
    return F_p, M_p, mag
