"""Cavity memory: the steady record and the screw motion behind it.

* ``steady_memory(x, delta)`` equals ``cavity_record`` evaluated at the state of
  t - tau, for straight flight with sideslip, a steady level turn (analytic
  circular path), a steady pitch-plane loop, and a general screw motion with
  p, q, r all non-zero (rotation integrated numerically).
* ``screw_back`` against an independent power-series reference: near omega = 0,
  on both sides of its series/exact switch (|omega|^2 dt^2 = 1e-2) and beyond.
* Straight flight without sideslip: the transom sits on the axis of the recorded
  section.
"""

from __future__ import annotations

import math

import casadi as ca
import numpy as np
import pytest

from supercav_casadi.layout import DEFLECTIONS, MEMORY, STATE
from supercav_casadi.model import VehicleModel
from supercav_casadi.physics.memory import screw_back
from supercav_casadi.physics.planing import planing_clearance

TOL_POS = 1e-9  # [m] recorded positions
TOL_DIR = 1e-10  # [-] / [m] recorded axis direction and shift

I_XE = STATE.slice("x_E", "z_E")
I_UVW = STATE.slice("u", "w")
I_PQR = STATE.slice("p", "r")
I_C = MEMORY.slice("xc_E", "zc_E")
I_E = MEMORY.slice("ex_E", "ez_E")
I_S = MEMORY.slice("sx_E", "sz_E")


# --------------------------------------------------------------------------- helpers
def rot_y(a):
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])


def rot_z(a):
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])


def rot_x(a):
    c, s = math.cos(a), math.sin(a)
    return np.array([[1, 0, 0], [0, c, -s], [0, s, c]])


def rot_np(phi, psi, theta):
    """R_b^E = R_y(psi) R_z(theta) R_x(phi), written out independently of the package."""
    return rot_y(psi) @ rot_z(theta) @ rot_x(phi)


def euler_from_rotation(R):
    """(phi, psi, theta) of R = R_y(psi) R_z(theta) R_x(phi), |theta| < 90 deg."""
    theta = math.asin(R[1, 0])
    psi = math.atan2(-R[2, 0], R[0, 0])
    phi = math.atan2(-R[1, 2], R[1, 1])
    return phi, psi, theta


def skew(a):
    return np.array([[0, -a[2], a[1]], [a[2], 0, -a[0]], [-a[1], a[0], 0]])


def dm(a):
    return np.array(a, dtype=float)


def screw_reference(omega, v, dt, terms=40):
    """E = exp(-[omega] dt), P = int_0^dt exp(-[omega] s) ds v, by power series.

    Independent of the package's Rodrigues form; accurate to rounding for
    |omega| dt <~ 3.
    """
    A = -skew(np.asarray(omega, float)) * dt
    E = np.eye(3)
    Q = np.eye(3)  # sum A^k/(k+1)!
    term = np.eye(3)
    for k in range(1, terms):
        term = term @ A / k  # A^k / k!
        E = E + term
        Q = Q + term / (k + 1)
    return E, dt * Q @ np.asarray(v, float)


def past_state(R, pos, v_b, om):
    """State vector from a rotation, a position and body rates/velocities."""
    phi, psi, theta = euler_from_rotation(R)
    np.testing.assert_allclose(rot_np(phi, psi, theta), R, rtol=0, atol=1e-14)
    return STATE.pack(
        x_E=pos[0], y_E=pos[1], z_E=pos[2], phi=phi, psi=psi, theta=theta,
        u=v_b[0], v=v_b[1], w=v_b[2], p=om[0], q=om[1], r=om[2],
    )


def integrate_back(R, pos, v_b, om, duration, n_steps=2000):
    """RK4 of R' = R [omega], pos' = R v_b from t back to t - duration (constant v_b, omega)."""
    W = skew(om)
    h = -duration / n_steps

    def f(Rk):
        return Rk @ W, Rk @ v_b

    R = R.copy()
    pos = pos.copy()
    for _ in range(n_steps):
        k1R, k1p = f(R)
        k2R, k2p = f(R + 0.5 * h * k1R)
        k3R, k3p = f(R + 0.5 * h * k2R)
        k4R, k4p = f(R + h * k3R)
        R = R + h / 6 * (k1R + 2 * k2R + 2 * k3R + k4R)
        pos = pos + h / 6 * (k1p + 2 * k2p + 2 * k3p + k4p)
    # remove the (tiny) drift from orthogonality
    U, _, Vt = np.linalg.svd(R)
    return U @ Vt, pos


