"""The terms of eq. (7), the cavity-axis shift, under its two readings.

Units SI; body frame (X_b forward, Y_b up, Z_b to starboard). Every term is a
displacement of the centre of the cavity section that lies a distance x behind
the cavitator, measured from a *reference line* through the cavitator. The
two readings (``VehicleParams.axis_shift``) differ in that line and in the
angle of the lift term:

``"independence"`` (default)
    The section was laid down by the cavitator x/V earlier and expands about
    where the cavitator then was (principle of independence, Section 2.5.1).
    The reference line is the cavitator's velocity direction e: the *trail*
    ``-x e`` is the tangent of the cavitator's path, the *arc*
    (:func:`arc_shift`, term 1) the path's departure from its tangent, the
    *drift* (:func:`drift_shift`, term 2) the sections' lag behind the path,
    the *lift* (:func:`lift_shift_incidence`, term 3) the deflection opposite
    to the cavitator's lift, with the disk incidence beta_n. In a steady turn
    trail + arc is the cavitator's circle, exactly.
``"literal"``
    Eq. (7) as printed: its three terms, measured from the body axis (the
    reference line is X_b, no trail), term 3 as ``+c3 sin(2 beta_c)`` with the
    cavitator flow angle beta_c of eq. (11) (:func:`lift_shift_flow_angle`).
    This is the independence reading only when beta_c = 0.

The arc and the drift are the same functions in both readings, with the
reference direction (e or X_b) and the speed (|V_c| or V) as arguments.
"""

from __future__ import annotations

import casadi as ca

from ..params import VehicleParams
from .cavity import drift_coefficient, lift_shift_coefficient

__all__ = [
    "arc_shift",
    "drift_shift",
    "lift_shift_incidence",
    "lift_shift_flow_angle",
    "literal_shift",
]

_X_B = ca.DM([1.0, 0.0, 0.0])


def arc_shift(e, omega_b, x, speed):
    """Term 1 of eq. (7): the departure of the cavitator's arc from its tangent e [m].

    ``x^2/V / (1 + sqrt(1 - |omega x e|^2 x^2/V^2)) (omega x e)``: towards
    the centre of the turn (-Z_b for q > 0), the printed
    ``(V/q)(sqrt(1 - (qx/V)^2) - 1)`` along Z_b for omega = q Y_b, e = X_b,
    written without the 0/0 at q = 0. The root's argument is floored at 1e-4
    (reached only for turn radii below ~x).

    Parameters
    ----------
    e : 3x1, unit reference direction (body frame)
    omega_b : 3x1 body rates [rad/s]
    x : distance behind the cavitator [m]
    speed : speed along the path [m/s]
    """
    oxe = ca.cross(omega_b, e)
    a2 = ca.dot(oxe, oxe) * x * x / (speed * speed)
    return x * x / speed / (1.0 + ca.sqrt(ca.fmax(1.0 - a2, 1e-4))) * oxe


def drift_shift(e, omega_b, x, speed, p: VehicleParams):
    """Term 2 of eq. (7): the drift of the sections to the outside of the turn [m].

    ``(1 + sigma)/3 x^2/V (e x omega)``; ``+(1 + sigma)/3 q x^2/V`` along Z_b
    for omega = q Y_b, e = X_b (printed sign).
    """
    return drift_coefficient(p) * x * x / speed * ca.cross(e, omega_b)


def lift_shift_incidence(e, n, x, p: VehicleParams):
    """Term 3 of eq. (7), independence reading: opposite to the cavitator's lift [m].

    ``2 c3(x) (n.e)(n - (n.e) e)``, magnitude ``c3 sin(2 beta_n)`` with beta_n
    the angle between the flow e and the disk normal n (the incidence that
    makes the lift), direction the reaction of the disk's lift on the fluid
    (eq. 22: the lift is ``-|F| (n.e)(n - (n.e) e)/...``).
    """
    ne = ca.dot(n, e)
    return 2.0 * lift_shift_coefficient(x, p) * ne * (n - ne * e)


def lift_shift_flow_angle(e, x, p: VehicleParams):
    """Term 3 of eq. (7) as printed: ``+c3(x) sin(2 beta_c)`` [m], beta_c the flow angle.

    ``2 c3(x) (e.X_b)(e - (e.X_b) X_b)``: along Z_b it is exactly
    ``c3 sin(2 beta_c)`` with ``beta_c = atan2(e_z, e_x)`` (eq. 11) for a
    horizontal flow, the same with the vertical flow angle along Y_b; on the
    side the cavitator's velocity leans to, whatever the disk's deflection.
    """
    ex = e[0]
    return 2.0 * lift_shift_coefficient(x, p) * ex * (e - ex * _X_B)


def literal_shift(e, omega_b, x, p: VehicleParams, with_arc: bool = True):
    """Eq. (7) as printed, as a body-frame vector measured from the body axis [m].

    Terms 1 and 2 with the reference direction X_b and the speed V of the
    vehicle, term 3 with the flow angle (:func:`lift_shift_flow_angle`). In
    the horizontal plane (omega = q Y_b) its Z_b component is the printed
    eq. (7) exactly. ``with_arc=False`` leaves out term 1 (the transom's
    record, where the recorded positions carry the arc).
    """
    shift = drift_shift(_X_B, omega_b, x, p.V, p) + lift_shift_flow_angle(e, x, p)
    return arc_shift(_X_B, omega_b, x, p.V) + shift if with_arc else shift
