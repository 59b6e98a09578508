"""Signs and directions: does each effect push the way physics says?

Conventions (physics/frames.py): earth Y_E up, body X_b forward, Y_b up, Z_b starboard;
attitude R_b^E = R_y(psi) R_z(theta) R_x(phi); yaw rate q about Y_b (q > 0 turns the nose
to port, -Z_b), pitch rate r about Z_b (r > 0 raises the nose), sway w along Z_b.

A moment M_y < 0 therefore yaws the nose to starboard, M_z < 0 pitches it down.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from supercav_casadi.layout import DEFLECTIONS, MEMORY, STATE
from supercav_casadi.model import Effects, VehicleModel

V = 75.0
G = 9.81
L_B = 1.8
R_B = 0.0508
X_C = 17.0 / 28.0 * L_B
X_F = -L_B / 7.0
X_P = -11.0 / 28.0 * L_B
ZERO_DIST = np.zeros(5)


def F(model, x, delta=None, memory=None, t=0.0):
    delta = DEFLECTIONS.pack() if delta is None else delta
    memory = model.steady_memory(x, delta, np.zeros(0)) if memory is None else memory
    out = model.forces(x=x, delta=delta, memory=memory, t=t)
    return {k: np.array(v, dtype=float).ravel() for k, v in out.items()}


def xdot(model, x, delta=None, memory=None, t=0.0):
    delta = DEFLECTIONS.pack() if delta is None else delta
    memory = model.steady_memory(x, delta, np.zeros(0)) if memory is None else memory
    return np.array(model.dynamics(x, delta, memory, t, ZERO_DIST, np.zeros(0)), dtype=float).ravel()


def R_hand(phi, psi, theta):
    """R_y(psi) R_z(theta) R_x(phi), typed in."""
    cy, sy = math.cos(psi), math.sin(psi)
    cz, sz = math.cos(theta), math.sin(theta)
    cx, sx = math.cos(phi), math.sin(phi)
    Ry = np.array([[cy, 0, sy], [0, 1, 0], [-sy, 0, cy]])
    Rz = np.array([[cz, -sz, 0], [sz, cz, 0], [0, 0, 1]])
    Rx = np.array([[1, 0, 0], [0, cx, -sx], [0, sx, cx]])
    return Ry @ Rz @ Rx


def skew(a):
    return np.array([[0, -a[2], a[1]], [a[2], 0, -a[0]], [-a[1], a[0], 0]])


GRAVITY_ONLY = Effects(gravity=True, cavitator=False, fins=False, planing=False, friction=False, thrust=False)


# --- gravity ---------------------------------------------------------------------
@pytest.fixture(scope="module")
def gravity_model():
    return VehicleModel.from_file(effects=GRAVITY_ONLY)


def test_gravity_pulls_down_at_rest_any_attitude(gravity_model):
    """Body at rest (v = 0, omega = 0), any attitude: d/dt (R v) = R v_dot = (0, -g, 0).

    With omega = 0 the omega x v term is absent, and at v = 0 the paper's mdot v term too.
    """
    rng = np.random.default_rng(1)
    for _ in range(20):
        phi, psi, theta = rng.uniform(-math.pi, math.pi), rng.uniform(-math.pi, math.pi), rng.uniform(-1.4, 1.4)
        x = STATE.pack(phi=phi, psi=psi, theta=theta)
        xd = xdot(gravity_model, x)
        v_dot = xd[STATE.slice("u", "w")]
        a_E = R_hand(phi, psi, theta) @ v_dot
        np.testing.assert_allclose(a_E, [0.0, -G, 0.0], atol=1e-12)  # round-off only
        np.testing.assert_allclose(xd[STATE.slice("p", "r")], 0.0, atol=1e-15)


def test_gravity_only_moving_and_rotating_textbook_mass():
    """Moving and rotating body, gravity only, textbook mass terms (no mdot v): the earth-frame
    acceleration d/dt(R v) = R (v_dot + omega x v) is (0, -g, 0) for any v, omega, attitude."""
    base = VehicleModel.from_file()
    model = VehicleModel.build(base.params.replace(mass_rate_terms="textbook"), GRAVITY_ONLY)
    rng = np.random.default_rng(2)
    for _ in range(20):
        phi, psi, theta = rng.uniform(-3, 3), rng.uniform(-3, 3), rng.uniform(-1.4, 1.4)
        v = rng.normal(size=3) * [20, 3, 3] + [V, 0, 0]
        om = rng.normal(size=3) * 0.5
        x = STATE.pack(phi=phi, psi=psi, theta=theta, u=v[0], v=v[1], w=v[2], p=om[0], q=om[1], r=om[2])
        xd = xdot(model, x)
        a_E = R_hand(phi, psi, theta) @ (xd[STATE.slice("u", "w")] + np.cross(om, v))
        np.testing.assert_allclose(a_E, [0.0, -G, 0.0], atol=1e-10)


# --- sideslip ----------------------------------------------------------------------
@pytest.mark.parametrize("w", [0.1, 0.5, 1.2])
def test_sideslip_fins_are_restoring(model, w):
    """Sway w > 0 (moving to starboard), zero deflections: the fins behind the CG feel the flow from
    starboard, their side force opposes the sideslip (F_z < 0) and their yaw moment turns the nose
    towards the velocity, to starboard (M_y < 0): weathercock stability."""
    f = F(model, STATE.pack(u=V, w=w))
    assert f["F_fins"][2] < 0.0
    assert f["M_fins"][1] < 0.0
    # the rudders do it; elevators (normal along Y_b) feel no sway
    assert f["F_elevator3"][2] == 0.0 and f["F_elevator4"][2] == 0.0
    # and it is antisymmetric in w
    g = F(model, STATE.pack(u=V, w=-w))
    assert g["M_fins"][1] == pytest.approx(-f["M_fins"][1], rel=1e-12)


@pytest.mark.parametrize("w", [0.0, 0.3, -0.8, 1.5])
def test_cavitator_no_moment_at_zero_deflection(model, w):
    """The undeflected disk's force lies along its normal, which is the body axis (eq. 22:
    F_c is parallel to n_c^b = [1, 0, 0]). A sideslip changes the size of that force (through
    |V_c|^2 cos beta_c), not its line of action, which passes through the CG: the cavitator gives
    exactly zero yaw (and pitch) moment and zero side force at zero deflection."""
    f = F(model, STATE.pack(u=V, w=w))
    assert f["F_cavitator"][1] == 0.0 and f["F_cavitator"][2] == 0.0
    assert np.all(f["M_cavitator"] == 0.0)


@pytest.mark.parametrize("dpsi", [0.05, -0.05, 0.2])
def test_cavitator_destabilising_with_deflection(model, dpsi):
    """With a deflected disk, a sway w > 0 adds a yaw moment M_y > 0 (nose away from the
    velocity): d(M_cavitator_y)/dw > 0, whatever the sign of delta_psi.

    By hand at w = 0: F_z = k |V| (u cos d - w sin d) sin d, k = rho S_n C_x/2, so
    dF_z/dw = -k u sin^2 d and dM_y/dw = -x_c dF_z/dw = x_c k u sin^2 d.
    Central difference with dw = 1e-3 m/s (error O(dw^2), relative < 1e-6)."""
    d = DEFLECTIONS.pack(delta_psi=dpsi)
    dw = 1e-3
    Mp = F(model, STATE.pack(u=V, w=dw), d)["M_cavitator"][1]
    Mm = F(model, STATE.pack(u=V, w=-dw), d)["M_cavitator"][1]
    dMdw = (Mp - Mm) / (2 * dw)
    assert dMdw > 0.0
    k = 0.5 * 1020.0 * 0.0011 * 0.83 * 1.03
    assert dMdw == pytest.approx(X_C * k * V * math.sin(dpsi) ** 2, rel=1e-6)


# --- deflections ---------------------------------------------------------------------
@pytest.mark.parametrize("delta", [0.02, 0.15])
def test_cavitator_yaw_deflection(model, delta):
    """+delta_psi: force pushes the nose to starboard (F_z > 0), yaw moment M_y < 0."""
    f = F(model, STATE.pack(u=V), DEFLECTIONS.pack(delta_psi=delta))
    assert f["F_cavitator"][2] > 0.0
    assert f["M_cavitator"][1] < 0.0
    assert f["F_cavitator"][1] == 0.0 and f["M_cavitator"][2] == 0.0 and f["M_cavitator"][0] == 0.0


@pytest.mark.parametrize("delta", [0.02, 0.15])
def test_cavitator_pitch_deflection(model, delta):
    """+delta_theta: force pushes the nose down (F_y < 0), pitch moment M_z < 0."""
    f = F(model, STATE.pack(u=V), DEFLECTIONS.pack(delta_theta=delta))
    assert f["F_cavitator"][1] < 0.0
    assert f["M_cavitator"][2] < 0.0
    assert f["F_cavitator"][2] == 0.0 and f["M_cavitator"][1] == 0.0 and f["M_cavitator"][0] == 0.0


@pytest.mark.parametrize("delta", [0.02, 0.2])
@pytest.mark.parametrize("fin, key, roll_sign", [("r1", "rudder1", -1), ("r2", "rudder2", +1)])
def test_rudder_deflection(model, delta, fin, key, roll_sign):
    """+delta_r pushes the tail to port (F_z < 0), yawing the nose to starboard (M_y < 0);
    the upper rudder r1 (+Y_b) then rolls the body M_x < 0, the lower one r2 M_x > 0."""
    f = F(model, STATE.pack(u=V), DEFLECTIONS.pack(**{f"delta_{fin}": delta}))
    Fr, Mr = f[f"F_{key}"], f[f"M_{key}"]
    assert Fr[2] < 0.0
    assert Mr[1] < 0.0
    assert np.sign(Mr[0]) == roll_sign
    assert Fr[0] < 0.0  # a deflected fin drags
    np.testing.assert_allclose(f["F_fins"], Fr, rtol=1e-12, atol=1e-12)


def test_rudders_together_cancel_roll(model):
    """Equal deflection of both rudders in straight flight: yaw moments add, roll moments cancel."""
    f = F(model, STATE.pack(u=V), DEFLECTIONS.pack(delta_r1=0.1, delta_r2=0.1))
    assert f["M_fins"][0] == pytest.approx(0.0, abs=1e-12)
    assert f["M_fins"][1] == pytest.approx(2 * f["M_rudder1"][1], rel=1e-12)


@pytest.mark.parametrize("delta", [0.02, 0.2])
@pytest.mark.parametrize("fin, key, roll_sign", [("e3", "elevator3", -1), ("e4", "elevator4", +1)])
def test_elevator_deflection(model, delta, fin, key, roll_sign):
    """+delta_e lifts the tail (F_y > 0), pitching the nose down (M_z < 0); the starboard and port
    elevators give opposite roll moments (e3 on +Z_b: M_x = -z F_y < 0; e4: > 0)."""
    f = F(model, STATE.pack(u=V), DEFLECTIONS.pack(**{f"delta_{fin}": delta}))
    Fe, Me = f[f"F_{key}"], f[f"M_{key}"]
    assert Fe[1] > 0.0
    assert Me[2] < 0.0
    assert np.sign(Me[0]) == roll_sign


# --- planing -------------------------------------------------------------------------
def test_planing_zero_inside_cavity(model):
    f = F(model, STATE.pack(u=V))
    assert f["h_p"][0] == 0.0
    assert np.all(f["F_planing"] == 0.0)
    assert np.all(f["M_planing"] == 0.0)
    assert f["planing_magnitude"][0] == 0.0
    assert f["transom_clearance"][0] > 0.0


def _shifted(model, axis, offset):
    x = STATE.pack(u=V)
    mem = np.array(model.steady_memory(x, DEFLECTIONS.pack(), np.zeros(0)), dtype=float).ravel()
    mem[MEMORY.index(f"{axis}c_E")] -= offset  # section centre moved to -axis: transom on the + side
    return x, mem


@pytest.mark.parametrize("axis, comp", [("z", 2), ("y", 1)])
@pytest.mark.parametrize("h", [1e-4, 3e-3])
def test_planing_pushes_transom_back(model, axis, comp, h):
    """Transom outside the cavity on the +Z_E (+Y_E) side: at zero attitude the body axes are the
    earth axes, and the planing force on the transom points back into the cavity, -Z_b (-Y_b);
    M_planing = r_p x F_p with r_p = (-11/28 L_b, 0, 0) (eq. 14)."""
    gap = model.derived()["transom_clearance_straight_m"]
    x, mem = _shifted(model, axis, gap + h)
    f = F(model, x, memory=mem)
    assert f["h_p"][0] > 0.0
    assert f["F_planing"][comp] < 0.0
    other = 3 - comp  # the other lateral component
    assert f["F_planing"][other] == pytest.approx(0.0, abs=1e-12 * abs(f["F_planing"][comp]))
    assert f["F_planing"][0] == 0.0
    np.testing.assert_allclose(f["M_planing"], np.cross([X_P, 0.0, 0.0], f["F_planing"]), rtol=1e-12, atol=1e-12)
    # the moment turns the nose towards the side the tail is pushed out to, i.e. it rotates the
    # tail back: for +Z_E, tail pushed to -Z, nose to +Z (starboard): M_y < 0
    if axis == "z":
        assert f["M_planing"][1] < 0.0
    else:  # tail pushed down, nose up: M_z > 0
        assert f["M_planing"][2] > 0.0


def test_planing_continuous_at_onset_and_growing(model):
    gap = model.derived()["transom_clearance_straight_m"]
    hs = [0.0, 1e-12, 1e-9, 1e-6, 1e-4, 1e-3, 3e-3, 1e-2, 2e-2]
    mags = []
    for h in hs:
        x, mem = _shifted(model, "z", gap + h)
        mags.append(F(model, x, memory=mem)["planing_magnitude"][0])
    # continuity: below 1 nm immersion the force is below 1 mN (the formula is ~linear in h,
    # slope ~ 1.9e5 N/m at onset)
    assert mags[0] < 1e-6
    assert mags[1] < 1e-6
    assert mags[2] < 1e-3
    # just inside the cavity it is exactly zero
    x, mem = _shifted(model, "z", gap - 1e-6)
    assert F(model, x, memory=mem)["planing_magnitude"][0] == 0.0
    # strictly growing with immersion
    assert all(b > a for a, b in zip(mags[2:], mags[3:]))


# --- kinematics, eq. (2) ----------------------------------------------------------------
def test_kinematics_phi_zero_equal_eq2(model):
    rng = np.random.default_rng(3)
    for _ in range(25):
        u, v, w = rng.uniform(50, 90), rng.uniform(-3, 3), rng.uniform(-3, 3)
        psi, theta = rng.uniform(-math.pi, math.pi), rng.uniform(-1.3, 1.3)
        p, q, r = rng.uniform(-2, 2, size=3)
        x = STATE.pack(u=u, v=v, w=w, psi=psi, theta=theta, p=p, q=q, r=r)
        xd = xdot(model, x)
        ct, st, cp, sp = math.cos(theta), math.sin(theta), math.cos(psi), math.sin(psi)
        expected = {
            "x_E": u * ct * cp - v * st * cp + w * sp,
            "y_E": u * st + v * ct,
            "z_E": -u * ct * sp + v * st * sp + w * cp,
            "psi": q / ct,
            "theta": r,
            "phi": p - q * math.tan(theta),
        }
        for name, val in expected.items():
            assert xd[STATE.index(name)] == pytest.approx(val, rel=1e-12, abs=1e-12), name


def test_kinematics_any_phi_consistent_with_body_rates(model):
    """For any roll angle the Euler-angle rates must make R_dot = R [omega]_x (omega in body axes).
    Check by a central difference of the typed-in R(phi, psi, theta) along the computed rates
    (step 1e-6 s: truncation ~1e-12, round-off ~1e-10)."""
    rng = np.random.default_rng(4)
    for _ in range(20):
        phi, psi, theta = rng.uniform(-3, 3), rng.uniform(-3, 3), rng.uniform(-1.2, 1.2)
        om = rng.uniform(-1, 1, size=3)
        x = STATE.pack(u=V, phi=phi, psi=psi, theta=theta, p=om[0], q=om[1], r=om[2])
        xd = xdot(model, x)
        rates = np.array([xd[STATE.index(k)] for k in ("phi", "psi", "theta")])
        h = 1e-6
        Rp = R_hand(*(np.array([phi, psi, theta]) + h * rates))
        Rm = R_hand(*(np.array([phi, psi, theta]) - h * rates))
        Rdot = (Rp - Rm) / (2 * h)
        np.testing.assert_allclose(Rdot, R_hand(phi, psi, theta) @ skew(om), atol=1e-8)
        # and the position rate is R v
        np.testing.assert_allclose(xd[STATE.slice("x_E", "z_E")], R_hand(phi, psi, theta) @ [V, 0, 0], rtol=1e-12, atol=1e-12)


# --- planing onset with a steady sway ----------------------------------------------------
def test_planing_onset_sway(model, record_property):
    w_star = model.planing_onset_sway()
    c = model.transom_clearance_straight_sway
    assert abs(c(w_star)) < 1e-9  # bisection to 1e-9 m/s; dc/dw ~ 0.024 m per m/s
    # the offset norm is regularised sqrt(d^2 + (1e-9 m)^2) in planing.py: a 1 nm bias at d = 0
    assert c(0.0) == pytest.approx(model.derived()["transom_clearance_straight_m"], abs=2e-9)
    for frac in (0.0, 0.5, 0.99):
        assert c(frac * w_star) > 0.0
    for frac in (1.01, 1.5):
        assert c(frac * w_star) < 0.0
    # small-angle estimate: the transom is offset from the section laid tau = L_b/V earlier by
    # beta (L_b + 2 c3): beta L_b from the sideslip, 2 c3 beta from term 3 of eq. (7), which the
    # model puts opposite to the cavitator lift (the disk's lift is towards +Z for w > 0)
    sigma, R_n, C_x0 = 0.03, 0.0191, 0.83
    L_c = 2 * R_n / sigma * math.sqrt(C_x0 * (1 + sigma) * math.log(1 / sigma))
    R_c = R_n * math.sqrt(C_x0 * (1 + sigma) / ((1 + 50 * sigma) / (1 + 56.2 * sigma) * sigma))
    R_cp = R_c * math.sqrt(1 - (1 - (R_n / R_c) ** 2) * abs(1 - 2 * L_B / L_c) ** (2 / 0.85))
    c3 = R_n * C_x0 * (1 + sigma) * (0.23 - 0.5 * sigma + L_B / L_c)
    estimate = (R_cp - R_B) / (L_B + 2 * c3) * V
    assert w_star == pytest.approx(estimate, rel=0.02)
    paper = 1.64  # Section 3.1, ref. [43]: reported, not asserted
    record_property("planing_onset_sway_m_s", w_star)
    record_property("planing_onset_sway_paper_m_s", paper)
    print(f"planing onset sway: model {w_star:.4f} m/s, small-angle {estimate:.4f} m/s, paper cites {paper} m/s")


# --- steady level turn -------------------------------------------------------------------
def test_steady_turn_fin_offset_and_efficiencies(model):
    """Level turn, q = 20 deg/s (nose to port, centre of the turn on -Z_b), w = 0.

    Eq. (7) at x = 1.35 m: term 1 (the cavitator's arc) pulls the cavity axis towards the centre
    (-Z_b), term 2 (drift of the sections) pushes it outwards; net towards the centre. Delta_z
    (body minus cavity axis) has that same sign: the fins sit inside the cavitator's trail. Note
    that this is not Delta_z = -(terms 1 + 2): the dominant part is that the cavitator moves at
    beta = -q x_c/V to the body axis, so the trail's tangent itself passes +q x_c x/V to
    starboard of the fin station. By hand, Z_b of the cavity axis at the fins relative to the body
    axis is  q x_c x/V + term1 + term2 + 2 c3(x) q x_c/V  (the last: term 3 with the disk
    incidence, opposite to the disk lift), Delta_z its negative (agreement to 1 %, small angles).

    Delta_y = 0, so the rudders are equally immersed; Delta_z < 0 immerses the port elevator e4
    more than the starboard one e3.
    """
    q = math.radians(20.0)
    x_fin = 1.35
    f = F(model, STATE.pack(u=V, q=q))
    d_y, d_z = f["fin_offset"]
    term1 = V / q * (math.sqrt(1 - (q * x_fin / V) ** 2) - 1)
    term2 = (1 + 0.03) / 3 * q * x_fin**2 / V
    assert term1 < 0.0 < term2
    net = term1 + term2
    assert net < 0.0
    assert d_y == 0.0
    assert np.sign(d_z) == np.sign(net)
    L_c = 2 * 0.0191 / 0.03 * math.sqrt(0.83 * 1.03 * math.log(1 / 0.03))
    c3 = 0.0191 * 0.83 * 1.03 * (0.23 - 0.015 + x_fin / L_c)
    axis_z = q * X_C * x_fin / V + net + 2 * c3 * q * X_C / V
    assert d_z == pytest.approx(-axis_z, rel=0.01)
    n_r1, n_r2, n_e3, n_e4 = f["fin_efficiency"]
    assert n_r1 == pytest.approx(n_r2, rel=1e-12)
    assert n_e4 > n_e3
    assert abs(n_e4 - n_e3) > 0.05  # 2 Delta_z / L_f ~ 0.13: not a round-off difference
    assert n_e4 - n_e3 == pytest.approx(-2 * d_z / 0.09, rel=1e-9)  # eq. (15), same sqrt for both


def test_steady_turn_fins_damp_yaw(model):
    """In the turn (q > 0) the fins behind the CG move to starboard relative to the water
    (-q x_f > 0): their force is to port and their yaw moment opposes q (yaw damping)."""
    f = F(model, STATE.pack(u=V, q=math.radians(20.0)))
    assert f["F_fins"][2] < 0.0
    assert f["M_fins"][1] < 0.0


# --- more signs: planing in sway and in a fast turn, thrust, mass terms -------------------
def test_planing_in_sway_above_onset_is_restoring(model):
    """Straight flight with w above the onset: the body drifts to starboard out of its own trail,
    the transom touches on the +Z side, the planing force pushes the tail to port (F_z < 0,
    opposing the sway) and yaws the nose to starboard, towards the velocity (M_y < 0)."""
    w = 1.2 * model.planing_onset_sway()
    f = F(model, STATE.pack(u=V, w=w))
    assert f["h_p"][0] > 0.0
    assert f["F_planing"][2] < 0.0
    assert f["M_planing"][1] < 0.0


def test_planing_in_a_fast_level_turn_pushes_tail_outwards(model):
    """q = 120 deg/s (centre on -Z_b): the transom lies inside the cavitator's trail, on the
    centre side, so the wall it touches pushes it outwards, +Z_b."""
    f = F(model, STATE.pack(u=V, q=math.radians(120.0)))
    assert f["h_p"][0] > 0.0
    assert f["F_planing"][2] > 0.0


def test_thrust_holds_the_speed(model):
    """Assumption 1: with thrust on, u_dot = 0 for any state and deflection."""
    rng = np.random.default_rng(5)
    for _ in range(10):
        x = STATE.pack(u=V, v=rng.normal(), w=rng.normal(), phi=rng.normal(), theta=0.3 * rng.normal(),
                       p=rng.normal(), q=0.3 * rng.normal(), r=0.3 * rng.normal())
        d = DEFLECTIONS.pack(**{k: 0.1 * rng.normal() for k in DEFLECTIONS.names})
        assert xdot(model, x, d)[STATE.index("u")] == pytest.approx(0.0, abs=1e-9)


def test_paper_mass_rate_terms_act_as_a_push(gravity_model):
    """Documents the paper's mdot*(u, v, w) terms (the default, 'paper'): with gravity only, a body
    moving at v (omega = 0) accelerates by -(mdot/m) v on top of gravity -- with mdot < 0 a push
    along its own velocity (+0.32 m/s^2 at 75 m/s) and a negative damping of sway. Textbook
    variable-mass mechanics has no such term (see test_gravity_only_moving_and_rotating_textbook_mass)."""
    v = np.array([V, 0.5, -1.0])
    x = STATE.pack(u=v[0], v=v[1], w=v[2], psi=0.4, theta=0.2)
    xd = xdot(gravity_model, x)
    m0, mdot = 23.1545, -0.1
    a_E = R_hand(0.0, 0.4, 0.2) @ xd[STATE.slice("u", "w")]
    np.testing.assert_allclose(a_E, np.array([0.0, -G, 0.0]) - mdot / m0 * (R_hand(0.0, 0.4, 0.2) @ v), atol=1e-10)


@pytest.mark.parametrize("state", [dict(r=math.radians(20.0)), dict(v=0.8)])
def test_vertical_plane_fin_offset_and_rudder_efficiencies(model, state):
    """Pull-up at r = 20 deg/s (centre above, +Y_b), or a heave v > 0 (rising out of the trail):
    the fin station sits above the cavitator's trail, Delta_y > 0, so the upper rudder r1 (+Y_b)
    is the more immersed, by eq. (15): n_r1 - n_r2 = 2 Delta_y/L_f; the elevators stay equal."""
    f = F(model, STATE.pack(u=V, **state))
    d_y, d_z = f["fin_offset"]
    assert d_y > 0.0
    assert d_z == 0.0
    n_r1, n_r2, n_e3, n_e4 = f["fin_efficiency"]
    assert n_r1 > n_r2
    assert n_r1 - n_r2 == pytest.approx(2 * d_y / 0.09, rel=1e-9)
    assert n_e3 == pytest.approx(n_e4, rel=1e-12)


@pytest.mark.parametrize("state", [dict(v=0.5), dict(r=0.3)])
def test_vertical_plane_fins_are_restoring_and_damping(model, state):
    """Heave v > 0 (rising): the flow meets the elevators from above, the tail is pushed down
    (F_y < 0) and the nose up, towards the velocity (M_z > 0). Pitch rate r > 0: the tail moves
    down through the water (r x_f < 0), the force on it is up (F_y > 0) and the moment opposes r
    (M_z < 0)."""
    f = F(model, STATE.pack(u=V, **state))
    if "v" in state:
        assert f["F_fins"][1] < 0.0 and f["M_fins"][2] > 0.0
    else:
        assert f["F_fins"][1] > 0.0 and f["M_fins"][2] < 0.0
