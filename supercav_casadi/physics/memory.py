"""Cavity memory and cavity centre-line, paper eqs. (7), (10)-(12).

Units SI; frames as in :mod:`supercav_casadi.physics.frames`.

By the principle of independence of cavity-section expansion, the section that
surrounds a station of the vehicle was laid down by the cavitator earlier and
expands about the point where the cavitator then was, perpendicular to the
cavitator velocity at that time. This module gives

* the *cavity record* (layout :data:`~supercav_casadi.layout.MEMORY`) that the
  cavitator lays down now: its earth position, the earth direction of its
  velocity (the axis of the section) and the hydrodynamic shift the section will
  have reached at age tau = L_b/V. A delay buffer reads it back at t - tau for
  the planing force; :func:`steady_record` gives its exact value when the motion
  has been steady (constant body velocity and rates: straight flight, a level
  turn) for at least tau.
* the *quasi-steady centre-line* at the fins (:func:`fin_offsets`), which uses
  the current state: the fins lie 18 ms of travel behind the cavitator.

The centre of a section laid at distance x behind the cavitator sits, relative
to the straight line through the cavitator along its velocity e, at

    arc + drift + lift,
    arc   = x^2/V / (1 + sqrt(1 - |omega x e|^2 x^2/V^2)) * (omega x e)   (eq. 7, term 1)
    drift = (1 + sigma)/3 * x^2/V * (e x omega)                          (eq. 7, term 2)
    lift  = 2 c3(x) (n.e) (n - (n.e) e)                                  (eq. 7, term 3)

with ``c3(x) = R_n C_x0 (1+sigma)(0.23 - 0.5 sigma + x/L_c)`` and n the disk
normal. In the horizontal plane (omega = q Y_b, undeflected disk) the Z_b
components are term 1 and term 2 of eq. (7) exactly, and term 3 with
``sin(2 beta_c)`` replaced by the sine of twice the disk incidence and the
sign that puts the shift opposite to the cavitator lift (see docs/model.md,
Deviations). The arc term is exact for the steady motion; with the delay buffer
the arc is carried by the recorded positions themselves and only
drift + lift are recorded.

That is the ``"independence"`` reading of eq. (7) (``VehicleParams.axis_shift``,
the default). Under ``"literal"`` the fin offsets are eq. (7) as printed,
measured from the body axis, and the recorded shift is its terms 2 and 3 as
printed; the terms of both readings are in :mod:`.axis_shift`.
"""

from __future__ import annotations

import casadi as ca

from ..params import VehicleParams
from .axis_shift import arc_shift, drift_shift, lift_shift_incidence, literal_shift
from .cavitator import cavitator_velocity, disk_normal

__all__ = [
    "section_shift",
    "arc_shift",  # re-exported from .axis_shift
    "cavity_record",
    "steady_record",
    "fin_offsets",
    "screw_back",
]


def section_shift(e, omega_b, n, x, speed, p: VehicleParams):
    """Hydrodynamic shift (drift + lift) of a section at distance x [m], body frame.

    Under ``p.axis_shift = "literal"`` the printed terms 2 and 3 of eq. (7)
    (:func:`~supercav_casadi.physics.axis_shift.literal_shift` without the arc).
    """
    if p.axis_shift == "literal":
        return literal_shift(e, omega_b, x, p, with_arc=False)
    return drift_shift(e, omega_b, x, speed, p) + lift_shift_incidence(e, n, x, p)


def _cavitator_flow(v_b, omega_b, delta_psi, delta_theta, p):
    V_c = cavitator_velocity(v_b, omega_b, p)
    speed = ca.norm_2(V_c)
    return V_c / speed, speed, disk_normal(delta_psi, delta_theta)


def cavity_record(pos_E, R_bE, v_b, omega_b, delta_psi, delta_theta, p: VehicleParams):
    """The cavity record (MEMORY layout, earth frame) laid down now.

    Parameters
    ----------
    pos_E : CG position, earth frame [m]
    R_bE : body-to-earth rotation
    v_b, omega_b : body velocity [m/s] and rates [rad/s]
    delta_psi, delta_theta : cavitator deflections [rad]
    """
    e, speed, n = _cavitator_flow(v_b, omega_b, delta_psi, delta_theta, p)
    s_b = section_shift(e, omega_b, n, p.L_b, speed, p)
    r_c = ca.DM([p.x_c, 0.0, 0.0])
    return ca.vertcat(pos_E + ca.mtimes(R_bE, r_c), ca.mtimes(R_bE, e), ca.mtimes(R_bE, s_b))


