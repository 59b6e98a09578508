"""Tests of the control allocation (paper Section 3.4, eqs. 58-59).

Both in-process solvers are checked on the same seeded cases:
:class:`IpoptAllocator` (the reference) and :class:`SqpAllocator` (the
bounded SQP of the generated C, called through ctypes).

Every residual and roll moment is recomputed here from ``model.actuators`` at
the returned deflections; ``result.tau`` / ``result.residual`` / ``result.roll``
are not trusted.

Reachable targets are built so that they are reachable *by construction*:
random deflections within the bounds (up to 95 % of each limit) are first
corrected so that their roll moment is zero (eq. 59; one fin is adjusted by
Newton's method), and the target is their ``(F_h, M_h, F_L, M_L)``. The
previous deflections are those perturbed by 5 % of each limit. The allocation
objective carries a regularisation ``mu sum((delta - delta_prev)/delta_max)^2``
with ``mu = 1e-6``: it moves the optimum off the exact solution set, leaving a
scaled residual of order ``mu`` (about ``20 mu |step|`` here, a few 1e-7 to
1e-6), which is why a reachable target is only met to ``1e-5`` of its scale,
not exactly.
"""

from __future__ import annotations

import math

import casadi as ca
import numpy as np
import pytest

from supercav_casadi.allocation.ipopt_allocator import IpoptAllocator
from supercav_casadi.allocation.sqp_allocator import SqpAllocator
from supercav_casadi.layout import DEFLECTIONS, STATE

N_REACHABLE = 120
N_UNREACHABLE = 60
REACH_TOL = 1e-5  # scaled residual accepted for a reachable target (O(mu), mu = 1e-6)
ROLL_TOL = 1e-8  # |roll| / moment_scale
SOLVERS = ("ipopt", "sqp")


# --- helpers -------------------------------------------------------------------
def actuators(model, x, delta):
    tau, roll = model.actuators(x, delta, np.zeros(0))
    return np.array(tau).ravel(), float(roll)


def random_state(rng, p):
    """A state in the flight envelope: u = V, small sway/heave, yaw rates to 40 deg/s."""
    return STATE.pack(
        x_E=rng.normal(0, 50), y_E=rng.normal(0, 5), z_E=rng.normal(0, 50),
        phi=rng.normal(0, 0.02), psi=rng.uniform(-np.pi, np.pi), theta=rng.normal(0, 0.05),
        u=p.V, v=rng.normal(0, 0.2), w=rng.normal(0, 0.3),
        p=rng.normal(0, 0.05), q=rng.uniform(-0.7, 0.7), r=rng.normal(0, 0.05),
    )


def zero_roll(model, x, d, j, ub):
    """Adjust deflection j (Newton, finite-difference slope) until the roll moment is 0.

    Returns None when that would leave 98 % of the bound or does not converge.
    """
    d = np.array(d, float)
    for _ in range(30):
        r0 = actuators(model, x, d)[1]
        if abs(r0) < 1e-11:
            break
        h = 1e-7
        d2 = d.copy()
        d2[j] += h
        slope = (actuators(model, x, d2)[1] - r0) / h
        if abs(slope) < 1e-6:
            return None
        d[j] -= r0 / slope
        if abs(d[j]) > 0.98 * ub[j]:
            return None
    return d if abs(actuators(model, x, d)[1]) < 1e-9 else None


def reachable_cases(model, n, seed, frac=0.95, prev_sigma=0.05):
    """n cases (x, tau_d, delta_prev, delta_true) with tau_d = actuators(x, delta_true), roll 0."""
    rng = np.random.default_rng(seed)
    p = model.params
    ub = np.array(p.deflection_limits)
    cases = []
    while len(cases) < n:
        x = random_state(rng, p)
        d = zero_roll(model, x, rng.uniform(-frac, frac, 6) * ub, int(rng.choice([2, 3, 4, 5])), ub)
        if d is None:
            continue
        assert np.all(np.abs(d) < ub)
        tau = actuators(model, x, d)[0]
        prev = np.clip(d + rng.normal(0, prev_sigma, 6) * ub, -ub, ub)
        cases.append((x, tau, prev, d))
    return cases


def unreachable_cases(model, n, seed, scales):
    """Targets of twice the cavitator drag (and drag x L_b): beyond all six actuators.

    Two thirds with a random sign pattern on all four components, one third with a
    single component at +-2 scale and the rest of the target reachable.
    """
    rng = np.random.default_rng(seed)
    p = model.params
    ub = np.array(p.deflection_limits)
    cases = []
    for k in range(n):
        x = random_state(rng, p)
        prev = np.clip(rng.normal(0, 0.3, 6) * ub, -ub, ub)
        if k % 3 < 2:
            tau = rng.choice([-2.0, 2.0], 4) * scales
        else:
            tau = actuators(model, x, prev)[0]
            i = int(rng.integers(4))
            tau[i] = rng.choice([-2.0, 2.0]) * scales[i]
        cases.append((x, tau, prev))
    return cases


