"""The allocator back-ends of the closed loop's step: how the step solves the allocation NLP.

Both take the allocation parameters P (:meth:`AllocationProblem.split`: state,
tau_d, the previous deflections, the roll target and, with free parameters,
p_free last) as MX and return the six deflections [rad], a status and the
three diagnostics the loop logs (KKT stationarity, max scaled residual, ok);
they satisfy :class:`~supercav_casadi.control.contracts.AllocatorBackend`.

* :class:`CBackend` (``"c"``, the default): the bounded C solver of
  :mod:`.c_solver` called through ``casadi.external`` and linked into the
  compiled step; ``rti_iter`` = 0 its converged mode, n >= 1 its real-time
  iteration mode with n SQP iterations a step. Free deflection limits are its
  run-time bounds and free model parameters (m0, sigma, C_x0) its run-time
  p_free (``supercav_alloc_solve_ext``, the one solve entry point, with an empty
  p_free in a build without them), so one build serves every sample.
* :class:`SqpmethodBackend` (``"sqpmethod"``): CasADi's sqpmethod graph
  (:func:`~.sqp_allocator.sqp_solve_function`), ``sqp_max_iter`` iterations.
"""

from __future__ import annotations

import casadi as ca
import numpy as np

from .c_solver import compiled_allocator
from .c_sources import LIBRARY_CHECKS
from .problem import KKT_TOL, AllocationProblem
from .rti_verdict import rti_answered
from .sqp_allocator import sqp_solve_function

__all__ = ["CBackend", "SqpmethodBackend", "BACKENDS", "make_backend"]


def _max_scaled_residual(problem: AllocationProblem, d, P):
    _, resid, _ = problem.residuals(d, P)
    return ca.mmax(ca.fabs(resid) / ca.DM(problem.scales))


class CBackend:
    """The C solver in the step (``supercav_alloc_solve_ext``: limits, RTI iterations, free model parameters).

    ``alloc_ok``: status converged or clipped (the KKT conditions met); in real-time
    iteration the step answered at physical tolerances (:func:`.rti_verdict.rti_answered`);
    ``alloc_stationarity``: the C's KKT stationarity, capped at 1e300 so that
    the closed-loop state stays finite (inf before any QP, NaN if invalid).
    """

    name = "c"

    def __init__(self, problem: AllocationProblem, rti_iter: int = 0):
        self.problem, self.rti_iter = problem, int(rti_iter)
        self._solvers = {}  # the C solver per build folder

    def solver(self, build_dir=None):
        """The C solver of the problem, built once into ``build_dir`` (default the cache's
        ``allocator/``: :func:`~.c_solver.compiled_allocator`)."""
        key = None if build_dir is None else str(build_dir)
        if key not in self._solvers:
            self._solvers[key] = compiled_allocator(self.problem, build_dir=build_dir)
        return self._solvers[key]

    def sources(self, build_dir=None):
        return self.solver(build_dir).sources, LIBRARY_CHECKS

    def allocate(self, P, applied=None, build_dir=None):
        # the C warm-starts from P's previous deflections: ``applied`` is that block already
        pr = self.problem
        x, tau_d, dprev, roll_d = pr.split(P)
        _, ub = pr.bounds(P)
        # the free model entries (m0, sigma, C_x0) only: the limits are ``ub``; (0,) when none
        p_free_m = ca.vertcat(ca.MX(0, 1), *(P[AllocationProblem.n_p + i] for i in pr.p_free_model))
        ext = ca.external("supercav_alloc_solve_ext", str(self.solver(build_dir).library))
        d, status, _, stat = ext(x, tau_d, dprev, roll_d, ub, float(self.rti_iter), p_free_m)
        if self.rti_iter:  # a real-time step: judged at physical tolerances (.rti_verdict)
            _, resid, roll = pr.residuals(d, P)
            rmax = ca.mmax(ca.fabs(resid) / ca.DM(pr.scales))
            ok = rti_answered(status, stat, rmax, ca.fabs(roll - roll_d) / pr.moment_scale)
        else:
            rmax = _max_scaled_residual(pr, d, P)
            ok = (status == 0) + (status == 2)
        stat = ca.if_else(stat <= 1e300, stat, 1e300)
        return d, status, ca.vertcat(stat, rmax, ok)


class SqpmethodBackend:
    """CasADi's sqpmethod in the step (``sqp_max_iter`` iterations); status 0 when the KKT
    stationarity and the roll equality are within KKT_TOL, else 1."""

    name = "sqpmethod"

    def __init__(self, problem: AllocationProblem, sqp_max_iter: int = 20):
        self.problem, self.sqp_max_iter = problem, sqp_max_iter

    def sources(self, build_dir=None):
        return {}, {}

    def allocate(self, P, applied, build_dir=None):
        pr = self.problem
        solve = sqp_solve_function(pr, self.sqp_max_iter)
        kkt = pr.kkt_function()
        d, lam_g, lam_x, _ = solve(applied, P)
        stat, rollv, _ = kkt(d, lam_g, lam_x, P)
        rmax = _max_scaled_residual(pr, d, P)
        ok = (stat < KKT_TOL) * (rollv < KKT_TOL)
        return d, 1 - ok, ca.vertcat(stat, rmax, ok)


BACKENDS = ("c", "sqpmethod")


def make_backend(name: str, problem: AllocationProblem, rti_iter: int = 0, sqp_max_iter: int = 20):
    """The back-end ``name`` (:data:`BACKENDS`) of ``problem``; ValueError naming ``allocator`` or
    ``rti_iter`` for a bad value."""
    if name not in BACKENDS:
        raise ValueError(f"allocator must be 'c' or 'sqpmethod', got {name!r}")
    if not (isinstance(rti_iter, (int, np.integer)) and rti_iter >= 0):
        raise ValueError(f"rti_iter must be an integer >= 0, got {rti_iter!r}")
    if rti_iter and name != "c":
        raise ValueError("rti_iter needs allocator='c'")
    return CBackend(problem, rti_iter) if name == "c" else SqpmethodBackend(problem, sqp_max_iter)
