"""Numbers computed by hand from the paper's formulas, against the package.

Every expected value here is evaluated with ``math`` from the formulas of
Yang, Lu & Xu (2023), Section 2, and the values of Table 1 typed in from the
paper (plus the two assumptions of MODEL_NOTES: V = 75 m/s, g = 9.81 m/s^2).
No package helper is called to produce an expected value; the package is only
asked for the value under test.

Tolerances:
* ``EXACT = 1e-9`` relative: the package evaluates the same closed formula in
  double precision, so only round-off may differ.
* looser tolerances are stated where a small-angle or printed-digit
  approximation is involved.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from supercav_casadi.layout import DEFLECTIONS, MEMORY, STATE
from supercav_casadi.model import Effects, VehicleModel
from supercav_casadi.physics import cavity as cav

EXACT = 1e-9  # relative tolerance for re-evaluating the same closed formula

# --- Table 1 and Section 2.4 of the paper, typed in --------------------------
M_TABLE = 23.1545  # kg
MDOT = -0.1  # kg/s
L_B = 1.8  # m
S_F = 0.0011  # m^2
L_F = 0.09  # m
R_B = 0.0508  # m
S_N = 0.0011  # m^2 (Table 1, not pi R_n^2)
R_N = 0.0191  # m
RHO_B = 2040.0  # kg/m^3
RHO = 1020.0  # kg/m^3
S_SIM = 1.0  # similarity ratio S of eq. (16)
SIGMA = 0.03
ETA = 0.85
C_X0 = 0.83
# MODEL_NOTES assumptions
V = 75.0  # m/s
G = 9.81  # m/s^2

# stations (body frame, from the CG, + forward): eqs. (14), (19), (22)
X_C = 17.0 / 28.0 * L_B
X_F = -L_B / 7.0
X_P = -11.0 / 28.0 * L_B


# --- hand formulas -------------------------------------------------------------
def hand_Cx():
    return C_X0 * (1.0 + SIGMA)


def hand_k():
    return (1.0 + 50.0 * SIGMA) / (1.0 + 56.2 * SIGMA)  # eq. (6)


def hand_Lc():
    return 2.0 * R_N / SIGMA * math.sqrt(C_X0 * (1.0 + SIGMA) * math.log(1.0 / SIGMA))  # eq. (4)


def hand_Rc():
    return R_N * math.sqrt(hand_Cx() / (hand_k() * SIGMA))  # eq. (5)


def hand_R(x):
    """Eq. (3), symmetric closure |1 - 2x/L_c| (MODEL_NOTES)."""
    Rc, Lc = hand_Rc(), hand_Lc()
    return Rc * math.sqrt(1.0 - (1.0 - R_N**2 / Rc**2) * abs(1.0 - 2.0 * x / Lc) ** (2.0 / ETA))


def hand_dRdx(x):
    """Derivative of eq. (3) for x > L_c/2 (closing half), by the chain rule."""
    Rc, Lc = hand_Rc(), hand_Lc()
    a = 1.0 - R_N**2 / Rc**2
    e = 2.0 / ETA
    xi = 2.0 * x / Lc - 1.0  # > 0 beyond mid-length
    assert xi > 0.0
    return Rc * (-a * e * xi ** (e - 1.0) * (2.0 / Lc)) / (2.0 * math.sqrt(1.0 - a * xi**e))


def hand_n_straight():
    """Eq. (15) with Delta_y = Delta_z = 0: (R_b + L_f - R_cf)/L_f."""
    return (R_B + L_F - hand_R(X_C - X_F)) / L_F


def f_eval(model, x, delta=None, memory=None, t=0.0):
    delta = DEFLECTIONS.pack() if delta is None else delta
    memory = model.steady_memory(x, delta, np.zeros(0)) if memory is None else memory
    out = model.forces(x=x, delta=delta, memory=memory, t=t)
    return {k: np.array(v, dtype=float).ravel() for k, v in out.items()}


# --- mass and inertia ----------------------------------------------------------
def test_mass_formula_matches_table1():
    """Table 1's 23.1545 kg is 7/9 rho_b pi R_b^2 L_b (to the printed 4 decimals)."""
    m = 7.0 / 9.0 * RHO_B * math.pi * R_B**2 * L_B
    assert m == pytest.approx(M_TABLE, abs=5e-5)  # half a unit of the last printed digit


