"""Rigid-body mechanics of the assembled model (eqs. 1-2).

* A free rigid body (no external force, constant mass) conserves the earth-frame
  linear momentum m R v, the angular momentum about the earth origin
  R J omega + m r x (R v), and the kinetic energy, through a tumbling motion with
  all three body rates non-zero.
* The paper's mass-rate terms differ from the textbook form by exactly
  -(mdot/m) v in v_dot and mdot u in the thrust.
* The thrust holds the surge speed: u_dot = 0.
"""

from __future__ import annotations

import math

import casadi as ca
import numpy as np
import pytest

from supercav_casadi.layout import DEFLECTIONS, DISTURBANCE, MEMORY, STATE
from supercav_casadi.model import Effects, VehicleModel
from supercav_casadi.params import load_params
from supercav_casadi.physics.planing import planing_clearance
from supercav_casadi.physics.rigid_body import inertia
from helpers import rot_np

SEED = 845

I_XE = STATE.slice("x_E", "z_E")
I_UVW = STATE.slice("u", "w")
I_PQR = STATE.slice("p", "r")




def dm(a):
    return np.array(a, dtype=float)


# --------------------------------------------------------------------------- free rigid body
T_FINAL = 2.0
N_OUT = 41


@pytest.fixture(scope="module")
def free_body():
    params = load_params().replace(mdot=0.0)
    model = VehicleModel.build(params, Effects.none())
    return params, model


def _invariants(x, params):
    """Earth-frame linear momentum, angular momentum about the origin, kinetic energy."""
    S = STATE.unpack(x)
    R = rot_np(S["phi"], S["psi"], S["theta"])
    m = params.m0
    J = np.array(inertia(params))
    v_b, om = x[I_UVW], x[I_PQR]
    r = x[I_XE]
    P = m * R @ v_b
    L = R @ (J * om) + np.cross(r, P)
    E = 0.5 * m * v_b.dot(v_b) + 0.5 * om.dot(J * om)
    return P, L, E


def _integrate_free(model, x0, t_final=T_FINAL, n_out=N_OUT):
    x = STATE.sym()
    t = ca.SX.sym("t")
    ode = model.dynamics(x, DEFLECTIONS.pack(), MEMORY.pack(), t, DISTURBANCE.pack(), np.zeros(0))
    grid = list(np.linspace(0.0, t_final, n_out)[1:])
    F = ca.integrator(
        "F", "cvodes", {"x": x, "t": t, "ode": ode}, 0.0, grid, {"abstol": 1e-13, "reltol": 1e-13, "max_num_steps": 100000}
    )
    out = dm(F(x0=x0)["xf"])
    return np.column_stack([x0, out])


def test_free_body_has_no_force(free_body):
    """Effects.none(): translational acceleration is only -omega x v, no thrust."""
    params, model = free_body
    x = STATE.pack(u=70.0, v=1.0, w=-2.0, p=0.5, q=0.3, r=-0.2, theta=0.3)
    f = model.forces(x=x, delta=DEFLECTIONS.pack(), memory=MEMORY.pack(), t=0.0)
    xdot = dm(model.dynamics(x, DEFLECTIONS.pack(), MEMORY.pack(), 0.0, DISTURBANCE.pack(), np.zeros(0))).ravel()
    assert float(f["thrust"]) == 0.0
    np.testing.assert_allclose(xdot[I_UVW], -np.cross(x[I_PQR], x[I_UVW]), rtol=0, atol=1e-13)


@pytest.mark.parametrize(
    "start",
    [
        dict(x_E=12.0, y_E=-3.0, z_E=5.0, phi=0.2, psi=0.4, theta=0.15, u=75.0, v=1.5, w=-2.0, p=0.5, q=0.3, r=-0.2),
        dict(x_E=-40.0, y_E=7.0, z_E=-9.0, phi=-1.0, psi=-2.0, theta=-0.3, u=60.0, v=-4.0, w=3.0, p=-2.0, q=-0.4, r=0.6),
    ],
    ids=["paper_rates", "fast_roll"],
)
def test_free_body_conserves_momentum_and_energy(free_body, start):
    params, model = free_body
    x0 = STATE.pack(**start)
    traj = _integrate_free(model, x0)
    P0, L0, E0 = _invariants(x0, params)
    thetas = traj[STATE.index("theta")]
    assert np.max(np.abs(thetas)) < math.radians(80.0), "left the Euler-angle chart; pick another start"
    # the motion is not trivial: body rates and velocities rotate a lot
    om_end = traj[I_PQR, -1]
    assert np.linalg.norm(om_end[1:] - x0[I_PQR][1:]) > 0.2
    assert np.linalg.norm(traj[I_UVW, -1] - x0[I_UVW]) > 1.0
    assert np.linalg.norm(np.cross(x0[I_XE], P0)) > 0.1 * np.linalg.norm(L0)
    worst = [0.0, 0.0, 0.0]
    for k in range(traj.shape[1]):
        P, L, E = _invariants(traj[:, k], params)
        worst[0] = max(worst[0], np.linalg.norm(P - P0) / np.linalg.norm(P0))
        worst[1] = max(worst[1], np.linalg.norm(L - L0) / np.linalg.norm(L0))
        worst[2] = max(worst[2], abs(E - E0) / E0)
    assert worst[0] < 1e-8, f"linear momentum drifts by {worst[0]:.2e}"
    assert worst[1] < 1e-8, f"angular momentum drifts by {worst[1]:.2e}"
    assert worst[2] < 1e-8, f"kinetic energy drifts by {worst[2]:.2e}"