def within_bounds(delta, ub):
    delta = np.asarray(delta)
    return delta.shape == (6,) and bool(np.all(np.isfinite(delta)) and np.all(delta <= ub) and np.all(delta >= -ub))


def objective(model, pr, x, tau_d, prev, delta):
    """The allocation objective, recomputed from model.actuators."""
    res = (actuators(model, x, delta)[0] - tau_d) / pr.scales
    step = (np.asarray(delta) - prev) / pr.ubx
    return float(np.dot(np.array(pr.weights.w) * res, res) + pr.weights.mu * np.dot(step, step))


# --- fixtures ------------------------------------------------------------------
@pytest.fixture(scope="module")
def allocators(model):
    return {"ipopt": IpoptAllocator(model), "sqp": SqpAllocator(model)}


@pytest.fixture(scope="module")
def reach(model):
    return reachable_cases(model, N_REACHABLE, seed=20230845)


@pytest.fixture(scope="module")
def reach_results(allocators, reach):
    """Results of both solvers on the reachable cases (exceptions are test failures)."""
    return {name: [a.solve(x, t, d0) for x, t, d0, _ in reach] for name, a in allocators.items()}


@pytest.fixture(scope="module")
def unreach(model, allocators):
    return unreachable_cases(model, N_UNREACHABLE, seed=42, scales=allocators["ipopt"].problem.scales)


@pytest.fixture(scope="module")
def unreach_results(allocators, unreach):
    return {name: [a.solve(x, t, d0) for x, t, d0 in unreach] for name, a in allocators.items()}


# --- the problem's scales ------------------------------------------------------
def test_scales_are_cavitator_drag(model, allocators):
    p = model.params
    F = 0.5 * p.rho * p.S_n * p.C_x0 * (1.0 + p.sigma) * p.V**2  # eq. (4) drag, C_x = C_x0 (1 + sigma)
    pr = allocators["ipopt"].problem
    assert F == pytest.approx(2697.74, abs=0.01)
    np.testing.assert_allclose(pr.scales, [F, F * p.L_b, F, F * p.L_b], rtol=1e-12)
    assert pr.moment_scale == pytest.approx(F * p.L_b, rel=1e-12)
    np.testing.assert_array_equal(pr.ubx, np.array(p.deflection_limits))
    np.testing.assert_array_equal(pr.lbx, -np.array(p.deflection_limits))
    assert pr.weights.mu == 1e-6


def test_reachable_generator_is_reachable(model, reach):
    """The cases themselves: roll-free deflections within the bounds produce the target."""
    ub = np.array(model.params.deflection_limits)
    assert len(reach) >= 100
    for x, tau, prev, d in reach:
        assert within_bounds(d, ub) and within_bounds(prev, ub)
        t, roll = actuators(model, x, d)
        np.testing.assert_array_equal(t, tau)
        assert abs(roll) < 1e-9


# --- reachable targets ---------------------------------------------------------
@pytest.mark.parametrize("name", SOLVERS)
def test_reachable_targets_are_met(model, allocators, reach, reach_results, name):
    pr = allocators[name].problem
    worst_res, worst_roll, failures = 0.0, 0.0, []
    for k, ((x, tau_d, prev, _), r) in enumerate(zip(reach, reach_results[name])):
        assert within_bounds(r.delta, pr.ubx), (k, r.delta)  # exact bounds, no tolerance
        tau, roll = actuators(model, x, r.delta)  # independent of r.tau / r.roll
        scaled = np.abs(tau - tau_d) / pr.scales
        worst_res = max(worst_res, float(np.max(scaled)))
        worst_roll = max(worst_roll, abs(roll) / pr.moment_scale)
        if not (r.success and r.status == "converged" and np.max(scaled) <= REACH_TOL
                and abs(roll) <= ROLL_TOL * pr.moment_scale):
            failures.append((k, r.status, r.reason, float(np.max(scaled)), roll))
    assert not failures, f"{len(failures)} of {len(reach)} reachable cases failed, e.g. {failures[:3]}"
    assert worst_res <= REACH_TOL and worst_roll <= ROLL_TOL
    # the regularisation leaves a residual of order mu, not zero and not much more
    assert worst_res > 0.0


@pytest.mark.parametrize("name", SOLVERS)
def test_reported_residual_matches_recomputed(model, allocators, reach, reach_results, name):
    """result.tau / residual / roll are what model.actuators gives at result.delta."""
    pr = allocators[name].problem
    for (x, tau_d, _, _), r in zip(reach, reach_results[name]):
        tau, roll = actuators(model, x, r.delta)
        np.testing.assert_allclose(r.tau, tau, rtol=0, atol=1e-9 * pr.force_scale)
        np.testing.assert_allclose(r.residual, tau - tau_d, rtol=0, atol=1e-9 * pr.force_scale)
        assert r.roll == pytest.approx(roll, abs=1e-9 * pr.moment_scale)