def test_mass_in_model_and_its_rate(model):
    x = STATE.pack(u=V)
    assert model.params.m0 == pytest.approx(M_TABLE, rel=EXACT)
    assert model.derived()["mass_kg"] == pytest.approx(M_TABLE, rel=EXACT)
    for t in (0.0, 10.0, 30.0):
        assert f_eval(model, x, t=t)["mass"][0] == pytest.approx(M_TABLE + MDOT * t, rel=EXACT)


def test_inertia_formulas(model):
    """J_xx = 11/30 rho_b pi R_b^4 L_b; J_yy = J_zz = 11 rho_b pi R_b^4 L_b/60 + 1891 rho_b pi R_b^2 L_b^3/45360."""
    d = model.derived()
    J_xx = 11.0 / 30.0 * RHO_B * math.pi * R_B**4 * L_B
    J_yy = 11.0 * RHO_B * math.pi * R_B**4 * L_B / 60.0 + 1891.0 * RHO_B * math.pi * R_B**2 * L_B**3 / 45360.0
    assert d["Jxx_kgm2"] == pytest.approx(J_xx, rel=EXACT)
    assert d["Jyy_kgm2"] == pytest.approx(J_yy, rel=EXACT)
    assert d["Jzz_kgm2"] == pytest.approx(J_yy, rel=EXACT)
    # a cone-cylinder is more compact than a uniform rod of the same length: J_yy < m L^2/12
    assert 0.5 < J_yy / (M_TABLE * L_B**2 / 12.0) < 1.0
    assert J_xx < 0.01 * J_yy


def test_mass_inertia_and_cg_from_cone_cylinder_geometry():
    """Section 2.1: a cone (nose, length L/3) and a cylinder twice as long, uniform density.

    Integrating slices of radius r(x) (x from the nose, r = 3 R x / L on the cone) by hand, exactly
    (fractions, rho_b pi R^2 L = 1): volume 7/9, CG 17/28 L behind the nose, and the slender part
    of J_yy about the CG 1891/45360 -- the coefficients printed under eq. (2) and in eqs. (14),
    (22). The disk part int r^4/4 dx gives 11/60 (and 11/30 for J_xx).
    """
    from fractions import Fraction as Fr

    cone_m, cyl_m = Fr(1, 9), Fr(2, 3)  # int_0^{1/3} 9x^2 dx ; int_{1/3}^1 dx
    m = cone_m + cyl_m
    first = Fr(9, 4) * Fr(1, 3) ** 4 + Fr(1, 2) * (1 - Fr(1, 3) ** 2)  # int x dm
    second = Fr(9, 5) * Fr(1, 3) ** 5 + Fr(1, 3) * (1 - Fr(1, 3) ** 3)  # int x^2 dm
    x_cg = first / m
    assert m == Fr(7, 9)
    assert x_cg == Fr(17, 28)
    assert second - m * x_cg**2 == Fr(1891, 45360)
    disk = Fr(81, 4) * Fr(1, 5) * Fr(1, 3) ** 5 + Fr(1, 4) * Fr(2, 3)  # int r^4/4 dx, R = L = 1
    assert disk == Fr(11, 60)