def test_free_body_rotational_energy_and_spin_separately(free_body):
    """Torque-free axisymmetric body (J_yy = J_zz): p and the rotational energy are constant."""
    params, model = free_body
    x0 = STATE.pack(phi=0.1, psi=0.2, theta=0.1, u=75.0, v=0.5, w=0.5, p=0.5, q=0.3, r=-0.2)
    traj = _integrate_free(model, x0, n_out=11)
    J = np.array(inertia(params))
    assert J[0] < 0.01 * J[1]
    E_rot = [0.5 * traj[I_PQR, k].dot(J * traj[I_PQR, k]) for k in range(traj.shape[1])]
    np.testing.assert_allclose(E_rot, E_rot[0], rtol=1e-9)
    np.testing.assert_allclose(traj[STATE.index("p")], 0.5, rtol=1e-9)
    # |(q, r)| constant, the vector rotates at (J_yy - J_xx)/J_yy p
    qr = traj[STATE.slice("q", "r")]
    np.testing.assert_allclose(np.hypot(qr[0], qr[1]), math.hypot(0.3, 0.2), rtol=1e-9)


# --------------------------------------------------------------------------- mass-rate terms
def _random_states(model, rng, n):
    p = model.params
    out = []
    for k in range(n):
        x = STATE.pack(
            x_E=rng.uniform(-50, 50),
            y_E=rng.uniform(-10, 10),
            z_E=rng.uniform(-50, 50),
            phi=rng.uniform(-0.5, 0.5),
            psi=rng.uniform(-3, 3),
            theta=rng.uniform(-0.5, 0.5),
            u=rng.uniform(70, 80),
            v=rng.uniform(-2, 2),
            w=rng.uniform(-2, 2),
            p=rng.uniform(-1, 1),
            q=rng.uniform(-0.7, 0.7),
            r=rng.uniform(-0.7, 0.7),
        )
        d = rng.uniform(-1, 1, 6) * np.array(p.deflection_limits)
        mem = dm(model.steady_memory(x, d, np.zeros(0))).ravel()
        if k % 2:
            # move the recorded section so the transom planes
            e = mem[3:6]
            a = rng.normal(size=3)
            a -= a.dot(e) * e
            mem[0:3] += (planing_clearance(p) + rng.uniform(0, 1e-2)) * a / np.linalg.norm(a)
        t = rng.uniform(0, 30)
        dist = rng.uniform(-3, 3, DISTURBANCE.size)
        out.append((x, d, mem, t, dist))
    return out


@pytest.fixture(scope="module")
def paper_textbook():
    base = load_params()
    assert base.mass_rate_terms == "paper" and base.mdot < 0
    return base, base.replace(mass_rate_terms="textbook")