def compare_records(rec, ref, what):
    rec, ref = dm(rec).ravel(), dm(ref).ravel()
    assert np.max(np.abs(rec[I_C] - ref[I_C])) <= TOL_POS, f"{what}: position {rec[I_C]} vs {ref[I_C]}"
    assert np.max(np.abs(rec[I_E] - ref[I_E])) <= TOL_DIR, f"{what}: axis {rec[I_E]} vs {ref[I_E]}"
    assert np.max(np.abs(rec[I_S] - ref[I_S])) <= TOL_DIR, f"{what}: shift {rec[I_S]} vs {ref[I_S]}"


@pytest.fixture(scope="module")
def model():
    return VehicleModel.from_file()


DEFL = DEFLECTIONS.pack(delta_psi=0.04, delta_theta=-0.03, delta_r1=0.1, delta_r2=-0.05, delta_e3=0.02, delta_e4=0.07)


# --------------------------------------------------------------------------- steady record
@pytest.mark.parametrize("d", [DEFLECTIONS.pack(), DEFL], ids=["undeflected", "deflected"])
def test_steady_record_straight_sideslip(model, d):
    tau = model.params.tau
    x = STATE.pack(x_E=31.0, y_E=-4.0, z_E=12.0, phi=0.3, psi=-0.8, theta=0.2, u=74.0, v=0.6, w=1.3)
    R = rot_np(0.3, -0.8, 0.2)
    pos_past = x[I_XE] - R @ x[I_UVW] * tau
    x_past = past_state(R, pos_past, x[I_UVW], x[I_PQR])
    rec_now = dm(model.cavity_record(x, d, np.zeros(0))).ravel()
    rec_past = dm(model.cavity_record(x_past, d, np.zeros(0))).ravel()
    # the record changes over tau by the path length |v| tau (non-trivial comparison)
    assert np.linalg.norm(rec_now[I_C] - rec_past[I_C]) == pytest.approx(np.linalg.norm(x[I_UVW]) * tau)
    compare_records(model.steady_memory(x, d, np.zeros(0)), rec_past, "straight sideslip")


@pytest.mark.parametrize("q_deg", [20.0, -20.0, 40.0])
@pytest.mark.parametrize("d", [DEFLECTIONS.pack(), DEFL], ids=["undeflected", "deflected"])
def test_steady_record_level_turn_analytic(model, q_deg, d):
    """Level turn (phi = theta = 0, omega = q Y_b): the CG path is a circle about Y_E."""
    p = model.params
    tau = p.tau
    q = math.radians(q_deg)
    psi = 0.7
    v_b = np.array([p.V, 0.0, -0.8])
    pos = np.array([15.0, -2.0, -6.0])
    x = STATE.pack(x_E=pos[0], y_E=pos[1], z_E=pos[2], psi=psi, u=v_b[0], v=v_b[1], w=v_b[2], q=q)
    # int_{-tau}^0 R_y(psi + q s) v_b ds, in closed form
    C = (math.sin(psi) - math.sin(psi - q * tau)) / q
    S = (math.cos(psi - q * tau) - math.cos(psi)) / q
    shift = np.array([C * v_b[0] + S * v_b[2], tau * v_b[1], -S * v_b[0] + C * v_b[2]])
    x_past = STATE.pack(
        x_E=pos[0] - shift[0], y_E=pos[1] - shift[1], z_E=pos[2] - shift[2],
        psi=psi - q * tau, u=v_b[0], v=v_b[1], w=v_b[2], q=q,
    )
    # cross-check the closed form against the kinematics of the package (eq. 2)
    xdot = dm(model.dynamics(x, d, model.steady_memory(x, d, np.zeros(0)), 0.0, np.zeros(5), np.zeros(0))).ravel()
    assert xdot[STATE.index("psi")] == pytest.approx(q, rel=1e-14)
    np.testing.assert_allclose(xdot[I_XE], rot_y(psi) @ v_b, rtol=1e-14)
    rec_past = model.cavity_record(x_past, d, np.zeros(0))
    compare_records(model.steady_memory(x, d, np.zeros(0)), rec_past, f"level turn q = {q_deg} deg/s")
    # and against the numerically integrated rotation
    R_past, pos_past = integrate_back(rot_y(psi), pos, v_b, np.array([0.0, q, 0.0]), tau)
    np.testing.assert_allclose(pos_past, pos - shift, rtol=0, atol=1e-11)
    np.testing.assert_allclose(R_past, rot_y(psi - q * tau), rtol=0, atol=1e-13)


