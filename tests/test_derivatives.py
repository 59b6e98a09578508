"""Derivatives of the assembled model: exact where smooth, finite at every switch.

* The CasADi Jacobians of ``dynamics`` (w.r.t. state, deflections and memory)
  agree with central finite differences at seeded-random points away from the
  switches, with and without planing.
* Value, Jacobian and Hessian stay finite (no NaN, no inf) at the switches
  themselves: q = 0, p = q = r = 0, planing onset, alpha_p <= 0, clipped fin
  efficiencies, zero deflections, d_perp = 0.
* The planing force and the friction are continuous through the onset.
"""

from __future__ import annotations

import math

import casadi as ca
import numpy as np
import pytest

from supercav_casadi.layout import DEFLECTIONS, DISTURBANCE, MEMORY, STATE
from supercav_casadi.model import VehicleModel
from supercav_casadi.physics.cavity import cavity_slope
from supercav_casadi.physics.planing import planing_clearance
from helpers import rot_np

SEED = 20230845
N_POINTS = 24  # per family (planing / no planing)
REL_TOL = 1e-6
SWITCH_MARGIN_M = 1e-4  # distance from planing onset [m]
SWITCH_MARGIN_EFF = 1e-4  # distance of a fin efficiency from 0 or 1 [-]
FD_STEP = 1e-6  # absolute central-difference step (states, deflections, memory)

I_XE = STATE.slice("x_E", "z_E")
I_UVW = STATE.slice("u", "w")
I_PQR = STATE.slice("p", "r")


# --------------------------------------------------------------------------- helpers


def body_rotation(x):
    S = STATE.unpack(x)
    return rot_np(S["phi"], S["psi"], S["theta"])


def transom_position(x, params):
    return np.asarray(x[I_XE]) + body_rotation(x) @ np.array([params.x_p, 0.0, 0.0])


def unit_perp(e, rng):
    """A random unit vector perpendicular to e."""
    a = rng.normal(size=3)
    a -= a.dot(e) * e
    return a / np.linalg.norm(a)


def memory_at_offset(x, memory, radius, params, n_dir):
    """Memory whose recorded position is moved so that |d_perp| = radius along n_dir.

    Keeps the recorded axis e and shift s; n_dir must be a unit vector perpendicular to e.
    """
    mem = np.array(memory, dtype=float).ravel()
    e, s = mem[3:6], mem[6:9]
    P_t = transom_position(x, params)
    d = P_t - (mem[0:3] + s)
    along = d.dot(e)
    mem[0:3] = P_t - s - along * e - radius * n_dir
    return mem


def dm(a):
    return np.array(a, dtype=float)


@pytest.fixture(scope="module")
def model():
    return VehicleModel.from_file()


@pytest.fixture(scope="module")
def sym(model):
    """Symbolic inputs, xdot and its Jacobians/Hessian (built once)."""
    x = STATE.sym()
    d = DEFLECTIONS.sym()
    mem = MEMORY.sym()
    t = ca.SX.sym("t")
    dist = DISTURBANCE.sym()
    xdot = model.dynamics(x, d, mem, t, dist, np.zeros(0))
    J = ca.Function(
        "J",
        [x, d, mem, t, dist],
        [xdot, ca.jacobian(xdot, x), ca.jacobian(xdot, d), ca.jacobian(xdot, mem)],
    )
    z = ca.vertcat(x, d, mem)
    H, _ = ca.hessian(ca.sumsqr(xdot), z)
    all_f = ca.Function("all", [x, d, mem, t, dist], [xdot, ca.jacobian(xdot, z), H])

    # the trim use: memory = steady_memory(x, delta)
    xdot_s = model.dynamics(x, d, model.steady_memory(x, d, np.zeros(0)), t, dist, np.zeros(0))
    zs = ca.vertcat(x, d)
    Hs, _ = ca.hessian(ca.sumsqr(xdot_s), zs)
    steady_f = ca.Function("steady_all", [x, d, t, dist], [xdot_s, ca.jacobian(xdot_s, zs), Hs])

    rec = model.steady_memory(x, d, np.zeros(0))
    Hr, _ = ca.hessian(ca.sumsqr(rec), zs)
    rec_f = ca.Function("rec_all", [x, d], [rec, ca.jacobian(rec, zs), Hr])
    return {"J": J, "all": all_f, "steady": steady_f, "rec": rec_f}