def test_dynamics_use_the_inertia_euler_equations():
    """Free rigid body (no external force): J omega_dot = -(omega x J omega), with the hand J.

    For J_yy = J_zz: p_dot = 0, q_dot = (J_zz - J_xx) r p / J_yy, r_dot = (J_xx - J_yy) p q / J_zz.
    """
    free = VehicleModel.from_file(effects=Effects.none())
    J_xx = 11.0 / 30.0 * RHO_B * math.pi * R_B**4 * L_B
    J_yy = 11.0 * RHO_B * math.pi * R_B**4 * L_B / 60.0 + 1891.0 * RHO_B * math.pi * R_B**2 * L_B**3 / 45360.0
    p, q, r = 3.0, 0.4, -0.7
    x = STATE.pack(u=V, p=p, q=q, r=r)
    xdot = np.array(free.dynamics(x, DEFLECTIONS.pack(), free.steady_memory(x, DEFLECTIONS.pack(), np.zeros(0)), 0.0, np.zeros(5), np.zeros(0))).ravel()
    assert xdot[STATE.index("p")] == pytest.approx(0.0, abs=1e-12)
    assert xdot[STATE.index("q")] == pytest.approx((J_yy - J_xx) * r * p / J_yy, rel=EXACT)
    assert xdot[STATE.index("r")] == pytest.approx((J_xx - J_yy) * p * q / J_yy, rel=EXACT)


# --- cavity, eqs. (3)-(6) --------------------------------------------------------
def test_cavity_parameters_eqs_4_to_6(model):
    d = model.derived()
    assert d["drag_coefficient_Cx"] == pytest.approx(0.83 * 1.03, rel=EXACT)
    assert d["cavity_k"] == pytest.approx(2.5 / 2.686, rel=EXACT)  # (1 + 1.5)/(1 + 1.686)
    assert d["cavity_length_m"] == pytest.approx(hand_Lc(), rel=EXACT)
    assert d["cavity_max_radius_m"] == pytest.approx(hand_Rc(), rel=EXACT)
    # sanity of the magnitudes: L_c ~ 2.2 m (longer than the 1.8 m body), R_c ~ 0.106 m (> R_b)
    assert hand_Lc() == pytest.approx(2.2047, abs=1e-4)
    assert hand_Rc() == pytest.approx(0.10569, abs=1e-5)
    assert L_B < hand_Lc() and R_B < hand_Rc()


def test_stations_from_the_nose(model):
    """Fins 1.35 m behind the cavitator (nose); transom L_b behind it."""
    p = model.params
    assert p.x_c == pytest.approx(X_C, rel=EXACT)
    assert p.x_f == pytest.approx(X_F, rel=EXACT)
    assert p.x_p == pytest.approx(X_P, rel=EXACT)
    assert X_C - X_F == pytest.approx(1.35, rel=EXACT)
    assert X_C - X_P == pytest.approx(L_B, rel=EXACT)


def test_cavity_radius_eq3_at_fins_and_transom(model):
    """Eq. (3) with |1 - 2x/L_c| at x = 1.35 m (fins) and x = L_b = 1.8 m (transom)."""
    d = model.derived()
    R_cf = hand_R(1.35)
    R_cp = hand_R(1.8)
    assert d["cavity_radius_at_fins_m"] == pytest.approx(R_cf, rel=EXACT)
    assert d["cavity_radius_at_transom_m"] == pytest.approx(R_cp, rel=EXACT)
    assert d["transom_clearance_straight_m"] == pytest.approx(R_cp - R_B, rel=EXACT)
    # both stations are past mid-length, so the cavity is closing there: R_cp < R_cf < R_c
    assert 1.35 > hand_Lc() / 2
    assert R_B < R_cp < R_cf < hand_Rc()
    # the symmetric closure: R(0) = R_n, R(L_c/2) = R_c, R(L_c) = R_n
    p = model.params
    for x, expected in ((0.0, R_N), (hand_Lc() / 2, hand_Rc()), (hand_Lc(), R_N)):
        assert float(cav.cavity_radius(x, p)) == pytest.approx(expected, rel=EXACT)


