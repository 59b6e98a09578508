"""The control-allocation problem, paper eqs. (58)-(59), built once.

Given the vehicle state ``x`` (which sets the flow angles, fin efficiencies
and cavity offsets), the desired generalized forces
``tau_d = (F_h, M_h, F_L, M_L)`` and the previous deflections ``delta_prev``,
find the six deflections ``delta`` that solve

    min   sum_i w_i ((tau_i(x, delta) - tau_d,i)/s_i)^2
          + mu sum_j ((delta_j - delta_prev,j)/delta_max,j)^2
    s.t.  (M_x(x, delta) - M_x,d) / M_scale = 0                (59)
          -delta_max <= delta <= delta_max

``tau`` and ``M_x`` are the cavitator + fin parts of the model's
``actuators`` function (the same symbolic forces the simulator uses), so
every derivative is exact. The scales ``s = (F, M, F, M)`` with
``F = 1/2 rho S_n C_x V^2`` (the cavitator drag, 2698 N) and ``M = F L_b``
make the four residuals comparable. ``mu`` is small (1e-6 by default), the
standard weighted-least-squares allocation weighting: for a reachable target
the residual is of order mu (|delta - delta_prev|/delta_max) relative to the
scale, and the regularisation picks the one solution of the remaining
freedom (6 unknowns, 4 targets, 1 equality) closest to the previous step.

The parameter vector of the NLP is
``P = [x (12), tau_d (4), delta_prev (6), M_x,d (1)]``. ``M_x,d = 0`` is the
paper's roll equality (59); the closed loop may set it to a roll-damping
moment (zero whenever roll angle and rate are zero, see docs/control.md).

Free parameters: for a model built with ``free=(...)`` the parameter vector
is ``P = [x, tau_d, delta_prev, M_x,d, p_free]`` (p_free last, layout
``model.free_layout``), and the deflection limits in p_free become run-time bounds:
:attr:`AllocationProblem.bounds` gives ``(lbx, ubx)`` as a function of P, to
pass to the solver at each call. The residual scales (F, M) stay fixed at the
nominal parameters (a normalisation, not physics); the regularisation is
normalised by the run-time limits. For the nominal model P, the bounds and
every expression are exactly those above.
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np

from ..checks import real_scalar, real_vector
from ..layout import DEFLECTIONS, STATE, Layout
from ..model import VehicleModel
from ..physics.cavitator import straight_drag
from ..free_params import FREE_PARAMETERS, symbolic_params

__all__ = ["TARGETS", "AllocationWeights", "AllocationProblem", "check_inputs", "TARGET_CLIP", "MODEL_RANGE", "REACH_TOL",
           "ROLL_TOL", "KKT_TOL"]

# Scaled allocation residual (max |tau - tau_d| / scale) counted as "target met",
# by the allocators, the generated C and the run summaries alike.
REACH_TOL = 1e-4
# |M_x - M_x,d| / M_scale of every result whose status is good (converged or
# unreachable/clipped), by every allocator: 1e-8 of the moment scale (5e-5 N m).
ROLL_TOL = 1e-8
# the KKT conditions hold: stationarity and roll violation below this, in scaled units
# (every SQP allocator and the C solver)
KKT_TOL = 1e-8

# Shared with the C solver (allocation/templates/supercav_alloc.c): a target more
# than TARGET_CLIP scales from what the actuators produce at the warm start is
# pulled in along its direction (the best fit changes by ~1/TARGET_CLIP
# relative, nothing overflows); model forces or slopes beyond MODEL_RANGE
# scales are refused as outside the model's range.
TARGET_CLIP = 1e6
MODEL_RANGE = 1e100


def check_vector(name: str, v, n: int) -> np.ndarray:
    """``v`` as a contiguous float array of shape (n,) (a row or column vector of
    that length, e.g. a CasADi DM, is accepted); NaN and inf pass (the solvers give
    them a status). ValueError naming ``name`` otherwise (:func:`~supercav_casadi.checks.real_vector`)."""
    return real_vector(name, v, n, finite=False)


def check_inputs(x, tau_d, delta_prev, roll_d=0.0):
    """``(x, tau_d, delta_prev, roll_d)`` as float arrays of shapes (12,), (4,),
    (6,) and a float; ValueError naming the argument otherwise (None, bool,
    complex, strings, 10**400, a wrong shape: :mod:`supercav_casadi.checks`).

    A row or column vector of the right length (e.g. a CasADi DM) is accepted.
    NaN/inf values are not refused here: they give a status, not an error.
    ``roll_d = None`` is refused like any other non-number, by every allocator.
    """
    out = [check_vector(name, v, n) for name, v, n in
           (("x", x, STATE.size), ("tau_d", tau_d, TARGETS.size), ("delta_prev", delta_prev, DEFLECTIONS.size))]
    return out[0], out[1], out[2], real_scalar("roll_d", roll_d, finite=False)


TARGETS = Layout(
    "tau",
    ("F_h", "M_h", "F_L", "M_L"),
    ("N", "N m", "N", "N m"),
    (
        "lateral force F_z of cavitator + fins (eq. 31/52)",
        "yaw moment M_y of cavitator + fins (eq. 29/51)",
        "vertical force F_y of cavitator + fins (eq. 40)",
        "pitch moment M_z of cavitator + fins (eq. 36)",
    ),
)


@dataclass(frozen=True)
class AllocationWeights:
    """Weights of the allocation objective.

    Attributes
    ----------
    w : tuple of 4 floats
        Weights of the scaled residuals of (F_h, M_h, F_L, M_L). The moments
        weigh 100 times the forces: when the actuators saturate, a yaw or pitch
        moment error makes the attitude run away (measured: at 32 deg/s with
        equal weights the allocation traded the yaw moment for side force and
        the vehicle spun up to 300 deg/s in 0.1 s), while a force error only
        lets the vehicle sideslip, which the sway loop corrects. For reachable
        targets the weights do not change the solution.
    mu : float
        Weight of the regularisation towards the previous deflections.
    """

    w: tuple[float, float, float, float] = (1.0, 100.0, 1.0, 100.0)
    mu: float = 1e-6

    def __post_init__(self):
        if len(self.w) != 4 or any(not np.isfinite(v) or v <= 0 for v in self.w):
            raise ValueError(f"AllocationWeights.w must be 4 positive numbers, got {self.w}")
        if not (np.isfinite(self.mu) and self.mu > 0):
            raise ValueError(f"AllocationWeights.mu must be > 0, got {self.mu}")


class AllocationProblem:
    """The symbolic allocation NLP for one vehicle model.

    Attributes
    ----------
    model : VehicleModel
    weights : AllocationWeights
    scales : np.ndarray, shape (4,)
        (F, M, F, M) scales of the residuals [N, N m].
    moment_scale : float
        M_scale of the roll equality [N m].
    lbx, ubx : np.ndarray
        Deflection bounds [rad] at the nominal parameters.
    lbx_P, ubx_P : ca.SX
        The bounds as expressions of P (constants unless a limit is free).
    bounds : ca.Function
        ``(P) -> (lbx, ubx)``: the run-time bounds of the NLP.
    nlp : dict
        ``{"x", "p", "f", "g"}`` SX expressions for ``ca.nlpsol``.
    residuals : ca.Function
        ``(delta, P) -> (tau, residual, roll)``.
    n_p : int
        Size of P (23 without free parameters, 23 + p_free size with).
    p_free_model : tuple of int
        Indices into p_free of the free *model* parameters (m0, sigma, C_x0:
        the entries the forces depend on), in p_free's order; empty when none
        is free. The C solver takes exactly these at run time
        (:meth:`model_functions`, :meth:`model_p_free`).
    """

    n_p = STATE.size + TARGETS.size + DEFLECTIONS.size + 1

    def __init__(self, model: VehicleModel, weights: AllocationWeights | None = None):
        self.model = model
        self.weights = weights or AllocationWeights()
        p = model.params
        F = straight_drag(p)
        self.force_scale = F
        self.moment_scale = F * p.L_b
        self.scales = np.array([F, F * p.L_b, F, F * p.L_b])
        self.ubx = np.array(p.deflection_limits)
        self.lbx = -self.ubx
        self.free_layout = model.free_layout
        self.p_free_model = tuple(i for i, n in enumerate(self.free_layout.names) if FREE_PARAMETERS[n].where == "model")
        n_base = type(self).n_p
        self.n_p = n_base + self.free_layout.size

        delta = DEFLECTIONS.sym()
        P = ca.SX.sym("P", self.n_p)
        x, tau_d, delta_prev, roll_d = self.split(P)
        p_free = P[n_base:]  # (0,) for the nominal model; its limits are then numbers
        tau, roll = model.actuators(x, delta, p_free)
        ubx_P = ca.vertcat(*symbolic_params(p, self.free_layout, ca.vertsplit(p_free)).deflection_limits)
        self.ubx_P, self.lbx_P = ubx_P, -ubx_P
        self.bounds = ca.Function("alloc_bounds", [P], [self.lbx_P, self.ubx_P], ["P"], ["lbx", "ubx"])
        res = (tau - tau_d) / ca.DM(self.scales)
        w = ca.DM(self.weights.w)
        step = (delta - delta_prev) / ubx_P
        f = ca.dot(w * res, res) + self.weights.mu * ca.dot(step, step)
        g = (roll - roll_d) / self.moment_scale
        self.delta_sym, self.P_sym = delta, P
        self.f, self.g, self.res = f, g, res
        self.nlp = {"x": delta, "p": P, "f": f, "g": g}
        self.residuals = ca.Function(
            "alloc_residuals", [delta, P], [tau, tau - tau_d, roll], ["delta", "P"], ["tau", "residual", "roll"]
        )

    @staticmethod
    def split(P):
        n1 = STATE.size
        n2 = n1 + TARGETS.size
        n3 = n2 + DEFLECTIONS.size
        return P[:n1], P[n1:n2], P[n2:n3], P[n3]

    def pack(self, x, tau_d, delta_prev, roll_d=0.0, p_free=None) -> np.ndarray:
        """Parameter vector P from its parts (numeric); ``p_free`` defaults to nominal."""
        th = self.model.p_free_nominal if p_free is None else np.ravel(p_free)
        if th.size != self.free_layout.size:
            if not self.free_layout.size:
                raise ValueError("this allocation problem's model has no free parameters (build it with free=(...))")
            raise ValueError(f"p_free has {th.size} entries, the model's free parameters "
                             f"{list(self.free_layout.names)} {self.free_layout.size}")
        parts = [np.ravel(x), np.ravel(tau_d), np.ravel(delta_prev), np.ravel(roll_d), th]
        return np.concatenate(parts).astype(float)

    def bounds_at(self, P) -> tuple[np.ndarray, np.ndarray]:
        """Numeric ``(lbx, ubx)`` [rad] for a parameter vector P."""
        lb, ub = self.bounds(ca.DM(P))
        return np.array(lb).ravel(), np.array(ub).ravel()

    def model_p_free(self, p_free=None) -> np.ndarray:
        """The free model parameters (:attr:`p_free_model` entries) of a full p_free
        (default nominal): what the C solver takes as its ``p_free``."""
        th = self.model.p_free_nominal if p_free is None else np.asarray(p_free, dtype=float).ravel()
        return np.array([th[i] for i in self.p_free_model], dtype=float)

    def model_functions(self, cse: bool = True) -> tuple[ca.Function, ca.Function, ca.Function, ca.Function]:
        """Pure SX functions of ``(delta, x)`` for the hand-written C solver.

        ``alloc_model_value -> (tau, roll)``, ``alloc_model_jac -> (tau,
        jac_tau (4x6), roll, grad_roll (6))``, ``alloc_model_hess -> hess
        (30x6)``: the Hessians of tau_0..3 and of the roll moment stacked
        (block i = rows 6i..6i+5), all dense, and ``alloc_model_roll -> (roll,
        grad_roll)``, the roll moment [N m] and its slopes [N m / rad] alone
        (the final projection on eq. 59). They depend on the model only (no
        target, weights or scales), so their generated C keeps no state.

        Every function is built with common subexpressions merged (CasADi's
        ``cse``; ``cse=False``: as written, for comparison): each sin/cos of a deflection or angle and each force term is
        evaluated once per call. Merging repeats the same floating-point
        operations on the same operands, so every output keeps its bits, and
        the outputs a function shares with another (roll, grad_roll) come out
        bit for bit the same from either.

        Free parameters: the deflection limits (and scenario entries) do not
        enter the forces; the C takes the limits at run time
        (``supercav_alloc_solve_opt``, ``delta_max``), and the functions keep
        the inputs ``(delta, x)``. Free *model* parameters (m0, sigma, C_x0:
        :attr:`p_free_model`) enter them: each function then takes a third
        input ``p_free`` holding just those entries (:meth:`model_p_free`), and
        the C passes it through (``supercav_alloc_solve_theta``).
        """
        d = self.delta_sym
        x = ca.SX.sym("x", STATE.size)
        ins, names = [d, x], ["delta", "x"]
        if self.p_free_model:
            th_m = ca.SX.sym("p_free", len(self.p_free_model))
            # the other entries (limits, scenario) do not enter the forces: fixed at nominal
            full = [th_m[self.p_free_model.index(i)] if i in self.p_free_model else ca.SX(v)
                    for i, v in enumerate(self.model.p_free_nominal)]
            tau, roll = self.model.actuators(x, d, ca.vertcat(*full))
            ins, names = [*ins, th_m], [*names, "p_free"]
        else:
            tau, roll = self.model.actuators(x, d, ca.DM(self.model.p_free_nominal))
        jt = ca.densify(ca.jacobian(tau, d))
        gr = ca.densify(ca.gradient(roll, d))
        hs = [ca.densify(ca.hessian(tau[i], d)[0]) for i in range(TARGETS.size)]
        hs.append(ca.densify(ca.hessian(roll, d)[0]))
        cse = {"cse": bool(cse)}
        value = ca.Function("alloc_model_value", ins, [tau, roll], names, ["tau", "roll"], cse)
        jac = ca.Function("alloc_model_jac", ins, [tau, jt, roll, gr], names, ["tau", "jac_tau", "roll", "grad_roll"],
                          cse)
        hess = ca.Function("alloc_model_hess", ins, [ca.vertcat(*hs)], names, ["hess"], cse)
        roll_f = ca.Function("alloc_model_roll", ins, [roll, gr], names, ["roll", "grad_roll"], cse)
        return value, jac, hess, roll_f

    def precondition(self, P, delta0):
        """The C solver's input rule, for the Python solvers.

        Returns ``(P, note)`` with a target more than ``TARGET_CLIP`` scales
        from what the actuators give at ``delta0`` pulled in along its
        direction, or ``None`` when the model's forces or slopes at ``delta0``
        are not finite or beyond ``MODEL_RANGE`` (e.g. u = 0, u = 1e300): such
        inputs are invalid. Works with free parameters (p_free in P).
        """
        if getattr(self, "_slopes", None) is None:
            d, Pv = self.delta_sym, self.P_sym
            self._slopes = ca.Function("alloc_slopes", [d, Pv], [ca.jacobian(self.res, d), ca.gradient(self.g, d)])
        P = np.array(P, dtype=float)
        tau0, _, roll0 = (np.array(v, dtype=float).ravel() for v in self.residuals(delta0, P))
        jr, gr = (np.array(v, dtype=float) for v in self._slopes(delta0, P))
        roll0 = float(roll0[0])
        values = np.concatenate([tau0, jr.ravel(), [roll0], gr.ravel()])
        if not np.all(np.isfinite(values)) or np.max(np.abs(jr)) > MODEL_RANGE:
            return None
        n1, n2 = STATE.size, STATE.size + TARGETS.size
        n3 = n2 + DEFLECTIONS.size
        note = ""
        tau_d, roll_d = P[n1:n2], P[n3]
        emax = float(np.max(np.abs((tau_d - tau0) / self.scales)))
        if emax > TARGET_CLIP:
            P[n1:n2] = tau0 + (tau_d - tau0) * (TARGET_CLIP / emax)
            note = f"target beyond {TARGET_CLIP:g} scales pulled in along its direction"
        if abs(roll_d - roll0) / self.moment_scale > TARGET_CLIP:
            P[n3] = roll0 + np.sign(roll_d - roll0) * TARGET_CLIP * self.moment_scale
            note = f"target beyond {TARGET_CLIP:g} scales pulled in along its direction"
        return P, note

    def kkt_function(self) -> ca.Function:
        """``(delta, lam_g, lam_x, P) -> (stationarity, roll_violation, bound_violation)``.

        Infinity norms of the KKT conditions of the NLP (scaled units), used
        to judge convergence of solvers that do not report it reliably.
        """
        lam_g = ca.SX.sym("lam_g")
        lam_x = ca.SX.sym("lam_x", DEFLECTIONS.size)
        grad = ca.gradient(self.f, self.delta_sym) + ca.jacobian(self.g, self.delta_sym).T * lam_g + lam_x
        bound = ca.fmax(ca.fmax(self.delta_sym - self.ubx_P, self.lbx_P - self.delta_sym), 0)
        return ca.Function(
            "alloc_kkt",
            [self.delta_sym, lam_g, lam_x, self.P_sym],
            [ca.norm_inf(grad), ca.fabs(self.g), ca.norm_inf(bound)],
            ["delta", "lam_g", "lam_x", "P"],
            ["stationarity", "roll_violation", "bound_violation"],
        )