def test_ipopt_and_sqp_agree(model, allocators, reach, reach_results):
    pr = allocators["ipopt"].problem
    bad = []
    for k, ((x, t, d0, _), ri, rs) in enumerate(zip(reach, reach_results["ipopt"], reach_results["sqp"])):
        err = float(np.max(np.abs(ri.delta - rs.delta)))
        if err <= 1e-5:
            continue
        fi, fs = objective(model, pr, x, t, d0, ri.delta), objective(model, pr, x, t, d0, rs.delta)
        if abs(fi - fs) > 1e-8 * max(abs(fi), abs(fs)):
            bad.append((k, err, fi, fs))
    assert not bad, f"{len(bad)} cases where Ipopt and SQP differ: {bad[:3]}"


def test_objective_reported_is_the_objective(model, allocators, reach, reach_results):
    pr = allocators["ipopt"].problem
    for name in SOLVERS:
        for (x, t, d0, _), r in zip(reach, reach_results[name]):
            assert r.objective == pytest.approx(objective(model, pr, x, t, d0, r.delta), rel=1e-6, abs=1e-18)


# --- unreachable targets -------------------------------------------------------
@pytest.mark.parametrize("name", SOLVERS)
def test_unreachable_flagged_and_within_bounds(model, allocators, unreach, unreach_results, name):
    """Never an exception (the fixture would error), success False, a reason, bounds held."""
    pr = allocators[name].problem
    assert len(unreach) >= 50
    for k, ((x, tau_d, _), r) in enumerate(zip(unreach, unreach_results[name])):
        assert within_bounds(r.delta, pr.ubx), (k, r.delta)
        assert not r.success, (k, r.status)
        assert isinstance(r.reason, str) and r.reason.strip(), (k, r.status)
        # sanity: the target really is far out of reach at the returned deflections
        tau, _ = actuators(model, x, r.delta)
        assert np.max(np.abs(tau - tau_d) / pr.scales) > 0.5


@pytest.mark.parametrize("name", ["ipopt", "sqp"])
def test_unreachable_is_best_feasible_fit(model, allocators, unreach, unreach_results, name):
    """Status 'unreachable' (converged, target out of reach) on every case, for
    Ipopt and for the SQP (the C solver: exact-Hessian SQP with a second start
    when saturated; the old Gauss-Newton sqpmethod reached it on about half).
    The roll equality holds and the bounds too.
    """
    pr = allocators[name].problem
    statuses = [r.status for r in unreach_results[name]]
    rolls = [abs(actuators(model, x, r.delta)[1]) / pr.moment_scale
             for (x, _, _), r in zip(unreach, unreach_results[name])]
    assert max(rolls) <= ROLL_TOL, f"roll moment up to {max(rolls):.2e} of moment_scale"
    assert not any(r.success for r in unreach_results[name])
    n_bad = sum(s != "unreachable" for s in statuses)
    assert n_bad == 0, f"{n_bad}/{len(statuses)} not 'unreachable': {sorted(set(statuses))}"
    for r in unreach_results[name]:
        if r.status != "unreachable":
            assert r.reason
            continue
        assert "not reachable" in r.reason


def test_unreachable_ipopt_and_sqp_same_fit_where_both_converge(unreach_results):
    """The SQP finds Ipopt's best fit on unreachable targets (deflections within 1e-6 rad)."""
    n = 0
    for ri, rs in zip(unreach_results["ipopt"], unreach_results["sqp"]):
        if rs.status == "unreachable":
            n += 1
            assert np.max(np.abs(ri.delta - rs.delta)) <= 1e-6
    assert n == len(unreach_results["sqp"])


# --- invalid input -------------------------------------------------------------
def _positions():
    n_x, n_t = STATE.size, 4
    out = []
    for i in range(n_x):
        out.append(("x", i))
    for i in range(n_t):
        out.append(("tau_d", i))
    for i in range(DEFLECTIONS.size):
        out.append(("delta_prev", i))
    return out


@pytest.mark.parametrize("name", SOLVERS)
@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf], ids=["nan", "+inf", "-inf"])
def test_non_finite_input_is_invalid(model, allocators, reach, name, bad):
    alloc = allocators[name]
    ub = alloc.problem.ubx
    x0, t0, p0, _ = reach[0]
    for where, i in _positions():
        x, t, p = x0.copy(), t0.copy(), p0.copy()
        {"x": x, "tau_d": t, "delta_prev": p}[where][i] = bad
        r = alloc.solve(x, t, p)
        assert r.status == "invalid_input", (where, i, r.status)
        assert not r.success and r.reason
        assert within_bounds(r.delta, ub), (where, i, r.delta)
        # documented: the previous deflections clipped, 0 where not finite
        expected = np.clip(np.where(np.isfinite(p), p, 0.0), -ub, ub)
        np.testing.assert_array_equal(r.delta, expected)