# --- fins: efficiency and forces, eqs. (15)-(19) ---------------------------------
def test_fin_efficiency_straight_flight(model):
    n = hand_n_straight()
    assert 0.0 < n < 1.0  # tips wet, roots dry
    assert n == pytest.approx(0.40722, abs=1e-5)
    derived = model.derived()["fin_efficiency_straight"]
    assert set(derived) == {"r1", "r2", "e3", "e4"}
    for name, val in derived.items():
        assert val == pytest.approx(n, rel=EXACT), name
    x = STATE.pack(u=V)
    f = f_eval(model, x)
    np.testing.assert_allclose(f["fin_efficiency"], [n] * 4, rtol=EXACT)
    np.testing.assert_allclose(f["fin_offset"], [0.0, 0.0], atol=1e-15)


@pytest.mark.parametrize("fin, sign", [("r1", +1.0), ("r2", -1.0)])
@pytest.mark.parametrize("delta", [0.05, -0.12, 0.3])
def test_rudder_force_eq16_straight(model, fin, sign, delta):
    """A single rudder at straight flight, eq. (16) with beta = q = 0, and M = l x F with l of eq. (19).

    F_rz = -1/2 rho S_f C_x n S V (V sin d) cos d,  F_rx = same with sin d.
    """
    x = STATE.pack(u=V)
    dl = DEFLECTIONS.pack(**{f"delta_{fin}": delta})
    f = f_eval(model, x, dl, model.steady_memory(x, DEFLECTIONS.pack(), np.zeros(0)))
    n = hand_n_straight()
    k = 0.5 * RHO * S_F * hand_Cx() * n * S_SIM * V * (V * math.sin(delta))
    F = np.array([-k * math.sin(delta), 0.0, -k * math.cos(delta)])
    l = np.array([X_F, sign * (R_B + (1.0 - n / 2.0) * L_F), 0.0])
    M = np.cross(l, F)
    key = "1" if fin == "r1" else "2"
    np.testing.assert_allclose(f[f"F_rudder{key}"], F, rtol=EXACT, atol=1e-12)
    np.testing.assert_allclose(f[f"M_rudder{key}"], M, rtol=EXACT, atol=1e-12)
    # the other fins do nothing in straight flight
    np.testing.assert_allclose(f["F_fins"], F, rtol=EXACT, atol=1e-12)


@pytest.mark.parametrize("fin, sign", [("e3", +1.0), ("e4", -1.0)])
@pytest.mark.parametrize("delta", [0.05, -0.12, 0.3])
def test_elevator_force_eq16_straight(model, fin, sign, delta):
    """A single elevator: F_ey = +1/2 rho S_f C_x n S V (V sin d) cos d, F_ex = -(...) sin d."""
    x = STATE.pack(u=V)
    dl = DEFLECTIONS.pack(**{f"delta_{fin}": delta})
    f = f_eval(model, x, dl, model.steady_memory(x, DEFLECTIONS.pack(), np.zeros(0)))
    n = hand_n_straight()
    k = 0.5 * RHO * S_F * hand_Cx() * n * S_SIM * V * (V * math.sin(delta))
    F = np.array([-k * math.sin(delta), +k * math.cos(delta), 0.0])
    l = np.array([X_F, 0.0, sign * (R_B + (1.0 - n / 2.0) * L_F)])
    M = np.cross(l, F)
    key = "3" if fin == "e3" else "4"
    np.testing.assert_allclose(f[f"F_elevator{key}"], F, rtol=EXACT, atol=1e-12)
    np.testing.assert_allclose(f[f"M_elevator{key}"], M, rtol=EXACT, atol=1e-12)