def guards_ok(model, x, d, mem, t):
    """True if (x, d, mem) is away from every switch of the model."""
    p = model.params
    f = model.forces(x=x, delta=d, memory=mem, t=t)
    clear = float(f["transom_clearance"])
    if abs(clear) < SWITCH_MARGIN_M:
        return False
    eff = dm(f["fin_efficiency"]).ravel()
    if np.any(np.abs(eff) < SWITCH_MARGIN_EFF) or np.any(np.abs(eff - 1.0) < SWITCH_MARGIN_EFF):
        return False
    # secondary switches: only meaningful while planing
    h_p, alpha_p = float(f["h_p"]), float(f["alpha_p"])
    if h_p > 0.0:
        if alpha_p < 1e-3:
            return False
        l_p = h_p / math.tan(alpha_p)
        if abs(l_p / (2.0 / 3.0 * p.L_b) - 1.0) < 1e-3:  # cap of the wetted length
            return False
        om = dm(x[I_PQR])
        V_t = np.linalg.norm(dm(x[I_UVW]) + np.cross(om, [p.x_p, 0, 0]))
        if abs(V_t * min(l_p, 2.0 / 3.0 * p.L_b) / p.nu_k / 1e5 - 1.0) < 1e-3:  # Re floor
            return False
    return True


def random_point(rng, model, planing):
    """One seeded-random (x, delta, memory, t, dist) with or without planing."""
    p = model.params
    lim = np.array(p.deflection_limits)
    for _ in range(1000):
        x = STATE.pack(
            x_E=rng.uniform(-50, 50),
            y_E=rng.uniform(-20, 20),
            z_E=rng.uniform(-50, 50),
            phi=rng.uniform(-0.6, 0.6),
            psi=rng.uniform(-math.pi, math.pi),
            theta=rng.uniform(-0.5, 0.5),
            u=rng.uniform(70.0, 80.0),
            v=rng.uniform(-1.2, 1.2),
            w=rng.uniform(-1.2, 1.2),
            p=rng.uniform(-1.0, 1.0),
            q=rng.uniform(-0.6, 0.6),
            r=rng.uniform(-0.6, 0.6),
        )
        d = rng.uniform(-0.8, 0.8, size=6) * lim
        t = rng.uniform(0.0, 20.0)
        dist = rng.uniform(-3.0, 3.0, size=DISTURBANCE.size)
        mem = dm(model.steady_memory(x, d, np.zeros(0))).ravel()
        if planing:
            # move the recorded section so the transom sits 1..8 mm outside the cavity
            n_dir = unit_perp(mem[3:6], rng)
            mem = memory_at_offset(x, mem, planing_clearance(p) + rng.uniform(1e-3, 8e-3), p, n_dir)
        f = model.forces(x=x, delta=d, memory=mem, t=t)
        if planing and not float(f["h_p"]) > 0.0:
            continue
        if not planing and float(f["h_p"]) != 0.0:
            continue
        if guards_ok(model, x, d, mem, t):
            return x, d, mem, t, dist
    raise AssertionError("no random point away from the switches in 1000 draws")


def fd_jacobian(fun, args, k, step):
    """Central-difference Jacobian of fun w.r.t. argument k."""
    base = [np.array(a, dtype=float) for a in args]
    n = base[k].size
    cols = []
    for i in range(n):
        hi = [a.copy() for a in base]
        lo = [a.copy() for a in base]
        hi[k][i] += step
        lo[k][i] -= step
        cols.append((dm(fun(*hi)).ravel() - dm(fun(*lo)).ravel()) / (2.0 * step))
    return np.column_stack(cols)


def rel_err(A, A_fd):
    return np.max(np.abs(A - A_fd)) / max(1.0, np.max(np.abs(A)))


def all_finite(*arrays):
    return all(np.all(np.isfinite(dm(a))) for a in arrays)