def test_steady_record_pitch_loop_analytic(model):
    """Steady pitch-plane loop (phi = 0, omega = r Z_b): theta advances at r."""
    p = model.params
    tau = p.tau
    r = math.radians(-25.0)
    psi, theta = -0.4, 0.3
    v_b = np.array([p.V, 0.9, 0.0])
    pos = np.array([-7.0, 3.0, 2.0])
    x = STATE.pack(x_E=pos[0], y_E=pos[1], z_E=pos[2], psi=psi, theta=theta, u=v_b[0], v=v_b[1], r=r)
    C = (math.sin(theta) - math.sin(theta - r * tau)) / r
    S = (math.cos(theta - r * tau) - math.cos(theta)) / r
    # int R_z(theta + r s) v_b ds
    vz = np.array([C * v_b[0] - S * v_b[1], S * v_b[0] + C * v_b[1], tau * v_b[2]])
    pos_past = pos - rot_y(psi) @ vz
    x_past = past_state(rot_y(psi) @ rot_z(theta - r * tau), pos_past, v_b, [0.0, 0.0, r])
    compare_records(model.steady_memory(x, DEFL, np.zeros(0)), model.cavity_record(x_past, DEFL, np.zeros(0)), "pitch loop")


@pytest.mark.parametrize(
    "om",
    [(0.5, 0.3, -0.2), (-1.5, 0.35, 0.2), (2.0, -0.6, -0.5)],
    ids=["paper_rates", "roll_dominated", "fast"],
)
def test_steady_record_general_screw(model, om):
    """Constant body velocity and rates p, q, r != 0: numerically integrated history."""
    p = model.params
    om = np.array(om)
    v_b = np.array([p.V - 1.0, -0.7, 1.1])
    phi, psi, theta = 0.4, 2.5, -0.35
    pos = np.array([44.0, -6.0, -23.0])
    x = STATE.pack(
        x_E=pos[0], y_E=pos[1], z_E=pos[2], phi=phi, psi=psi, theta=theta,
        u=v_b[0], v=v_b[1], w=v_b[2], p=om[0], q=om[1], r=om[2],
    )
    R_past, pos_past = integrate_back(rot_np(phi, psi, theta), pos, v_b, om, p.tau)
    x_past = past_state(R_past, pos_past, v_b, om)
    # the history is a real screw: the attitude changed by |omega| tau
    assert np.linalg.norm(x_past[STATE.slice("phi", "theta")] - x[STATE.slice("phi", "theta")]) > 0.5 * np.linalg.norm(om) * p.tau
    rec_past = model.cavity_record(x_past, DEFL, np.zeros(0))
    compare_records(model.steady_memory(x, DEFL, np.zeros(0)), rec_past, f"screw omega = {om}")


def test_steady_record_differs_from_current_record(model):
    """Control: the current record is not the steady one (the comparison above is not vacuous)."""
    p = model.params
    x = STATE.pack(u=p.V, w=1.0, p=0.5, q=0.3, r=-0.2)
    now = dm(model.cavity_record(x, DEFL, np.zeros(0))).ravel()
    past = dm(model.steady_memory(x, DEFL, np.zeros(0))).ravel()
    assert np.linalg.norm(now[I_C] - past[I_C]) == pytest.approx(p.L_b, rel=1e-3)
    assert np.linalg.norm(now[I_E] - past[I_E]) > 1e-3


