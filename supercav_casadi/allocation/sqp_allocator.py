"""SQP allocators of the allocation NLP.

Two things live here:

* :func:`sqp_solve_function`: CasADi's ``sqpmethod`` with the ``qrqp`` QP
  solver as a plain ``ca.Function``, which the compiled closed loop embeds. It
  is given the Gauss-Newton Hessian of the least-squares objective,
  ``2 J_r^T W J_r + 2 mu D^2`` (positive definite), through ``hess_lag``; at
  most 20 iterations, then two Newton steps on the roll equality. Kept
  unchanged so that the studies' numbers do not move; on saturated targets it
  converges only linearly (docs/allocation.md). With free parameters (a model
  built with ``free=(...)``) its bounds, those of its roll projection and the
  Hessian's regularisation are the run-time ones, ``problem.bounds(P)``, so one
  compiled closed loop serves every deflection limit in p_free; for the nominal
  model they are the constants of before (bit-identical output).
* :class:`SqpAllocator`: the bounded, reentrant C solver of
  :mod:`.c_solver` (exact active-set QPs, exact Hessian where
  the residual is large, a second start when saturated), compiled once and
  called through ctypes, so that it and the generated C are one implementation.

Convergence is judged by the KKT residuals, never by a solver's return flag:
the generated ``sqpmethod`` returns 0 even at its iteration limit.
"""

from __future__ import annotations

import casadi as ca
import numpy as np

from ..model import VehicleModel
from .c_solver import compiled_allocator
from .problem import KKT_TOL, REACH_TOL, AllocationProblem, AllocationWeights
from .result import AllocationResult

__all__ = ["gauss_newton_hessian", "sqp_solve_function", "SqpAllocator"]


def gauss_newton_hessian(problem: AllocationProblem) -> ca.Function:
    """``hess_lag`` function for sqpmethod: the Gauss-Newton Hessian times lam_f."""
    d, P = problem.delta_sym, problem.P_sym
    J_r = ca.jacobian(problem.res, d)
    w = ca.DM(problem.weights.w)
    ubx = problem.ubx_P  # the run-time limits when free, the file's otherwise
    H = 2 * ca.mtimes([J_r.T, ca.diag(w), J_r]) + 2 * problem.weights.mu * ca.diag(1 / ubx ** 2)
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
    CasADi expressions and code-generated to self-contained C. With free
    parameters the bounds are ``problem.bounds(P)`` (run-time limits).
    """
    S = sqp_solver(problem, max_iter)
    x0 = ca.MX.sym("x0", 6)
    P = ca.MX.sym("P", problem.n_p)
    lbx, ubx = problem.bounds(P) if problem.free_layout.size else (problem.lbx, problem.ubx)
    sol = S(x0=x0, p=P, lbx=lbx, ubx=ubx, lbg=0.0, ubg=0.0)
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
    nothing measurable. The bounds are the run-time ones (``problem.bounds``)
    when the model has free parameters.
    """
    d, P = problem.delta_sym, problem.P_sym
    lb, ub = problem.lbx_P, problem.ubx_P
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


class SqpAllocator:
    """Allocation by the bounded SQP of the generated C, in-process.

    This is the hand-written reentrant C solver
    (``allocation/templates/supercav_alloc.c``: exact active-set QPs, exact or
    shifted Hessian, l1 line search, fixed iteration bounds), compiled once
    per model and options into a content-hashed build folder and called
    through ctypes: one implementation, so this class and the generated C
    give the same answers bit for bit. It needs a C compiler (gcc or cc).
    The CasADi ``sqpmethod`` graph that the compiled closed loop embeds is
    :func:`sqp_solve_function` (unchanged).

    Same ``solve`` interface and result as :class:`IpoptAllocator`;
    ``result.iterations`` is the real SQP iteration count.
    """

    def __init__(
        self,
        model: VehicleModel,
        weights: AllocationWeights | None = None,
        reach_tol: float = REACH_TOL,
        max_iter: int = 40,
        build_dir=None,
    ):
        self.problem = AllocationProblem(model, weights)
        self.reach_tol = reach_tol
        self.max_iter = max_iter
        self._c = compiled_allocator(self.problem, max_iter=max_iter, reach_tol=reach_tol, build_dir=build_dir)

    def solve(self, x, tau_d, delta_prev, delta_init=None, roll_d: float = 0.0, p_free=None,
              rti: bool = False) -> AllocationResult:
        """Allocate ``tau_d`` at ``x``; never raises for bad numbers (a status),
        ValueError naming the argument for a wrong shape. ``delta_init`` is not
        used (the C warm-starts from ``delta_prev``). ``p_free``: the free
        parameters of a parametric model, default nominal: free deflection
        limits become the C's run-time limits (:meth:`AllocationProblem.bounds_at`),
        free model parameters (m0, sigma, C_x0) its run-time ``p_free``
        (:meth:`AllocationProblem.model_p_free`).
        ``rti``: the real-time-iteration mode of the C (docs/allocation.md)."""
        pr = self.problem
        try:
            th = pr.model.p_free_value(p_free)  # (0,) for the nominal model
        except ValueError as exc:
            raise ValueError(f"allocator: {exc}") from None
        # the limits at p_free (the closed loop's C call passes them too); the model entries of p_free
        delta_max = pr.bounds_at(pr.pack(np.zeros(12), np.zeros(4), np.zeros(6), 0.0, th))[1]
        p_free_m = pr.model_p_free(th)
        r = self._c.solve(x, tau_d, delta_prev, delta_init, roll_d=roll_d, delta_max=delta_max, rti=rti,
                          p_free=p_free_m)
        r.solver = "sqp"
        return r