@pytest.mark.parametrize("thrust", [True, False], ids=["thrust_holds_speed", "free_surge"])
def test_mass_rate_terms_paper_vs_textbook(paper_textbook, thrust):
    pp, pt = paper_textbook
    fx = Effects() if thrust else Effects(thrust=False)
    mp, mt = VehicleModel.build(pp, fx), VehicleModel.build(pt, fx)
    rng = np.random.default_rng(SEED)
    n_planing = 0
    for x, d, mem, t, dist in _random_states(mp, rng, 12):
        xp = dm(mp.dynamics(x, d, mem, t, dist, np.zeros(0))).ravel()
        xt = dm(mt.dynamics(x, d, mem, t, dist, np.zeros(0))).ravel()
        fp = mp.forces(x=x, delta=d, memory=mem, t=t)
        ft = mt.forces(x=x, delta=d, memory=mem, t=t)
        n_planing += float(fp["planing_magnitude"]) > 0.0
        m = float(fp["mass"])
        assert m == pytest.approx(pp.m0 + pp.mdot * t, rel=1e-15)
        v_b = x[I_UVW]
        expected = -(pp.mdot / m) * v_b
        if thrust:
            # the thrust takes up the surge term: u_dot = 0 in both, heave and sway differ
            expected[0] = 0.0
            assert float(fp["thrust"]) - float(ft["thrust"]) == pytest.approx(pp.mdot * v_b[0], abs=1e-9)
        else:
            assert float(fp["thrust"]) == 0.0 == float(ft["thrust"])
        diff = xp[I_UVW] - xt[I_UVW]
        np.testing.assert_allclose(diff, expected, rtol=0, atol=1e-12)
        # all else identical
        others = np.r_[0:6, 9:12]
        np.testing.assert_allclose(xp[others], xt[others], rtol=1e-15, atol=1e-14)
        # forces other than the thrust are unaffected
        for name in ("F_cavitator", "F_fins", "F_planing", "F_friction", "F_gravity", "M_total"):
            np.testing.assert_array_equal(dm(fp[name]), dm(ft[name]))
    assert n_planing >= 3


# --------------------------------------------------------------------------- thrust holds speed
def test_thrust_holds_speed_at_random_states():
    model = VehicleModel.from_file()
    rng = np.random.default_rng(SEED + 1)
    thrusts = []
    for x, d, mem, t, dist in _random_states(model, rng, 30):
        xdot = dm(model.dynamics(x, d, mem, t, dist, np.zeros(0))).ravel()
        f = model.forces(x=x, delta=d, memory=mem, t=t)
        thrusts.append(float(f["thrust"]))
        assert abs(xdot[STATE.index("u")]) < 1e-10, f"u_dot = {xdot[STATE.index('u')]:.3e}"
        # the heave and sway equations still move (the test is not vacuous)
        assert np.max(np.abs(xdot[STATE.slice("v", "w")])) > 1e-3
        # F_total includes the thrust and its x-component balances m (q w - r v) + mdot u
        S = STATE.unpack(x)
        m = float(f["mass"])
        Fx = float(f["F_total"][0])
        assert Fx == pytest.approx(m * (S["q"] * S["w"] - S["r"] * S["v"]) + model.params.mdot * S["u"], abs=1e-9)
    assert np.std(thrusts) > 10.0  # the thrust really varies with the state


def test_without_thrust_the_speed_decays():
    """Control for the previous test: with thrust=False the cavitator drag decelerates."""
    model = VehicleModel.build(load_params(), Effects(thrust=False))
    x = STATE.pack(u=75.0)
    d = DEFLECTIONS.pack()
    xdot = dm(model.dynamics(x, d, model.steady_memory(x, d, np.zeros(0)), 0.0, DISTURBANCE.pack(), np.zeros(0))).ravel()
    assert xdot[STATE.index("u")] < -50.0


def test_rigid_body_rates_from_named_inputs_by_hand():
    """Level flight at u = 75 m/s, pitching at r = 0.2 rad/s (about Z_b), no force: v_dot = -omega x v - k_m mdot v / m
    = (-k_m mdot u / m, -r u, 0); a 1 m/s^2 disturbance adds to v_dot; omega_dot = -(omega x J omega) / J
    vanishes for a spin about one principal axis; the CG moves at R_bE v_b."""
    import casadi as ca
    import numpy as np

    from supercav_casadi.params import load_params
    from supercav_casadi.physics.rigid_body import RigidBodyInputs, rigid_body_rates

    p = load_params()
    m, u, r = 100.0, 75.0, 0.2
    s = RigidBodyInputs(ca.DM.eye(3), 0.0, 0.0, ca.DM([u, 0, 0]), ca.DM([0, 0, r]), ca.DM.zeros(3), ca.DM.zeros(3),
                        m, accel=ca.DM([0, 1.0, 0]))
    pos, eul, v_dot, om_dot = (np.array(ca.DM(a)).ravel() for a in rigid_body_rates(s, p))
    k_m = 1.0 if p.mass_rate_terms == "paper" else 0.0
    np.testing.assert_allclose(v_dot, [-k_m * p.mdot * u / m, -r * u + 1.0, 0.0], atol=1e-12)
    np.testing.assert_allclose(om_dot, 0.0, atol=1e-12)
    np.testing.assert_allclose(pos, [u, 0.0, 0.0], atol=1e-12)
    np.testing.assert_allclose(eul, [0.0, 0.0, r], atol=1e-12)  # eq. (2) at phi = theta = 0: theta' = r