def test_rudder_force_eq16_with_sideslip_and_yaw_rate(model):
    """Eq. (16) in full for a rudder: (V sin(d + beta) - x_f q cos d), V = |v_b|, beta = atan(w/u).

    With p = r = 0 the fin velocity of eq. (18) is (u, 0, w - x_f q) at the centroid, so
    |V_f| = sqrt(u^2 + (w - x_f q)^2). The efficiency comes from the model (it depends on the
    cavity offset, tested elsewhere); the rest is by hand.
    """
    u, w, q, d = V, 0.6, 0.2, 0.07
    x = STATE.pack(u=u, w=w, q=q)
    dl = DEFLECTIONS.pack(delta_r1=d)
    f = f_eval(model, x, dl)
    n = f["fin_efficiency"][0]
    Vb = math.hypot(u, w)
    beta = math.atan(w / u)
    Vf = math.hypot(u, w - X_F * q)
    inner = Vb * math.sin(d + beta) - X_F * q * math.cos(d)
    k = 0.5 * RHO * S_F * hand_Cx() * n * S_SIM * Vf * inner
    np.testing.assert_allclose(f["F_rudder1"], [-k * math.sin(d), 0.0, -k * math.cos(d)], rtol=EXACT, atol=1e-12)


# --- cavitator, eq. (22) -------------------------------------------------------
def test_cavitator_drag_straight(model):
    drag = 0.5 * RHO * S_N * hand_Cx() * V**2
    assert drag == pytest.approx(2697.74, abs=0.01)
    assert model.derived()["cavitator_drag_N"] == pytest.approx(drag, rel=EXACT)
    f = f_eval(model, STATE.pack(u=V))
    np.testing.assert_allclose(f["F_cavitator"], [-drag, 0.0, 0.0], rtol=EXACT, atol=1e-12)
    np.testing.assert_allclose(f["M_cavitator"], [0.0, 0.0, 0.0], atol=1e-12)


def test_thrust_straight_paper_mass_terms(model):
    """Assumption 1 with eq. (1)'s mdot*u term: T = drag - F_x(other) + mdot u = drag + mdot V."""
    drag = 0.5 * RHO * S_N * hand_Cx() * V**2
    assert model.derived()["thrust_straight_N"] == pytest.approx(drag + MDOT * V, rel=EXACT)


@pytest.mark.parametrize("dpsi", [0.02, -0.08, 0.2])
def test_cavitator_lateral_force_eq22_delta_psi(model, dpsi):
    """Eq. (22) at straight flight: beta_c (flow vs disk normal) = delta_psi,
    n_c = R_y(delta_psi) [1,0,0] = (cos, 0, -sin), F = -1/2 rho S_n C_x V^2 cos(beta_c) n_c,
    M = r_c x F (23)."""
    x = STATE.pack(u=V)
    f = f_eval(model, x, DEFLECTIONS.pack(delta_psi=dpsi), model.steady_memory(x, DEFLECTIONS.pack(), np.zeros(0)))
    K = 0.5 * RHO * S_N * hand_Cx() * V**2 * math.cos(dpsi)
    F = -K * np.array([math.cos(dpsi), 0.0, -math.sin(dpsi)])
    M = np.cross([X_C, 0.0, 0.0], F)
    np.testing.assert_allclose(f["F_cavitator"], F, rtol=EXACT, atol=1e-12)
    np.testing.assert_allclose(f["M_cavitator"], M, rtol=EXACT, atol=1e-12)
    # magnitude of the lateral component, as a physicist writes it: 1/2 rho S_n C_x V^2 sin(2 d)/2
    assert abs(f["F_cavitator"][2]) == pytest.approx(0.25 * RHO * S_N * hand_Cx() * V**2 * abs(math.sin(2 * dpsi)), rel=EXACT)


@pytest.mark.parametrize("dth", [0.03, -0.1])
def test_cavitator_force_eq22_delta_theta(model, dth):
    """n_c = R_z(delta_theta) [1,0,0] = (cos, sin, 0)."""
    x = STATE.pack(u=V)
    f = f_eval(model, x, DEFLECTIONS.pack(delta_theta=dth), model.steady_memory(x, DEFLECTIONS.pack(), np.zeros(0)))
    K = 0.5 * RHO * S_N * hand_Cx() * V**2 * math.cos(dth)
    F = -K * np.array([math.cos(dth), math.sin(dth), 0.0])
    np.testing.assert_allclose(f["F_cavitator"], F, rtol=EXACT, atol=1e-12)
    np.testing.assert_allclose(f["M_cavitator"], np.cross([X_C, 0.0, 0.0], F), rtol=EXACT, atol=1e-12)


