"""Ipopt allocator: the reference path (Python-stepped)."""

from __future__ import annotations

import time
from dataclasses import dataclass

import casadi as ca
import numpy as np

from ..model import VehicleModel
from ..layout import DEFLECTIONS
from .problem import REACH_TOL, ROLL_TOL, AllocationProblem, AllocationWeights, check_inputs, check_vector
from .result import AllocationResult

__all__ = ["IpoptAllocator"]

_IPOPT_OK = {"Solve_Succeeded", "Solved_To_Acceptable_Level"}



@dataclass(frozen=True)
class _Solved:
    """What a solver returned for one allocation, before it is judged (:meth:`IpoptAllocator._finish`).

    Attributes
    ----------
    delta : np.ndarray (6,), the deflections [rad], clipped into the bounds
    ok : bool, the solver's own status is a success
    status : str, the solver's status text
    iterations : int
    solve_time_s : float, wall time of the solve [s]
    objective : float
    solver : str, its name
    lam_g : float, the multiplier of the roll equality
    lam_x : np.ndarray (6,), the multipliers of the bounds
    """

    delta: np.ndarray
    ok: bool
    status: str
    iterations: int
    solve_time_s: float
    objective: float
    solver: str
    lam_g: float
    lam_x: np.ndarray

class IpoptAllocator:
    """Allocation NLP solved by Ipopt, warm-started from the previous step.

    Parameters
    ----------
    model : VehicleModel
    weights : AllocationWeights, optional
    compiled : bool
        JIT-compile the NLP's expressions with the system C compiler (gcc -O2)
        when the solver is built (a few seconds, once). Without it CasADi's
        virtual machine evaluates them (same results, slower).
    reach_tol : float
        A target counts as reached when every scaled residual is below this
        (1e-4 of the scale: 0.27 N, 0.49 N m). With mu = 1e-6 a reachable
        target is met to ~1e-6 of the scale when delta_prev is near the
        solution, as in a control loop, and to <= 2e-5 from far away.
    max_iter : int
        Ipopt iteration limit.
    max_cpu_time : float
        Ipopt CPU-time limit per solve [s] (a call never hangs).
    """

    def __init__(
        self,
        model: VehicleModel,
        weights: AllocationWeights | None = None,
        compiled: bool = False,
        reach_tol: float = REACH_TOL,
        max_iter: int = 200,
        max_cpu_time: float = 10.0,
    ):
        self.problem = AllocationProblem(model, weights)
        self.reach_tol = reach_tol
        opts = {
            "expand": True,
            "print_time": False,
            "error_on_fail": False,
            "ipopt": {
                "print_level": 0,
                "sb": "yes",
                "tol": 1e-12,
                "constr_viol_tol": 1e-12,
                "acceptable_tol": 1e-9,
                "max_iter": max_iter,
                "max_cpu_time": max_cpu_time,
                "hessian_approximation": "exact",
                "mu_strategy": "adaptive",
                "bound_relax_factor": 0.0,
                "honor_original_bounds": "yes",
            },
        }
        if compiled:
            opts.update({"jit": True, "compiler": "shell", "jit_options": {"flags": ["-O2"], "verbose": False}})
        self.solver = ca.nlpsol("alloc_ipopt", "ipopt", self.problem.nlp, opts)

    def solve(self, x, tau_d, delta_prev, delta_init=None, roll_d: float = 0.0, p_free=None) -> AllocationResult:
        """Allocate ``tau_d`` at state ``x`` (roll moment ``roll_d``, 0 = eq. 59).

        ``p_free``: the free parameters of a model built with ``free=(...)``
        (default nominal): the forces at p_free, the bounds ``problem.bounds(P)``
        (the reference the C solver's p_free is checked against).

        Never raises for bad numbers: NaN/inf inputs, or finite inputs at
        which the model's forces are not finite (u = 0, 1e300), give ``status
        = "invalid_input"`` and the previous deflections clipped to the bounds
        (zero where those are not finite). Targets beyond 1e6 scales are
        pulled in along their direction (as in the C). Wrong shapes raise
        ValueError naming the argument.
        """
        pr = self.problem
        P, x0, invalid, tau_given, note = self._prepare(x, tau_d, delta_prev, delta_init, roll_d, "ipopt", p_free)
        if invalid is not None:
            return invalid
        lbx, ubx = pr.bounds_at(P)
        t0 = time.perf_counter()
        sol = self.solver(x0=x0, p=P, lbx=lbx, ubx=ubx, lbg=0.0, ubg=0.0)
        dt = time.perf_counter() - t0
        stats = self.solver.stats()
        delta = np.clip(np.array(sol["x"]).ravel(), lbx, ubx)
        status = stats.get("return_status", "?")
        solved = _Solved(delta, status in _IPOPT_OK, status, int(stats.get("iter_count", 0)), dt, float(sol["f"]),
                         "ipopt", float(sol["lam_g"]), np.array(sol["lam_x"]).ravel())
        return self._finish(solved, P, tau_given, note)

    def _prepare(self, x, tau_d, delta_prev, delta_init, roll_d, solver, p_free=None):
        """(P, warm start, None, (tau_d, roll_d) as given, note), or (None, None, result, None, "")
        for invalid inputs. P may hold the target pulled in (``precondition``)."""
        pr = self.problem
        x, tau_d, delta_prev, roll_d = check_inputs(x, tau_d, delta_prev, roll_d)
        if delta_init is not None:
            delta_init = check_vector("delta_init", delta_init, DEFLECTIONS.size)
        P = pr.pack(x, tau_d, delta_prev, roll_d, pr.model.p_free_value(p_free))
        lbx, ubx = pr.bounds_at(P)
        safe = np.clip(np.where(np.isfinite(delta_prev), delta_prev, 0.0), lbx, ubx)

        def invalid(why):
            return None, None, AllocationResult(
                safe, np.full(4, np.nan), np.full(4, np.nan), float("nan"), False, "invalid_input", why,
                solver=solver), None, ""

        if not np.all(np.isfinite(P)):
            return invalid("state, target or previous deflections contain NaN or inf")
        x0 = np.clip(delta_prev if delta_init is None else np.where(np.isfinite(delta_init), delta_init, 0.0),
                     lbx, ubx)
        with np.errstate(all="ignore"):
            cond = pr.precondition(P, x0)
        if cond is None:
            return invalid("invalid input: model forces not finite or out of range at these inputs")
        P, note = cond
        return P, x0, None, (tau_d, roll_d), note

    def _finish(self, solved: _Solved, P, tau_given, note) -> AllocationResult:
        """The result of a solve: its residual against ``tau_given`` = (tau_d, roll_d) as given, and
        its status (converged, not_converged, unreachable) with the reason."""
        pr = self.problem
        delta, solver_ok, solver_status = solved.delta, solved.ok, solved.status
        tau_given, roll_given = tau_given
        tau, _, roll = (np.array(v).ravel() for v in pr.residuals(delta, P))
        resid = tau - tau_given  # against the target as given (P may hold it pulled in)
        scaled = np.abs(resid) / pr.scales
        roll_err = abs(float(roll[0]) - roll_given) / pr.moment_scale
        if not solver_ok:
            status, ok, reason = "not_converged", False, f"solver stopped: {solver_status}"
        elif not roll_err <= ROLL_TOL:  # never a good status with the roll equality broken
            status, ok, reason = "not_converged", False, (f"roll equality not met: |M_x - roll_d| = "
                                                          f"{roll_err:.2e} of the moment scale > {ROLL_TOL:g}")
        elif np.max(scaled) > self.reach_tol:
            worst = int(np.argmax(scaled))
            names = ("F_h", "M_h", "F_L", "M_L")
            at = [n for n, d, u in zip(("delta_psi", "delta_theta", "delta_r1", "delta_r2", "delta_e3", "delta_e4"),
                                        delta, pr.ubx) if abs(abs(d) - u) < 1e-9]
            status, ok = "unreachable", False
            reason = (f"target not reachable within the bounds: {names[worst]} misses by "
                      f"{resid[worst]:.4g} ({scaled[worst]:.2e} of scale)"
                      + (f"; at limit: {', '.join(at)}" if at else ""))
        else:
            status, ok, reason = "converged", True, ""
        if note:
            reason = f"{reason}; {note}" if reason else note
        return AllocationResult(delta, tau, resid, float(roll[0]), ok, status, reason, solved.iterations,
                                solved.solve_time_s, solved.objective, solved.solver, solved.lam_g, solved.lam_x)
