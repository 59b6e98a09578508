"""Tests of the steady level-turn trim and the maximum yaw rate (paper Section 4.1).

A level turn at yaw rate q = Omega with u = V, v = w = 0, p = r = 0 and zero
attitude angles. Rigid-body balance in the body frame (omega = (0, q, 0),
velocity (u, 0, 0), omega x V = (0, 0, -u q)):

* vertical:    F_y(cavitator + fins) - m g = 0   (gravity along -Y_E = -Y_b),
* lateral:     F_z(cavitator + fins) = -m u q    (the centripetal force),

with no planing (the transom inside the cavity) and hence no planing force.
The paper reports that steady turns hold below 40 deg/s and the allocation has
no solution above 42 deg/s; with this project's assumed deflection limits
(15 deg cavitator, 25 deg fins) the maximum is computed, not assumed, here.
"""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from supercav_casadi.allocation.trim import TurnTrim, max_yaw_rate
from supercav_casadi.cli import main
from supercav_casadi.layout import DEFLECTIONS, STATE

I_PSI, I_THETA, I_R1, I_R2, I_E3, I_E4 = range(6)


@pytest.fixture(scope="module")
def trim(model):
    return TurnTrim(model)


@pytest.fixture(scope="module")
def max_res(trim):
    return trim.solve_max()


@pytest.fixture(scope="module")
def max_deg(max_res):
    return math.degrees(max_res.yaw_rate)


def actuator_forces(model, Omega, delta):
    """(F_cavitator + F_fins) in the body frame [N], from model.forces at the turn state."""
    x = STATE.pack(u=model.params.V, q=Omega)
    mem = model.steady_memory(x, delta, np.zeros(0))
    f = model.forces(x=x, delta=delta, memory=mem, t=0.0)
    F = np.array(f["F_cavitator"] + f["F_fins"]).ravel()
    return F, f


# --- straight and level --------------------------------------------------------
def test_trim_at_zero_yaw_rate(model, trim):
    r = trim.solve(0.0)
    assert r.feasible, r.status
    d = r.delta
    assert abs(d[I_R1]) <= 1e-9 and abs(d[I_R2]) <= 1e-9
    assert abs(d[I_E3] - d[I_E4]) <= 1e-9
    assert abs(d[I_PSI]) <= 1e-9
    assert not r.planing and r.transom_clearance > 0.0
    # the vertical force balance supports the weight
    p = model.params
    F, f = actuator_forces(model, 0.0, d)
    m = p.m0  # t = 0
    assert float(f["mass"]) == pytest.approx(m, rel=1e-12)
    assert F[1] == pytest.approx(m * p.g, rel=1e-6)
    assert abs(F[2]) <= 1e-9 * m * p.g
    np.testing.assert_array_equal(np.array(f["F_planing"]).ravel(), 0.0)
    # lift comes from the fins and the cavitator pitch: elevators produce the
    # upward force, so they are deflected (not zero)
    assert abs(d[I_E3]) > 1e-3


# --- turns up to the maximum ---------------------------------------------------
@pytest.fixture(scope="module")
def turn_series(trim, max_deg):
    rates = [float(v) for v in np.arange(5.0, max_deg, 5.0)]
    rates.append(max_deg - 0.05)
    assert rates == sorted(rates) and len(rates) >= 7
    return rates, [trim.solve(math.radians(w)) for w in rates]


def test_turns_below_max_are_feasible(model, trim, turn_series):
    rates, results = turn_series
    M_scale = 0.5 * model.params.rho * model.params.S_n * model.params.C_x0 * (1 + model.params.sigma) \
        * model.params.V**2 * model.params.L_b
    for w, r in zip(rates, results):
        assert r.feasible, (w, r.status)
        assert r.max_equation_residual <= 1e-8, w
        assert not r.planing and r.transom_clearance > 0.0, w
        assert abs(r.roll_moment) <= 1e-8 * M_scale, (w, r.roll_moment)
        assert np.all(np.abs(r.delta) <= trim.ubx), w
        assert r.yaw_rate == pytest.approx(math.radians(w), rel=1e-15)
        # accelerations recomputed from the dynamics
        x = STATE.pack(u=model.params.V, q=math.radians(w))
        xdot = np.array(model.dynamics(x, r.delta, model.steady_memory(x, r.delta, np.zeros(0)), 0.0, np.zeros(5), np.zeros(0))).ravel()
        acc = xdot[[STATE.index(k) for k in ("v", "w", "p", "q", "r")]]
        assert np.max(np.abs(acc)) <= 1e-8, (w, acc)