# --- planing, eqs. (8), (9), (13) -----------------------------------------------
def shifted_memory(model, axis, offset):
    """Straight-flight steady memory with the recorded cavitator position moved by -offset
    along earth axis ``axis`` ("y" or "z"): the transom sits ``offset`` from the section centre
    on the + side of that axis."""
    x = STATE.pack(u=V)
    mem = np.array(model.steady_memory(x, DEFLECTIONS.pack(), np.zeros(0)), dtype=float).ravel()
    mem[MEMORY.index(f"{axis}c_E")] -= offset
    return x, mem


def hand_planing(h, alpha):
    """Eq. (13), magnitude, with V_t = V (straight flight, omega = 0)."""
    gap = hand_R(L_B) - R_B
    return (
        RHO * math.pi * V**2 * R_B**2 * math.sin(alpha) * math.cos(alpha)
        * (1.0 - (gap / (h + gap)) ** 2)
        * (R_B + h) / (R_B + 2.0 * h)
    )


@pytest.mark.parametrize("axis", ["z", "y"])
@pytest.mark.parametrize("h", [1e-4, 1e-3, 4e-3, 1.2e-2])
def test_planing_magnitude_eq13(model, axis, h):
    gap = hand_R(L_B) - R_B
    x, mem = shifted_memory(model, axis, gap + h)
    f = f_eval(model, x, memory=mem)
    assert f["h_p"][0] == pytest.approx(h, rel=1e-9, abs=1e-15)  # eq. (8): offset - (R_cp - R_b)
    alpha = f["alpha_p"][0]
    assert f["planing_magnitude"][0] == pytest.approx(hand_planing(h, alpha), rel=EXACT)
    # at zero attitude the force is perpendicular to the body axis, so |F_planing| = eq. (13)
    assert np.linalg.norm(f["F_planing"]) == pytest.approx(hand_planing(h, alpha), rel=EXACT)


def test_planing_angle_is_the_wall_slope_for_an_aligned_body(model):
    """Eq. (9) for a body parallel to the section axis: alpha_p = R_dot_c/V = -dR/dx at x = L_b.

    The package uses atan(-R'), the paper -R' itself; they differ by (R')^2/3 ~ 0.17 % here,
    so atan(-R') is checked to 1e-9 and the paper's form to 0.5 %.
    """
    gap = hand_R(L_B) - R_B
    x, mem = shifted_memory(model, "z", gap + 2e-3)
    alpha = f_eval(model, x, memory=mem)["alpha_p"][0]
    slope = hand_dRdx(L_B)
    assert slope < 0.0  # closing half
    assert alpha == pytest.approx(math.atan(-slope), rel=EXACT)
    assert alpha == pytest.approx(-slope, rel=5e-3)


# --- eq. (7), axis shift in the horizontal plane -------------------------------
def printed_eq7(q, beta_c, x):
    """Eq. (7) as printed (q != 0); term 1 via expm1/log1p, which is the same number without
    the cancellation of sqrt(1 - a^2) - 1 for small a."""
    return (
        V / q * math.expm1(0.5 * math.log1p(-((q * x / V) ** 2)))
        + (1.0 + SIGMA) / 3.0 * q * x**2 / V
        + R_N * C_X0 * (1.0 + SIGMA) * (0.23 - 0.5 * SIGMA + x / hand_Lc()) * math.sin(2.0 * beta_c)
    )