# --------------------------------------------------------------------------- Jacobians vs FD
@pytest.mark.parametrize("planing", [False, True], ids=["no_planing", "planing"])
def test_jacobians_match_finite_differences(model, sym, planing):
    rng = np.random.default_rng(SEED + int(planing))
    worst = {"x": 0.0, "delta": 0.0, "memory": 0.0}
    n_planing_force = 0
    for _ in range(N_POINTS):
        x, d, mem, t, dist = random_point(rng, model, planing)
        f = model.forces(x=x, delta=d, memory=mem, t=t)
        n_planing_force += float(f["planing_magnitude"]) > 0.0
        _, Ax, Ad, Am = (dm(a) for a in sym["J"](x, d, mem, t, dist))
        args = (x, d, mem, t, dist, np.zeros(0))
        for k, name, A in ((0, "x", Ax), (1, "delta", Ad), (2, "memory", Am)):
            A_fd = fd_jacobian(model.dynamics, args, k, FD_STEP)
            err = rel_err(A, A_fd)
            worst[name] = max(worst[name], err)
            assert err <= REL_TOL, (
                f"d xdot / d {name}: rel. error {err:.2e} at x={x.tolist()}, delta={d.tolist()}, "
                f"memory={mem.tolist()}"
            )
    if planing:
        # the family must actually exercise the planing force (not just h_p > 0)
        assert n_planing_force == N_POINTS
    print(f"worst relative errors ({'planing' if planing else 'no planing'}): {worst}")


def test_planing_points_have_stiff_position_jacobian(model, sym):
    """Sanity check of the planing family: the transom offset drives w_dot strongly.

    Guards against a planing family that silently stays inside the cavity.
    """
    rng = np.random.default_rng(SEED + 7)
    x, d, mem, t, dist = random_point(rng, model, planing=True)
    _, Ax, _, _ = (dm(a) for a in sym["J"](x, d, mem, t, dist))
    x0, d0, m0, _, _ = random_point(rng, model, planing=False)
    _, Ax0, _, _ = (dm(a) for a in sym["J"](x0, d0, m0, t, dist))
    iv = STATE.slice("v", "w")
    # d(v_dot, w_dot)/d(x_E, y_E, z_E): zero without planing, O(100..10^4) 1/s^2 with it
    assert np.max(np.abs(Ax0[iv, I_XE])) == 0.0
    assert np.max(np.abs(Ax[iv, I_XE])) > 10.0


# --------------------------------------------------------------------------- switches
def _bisect(fun, lo, hi, max_iter=200):
    """Bisection to adjacent floats on the sign change of fun (fun(lo) > 0 >= fun(hi))."""
    flo, fhi = fun(lo), fun(hi)
    assert flo > 0.0 >= fhi
    for _ in range(max_iter):
        mid = 0.5 * (lo + hi)
        if mid in (lo, hi):
            break
        if fun(mid) > 0.0:
            lo = mid
        else:
            hi = mid
    return lo, hi