def test_centripetal_balance(model, turn_series):
    p = model.params
    for w, r in zip(*turn_series):
        q = math.radians(w)
        F, _ = actuator_forces(model, q, r.delta)
        x = STATE.pack(u=p.V, q=q)
        tau = np.array(model.actuators(x, r.delta, np.zeros(0))[0]).ravel()
        assert tau[0] == pytest.approx(F[2], rel=1e-12)  # F_h is F_z of cavitator + fins
        assert F[2] == pytest.approx(-p.m0 * p.V * q, rel=1e-6), w
        assert F[1] == pytest.approx(p.m0 * p.g, rel=1e-6), w


def test_deflections_grow_with_yaw_rate(trim, turn_series):
    """|delta_r1|, |delta_r2|, |delta_psi| grow strictly with the yaw rate until they
    reach their limit (a deflection at its limit stays there up to the maximum)."""
    rates, results = turn_series
    rates = [0.0] + rates
    D = np.array([trim.solve(0.0).delta] + [r.delta for r in results])
    for j in (I_R1, I_R2, I_PSI):
        a = np.abs(D[:, j])
        lim = trim.ubx[j]
        for k in range(1, len(a)):
            if a[k - 1] >= lim - 1e-9:
                assert a[k] >= lim - 1e-9, (DEFLECTIONS.names[j], rates[k], a[k])
            else:
                assert a[k] > a[k - 1], (DEFLECTIONS.names[j], rates[k - 1], rates[k], a[k - 1], a[k])
    # positive yaw rate: rudders and cavitator yaw have one sign each (no sign flip)
    assert np.all(D[1:, I_R1] > 0) and np.all(D[1:, I_R2] > 0) and np.all(D[1:, I_PSI] < 0)


def test_above_max_is_infeasible(trim, max_deg):
    r = trim.solve(math.radians(max_deg + 0.5))
    assert r.feasible is False
    assert r.max_equation_residual > 1e-8 or r.planing or r.status not in ("Solve_Succeeded",)


def test_far_above_max_is_infeasible(trim, max_deg):
    for w in (max_deg + 5.0, 60.0):
        assert trim.solve(math.radians(w)).feasible is False


@pytest.mark.parametrize("deg", [0.0, 10.0, 20.0, 30.0])
def test_trim_is_minimum_norm(model, trim, deg):
    """Five equations, six deflections: the trim is the one with the smallest
    sum (delta/delta_max)^2. With no bound active, first-order optimality says the
    objective's gradient is orthogonal to the one free direction of the trim set."""
    import casadi as ca

    q = math.radians(deg)
    r = trim.solve(q)
    assert r.feasible
    assert np.all(np.abs(r.delta) < trim.ubx - 1e-6)
    d = ca.SX.sym("d", 6)
    x = STATE.pack(u=model.params.V, q=q)
    xdot = model.dynamics(x, d, model.steady_memory(x, d, np.zeros(0)), 0.0, np.zeros(5), np.zeros(0))
    acc = ca.vertcat(*[xdot[STATE.index(k)] for k in ("v", "w", "p", "q", "r")])
    J = np.array(ca.Function("J", [d], [ca.jacobian(acc, d)])(r.delta))
    assert np.linalg.matrix_rank(J) == 5
    null = np.linalg.svd(J)[2][-1]
    g = r.delta / trim.ubx**2
    assert abs(null @ g) <= 1e-6 * np.linalg.norm(g), (null @ g, np.linalg.norm(g))


# --- maximum yaw rate ----------------------------------------------------------
def test_max_yaw_rate_nlp_and_bisection_agree(trim, max_res, max_deg):
    assert max_res.trim.feasible, max_res.status
    assert 10.0 < max_deg < 60.0
    b = math.degrees(trim.bisect_max())
    assert abs(b - max_deg) <= 0.1, (b, max_deg)
    # bisection returns a feasible lower bound
    assert trim.solve(math.radians(b)).feasible


def test_binding_constraints_are_active(trim, max_res):
    d = max_res.trim.delta
    assert max_res.binding, "at the maximum something must bind"
    named = set()
    for b in max_res.binding:
        if b.startswith("no_planing"):
            assert max_res.trim.transom_clearance <= 1e-7
            continue
        j = DEFLECTIONS.index(b)
        named.add(j)
        assert abs(abs(d[j]) - trim.ubx[j]) <= 1e-7, (b, d[j], trim.ubx[j])
    # and the ones not listed are not at their limits
    for j in set(range(6)) - named:
        assert abs(d[j]) < trim.ubx[j] - 1e-7, DEFLECTIONS.names[j]


def test_max_yaw_rate_function(model, max_res):
    res = max_yaw_rate(model, check=True)
    assert res.yaw_rate == pytest.approx(max_res.yaw_rate, abs=1e-9)
    assert abs(res.bisection - res.yaw_rate) <= math.radians(0.1)