@pytest.mark.parametrize("q", [0.05, -0.05, 0.35, -0.7, 2.0])
@pytest.mark.parametrize("beta_c", [0.0, 0.01, -0.03])
@pytest.mark.parametrize("x", [0.6, 1.35, 1.8])
def test_axis_shift_paper_equals_printed_eq7(model, q, beta_c, x):
    got = float(cav.axis_shift_paper(q, beta_c, x, model.params))
    assert got == pytest.approx(printed_eq7(q, beta_c, x), rel=1e-10, abs=1e-16)


@pytest.mark.parametrize("q", [1e-3, -0.2, 0.5, 3.0])
@pytest.mark.parametrize("x", [1.35, 1.8])
def test_arc_term_smooth_form_equals_printed(q, x):
    got = float(cav.arc_offset(q, x, V))
    # the printed form evaluated without cancellation: sqrt(1 - a^2) - 1 = expm1(log1p(-a^2)/2)
    printed = V / q * math.expm1(0.5 * math.log1p(-((q * x / V) ** 2)))
    assert got == pytest.approx(printed, rel=1e-12)
    if abs(q) >= 0.1:  # literally as printed, where cancellation costs < 1e-9 relative
        assert got == pytest.approx(V / q * (math.sqrt(1.0 - (q * x / V) ** 2) - 1.0), rel=1e-8)
    # term 1 lies on the side of the turn centre: opposite in sign to q
    assert got * q < 0.0


@pytest.mark.parametrize("x", [1.35, 1.8])
def test_eq7_continuous_and_smooth_at_q_zero(model, x):
    """At q = 0 eq. (7) is term 3 alone; near q = 0 it is linear in q with slope
    x^2/V ((1 + sigma)/3 - 1/2) (the limit of term 1 is -q x^2/(2V))."""
    p = model.params
    beta = 0.02
    term3 = R_N * C_X0 * (1.0 + SIGMA) * (0.23 - 0.5 * SIGMA + x / hand_Lc()) * math.sin(2.0 * beta)
    assert float(cav.arc_offset(0.0, x, V)) == 0.0
    at0 = float(cav.axis_shift_paper(0.0, beta, x, p))
    assert math.isfinite(at0)
    assert at0 == pytest.approx(term3, rel=EXACT)
    slope = x**2 / V * ((1.0 + SIGMA) / 3.0 - 0.5)
    for q in (1e-9, -1e-9, 1e-5, -1e-5):
        val = float(cav.axis_shift_paper(q, beta, x, p))
        # the next term of term 1 is -q^3 x^4/(8 V^3): relative 1e-12 at q = 1e-5
        assert val - term3 == pytest.approx(slope * q, rel=1e-6, abs=1e-18)


