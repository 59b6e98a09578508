"""Tests of the RK4 step (``supercav_casadi.simulation.integrator``) against hand-solved ODEs.

* x' = lambda x: one classical RK4 step multiplies x by the Taylor polynomial
  of exp(z) to degree 4, ``1 + z + z^2/2 + z^3/6 + z^4/24`` (z = lambda h);
* x' = f(t) only: RK4 is Simpson's rule, exact for cubics in t, which checks
  the stage times t, t + h/2, t + h/2, t + h;
* x' = -2 x + t, x(0) = 1: exact solution x(t) = 1.25 exp(-2 t) + t/2 - 1/4;
  the global error of a 4th-order method falls 16-fold when h is halved
  (measured 16.7 and 16.3 for h = 1/20 -> 1/40 -> 1/80);
* the same step on CasADi symbols gives the same numbers.
"""

from __future__ import annotations

import math

import casadi as ca
import numpy as np
import pytest

from supercav_casadi.simulation.integrator import rk4, rk4_step


@pytest.mark.parametrize("lam, h", [(-2.0, 0.1), (3.0, 0.05), (-50.0, 0.01)])
def test_linear_ode_one_step_is_the_degree_4_taylor_polynomial(lam, h):
    z = lam * h
    x1 = rk4_step(lambda x, t: lam * x, 1.5, 0.0, h)
    assert x1 == pytest.approx(1.5 * (1 + z + z**2 / 2 + z**3 / 6 + z**4 / 24), rel=1e-14)
    # and not the exact exp(z): the local error is the z^5/120 term
    assert abs(x1 - 1.5 * math.exp(z)) == pytest.approx(1.5 * abs(z) ** 5 / 120, rel=0.2)


def test_time_only_ode_is_simpsons_rule_exact_for_cubics():
    t0, h = 0.7, 0.3
    f = lambda x, t: 4 * t**3 - 3 * t**2 + 1.0  # noqa: E731
    x1 = rk4_step(f, 2.0, t0, h)
    F = lambda t: t**4 - t**3 + t  # noqa: E731
    assert x1 == pytest.approx(2.0 + F(t0 + h) - F(t0), rel=1e-14)
    # a quartic is not integrated exactly (Simpson's error -h^5/2880 f''''), so the stage times matter
    x2 = rk4_step(lambda x, t: 5 * t**4, 0.0, t0, h)
    assert x2 - ((t0 + h) ** 5 - t0**5) == pytest.approx(h**5 / 2880 * 120, rel=1e-6)


def exact(t):
    return 1.25 * math.exp(-2 * t) + t / 2 - 0.25


def test_fourth_order_convergence_on_a_forced_linear_ode():
    f = lambda x, t: -2 * x + t  # noqa: E731
    errs = []
    for n in (20, 40, 80):
        h, x = 1.0 / n, 1.0
        for k in range(n):
            x = rk4_step(f, x, k * h, h)
        errs.append(abs(x - exact(1.0)))
    r1, r2 = errs[0] / errs[1], errs[1] / errs[2]
    # measured 16.68 and 16.34: 2^4 = 16 approached from above as h -> 0 (a 3rd- or 5th-order method gives 8 or 32)
    assert 15.5 < r1 < 17.0 and 15.5 < r2 < 16.5 and r2 < r1, (r1, r2)


def test_rk4_loop_equals_the_steps():
    f = lambda x, t: -2 * x + t  # noqa: E731
    x = 1.0
    for k in range(5):
        x = rk4_step(f, x, k * 0.2, 0.2)
    assert rk4(f, 1.0, 1.0, 5) == x
    assert rk4(f, 1.0, 1.0, 1) == rk4_step(f, 1.0, 0.0, 1.0)


def test_symbolic_step_equals_the_numeric_one():
    A = np.array([[0.0, 1.0], [-4.0, -0.4]])
    x = ca.SX.sym("x", 2)
    t = ca.SX.sym("t")
    f = lambda x, s: ca.mtimes(ca.DM(A), x) + ca.vertcat(0.0, ca.sin(s))  # noqa: E731
    F = ca.Function("F", [x, t], [rk4_step(f, x, t, 0.05)])
    fn = lambda x, s: A @ x + np.array([0.0, math.sin(s)])  # noqa: E731
    x0 = np.array([1.0, -0.5])
    np.testing.assert_allclose(np.array(F(x0, 0.3)).ravel(), rk4_step(fn, x0, 0.3, 0.05), rtol=1e-15, atol=1e-16)