@pytest.mark.parametrize("name", SOLVERS)
def test_invalid_input_clips_out_of_range_previous(model, allocators, reach, name):
    alloc = allocators[name]
    ub = alloc.problem.ubx
    x, t, _, _ = reach[1]
    x = x.copy()
    x[STATE.index("q")] = math.nan
    prev = np.array([10.0, -10.0, 1e300, -1e300, math.inf, math.nan])
    r = alloc.solve(x, t, prev)
    assert r.status == "invalid_input" and within_bounds(r.delta, ub)
    np.testing.assert_array_equal(r.delta, [ub[0], -ub[1], ub[2], -ub[3], 0.0, 0.0])


@pytest.mark.parametrize("name", SOLVERS)
def test_out_of_range_previous_still_within_bounds(model, allocators, reach, name):
    """Finite previous deflections beyond the limits: a normal solve, bounds held."""
    alloc = allocators[name]
    ub = alloc.problem.ubx
    x, t, _, _ = reach[2]
    r = alloc.solve(x, t, 3.0 * ub * np.array([1, -1, 1, -1, 1, -1]))
    assert within_bounds(r.delta, ub)
    assert r.status in ("converged", "unreachable", "not_converged")


# --- the regularisation --------------------------------------------------------
def test_regularisation_pulls_towards_previous(model, allocators):
    """Same target, two previous deflections: each solution is nearer its own delta_prev.

    6 unknowns, 4 targets and the roll equality leave one free direction (to first
    order: differential rudder against differential elevator). The regulariser must
    pick the point of that curve nearest delta_prev in the (delta/delta_max) metric.
    """
    p = model.params
    ub = np.array(p.deflection_limits)
    x = STATE.pack(u=p.V, q=math.radians(10.0), w=0.1)
    d = zero_roll(model, x, np.array([0.03, -0.02, 0.12, 0.10, 0.05, 0.07]), 3, ub)
    assert d is not None
    tau = actuators(model, x, d)[0]
    free = np.array([0.0, 0.0, 1.0, -1.0, -1.0, 1.0]) * 0.08  # differential rudders vs elevators
    prev_a, prev_b = d + free, d - free
    for name, alloc in allocators.items():
        pr = alloc.problem
        ra, rb = alloc.solve(x, tau, prev_a), alloc.solve(x, tau, prev_b)
        assert ra.success and rb.success, (name, ra.reason, rb.reason)
        for r in (ra, rb):
            assert np.max(np.abs(actuators(model, x, r.delta)[0] - tau) / pr.scales) <= REACH_TOL

        def dist(a, b):
            return float(np.linalg.norm((a - b) / ub))

        assert dist(ra.delta, rb.delta) > 0.1, (name, ra.delta, rb.delta)  # the free direction was used
        assert dist(ra.delta, prev_a) < dist(rb.delta, prev_a), name
        assert dist(rb.delta, prev_b) < dist(ra.delta, prev_b), name
        # first-order optimality: the step to the solution is orthogonal (in the
        # regulariser's metric) to the free direction of the solution set
        dsym = ca.SX.sym("d", 6)
        tsym, rsym = model.actuators(x, dsym, np.zeros(0))
        Jf = ca.Function("J", [dsym], [ca.jacobian(ca.vertcat(tsym / ca.DM(pr.scales), rsym / pr.moment_scale), dsym)])
        for r, prev in ((ra, prev_a), (rb, prev_b)):
            J = np.array(Jf(r.delta))
            null = np.linalg.svd(J)[2][-1]  # unit vector spanning the null space
            g = (r.delta - prev) / ub**2
            assert abs(null @ g) <= 1e-4 * np.linalg.norm(g), (name, null @ g, np.linalg.norm(g))


def test_regularisation_with_previous_equal_to_a_solution(model, allocators):
    """delta_prev already an exact solution: the allocator returns it (up to O(mu))."""
    p = model.params
    ub = np.array(p.deflection_limits)
    x = STATE.pack(u=p.V, q=math.radians(-15.0), v=-0.05)
    d = zero_roll(model, x, np.array([-0.05, 0.01, -0.2, -0.15, 0.02, -0.03]), 2, ub)
    tau = actuators(model, x, d)[0]
    for name, alloc in allocators.items():
        r = alloc.solve(x, tau, d)
        assert r.success, name
        np.testing.assert_allclose(r.delta, d, rtol=0, atol=1e-7)
