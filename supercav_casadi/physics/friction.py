"""Friction drag of the wetted (planing) afterbody, paper eqs. (20)-(21).

Units SI; the force acts along -X_b through the body axis (no moment).

    F_f = -1/2 rho V^2 cos^2(alpha_p) S_w C_d                    (20)
    S_w = 4 R_cp (R_cp - R_b) cot(alpha_p) ((1 + u_c^2) atan(u_c) - u_c),
          u_c = sqrt(h_p/(R_cp - R_b))                            (21), first term
    C_d = 0.075/(log10(Re) - 2)^2,   Re = V l_p / nu_k,   l_p = h_p cot(alpha_p)

Friction exists only while the transom is wetted: S_w = 0 at h_p = 0 and grows
as h_p^(3/2). The second term of (21) is printed with
``u_s = 1/(2 R_cp sqrt(h_p (R_cp - R_b)))``, which is unbounded as h_p -> 0 and
makes ``arcsin(u_s)`` undefined; it is left out (docs/model.md, Deviations).
The wetted length ``l_p = h_p cot(alpha_p)`` (the paper prints h_p tan; the
geometry of a line meeting a wall at alpha gives cot) is capped at the
cylindrical afterbody, 2/3 L_b, and Re is floored at 1e5 where the ITTC-1957
line starts to hold; both keep the expression finite as alpha_p -> 0.
"""

from __future__ import annotations

import casadi as ca

from ..params import VehicleParams
from . import _num
from .planing import planing_clearance
from .cavity import cavity_radius

__all__ = ["friction_force", "wetted_area"]


def _f_of_u(u):
    exact = (1.0 + u * u) * ca.atan(u) - u
    series = (2.0 / 3.0) * u**3 - (2.0 / 15.0) * u**5 + (2.0 / 35.0) * u**7
    return ca.if_else(u < 1e-2, series, exact)


def wetted_area(h_p, alpha_p, p: VehicleParams):
    """Wetted area S_w [m^2] and wetted length l_p [m]."""
    gap = planing_clearance(p)
    R_cp = _num.value(cavity_radius(p.L_b, p))
    l_max = 2.0 / 3.0 * p.L_b
    alpha = ca.fmax(alpha_p, 0.0)
    h = ca.fmax(h_p, 0.0)
    u = ca.sqrt(h / gap + 1e-30)
    f = _f_of_u(u)
    cot = ca.cos(alpha) / ca.fmax(ca.sin(alpha), 1e-9)
    # S_w = 4 R_cp gap f cot, with cot capped so that l_p = h cot <= l_max; f/u^2 ~ 2u/3 -> 0
    g = ca.if_else(u < 1e-2, (2.0 / 3.0) * u - (2.0 / 15.0) * u**3, f / (u * u + 1e-300))
    S_w = 4.0 * R_cp * ca.fmin(gap * f * cot, l_max * g)
    l_p = ca.fmin(h * cot, l_max)
    return S_w, l_p


def friction_force(h_p, alpha_p, speed, p: VehicleParams):
    """Friction force (3x1, body frame) [N] and its magnitude."""
    S_w, l_p = wetted_area(h_p, alpha_p, p)
    Re = ca.fmax(speed * l_p / p.nu_k, 1e5)
    C_d = 0.075 / (ca.log10(Re) - 2.0) ** 2
    alpha = ca.fmax(alpha_p, 0.0)
    mag = 0.5 * p.rho * speed**2 * ca.cos(alpha) ** 2 * S_w * C_d
    return ca.vertcat(-mag, 0.0, 0.0), mag