# --- steady memory in a level turn: geometry of a circle ------------------------
def test_steady_memory_level_turn_is_the_circle(model):
    """Level turn, w = 0, yaw rate q, CG at the origin, psi = 0 now. By hand: psi(s) = q s, the CG
    velocity is R_y(psi)(u,0,0) = u (cos psi, 0, -sin psi), so tau ago the CG was at
    (-u sin(q tau)/q, 0, -u (1 - cos(q tau))/q) and heading -q tau; the cavitator sat x_c ahead of it.
    The recorded velocity direction is R_y(-q tau) (u, 0, -q x_c)/|.|."""
    q = math.radians(20.0)
    tau = L_B / V
    x = STATE.pack(u=V, q=q)
    mem = np.array(model.steady_memory(x, DEFLECTIONS.pack(), np.zeros(0)), dtype=float).ravel()
    a = -q * tau
    cg = np.array([-V * math.sin(q * tau) / q, 0.0, -V * (1.0 - math.cos(q * tau)) / q])
    Ry = np.array([[math.cos(a), 0, math.sin(a)], [0, 1, 0], [-math.sin(a), 0, math.cos(a)]])
    c = cg + Ry @ np.array([X_C, 0.0, 0.0])
    e_b = np.array([V, 0.0, -q * X_C])
    e = Ry @ (e_b / np.linalg.norm(e_b))
    np.testing.assert_allclose(mem[0:3], c, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(mem[3:6], e, rtol=1e-9, atol=1e-12)


# --- friction, eqs. (20)-(21), as the package documents it ---------------------------
@pytest.mark.parametrize("h", [1e-3, 5e-3, 1.2e-2])
def test_friction_eq20_21_by_hand(model, h):
    """Eq. (20) with the first term of eq. (21) and l_p = h_p cot(alpha_p) (physics/friction.py
    documents both deviations: the printed u_s term is unbounded as h_p -> 0, and a line meeting
    a wall at alpha has wetted length h cot(alpha), not h tan(alpha)). For these h the wetted length
    is below the 2/3 L_b cap and Re above the 1e5 floor, so neither regularisation acts."""
    gap = hand_R(L_B) - R_B
    x, mem = shifted_memory(model, "z", gap + h)
    f = f_eval(model, x, memory=mem)
    alpha = f["alpha_p"][0]
    u_c = math.sqrt(h / gap)
    cot = 1.0 / math.tan(alpha)
    S_w = 4.0 * hand_R(L_B) * gap * cot * ((1.0 + u_c**2) * math.atan(u_c) - u_c)
    l_p = h * cot
    assert l_p < 2.0 / 3.0 * L_B
    Re = V * l_p / 1e-6
    assert Re > 1e5
    C_d = 0.075 / (math.log10(Re) - 2.0) ** 2
    F_f = 0.5 * RHO * V**2 * math.cos(alpha) ** 2 * S_w * C_d
    np.testing.assert_allclose(f["F_friction"], [-F_f, 0.0, 0.0], rtol=1e-9)


def test_transom_clearance_in_a_level_turn_by_hand(model):
    """Level turn at q = 20 deg/s, w = 0, steady memory. In the turn every body station moves on a
    circle about the centre (radius R0 = V/q at the CG); the cavitator's trail has radius
    sqrt(R0^2 + x_c^2), the transom sqrt(R0^2 + x_p^2), so the transom sits (x_c^2 - x_p^2) q/(2V)
    inside the trail. The sections drift outwards by (1+sigma)/3 L_b^2 q/V (term 2 of eq. 7) and
    are deflected by the disk, 2 c3(L_b) q x_c/V outwards (term 3, opposite to the disk's lift).
    All three put the transom on the centre side: offset = sum; clearance = R_cp - R_b - offset.
    Small-angle errors are O(beta^2) ~ 3e-5: tolerance 0.1 % of the offset."""
    q = math.radians(20.0)
    f = f_eval(model, STATE.pack(u=V, q=q))
    c3 = R_N * C_X0 * (1.0 + SIGMA) * (0.23 - 0.5 * SIGMA + L_B / hand_Lc())
    offset = (X_C**2 - X_P**2) * q / (2 * V) + (1 + SIGMA) / 3 * L_B**2 * q / V + 2 * c3 * q * X_C / V
    gap = hand_R(L_B) - R_B
    assert gap - f["transom_clearance"][0] == pytest.approx(offset, rel=1e-3)


def test_planing_angle_in_straight_sway_eq9(model):
    """Eq. (9) in steady straight sway above the onset: psi(t+tau) = psi(t), psi_ctau = psi - beta_c
    (eq. 11, q = 0: beta_c = atan(w/u)), so alpha_p = beta_c + R_dot_c/V. The body axis is turned
    by beta_c from the section axis, tail outwards, so the angle adds to the wall slope.
    (Wall term as atan(-R'), see test_planing_angle_is_the_wall_slope_for_an_aligned_body.)"""
    w = 1.8
    f = f_eval(model, STATE.pack(u=V, w=w))
    assert f["h_p"][0] > 0.0
    expected = math.atan(w / V) + math.atan(-hand_dRdx(L_B))
    assert f["alpha_p"][0] == pytest.approx(expected, rel=1e-9)