def _switch_points(model):
    """Named (x, delta, memory) triples sitting exactly on the switches."""
    p = model.params
    V = p.V
    gap = planing_clearance(p)
    d_gen = np.array([0.05, -0.03, 0.1, -0.08, 0.06, 0.02])
    d0 = DEFLECTIONS.pack()
    pts = {}

    def steady(x, d):
        return dm(model.steady_memory(x, d, np.zeros(0))).ravel()

    x = STATE.pack(x_E=3.0, z_E=-2.0, psi=0.3, theta=0.1, phi=0.2, u=V, v=0.2, w=0.4, p=0.3, q=0.0, r=0.1)
    pts["q_zero"] = (x, d_gen, steady(x, d_gen))
    x = STATE.pack(x_E=3.0, psi=0.3, theta=0.1, u=V, v=0.2, w=0.4)
    pts["pqr_zero"] = (x, d_gen, steady(x, d_gen))
    x = STATE.pack(x_E=3.0, psi=0.3, theta=0.1, u=V, w=0.4, p=0.2, q=0.1, r=-0.1)
    pts["deflections_zero"] = (x, d0, steady(x, d0))
    x = STATE.pack(u=V)
    pts["straight_all_zero"] = (x, d0, steady(x, d0))

    # transom exactly at planing onset: bisection on the sway of a steady straight flight
    def clear_w(w):
        xx = STATE.pack(psi=0.2, u=V, w=w, q=0.0)
        return float(model.forces(x=xx, delta=d0, memory=steady(xx, d0), t=0.0)["transom_clearance"])

    lo, hi = _bisect(clear_w, 0.0, 3.0)
    for tag, w in (("onset_inside", lo), ("onset_outside", hi)):
        xx = STATE.pack(psi=0.2, u=V, w=w)
        pts[tag] = (xx, d0, steady(xx, d0))

    # h_p = 0 with alpha_p < 0, and alpha_p = 0 while planing: the recorded axis tilted
    # against the body axis (by gamma) in the plane of the offset
    x = STATE.pack(x_E=1.0, psi=0.4, theta=0.05, u=V, w=0.3, q=0.05)
    R = body_rotation(x)
    X_b = R[:, 0]
    n0 = unit_perp(X_b, np.random.default_rng(3))
    wall = math.atan(-cavity_slope(p.L_b, p))
    for tag, gamma, radius in (
        ("alpha_negative_h_zero", wall + 0.03, gap - 1e-6),
        ("alpha_negative_at_onset", wall + 0.03, gap),
        ("alpha_negative_planing", wall + 0.03, gap + 3e-3),
        ("alpha_zero_planing", wall, gap + 3e-3),
    ):
        e = math.cos(gamma) * X_b - math.sin(gamma) * n0
        n = math.cos(gamma) * n0 + math.sin(gamma) * X_b
        mem = steady(x, d0)
        mem[3:6] = e
        mem = memory_at_offset(x, mem, radius, p, n)
        pts[tag] = (x, d0, mem)

    # fin efficiencies exactly at the clip (bisection on sway), and deep in it
    def eff_w(w, i, target):
        xx = STATE.pack(u=V, w=w)
        eff = dm(model.forces(x=xx, delta=d0, memory=steady(xx, d0), t=0.0)["fin_efficiency"]).ravel()
        return target - eff[i] if target == 1.0 else eff[i] - target

    for tag, i, target in (("fin_e3_at_1", 2, 1.0), ("fin_e4_at_0", 3, 0.0)):
        lo, hi = _bisect(lambda w: eff_w(w, i, target), 0.0, 10.0)
        for side, w in (("below", lo), ("at", hi)):
            xx = STATE.pack(u=V, w=w)
            pts[f"{tag}_{side}"] = (xx, d0, steady(xx, d0))
    x = STATE.pack(u=V, w=6.0, v=-4.0)
    pts["fins_deeply_clipped"] = (x, d0, steady(x, d0))

    # memory record at the transom position itself: d_perp = 0
    x = STATE.pack(x_E=2.0, psi=-0.3, theta=0.2, phi=0.1, u=V, v=0.3, w=-0.5, p=0.2, q=0.1, r=0.05)
    mem = steady(x, d_gen)
    mem[0:3] = transom_position(x, p) - mem[6:9]
    pts["d_perp_zero"] = (x, d_gen, mem)
    return pts


SWITCH_NAMES = [
    "q_zero",
    "pqr_zero",
    "deflections_zero",
    "straight_all_zero",
    "onset_inside",
    "onset_outside",
    "alpha_negative_h_zero",
    "alpha_negative_at_onset",
    "alpha_negative_planing",
    "alpha_zero_planing",
    "fin_e3_at_1_below",
    "fin_e3_at_1_at",
    "fin_e4_at_0_below",
    "fin_e4_at_0_at",
    "fins_deeply_clipped",
    "d_perp_zero",
]


@pytest.fixture(scope="module")
def switch_points(model):
    return _switch_points(model)