# --------------------------------------------------------------------------- screw_back
@pytest.fixture(scope="module")
def screw_f():
    om = ca.SX.sym("om", 3)
    v = ca.SX.sym("v", 3)
    dt = ca.SX.sym("dt")
    E, P = screw_back(om, v, dt)
    z = ca.vertcat(om, v)
    out = ca.vertcat(ca.vec(E), P)
    H, _ = ca.hessian(ca.sumsqr(out), z)
    return ca.Function("screw", [om, v, dt], [E, P, ca.jacobian(out, z), H])


V_TEST = np.array([75.0, -0.7, 1.3])
DIR = np.array([0.5, 0.3, -0.2]) / np.linalg.norm([0.5, 0.3, -0.2])


def _screw(screw_f, om, dt, v=V_TEST):
    E, P, J, H = (dm(a) for a in screw_f(om, v, dt))
    return E, P.ravel(), J, H


@pytest.mark.parametrize("dt", [0.024, 1.0])
def test_screw_back_at_and_near_zero_rate(screw_f, dt):
    E, P, J, H = _screw(screw_f, np.zeros(3), dt)
    np.testing.assert_array_equal(E, np.eye(3))
    np.testing.assert_allclose(P, dt * V_TEST, rtol=1e-15)
    assert np.all(np.isfinite(J)) and np.all(np.isfinite(H))
    # dE/domega at 0 is -dt [.]x: E ~ I - [omega] dt
    Ej = J[:9, :3]
    for k in range(3):
        ek = np.zeros(3)
        ek[k] = 1.0
        np.testing.assert_allclose(Ej[:, k].reshape(3, 3, order="F"), -dt * skew(ek), atol=1e-15)
    for n in (1e-6, 1e-4):
        om = n * DIR
        E, P, _, _ = _screw(screw_f, om, dt)
        E_ref, P_ref = screw_reference(om, V_TEST, dt)
        assert np.max(np.abs(E - E_ref)) <= 1e-12
        assert np.max(np.abs(P - P_ref)) <= 1e-12 * max(1.0, dt * np.linalg.norm(V_TEST))
        # E is a rotation
        np.testing.assert_allclose(E @ E.T, np.eye(3), atol=1e-15)


@pytest.mark.parametrize("theta", [1e-3, 1e-2, 0.05, 0.3, 1.0, 2.5])
def test_screw_back_exact_away_from_switch(screw_f, theta):
    dt = 0.024
    om = theta / dt * DIR
    E, P, _, _ = _screw(screw_f, om, dt)
    E_ref, P_ref = screw_reference(om, V_TEST, dt)
    assert np.max(np.abs(E - E_ref)) <= 1e-12
    assert np.max(np.abs(P - P_ref)) <= 1e-12 * dt * np.linalg.norm(V_TEST) + 1e-14


_OM = ca.SX.sym("om", 3)
_DT = ca.SX.sym("dt")
# the switch variable exactly as screw_back computes it (rounding decides the branch)
_T2 = ca.Function("t2", [_OM, _DT], [ca.dot(_OM, _OM) * _DT * _DT])


def _switch_triple(screw_f, dt=0.024):
    """Rates just below (series branch), exactly at and just above |omega|^2 dt^2 = 1e-2.

    Returns a dict side -> (omega, (E, P, J, H)), side in ("below", "at", "above").
    """
    base = 0.1 / dt * DIR
    found = {}
    s = 1.0
    for _ in range(16):  # walk down a few ulps
        s = np.nextafter(s, 0.0)
    for _ in range(32):
        t2 = float(_T2(s * base, dt))
        if t2 < 1e-2:
            found["below"] = s  # the last one below
        elif t2 == 1e-2:
            found.setdefault("at", s)
        else:
            found.setdefault("above", s)  # the first one above
        s = np.nextafter(s, 2.0)
    assert set(found) == {"below", "at", "above"}, found
    return {k: (v * base, _screw(screw_f, v * base, dt)) for k, v in found.items()}, dt


