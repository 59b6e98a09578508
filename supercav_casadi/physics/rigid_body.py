"""Rigid body with falling mass, gravity and speed-holding thrust, eqs. (1)-(2).

Units SI; forces and moments in the body frame about the CG.

Translational (eq. 1 with the typos of MODEL_NOTES fixed, omega x V in full):

    m (v_dot + omega x v) + k_m mdot v = F + T X_b,

with ``k_m = 1`` (``mass_rate_terms = "paper"``) or 0 (``"textbook"``). The
thrust T holds the surge speed (Assumption 1): it is the value that makes
``u_dot = 0``,  ``T = m (q w - r v) + k_m mdot u - F_x``.

Rotational: ``J omega_dot + omega x (J omega) = M``, J = diag(J_xx, J_yy, J_zz)
from the formulas under eq. (2), with the initial density (constant; the
paper's formulas assume a uniform body).

Gravity ``G = R_b^E^T (0, -m g, 0)``: -g along Y_E.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import casadi as ca

from ..params import VehicleParams
from .frames import euler_rates

__all__ = ["inertia", "mass_at", "gravity_force", "thrust_holding_speed", "RigidBodyInputs", "rigid_body_rates"]


def inertia(p: VehicleParams) -> tuple[float, float, float]:
    """(J_xx, J_yy, J_zz) [kg m^2], formulas under eq. (2)."""
    base = p.rho_b * math.pi * p.R_b**2 * p.L_b
    J_xx = 11.0 / 30.0 * base * p.R_b**2
    J_yy = 11.0 / 60.0 * base * p.R_b**2 + 1891.0 / 45360.0 * base * p.L_b**2
    return J_xx, J_yy, J_yy


def mass_at(t, p: VehicleParams):
    """Mass m(t) = m0 + mdot t [kg]; valid for t < m0/|mdot|."""
    return p.m0 + p.mdot * t


def gravity_force(R_bE, m, p: VehicleParams):
    """Gravity in the body frame [N]."""
    return ca.mtimes(R_bE.T, ca.vertcat(0.0, -m * p.g, 0.0))


def _km(p: VehicleParams) -> float:
    return 1.0 if p.mass_rate_terms == "paper" else 0.0


def thrust_holding_speed(F_b, v_b, omega_b, m, p: VehicleParams):
    """Thrust [N] along X_b that makes u_dot = 0 given the other forces F_b."""
    u, v, w = v_b[0], v_b[1], v_b[2]
    q, r = omega_b[1], omega_b[2]
    return m * (q * w - r * v) + _km(p) * p.mdot * u - F_b[0]


class RigidBodyInputs(NamedTuple):
    """What the rigid-body rates are computed from, as CasADi expressions (or numbers; typed
    ``object``, which both are).

    Attributes
    ----------
    R_bE : 3x3, the rotation from body to earth axes, ``x_E = R_bE x_b``
    phi, theta : roll and pitch angles [rad] (Euler order of :mod:`.frames`)
    v_b : 3x1, the velocity of the CG in the body frame (u, v, w) [m/s]
    omega_b : 3x1, the angular velocity in the body frame (p, q, r) [rad/s]
    F_b : 3x1, the total force in the body frame, thrust included [N]
    M_b : 3x1, the total moment about the CG in the body frame [N m]
    m : the mass m(t) [kg]
    accel, ang_accel : 3x1 or None, accelerations added to v_dot [m/s^2] and omega_dot [rad/s^2]
        (the disturbances of eqs. 42-43); None: none
    """

    R_bE: object
    phi: object
    theta: object
    v_b: object
    omega_b: object
    F_b: object
    M_b: object
    m: object
    accel: object = None
    ang_accel: object = None


def rigid_body_rates(s: RigidBodyInputs, p: VehicleParams):
    """State derivative parts: (pos_dot_E, (phi,psi,theta)_dot, v_dot, omega_dot), eqs. (1)-(2).

    ``s.F_b`` includes the thrust; ``s.accel``/``s.ang_accel`` (3x1, when given) are added to
    v_dot/omega_dot (disturbances, eqs. 42-43).
    """
    J = ca.vertcat(*inertia(p))
    v_b, omega_b = s.v_b, s.omega_b
    v_dot = (s.F_b - _km(p) * p.mdot * v_b) / s.m - ca.cross(omega_b, v_b)
    omega_dot = (s.M_b - ca.cross(omega_b, J * omega_b)) / J
    if s.accel is not None:
        v_dot = v_dot + s.accel
    if s.ang_accel is not None:
        omega_dot = omega_dot + s.ang_accel
    pos_dot = ca.mtimes(s.R_bE, v_b)
    phi_dot, psi_dot, theta_dot = euler_rates(s.phi, s.theta, omega_b[0], omega_b[1], omega_b[2])
    return pos_dot, ca.vertcat(phi_dot, psi_dot, theta_dot), v_dot, omega_dot