def test_switch_points_sit_on_their_switches(model, switch_points):
    """The constructed points really are on the switches (else the finiteness test is empty)."""
    p = model.params

    def F(name):
        x, d, mem = switch_points[name]
        return model.forces(x=x, delta=d, memory=mem, t=0.0)

    def raw_alpha(name):
        # forces() reports alpha_p = 0 inside the cavity (eq. 9); the switch is on the raw angle
        from supercav_casadi.physics.frames import rotation_body_to_earth
        from supercav_casadi.physics.planing import transom_geometry

        x, _, mem = switch_points[name]
        S = STATE.unpack(x)
        R = rotation_body_to_earth(S["phi"], S["psi"], S["theta"])
        return float(transom_geometry(ca.DM(x[:3]), R, ca.DM(mem), model.params)["alpha_p"])

    assert STATE.unpack(switch_points["q_zero"][0])["q"] == 0.0
    assert not np.any(switch_points["pqr_zero"][0][I_PQR])
    assert not np.any(switch_points["deflections_zero"][1])
    c_in = float(F("onset_inside")["transom_clearance"])
    c_out = float(F("onset_outside")["transom_clearance"])
    assert 0.0 < c_in < 1e-15 and -1e-15 < c_out <= 0.0
    assert float(F("onset_outside")["h_p"]) < 1e-15
    assert raw_alpha("alpha_negative_h_zero") < 0.0
    assert float(F("alpha_negative_h_zero")["alpha_p"]) == 0.0
    assert float(F("alpha_negative_h_zero")["h_p"]) == 0.0
    assert raw_alpha("alpha_negative_at_onset") < 0.0
    assert abs(float(F("alpha_negative_at_onset")["transom_clearance"])) < 1e-15
    assert float(F("alpha_negative_planing")["alpha_p"]) < 0.0 < float(F("alpha_negative_planing")["h_p"])
    assert abs(float(F("alpha_zero_planing")["alpha_p"])) < 1e-12
    assert float(F("alpha_zero_planing")["h_p"]) > 0.0
    assert dm(F("fin_e3_at_1_at")["fin_efficiency"])[2, 0] == 1.0
    assert 1.0 - 1e-12 < dm(F("fin_e3_at_1_below")["fin_efficiency"])[2, 0] < 1.0
    assert dm(F("fin_e4_at_0_at")["fin_efficiency"])[3, 0] == 0.0
    assert 0.0 < dm(F("fin_e4_at_0_below")["fin_efficiency"])[3, 0] < 1e-12
    eff = dm(F("fins_deeply_clipped")["fin_efficiency"]).ravel()
    assert np.sum(eff == 0.0) >= 1 and np.sum(eff == 1.0) >= 1
    x, d, mem = switch_points["d_perp_zero"]
    dd = transom_position(x, p) - (mem[0:3] + mem[6:9])
    assert np.linalg.norm(dd - dd.dot(mem[3:6]) * mem[3:6]) < 1e-12
    # the transom is inside the cavity there: clearance = gap - 1e-9 regularisation
    assert abs(float(F("d_perp_zero")["transom_clearance"]) - planing_clearance(p)) < 2e-9


@pytest.mark.parametrize("name", SWITCH_NAMES)
def test_finite_at_switches(sym, switch_points, name):
    x, d, mem = switch_points[name]
    dist = DISTURBANCE.pack(D_v=0.1, D_w=-0.2, D_q=0.05)
    for t in (0.0, 5.0):
        val, jac, hess = sym["all"](x, d, mem, t, dist)
        assert all_finite(val, jac, hess), f"{name}: NaN/inf in dynamics value/Jacobian/Hessian"
        val, jac, hess = sym["steady"](x, d, t, dist)
        assert all_finite(val, jac, hess), f"{name}: NaN/inf with memory = steady_memory(x, delta)"
    rec, jac, hess = sym["rec"](x, d)
    assert all_finite(rec, jac, hess), f"{name}: NaN/inf in steady_memory"


def test_finite_at_screw_switch(model, sym):
    """|omega| tau exactly at the series/exact switch of the steady record (t2 = 1e-2)."""
    p = model.params
    om = np.array([0.3, -0.5, 0.4])
    om *= 0.1 / (np.linalg.norm(om) * p.tau)
    for scale in (1.0, np.nextafter(1.0, 0.0), np.nextafter(1.0, 2.0)):
        x = STATE.pack(u=p.V, w=0.3, p=om[0] * scale, q=om[1] * scale, r=om[2] * scale)
        d = DEFLECTIONS.pack(delta_psi=0.02)
        rec, jac, hess = sym["rec"](x, d)
        assert all_finite(rec, jac, hess)
        val, jac, hess = sym["steady"](x, d, 0.0, DISTURBANCE.pack())
        assert all_finite(val, jac, hess)


