"""Fins: immersion efficiencies and forces, paper eqs. (15)-(19).

Units SI; body frame (X_b forward, Y_b up, Z_b starboard), origin at the CG.

Cross configuration at the station x_f = -L_b/7 (1.35 m behind the nose):
rudder r1 on +Y_b, r2 on -Y_b; elevator e3 on +Z_b, e4 on -Z_b. Each spans
R_b .. R_b + L_f from the axis. ``Delta_y, Delta_z`` are the body axis minus the
cavity axis at the fin station; R_cf the section radius there.

Efficiency (wetted fraction of the span), eq. (15), clipped to [0, 1]:

    n_r1,2 = (R_b + L_f +- Delta_y - sqrt(R_cf^2 - Delta_z^2)) / L_f
    n_e3,4 = (R_b + L_f +- Delta_z - sqrt(R_cf^2 - Delta_y^2)) / L_f

Force, eq. (16) in vector form: a fin with unit normal ``nu`` whose wetted
centroid ``l`` (eq. 19) moves through the water at ``V_f = v_b + omega x l``
(eq. 18) feels

    F = -1/2 rho S_f C_x n S |V_f| (V_f . nu) nu,      M = l x F     (17)

Rudders, rotated by delta_r about Y_b: ``nu = (sin d, 0, cos d)``; for
p = r = 0, ``V_f . nu = V sin(d + beta) - x_f q cos d`` and the components are
F_rx, F_rz of eq. (16). Elevators, rotated by delta_e about Z_b:
``nu = (sin d, -cos d, 0)``; ``V_f . nu = V sin(alpha + d) - x_f r cos d`` with
``alpha = atan(-v/u)``, giving F_ex, F_ey of (16). Signs: +delta_r (leading
edge to port) pushes the tail to port, yawing the nose to starboard
(M_y < 0); +delta_e (leading edge up) lifts the tail, pitching the nose down
(M_z < 0). A sideslip w > 0 gives F_z < 0 and M_y < 0 (restoring).
The roll terms p of ``omega x l`` are kept: they damp roll.
"""

from __future__ import annotations

import casadi as ca

from ..params import VehicleParams
from . import _num
from .cavity import cavity_radius, drag_coefficient

__all__ = ["fin_radius", "fin_efficiencies", "fin_forces", "FIN_NAMES"]

FIN_NAMES = ("r1", "r2", "e3", "e4")


def fin_radius(p: VehicleParams) -> float:
    """Cavity radius R_cf at the fin station [m] (x = x_c - x_f behind the cavitator)."""
    return _num.value(cavity_radius(p.x_c - p.x_f, p))


def _clip01(x):
    return ca.fmin(ca.fmax(x, 0.0), 1.0)


def fin_efficiencies(d_y, d_z, p: VehicleParams, clip: bool = True):
    """Immersion efficiencies (n_r1, n_r2, n_e3, n_e4) [-], eq. (15).

    The square roots' arguments are floored at (R_cf/100)^2 so that an offset
    larger than the section (then every fin is fully wet anyway) stays finite.
    """
    R_cf = fin_radius(p)
    floor = (0.01 * R_cf) ** 2
    wz = ca.sqrt(ca.fmax(R_cf**2 - d_z**2, floor))
    wy = ca.sqrt(ca.fmax(R_cf**2 - d_y**2, floor))
    tip = p.R_b + p.L_f
    raw = [(tip + d_y - wz) / p.L_f, (tip - d_y - wz) / p.L_f, (tip + d_z - wy) / p.L_f, (tip - d_z - wy) / p.L_f]
    return [_clip01(n) for n in raw] if clip else raw


def _fin(n, l, nu, v_b, omega_b, p):
    V_f = v_b + ca.cross(omega_b, l)
    k = 0.5 * p.rho * p.S_f * drag_coefficient(p) * p.s
    F = -k * n * ca.norm_2(V_f) * ca.dot(V_f, nu) * nu
    return F, ca.cross(l, F)


def fin_forces(v_b, omega_b, deflections, efficiencies, p: VehicleParams):
    """Forces and moments of the four fins, body frame.

    Parameters
    ----------
    deflections : (delta_r1, delta_r2, delta_e3, delta_e4) [rad]
    efficiencies : (n_r1, n_r2, n_e3, n_e4) [-]

    Returns
    -------
    list of (F, M) pairs in FIN_NAMES order [N], [N m]
    """
    d1, d2, d3, d4 = deflections
    n1, n2, n3, n4 = efficiencies
    xf, Rb, Lf = p.x_f, p.R_b, p.L_f
    out = []
    for n, sign, d in ((n1, 1.0, d1), (n2, -1.0, d2)):
        l = ca.vertcat(xf, sign * (Rb + (1.0 - n / 2.0) * Lf), 0.0)
        nu = ca.vertcat(ca.sin(d), 0.0, ca.cos(d))
        out.append(_fin(n, l, nu, v_b, omega_b, p))
    for n, sign, d in ((n3, 1.0, d3), (n4, -1.0, d4)):
        l = ca.vertcat(xf, 0.0, sign * (Rb + (1.0 - n / 2.0) * Lf))
        nu = ca.vertcat(ca.sin(d), -ca.cos(d), 0.0)
        out.append(_fin(n, l, nu, v_b, omega_b, p))
    return out
