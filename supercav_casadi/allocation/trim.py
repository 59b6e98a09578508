"""Steady level turn trim and the maximum feasible yaw rate (paper Section 4.1).

The trim is the motion the paper's controllers hold: surge speed V, no sway
and no heave (w = v = 0, eqs. 31, 40), zero pitch and roll (eq. 36, eq. 59),
turning at a constant yaw rate q = Omega (p = r = 0). The unknowns are the six
deflections; the conditions are that every acceleration is zero,

    v_dot = w_dot = p_dot = q_dot = r_dot = 0      (u_dot = 0 by the thrust),

with the cavity memory at its exact steady value (``steady_memory``), and no
planing (transom clearance >= 0). Five equations for six unknowns: the trim
is the one with the smallest ``sum (delta_j/delta_max,j)^2``.

The maximum yaw rate is the largest Omega for which this set is non-empty:
an NLP in (delta, Omega) that maximises Omega, cross-checked by bisection on
the trim's feasibility.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import casadi as ca
import numpy as np

from ..layout import DEFLECTIONS, DISTURBANCE, STATE
from ..model import VehicleModel
from ..physics.cavitator import straight_drag
from ..physics.rigid_body import inertia
from ..free_params import symbolic_params

__all__ = ["TrimResult", "TurnTrim", "MaxYawRateResult", "max_yaw_rate", "default_disturbed_yaw_rate"]

_ACC = [STATE.index(k) for k in ("v", "w", "p", "q", "r")]
_IPOPT_OK = {"Solve_Succeeded", "Solved_To_Acceptable_Level"}


@dataclass
class TrimResult:
    """A steady-turn trim.

    Attributes
    ----------
    yaw_rate : float [rad/s]
    feasible : bool
        Solver converged, every acceleration zero to tolerance, no planing.
    delta : np.ndarray (6,) [rad]
    fin_efficiency : np.ndarray (4,)
    thrust : float [N]
    max_equation_residual : float
        Largest |acceleration| of v, w (m/s^2) and p, q, r (rad/s^2).
    roll_moment : float [N m]
    planing : bool
    transom_clearance : float [m]
    status : str
    fin_offset : np.ndarray (2,) [m]
    """

    yaw_rate: float
    feasible: bool
    delta: np.ndarray
    fin_efficiency: np.ndarray
    thrust: float
    max_equation_residual: float
    roll_moment: float
    planing: bool
    transom_clearance: float
    status: str
    fin_offset: np.ndarray = field(default_factory=lambda: np.zeros(2))

    def as_dict(self) -> dict:
        return {
            "yaw_rate_deg_s": math.degrees(self.yaw_rate),
            "feasible": bool(self.feasible),
            "deflections_deg": {k: math.degrees(v) for k, v in zip(DEFLECTIONS.names, self.delta)},
            "fin_efficiency": dict(zip(("r1", "r2", "e3", "e4"), map(float, self.fin_efficiency))),
            "thrust_N": float(self.thrust),
            "max_equation_residual": float(self.max_equation_residual),
            "roll_moment_Nm": float(self.roll_moment),
            "planing": bool(self.planing),
            "transom_clearance_m": float(self.transom_clearance),
            "fin_offset_m": {"Delta_y": float(self.fin_offset[0]), "Delta_z": float(self.fin_offset[1])},
            "status": self.status,
        }


def _turn_state(Omega, p):
    """Symbolic/numeric level-turn state with yaw rate Omega."""
    x = ca.SX.zeros(STATE.size) if isinstance(Omega, ca.SX) else np.zeros(STATE.size)
    x[STATE.index("u")] = p.V
    x[STATE.index("q")] = Omega
    return x


class TurnTrim:
    """Trim NLPs for one vehicle model, built once.

    Parameters
    ----------
    model : VehicleModel
        With free parameters (``model.free_layout`` not empty) the NLPs take p_free
        as a parameter: every method accepts ``p_free=`` (default: nominal) and
        the deflection limits in p_free are run-time bounds of the NLPs.
    t : float
        Time [s] at which the mass is taken (m(t) = m0 + mdot t).
    residual_tol : float
        Largest acceleration [m/s^2 or rad/s^2] accepted as zero.

    Attributes
    ----------
    ubx : np.ndarray (6,)
        Nominal deflection limits [rad] (:meth:`limits` gives them for a p_free).
    p_free_read : tuple of int
        The entries of p_free (``model.free_layout`` order) the trim NLP depends on
        (structurally: its objective, the accelerations and transom clearance, the bounds):
        the vehicle's parameters and the deflection limits, never a controller gain or
        guidance setting. Two p_free equal in these entries have the same trims.
    max_nlp : dict
        The max-yaw-rate NLP ``{"x": (delta, Omega), "f", "g", "p": p_free}``
        and its bounds ``lbx``/``ubx`` as expressions of p_free (for
        :mod:`supercav_casadi.allocation.sensitivity`).
    """

    def __init__(self, model: VehicleModel, t: float = 0.0, residual_tol: float = 1e-8):
        self.model = model
        self.t = float(t)
        self.residual_tol = residual_tol
        p = model.params
        self.ubx = np.array(p.deflection_limits)
        F = straight_drag(p)
        m = p.m0 + p.mdot * self.t
        J = inertia(p)
        # scale accelerations into force / moment units relative to the cavitator drag
        # (a fixed normalisation at the nominal parameters, also for a free m0)
        self.eq_scale = np.array([m / F, m / F, J[0] / (F * p.L_b), J[1] / (F * p.L_b), J[2] / (F * p.L_b)])

        self.layout = model.free_layout
        p_free = self.layout.sym()
        # the nominal limits are numbers (the nominal NLP's bounds stay constants)
        ubx_expr = ca.vertcat(*symbolic_params(p, self.layout, ca.vertsplit(p_free)).deflection_limits)
        self._limits_fn = ca.Function("trim_limits", [p_free], [ubx_expr], ["p_free"], ["ubx"])

        delta = DEFLECTIONS.sym()
        Omega = ca.SX.sym("Omega")
        x = _turn_state(Omega, p)
        mem = model.steady_memory(x, delta, p_free)
        xdot = model.dynamics(x, delta, mem, self.t, ca.DM.zeros(DISTURBANCE.size), p_free)
        acc = ca.vertcat(*[xdot[i] for i in _ACC])
        f_out = model.forces(x=x, delta=delta, memory=mem, t=self.t, p_free=p_free)
        clearance = f_out["transom_clearance"]
        g = ca.vertcat(acc * ca.DM(self.eq_scale), clearance / p.R_b)
        self._g_fun = ca.Function("trim_g", [delta, Omega, p_free], [acc, clearance])
        ipopt = {"print_level": 0, "sb": "yes", "tol": 1e-12, "constr_viol_tol": 1e-12, "max_iter": 500,
                 "bound_relax_factor": 0.0, "honor_original_bounds": "yes"}
        base = {"expand": True, "print_time": False, "error_on_fail": False, "ipopt": ipopt}
        step = delta / ubx_expr
        P_trim = ca.vertcat(Omega, p_free)
        self.trim_solver = ca.nlpsol("trim", "ipopt", {"x": delta, "p": P_trim, "f": ca.dot(step, step), "g": g}, base)
        z = ca.vertcat(delta, Omega)
        scale_O = 1.0  # rad/s
        max_nlp = {"x": z, "f": -Omega / scale_O + 1e-6 * ca.dot(step, step), "g": g, "p": p_free}
        self.max_solver = ca.nlpsol("max_yaw_rate", "ipopt", max_nlp, base)
        self.max_nlp = {**max_nlp, "lbx": ca.vertcat(-ubx_expr, 0.0),
                        "ubx": ca.vertcat(ubx_expr, math.radians(180.0))}
        self.n_eq = 5
        # the entries of p_free the straight trim's NLP reads: its objective, constraints and bounds
        nlp = ca.vertcat(ca.dot(step, step), g, ubx_expr)
        reads = ca.which_depends(nlp, p_free, 1, False) if p_free.numel() else []
        self.p_free_read = tuple(i for i, r in enumerate(reads) if r)

    def _p_free(self, p_free):
        """The checked p_free vector (default nominal, (0,) for the nominal model)."""
        try:
            return self.model.p_free_value(p_free)
        except ValueError as exc:
            raise ValueError(f"trim: {exc}") from None

    def limits(self, p_free=None) -> np.ndarray:
        """Deflection limits [rad] (DEFLECTIONS order) at ``p_free`` (default nominal)."""
        return np.array(self._limits_fn(self._p_free(p_free))).ravel()

    def _bounds(self):
        lbg = np.r_[np.zeros(self.n_eq), 0.0]
        ubg = np.r_[np.zeros(self.n_eq), np.inf]
        return lbg, ubg

    def evaluate(self, delta, Omega, status="evaluated", solver_ok=True, p_free=None) -> TrimResult:
        """Diagnostics of the deflections ``delta`` as a trim at yaw rate Omega."""
        p = self.model.params
        th = self._p_free(p_free)
        ubx = self.limits(th)
        x = _turn_state(Omega, p)
        mem = self.model.steady_memory(x, delta, th)
        f = self.model.forces(x=x, delta=delta, memory=mem, t=self.t, p_free=th)
        acc, clearance = (np.array(v).ravel() for v in self._g_fun(delta, Omega, th))
        resid = float(np.max(np.abs(acc)))
        clearance = float(clearance[0])
        planing = clearance < 0.0
        in_bounds = bool(np.all(np.abs(delta) <= ubx + 1e-12))
        feasible = bool(solver_ok and resid <= self.residual_tol and not planing and in_bounds)
        return TrimResult(
            float(Omega), feasible, np.asarray(delta, float).ravel(), np.array(f["fin_efficiency"]).ravel(),
            float(f["thrust"]), resid, float(f["M_fins"][0] + f["M_cavitator"][0]), planing, clearance,
            status, np.array(f["fin_offset"]).ravel(),
        )

    def solve(self, Omega: float, delta_init=None, p_free=None) -> TrimResult:
        """Trim at yaw rate ``Omega`` [rad/s] (free parameters at ``p_free``, default nominal)."""
        th = self._p_free(p_free)
        ubx = self.limits(th)
        lbg, ubg = self._bounds()
        x0 = np.zeros(6) if delta_init is None else np.clip(delta_init, -ubx, ubx)
        P = np.r_[Omega, th]
        sol = self.trim_solver(x0=x0, p=P, lbx=-ubx, ubx=ubx, lbg=lbg, ubg=ubg)
        st = self.trim_solver.stats()["return_status"]
        delta = np.clip(np.array(sol["x"]).ravel(), -ubx, ubx)
        return self.evaluate(delta, Omega, st, st in _IPOPT_OK, th)

    def bisect_max(self, hi: float = math.radians(90.0), tol: float = math.radians(0.01), p_free=None) -> float:
        """Largest feasible yaw rate [rad/s] by bisection on :meth:`solve`."""
        lo = 0.0
        if not self.solve(0.0, p_free=p_free).feasible:
            return float("nan")
        if self.solve(hi, p_free=p_free).feasible:
            return hi
        guess = None
        for _ in range(100):  # bounded even for tol <= 0
            if not hi - lo > tol:
                break
            mid = 0.5 * (lo + hi)
            r = self.solve(mid, guess, p_free=p_free)
            if r.feasible:
                lo, guess = mid, r.delta
            else:
                hi = mid
        return lo

    def solve_max(self, Omega_init: float = math.radians(20.0), p_free=None) -> "MaxYawRateResult":
        """Maximise the yaw rate over the trim set (NLP in delta and Omega)."""
        th = self._p_free(p_free)
        ubx = self.limits(th)
        lbg, ubg = self._bounds()
        start = self.solve(Omega_init, p_free=th)
        z0 = np.r_[start.delta, Omega_init]
        lbx = np.r_[-ubx, 0.0]
        ubx_z = np.r_[ubx, math.radians(180.0)]
        sol = self.max_solver(x0=z0, lbx=lbx, ubx=ubx_z, lbg=lbg, ubg=ubg, p=th)
        st = self.max_solver.stats()["return_status"]
        z = np.array(sol["x"]).ravel()
        delta, Omega = np.clip(z[:6], -ubx, ubx), float(z[6])
        trim = self.evaluate(delta, Omega, st, st in _IPOPT_OK, th)
        binding = [n for n, d, u in zip(DEFLECTIONS.names, delta, ubx) if abs(d) >= u - 1e-7]
        if trim.transom_clearance <= 1e-7:
            binding.append("no_planing (transom clearance)")
        res = MaxYawRateResult(Omega, trim, binding, st)
        res.solution = {"x": z, "lam_x": np.array(sol["lam_x"]).ravel(), "lam_g": np.array(sol["lam_g"]).ravel(),
                        "p_free": th}
        return res


@dataclass
class MaxYawRateResult:
    """The largest feasible steady yaw rate.

    Attributes
    ----------
    yaw_rate : float [rad/s]
    trim : TrimResult at that yaw rate
    binding : list of str
        Active constraints at the optimum (deflection limits, no-planing).
    status : str
        Ipopt's return status.
    bisection : float
        Cross-check by bisection [rad/s] (NaN if not run).
    solution : dict
        The NLP's primal-dual solution ``x`` (delta, Omega), ``lam_x``,
        ``lam_g`` and the ``p_free`` it was solved at (None: nominal model).
    """

    yaw_rate: float
    trim: TrimResult
    binding: list
    status: str
    bisection: float = float("nan")
    solution: dict = field(default_factory=dict, repr=False)

    def as_dict(self, V: float) -> dict:
        return {
            "max_yaw_rate_deg_s": math.degrees(self.yaw_rate),
            "turn_radius_m": V / self.yaw_rate if self.yaw_rate > 0 else float("inf"),
            "binding": list(self.binding),
            "method": "NLP (Ipopt): maximise Omega over the steady-turn trim set; cross-checked by bisection",
            "bisection_deg_s": math.degrees(self.bisection),
            "solver_status": self.status,
            "feasible": self.trim.feasible,
            "trim": self.trim.as_dict(),
        }


def max_yaw_rate(model: VehicleModel, t: float = 0.0, check: bool = True, p_free=None) -> MaxYawRateResult:
    """Maximum steady yaw rate of a model; with ``check`` also by bisection."""
    tt = TurnTrim(model, t)
    res = tt.solve_max(p_free=p_free)
    if check:
        res.bisection = tt.bisect_max(p_free=p_free)
    return res


def default_disturbed_yaw_rate(model: VehicleModel) -> float:
    """The 'maximum yaw rate' of Section 4.2 for this vehicle [rad/s]: the largest
    whole number of deg/s at least 1 deg/s below the steady-turn maximum (the
    paper flies at its stable maximum of 40 deg/s, its limit being 42)."""
    res = max_yaw_rate(model, check=False)
    return math.radians(math.floor(math.degrees(res.yaw_rate)) - 1.0)