# --------------------------------------------------------------------------- continuity
def _onset_family(model, eps):
    """Points with the transom at |d_perp| = gap + eps, for several directions/states."""
    p = model.params
    gap = planing_clearance(p)
    rng = np.random.default_rng(SEED + 11)
    out = []
    for _ in range(6):
        x = STATE.pack(
            x_E=rng.uniform(-10, 10),
            psi=rng.uniform(-1, 1),
            theta=rng.uniform(-0.3, 0.3),
            phi=rng.uniform(-0.3, 0.3),
            u=p.V,
            v=rng.uniform(-0.5, 0.5),
            w=rng.uniform(-0.5, 0.5),
            q=rng.uniform(-0.3, 0.3),
            r=rng.uniform(-0.3, 0.3),
        )
        d = DEFLECTIONS.pack()
        mem = dm(model.steady_memory(x, d, np.zeros(0))).ravel()
        n_dir = unit_perp(mem[3:6], rng)
        out.append((x, d, mem, n_dir))
    return [(x, d, memory_at_offset(x, mem, gap + eps, p, n_dir)) for x, d, mem, n_dir in out]


def test_planing_and_friction_continuous_through_onset(model):
    p = model.params
    inside = _onset_family(model, -1e-9)
    outside = _onset_family(model, +1e-9)
    deeper = _onset_family(model, +1e-3)
    for (x, d, m_in), (_, _, m_out), (_, _, m_deep) in zip(inside, outside, deeper):
        f_in = model.forces(x=x, delta=d, memory=m_in, t=0.0)
        f_out = model.forces(x=x, delta=d, memory=m_out, t=0.0)
        f_deep = model.forces(x=x, delta=d, memory=m_deep, t=0.0)
        assert float(f_in["transom_clearance"]) > 0.0 > float(f_out["transom_clearance"])
        assert float(f_in["planing_magnitude"]) == 0.0
        # (not exactly 0: u = sqrt(h/gap + 1e-30) leaves ~1e-42 N)
        assert abs(float(f_in["F_friction"][0])) < 1e-30
        # 1 mm of immersion gives a large force: continuity is not trivial here
        F_deep = float(f_deep["planing_magnitude"])
        assert F_deep > 10.0
        # F_p ~ h_p linearly near contact: 1e-9 m gives ~1e-6 of the 1 mm force
        assert float(f_out["planing_magnitude"]) <= 1e-5 * F_deep
        assert np.max(np.abs(dm(f_out["F_planing"]))) <= 1e-5 * F_deep
        assert np.max(np.abs(dm(f_out["M_planing"]))) <= 1e-5 * F_deep
        # friction ~ h_p^(3/2)
        assert abs(float(f_out["F_friction"][0])) <= 1e-8 * max(1.0, abs(float(f_deep["F_friction"][0])))
        assert float(f_deep["F_friction"][0]) < 0.0
        # and the whole right-hand side jumps by no more than its slope allows
        dist = DISTURBANCE.pack()
        jump = dm(model.dynamics(x, d, m_out, 0.0, dist, np.zeros(0))) - dm(model.dynamics(x, d, m_in, 0.0, dist, np.zeros(0)))
        assert np.max(np.abs(jump)) < 1e-3


def test_friction_continuous_at_series_switch(model):
    """friction.py switches from series to exact at u = sqrt(h/gap) = 1e-2."""
    p = model.params
    gap = planing_clearance(p)
    (x, d, _m), = _onset_family(model, 0.0)[:1]
    mem0 = dm(model.steady_memory(x, d, np.zeros(0))).ravel()
    n_dir = unit_perp(mem0[3:6], np.random.default_rng(5))
    h_switch = 1e-4 * gap
    vals = []
    for h in (h_switch * (1 - 1e-9), h_switch * (1 + 1e-9)):
        mem = memory_at_offset(x, mem0, gap + h, p, n_dir)
        vals.append(float(model.forces(x=x, delta=d, memory=mem, t=0.0)["F_friction"][0]))
    assert vals[0] < 0.0 and vals[1] < 0.0
    assert abs(vals[1] - vals[0]) <= 1e-6 * abs(vals[0])
