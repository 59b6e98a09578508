"""SQP allocator: the same NLP by Gauss-Newton SQP with the ``qrqp`` QP solver.

This is the solver that code generation turns into self-contained C
(:mod:`supercav_casadi.codegen`) and that the compiled closed-loop step embeds.
CasADi's ``sqpmethod`` is given the Gauss-Newton Hessian of the least-squares
objective, ``2 J_r^T W J_r + 2 mu D^2`` (positive definite), through its
``hess_lag`` option: the QP subproblems are then convex, which ``qrqp``
needs, and the iteration converges in 2-5 steps from a warm start. The
curvature of the roll equality is left out of the Hessian (Gauss-Newton); it
changes the path, not the solution.

Convergence is judged by the KKT residuals (:meth:`AllocationProblem.kkt_function`),
not by the solver's return flag: the generated ``sqpmethod`` returns 0 even
when it stops at its iteration limit.
"""

from __future__ import annotations

import time

import casadi as ca
import numpy as np

from ..model import VehicleModel
from .ipopt_allocator import IpoptAllocator
from .problem import REACH_TOL, AllocationProblem, AllocationWeights
from .result import AllocationResult

__all__ = ["gauss_newton_hessian", "sqp_solve_function", "SqpAllocator", "KKT_TOL"]

KKT_TOL = 1e-8  # scaled units, stationarity and roll violation


def gauss_newton_hessian(problem: AllocationProblem) -> ca.Function:
    """``hess_lag`` function for sqpmethod: the Gauss-Newton Hessian times lam_f."""
    d, P = problem.delta_sym, problem.P_sym
    J_r = ca.jacobian(problem.res, d)
    w = ca.DM(problem.weights.w)
    H = 2 * ca.mtimes([J_r.T, ca.diag(w), J_r]) + 2 * problem.weights.mu * ca.diag(1 / ca.DM(problem.ubx) ** 2)
    lam_f = ca.SX.sym("lam_f")
    lam_g = ca.SX.sym("lam_g")
    return ca.Function(
        "nlp_hess_l", [d, P, lam_f, lam_g], [lam_f * H], ["x", "p", "lam_f", "lam_g"], ["hess_gamma_x_x"]
    )


def sqp_solver(problem: AllocationProblem, max_iter: int = 20) -> ca.Function:
    """The ``sqpmethod``/``qrqp`` nlpsol for the allocation NLP."""
    opts = {
        "qpsol": "qrqp",
        "qpsol_options": {"print_iter": False, "print_header": False, "error_on_fail": False},
        "hess_lag": gauss_newton_hessian(problem),
        "max_iter": max_iter,
        "tol_pr": 1e-12,
        "tol_du": 1e-12,
        "min_step_size": 1e-14,
        "print_header": False,
        "print_iteration": False,
        "print_status": False,
        "print_time": False,
        "expand": True,
        "error_on_fail": False,
    }
    return ca.nlpsol("alloc_sqp", "sqpmethod", problem.nlp, opts)


def sqp_solve_function(problem: AllocationProblem, max_iter: int = 20) -> ca.Function:
    """``alloc_solve(x0, P) -> (delta, lam_g, lam_x, f)``: a bounded SQP solve.

    A plain ``ca.Function`` (no Python in the loop): embeddable in other
    CasADi expressions and code-generated to self-contained C.
    """
    S = sqp_solver(problem, max_iter)
    x0 = ca.MX.sym("x0", 6)
    P = ca.MX.sym("P", problem.n_p)
    sol = S(x0=x0, p=P, lbx=problem.lbx, ubx=problem.ubx, lbg=0.0, ubg=0.0)
    delta = roll_projection(problem)(sol["x"], P)
    return ca.Function(
        "alloc_solve", [x0, P], [delta, sol["lam_g"], sol["lam_x"], sol["f"]],
        ["x0", "P"], ["delta", "lam_g", "lam_x", "f"],
    )


def roll_projection(problem: AllocationProblem, steps: int = 2) -> ca.Function:
    """``(delta, P) -> delta``: Newton steps that zero the roll moment (eq. 59).

    When the SQP stops at its iteration limit (large-residual, unreachable
    targets make Gauss-Newton converge only linearly) its last iterate may
    violate the roll equality by ~1e-4 of the moment scale. Two minimum-norm
    Newton steps on the equality alone, moving only the deflections that are
    not at a bound, bring it to round-off; at a converged solution they move
    nothing measurable.
    """
    d, P = problem.delta_sym, problem.P_sym
    lb, ub = ca.DM(problem.lbx), ca.DM(problem.ubx)
    x = d
    for _ in range(steps):
        g = ca.substitute(problem.g, d, x)
        grad = ca.substitute(ca.gradient(problem.g, d), d, x)
        free = (x > lb + 1e-9) * (x < ub - 1e-9)
        gf = free * grad
        n2 = ca.dot(gf, gf)
        step = ca.if_else(n2 > 1e-300, -g / ca.fmax(n2, 1e-300), 0.0) * gf
        x = ca.fmin(ca.fmax(x + step, lb), ub)
    return ca.Function("alloc_roll_projection", [d, P], [x], ["delta_in", "P"], ["delta"])


class SqpAllocator(IpoptAllocator):
    """Allocation by the bounded Gauss-Newton SQP, in-process (CasADi VM).

    Same interface and result as :class:`IpoptAllocator`.
    """

    def __init__(
        self,
        model: VehicleModel,
        weights: AllocationWeights | None = None,
        reach_tol: float = REACH_TOL,
        max_iter: int = 20,
    ):
        self.problem = AllocationProblem(model, weights)
        self.reach_tol = reach_tol
        self.max_iter = max_iter
        self.solve_fn = sqp_solve_function(self.problem, max_iter)
        self.kkt = self.problem.kkt_function()

    def solve(self, x, tau_d, delta_prev, delta_init=None, roll_d: float = 0.0) -> AllocationResult:
        pr = self.problem
        P, x0, invalid = self._prepare(x, tau_d, delta_prev, delta_init, roll_d, "sqp")
        if invalid is not None:
            return invalid
        t0 = time.perf_counter()
        d, lam_g, lam_x, f = self.solve_fn(ca.DM(x0), ca.DM(P))
        dt = time.perf_counter() - t0
        delta = np.array(d).ravel()
        stat, roll_v, _ = (float(v) for v in self.kkt(d, lam_g, lam_x, ca.DM(P)))
        ok = np.all(np.isfinite(delta)) and stat < KKT_TOL and roll_v < KKT_TOL
        if not np.all(np.isfinite(delta)):
            delta = x0
        delta = np.clip(delta, pr.lbx, pr.ubx)
        why = "converged" if ok else f"KKT not met after {self.max_iter} iterations (stationarity {stat:.1e}, roll {roll_v:.1e})"
        return self._finish(delta, P, ok, why, self.max_iter, dt, float(f), "sqp", float(lam_g),
                            np.array(lam_x).ravel())