# --- symmetry --------------------------------------------------------------------
def test_turn_mirror_symmetry(trim):
    rp, rm = trim.solve(math.radians(20.0)), trim.solve(math.radians(-20.0))
    assert rp.feasible and rm.feasible
    dp, dm = rp.delta, rm.delta
    tol = 1e-8
    assert dm[I_PSI] == pytest.approx(-dp[I_PSI], abs=tol)
    assert dm[I_R1] == pytest.approx(-dp[I_R1], abs=tol)
    assert dm[I_R2] == pytest.approx(-dp[I_R2], abs=tol)
    assert dm[I_THETA] == pytest.approx(dp[I_THETA], abs=tol)
    assert dm[I_E3] == pytest.approx(dp[I_E4], abs=tol)
    assert dm[I_E4] == pytest.approx(dp[I_E3], abs=tol)
    assert abs(dp[I_R1]) > 0.05 and abs(dp[I_E3] - dp[I_E4]) > 1e-4  # not trivially symmetric
    # mirrored efficiencies (r1, r2, e3, e4): rudders keep theirs, elevators swap
    ep, em = rp.fin_efficiency, rm.fin_efficiency
    np.testing.assert_allclose(em, ep[[0, 1, 3, 2]], rtol=0, atol=1e-8)
    assert rm.thrust == pytest.approx(rp.thrust, rel=1e-9)


# --- CLI ---------------------------------------------------------------------------
TRIM_KEYS = {"yaw_rate_deg_s", "feasible", "deflections_deg", "fin_efficiency", "thrust_N",
             "max_equation_residual", "roll_moment_Nm", "planing", "transom_clearance_m"}


def test_cli_trim_json(capsys, trim):
    rc = main(["trim", "--yaw-rate", "20", "--json"])
    d = json.loads(capsys.readouterr().out)
    assert rc == 0
    assert TRIM_KEYS <= set(d)
    assert d["yaw_rate_deg_s"] == pytest.approx(20.0, rel=1e-12)
    assert d["feasible"] is True and d["planing"] is False
    assert set(d["deflections_deg"]) == set(DEFLECTIONS.names) and len(d["deflections_deg"]) == 6
    assert set(d["fin_efficiency"]) == {"r1", "r2", "e3", "e4"}
    ref = trim.solve(math.radians(20.0))
    for k, v in zip(DEFLECTIONS.names, ref.delta):
        assert d["deflections_deg"][k] == pytest.approx(math.degrees(v), abs=1e-7)
    assert d["thrust_N"] == pytest.approx(ref.thrust, rel=1e-9)
    assert d["max_equation_residual"] <= 1e-8
    assert d["transom_clearance_m"] > 0
    assert all(0.0 <= v <= 1.0 for v in d["fin_efficiency"].values())


def test_cli_max_yaw_rate_json(capsys, model, max_res):
    rc = main(["max-yaw-rate", "--json"])
    d = json.loads(capsys.readouterr().out)
    assert rc == 0
    for k in ("max_yaw_rate_deg_s", "turn_radius_m", "binding", "method"):
        assert k in d, k
    assert d["max_yaw_rate_deg_s"] == pytest.approx(math.degrees(max_res.yaw_rate), abs=1e-6)
    assert d["turn_radius_m"] == pytest.approx(model.params.V / math.radians(d["max_yaw_rate_deg_s"]), rel=1e-12)
    assert d["binding"] == list(max_res.binding)
    assert isinstance(d["method"], str) and d["method"]
    assert abs(d["bisection_deg_s"] - d["max_yaw_rate_deg_s"]) <= 0.1


# --- free parameters -------------------------------------------------------------------
def test_nominal_trim_refuses_theta(trim):
    with pytest.raises(ValueError, match="no free parameters"):
        trim.solve(0.1, p_free=[0.03])
    np.testing.assert_array_equal(trim.limits(), trim.ubx)


def test_trim_limits_follow_theta():
    """All-fin limit as one free parameter: the run-time bounds of rudders and elevators move together,
    the cavitator's stay, and a trim needing more rudder than the bound is infeasible."""
    from supercav_casadi.model import VehicleModel

    m = VehicleModel.from_file(free=("delta_f_max",))
    tt = TurnTrim(m)
    lim = tt.limits([math.radians(12.0)])
    np.testing.assert_allclose(lim[2:], math.radians(12.0), rtol=1e-15)
    np.testing.assert_array_equal(lim[:2], tt.ubx[:2])
    assert tt.solve(math.radians(15.0), p_free=[math.radians(20.0)]).feasible
    r = tt.solve(math.radians(25.0), p_free=[math.radians(12.0)])
    assert not r.feasible and np.all(np.abs(r.delta) <= lim + 1e-12)
    with pytest.raises(ValueError, match="delta_f_max"):
        tt.solve(0.1, p_free=[float("nan")])