def test_screw_back_branches_close_at_switch(screw_f):
    """Both branches at |omega|^2 dt^2 = 1e-2 agree (series to theta^6)."""
    pts, dt = _switch_triple(screw_f)
    (_, lo), (om_hi, hi) = pts["below"], pts["above"]
    assert np.max(np.abs(lo[0] - hi[0])) <= 1e-10
    assert np.max(np.abs(lo[1] - hi[1])) <= 1e-10
    E_ref, P_ref = screw_reference(om_hi, V_TEST, dt)
    assert np.max(np.abs(hi[0] - E_ref)) <= 1e-13  # exact branch
    assert np.max(np.abs(hi[1] - P_ref)) <= 1e-13


def test_screw_back_branches_agree_to_1e12_at_switch(screw_f):
    pts, dt = _switch_triple(screw_f)
    (om_lo, lo), (_, hi) = pts["below"], pts["above"]
    E_ref, P_ref = screw_reference(om_lo, V_TEST, dt)
    assert np.max(np.abs(lo[0] - E_ref)) <= 1e-12
    assert np.max(np.abs(lo[1] - P_ref)) <= 1e-12
    assert np.max(np.abs(lo[0] - hi[0])) <= 1e-12
    assert np.max(np.abs(lo[1] - hi[1])) <= 1e-12


def test_screw_back_derivatives_at_switch(screw_f):
    """Finite on both sides and at the switch; the Jacobian is nearly continuous across it."""
    pts, _ = _switch_triple(screw_f)
    for _, (E, P, J, H) in pts.values():
        assert np.all(np.isfinite(J)) and np.all(np.isfinite(H))
    lo, hi = pts["below"][1], pts["above"][1]
    # series vs exact slope at the switch
    assert np.max(np.abs(lo[2] - hi[2])) <= 1e-8 * np.max(np.abs(hi[2]))


def test_screw_back_jacobian_exactly_at_switch(screw_f):
    pts, _ = _switch_triple(screw_f)
    at, hi = pts["at"][1], pts["above"][1]
    assert np.max(np.abs(at[2] - hi[2])) <= 1e-6 * np.max(np.abs(hi[2]))


# --------------------------------------------------------------------------- transom on axis
@pytest.mark.parametrize("seed", range(6))
def test_straight_flight_transom_on_section_axis(model, seed):
    p = model.params
    rng = np.random.default_rng(seed)
    x = STATE.pack(
        x_E=rng.uniform(-100, 100), y_E=rng.uniform(-20, 20), z_E=rng.uniform(-100, 100),
        phi=rng.uniform(-1, 1), psi=rng.uniform(-3, 3), theta=rng.uniform(-0.6, 0.6),
        u=rng.uniform(60, 80),
    )
    # fins deflected, cavitator not (a deflected disk shifts the cavity by its lift)
    d = DEFLECTIONS.pack(delta_r1=rng.uniform(-0.3, 0.3), delta_e3=rng.uniform(-0.3, 0.3))
    mem = dm(model.steady_memory(x, d, np.zeros(0))).ravel()
    R = rot_np(*(STATE.unpack(x)[k] for k in ("phi", "psi", "theta")))
    np.testing.assert_allclose(mem[I_E], R[:, 0], atol=1e-15)
    np.testing.assert_allclose(mem[I_S], 0.0, atol=1e-15)
    P_t = x[I_XE] + R @ np.array([p.x_p, 0.0, 0.0])
    dd = P_t - mem[I_C] - mem[I_S]
    assert np.linalg.norm(dd - dd.dot(mem[I_E]) * mem[I_E]) < 1e-12
    f = model.forces(x=x, delta=d, memory=mem, t=0.0)
    # clearance = R_cp - R_b - sqrt(|d_perp|^2 + (1e-9 m)^2): the regularisation is the whole error
    assert abs(float(f["transom_clearance"]) - planing_clearance(p)) <= 1e-9 * (1 + 1e-6)
    assert float(f["h_p"]) == 0.0
    assert float(f["planing_magnitude"]) == 0.0