def _series_or_exact(t2, exact, series):
    return ca.if_else(t2 < 1e-2, series, exact)


def screw_back(omega_b, v_b, dt):
    """Pose change over the last ``dt`` seconds of a steady screw motion.

    With constant body velocity v_b and rates omega_b, the body frame at
    t - dt is ``R(t) E`` and the CG was at ``pos(t) - R(t) P``, where
    ``E = exp(-[omega] dt)`` and ``P = int_0^dt exp(-[omega] s) ds v_b``.
    Rodrigues' formula; for |omega dt| < 0.1 the series to theta^6 (error
    < 3e-14), so the result is smooth through omega = 0.

    Returns
    -------
    E : 3x3, P : 3x1 (body frame at t)
    """
    W = ca.skew(omega_b) * dt
    W2 = ca.mtimes(W, W)
    t2 = ca.dot(omega_b, omega_b) * dt * dt
    # the floor sits below the switch, so the exact branch never meets it
    th = ca.sqrt(ca.fmax(t2, 0.5e-2))
    t4, t6 = t2 * t2, t2 * t2 * t2
    f1 = _series_or_exact(t2, ca.sin(th) / th, 1 - t2 / 6 + t4 / 120 - t6 / 5040)
    f2 = _series_or_exact(t2, (1 - ca.cos(th)) / th**2, 0.5 - t2 / 24 + t4 / 720 - t6 / 40320)
    f3 = _series_or_exact(t2, (th - ca.sin(th)) / th**3, 1.0 / 6 - t2 / 120 + t4 / 5040 - t6 / 362880)
    I3 = ca.DM.eye(3)
    E = I3 - f1 * W + f2 * W2
    P = dt * ca.mtimes(I3 - f2 * W + f3 * W2, v_b)
    return E, P


def steady_record(pos_E, R_bE, v_b, omega_b, delta_psi, delta_theta, p: VehicleParams, delay=None):
    """Exact cavity record of t - delay (default tau) for a motion steady since.

    Exact for any motion with constant body velocity, rates and deflections:
    straight flight (omega = 0) and a steady level turn among them. The
    simulator fills its delay buffer with it at the start of a run.
    """
    E, P = screw_back(omega_b, v_b, p.tau if delay is None else delay)
    R_past = ca.mtimes(R_bE, E)
    pos_past = pos_E - ca.mtimes(R_bE, P)
    return cavity_record(pos_past, R_past, v_b, omega_b, delta_psi, delta_theta, p)


def fin_offsets(v_b, omega_b, delta_psi, delta_theta, p: VehicleParams):
    """Centre-line offsets (Delta_y, Delta_z) at the fin station [m], eq. (15).

    Body axis minus cavity axis, along Y_b and Z_b (the sign of eq. 15:
    Delta_z > 0 immerses the starboard elevator). Quasi-steady: the cavitator
    trail over the 1.35 m to the fins is the steady arc of the current motion
    (``"independence"``), or eq. (7) as printed at x = 1.35 m from the body
    axis (``"literal"``, :func:`_fin_centre_literal`).
    """
    if p.axis_shift == "literal":
        centre = _fin_centre_literal(v_b, omega_b, p)
    else:
        centre = _fin_centre_independence(v_b, omega_b, delta_psi, delta_theta, p)
    return -centre[1], -centre[2]


def _fin_centre_independence(v_b, omega_b, delta_psi, delta_theta, p: VehicleParams):
    """Section centre in the fin plane, independence reading (body frame, from the CG) [m]."""
    e, speed, n = _cavitator_flow(v_b, omega_b, delta_psi, delta_theta, p)
    # distance along the trail to the plane of the fins
    xi = (p.x_c - p.x_f) / e[0]
    return (
        ca.DM([p.x_c, 0.0, 0.0])
        - xi * e
        + arc_shift(e, omega_b, xi, speed)
        + section_shift(e, omega_b, n, xi, speed, p)
    )


def _fin_centre_literal(v_b, omega_b, p: VehicleParams):
    """Section centre in the fin plane, eq. (7) as printed (body frame, from the CG) [m]."""
    e = cavitator_velocity(v_b, omega_b, p)
    e = e / ca.norm_2(e)
    x = p.x_c - p.x_f
    return ca.DM([p.x_f, 0.0, 0.0]) + literal_shift(e, omega_b, x, p)
