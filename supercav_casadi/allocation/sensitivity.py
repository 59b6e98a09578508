"""Exact sensitivity of the maximum steady yaw rate to the vehicle parameters.

The maximum yaw rate is the optimal value of the NLP of
:meth:`~supercav_casadi.allocation.trim.TurnTrim.solve_max`,

    max  Omega  (minus 1e-6 sum (delta/delta_max)^2)
    s.t. v_dot = w_dot = p_dot = q_dot = r_dot = 0,  transom clearance >= 0,
         -delta_max(p_free) <= delta <= delta_max(p_free),

built with the free parameters p_free as NLP parameters (``free=(...)``) and
the deflection limits as run-time bounds. At the solution the active set is
fixed (the equalities, the constraints with a non-zero multiplier: the two
rudder limits in the default vehicle, the no-planing constraint at large
sigma) and the implicit-function theorem on the KKT system gives the exact
derivative of the primal-dual solution with respect to p_free:

    [ H    J_A^T  E_B^T ] [dz  ]     [ d(grad_z L)/d p_free ]
    [ J_A  0      0     ] [dlam] = - [ d g_A / d p_free     ]
    [ E_B  0      0     ] [dmu ]     [ -d b_B / d p_free    ]

with H the exact Hessian of the Lagrangian, J_A the Jacobian of the active
constraints, E_B the rows of the identity picking the variables at a bound
and b_B(p_free) those bounds. ``dOmega/dtheta`` is the last row of dz. Every
matrix is an exact CasADi derivative (SX); only the linear solve is numeric.

Two independent checks are provided: the envelope theorem (the derivative of
the optimal value is the partial derivative of the Lagrangian, from the
multipliers alone) and central finite differences of the envelope, rebuilding
the model from the parameter file with one value changed
(:func:`finite_difference`).
"""

from __future__ import annotations

import math

import casadi as ca
import numpy as np

from ..layout import DEFLECTIONS
from ..model import VehicleModel
from ..params import VehicleParams
from ..free_params import FREE_PARAMETERS, params_with
from .trim import MaxYawRateResult, TurnTrim, max_yaw_rate

__all__ = ["SENSITIVITY_PARAMETERS", "MaxYawRateSensitivity", "finite_difference", "sensitivity_table",
           "format_sensitivity_table"]

# the vehicle parameters of the table, as declared in FREE_PARAMETERS (the scenario entries of p_free
# do not enter a steady turn)
SENSITIVITY_PARAMETERS = tuple(n for n, f in FREE_PARAMETERS.items() if f.sensitivity)

_ACTIVE_MULT = 1e-10  # a constraint with a smaller multiplier is treated as inactive
_ACTIVE_GAP = 1e-7  # [rad] / scaled units: how close to its bound an active constraint must be
_ZERO_SENS = 1e-12  # [rad/s per SI unit]: a derivative below this is zero (a limit that does not bind)


_LIMITED = {  # deflections each limit parameter bounds
    "delta_psi_max": ("delta_psi",), "delta_theta_max": ("delta_theta",), "delta_r_max": ("delta_r1", "delta_r2"),
    "delta_e_max": ("delta_e3", "delta_e4"), "delta_f_max": ("delta_r1", "delta_r2", "delta_e3", "delta_e4"),
}


def _refuse_scenario(names) -> None:
    bad = [n for n in names if n in FREE_PARAMETERS and not FREE_PARAMETERS[n].vehicle]
    if bad:
        raise ValueError(f"{', '.join(bad)}: closed-loop quantities do not enter a steady turn; "
                         f"vehicle parameters: {', '.join(n for n, f in FREE_PARAMETERS.items() if f.vehicle)}")


def _display(name: str):
    """(unit shown, factor from SI to the unit shown) of a free parameter."""
    unit = FREE_PARAMETERS[name].unit
    return ("deg", 180.0 / math.pi) if unit == "rad" else (unit, 1.0)


class MaxYawRateSensitivity:
    """The max-yaw-rate NLP of a parametric model and its exact sensitivities.

    Parameters
    ----------
    params : VehicleParams
        Nominal parameters.
    free : sequence of str
        Free parameters (default :data:`SENSITIVITY_PARAMETERS`).
    t : float
        Time [s] at which the mass is taken.

    Attributes
    ----------
    model : VehicleModel
        Built once with ``free``; every evaluation at another p_free reuses it.
    trim : TurnTrim
    """

    def __init__(self, params: VehicleParams, free=SENSITIVITY_PARAMETERS, t: float = 0.0):
        _refuse_scenario(free)
        self.model = VehicleModel.build(params, free=tuple(free))
        self.trim = TurnTrim(self.model, t)
        nlp = self.trim.max_nlp
        z, th, f, g = nlp["x"], nlp["p"], nlp["f"], nlp["g"]
        lam_g = ca.SX.sym("lam_g", g.numel())
        lag = f + ca.dot(lam_g, g)
        grad = ca.gradient(lag, z)
        self._kkt_parts = ca.Function(
            "max_yaw_rate_kkt_parts",
            [z, lam_g, th],
            [ca.jacobian(grad, z), ca.jacobian(grad, th), g, ca.jacobian(g, z), ca.jacobian(g, th),
             nlp["lbx"], nlp["ubx"], ca.jacobian(nlp["lbx"], th), ca.jacobian(nlp["ubx"], th), ca.gradient(f, th)],
            ["z", "lam_g", "p_free"],
            ["H", "H_theta", "g", "J", "J_theta", "lbx", "ubx", "dlbx", "dubx", "df_theta"],
        )
        self.lbg, self.ubg = self.trim._bounds()

    @property
    def names(self) -> tuple[str, ...]:
        return self.model.free_layout.names

    def p_free(self, **values) -> np.ndarray:
        """p_free with some entries changed from nominal (SI units)."""
        return self.model.p_free_of(**values)

    def solve(self, p_free=None) -> MaxYawRateResult:
        """The maximum steady yaw rate at ``p_free`` (default nominal)."""
        return self.trim.solve_max(p_free=p_free)

    def derivatives(self, res: MaxYawRateResult) -> dict:
        """Exact dOmega_max/dtheta at a solution of :meth:`solve` (implicit-function theorem).

        Returns
        -------
        dict with ``d_yaw_rate`` (np.ndarray, rad/s per SI unit of each p_free
        entry), ``envelope`` (the same from the envelope theorem, value
        derivative of the NLP: agrees to the 1e-6 regularisation),
        ``active_constraints`` (names) and ``multipliers`` (name -> value).

        Raises
        ------
        ValueError
            If the solution is not feasible (no derivative to take) or the
            KKT matrix is singular with this active set (a degenerate point).
        """
        if not res.trim.feasible:
            raise ValueError(f"no sensitivity at an infeasible maximum ({res.status})")
        sol = res.solution
        z, lam_g, lam_x, th = sol["x"], sol["lam_g"], sol["lam_x"], sol["p_free"]
        H, H_th, g, J, J_th, lbx, ubx, dlbx, dubx, df_th = (np.array(v) for v in self._kkt_parts(z, lam_g, th))
        lbx, ubx, g, df_th = lbx.ravel(), ubx.ravel(), g.ravel(), df_th.ravel()
        n, n_th = z.size, th.size
        names_z = list(DEFLECTIONS.names) + ["Omega"]
        names_g = ["v_dot", "w_dot", "p_dot", "q_dot", "r_dot", "no_planing (transom clearance)"]
        eq = self.lbg == self.ubg
        act_g = [i for i in range(g.size) if eq[i] or (abs(lam_g[i]) > _ACTIVE_MULT
                                                       and min(abs(g[i] - self.lbg[i]), abs(g[i] - self.ubg[i])) < _ACTIVE_GAP)]
        act_b, db = [], []
        for i in range(n):
            if lam_x[i] > _ACTIVE_MULT and abs(z[i] - ubx[i]) < _ACTIVE_GAP:
                act_b.append(i)
                db.append(dubx[i])
            elif lam_x[i] < -_ACTIVE_MULT and abs(z[i] - lbx[i]) < _ACTIVE_GAP:
                act_b.append(i)
                db.append(dlbx[i])
        E = np.zeros((len(act_b), n))
        for k, i in enumerate(act_b):
            E[k, i] = 1.0
        J_A = J[act_g, :]
        m_a, m_b = len(act_g), len(act_b)
        K = np.block([
            [H, J_A.T, E.T],
            [J_A, np.zeros((m_a, m_a + m_b))],
            [E, np.zeros((m_b, m_a + m_b))],
        ])
        rhs = -np.vstack([H_th, J_th[act_g, :], -np.array(db).reshape(m_b, n_th)])
        if np.linalg.matrix_rank(K) < K.shape[0]:
            raise ValueError("KKT matrix singular at this solution (degenerate active set): no unique derivative")
        dz = np.linalg.solve(K, rhs)
        # envelope theorem: d f*/d p_free = d_theta L = df/dtheta + lam_g^T dg/dtheta - sum_B lam_x db_B/dtheta
        df_star = df_th + lam_g[act_g] @ J_th[act_g, :] - sum(lam_x[i] * d for i, d in zip(act_b, db))
        return {
            "d_yaw_rate": dz[n - 1, :],
            "d_delta": dz[: n - 1, :],
            "envelope": -np.ravel(df_star),
            "active_constraints": [names_g[i] for i in act_g if not eq[i]] + [names_z[i] for i in act_b],
            "multipliers": {**{names_g[i]: float(lam_g[i]) for i in act_g},
                            **{names_z[i]: float(lam_x[i]) for i in act_b}},
        }


def finite_difference(params: VehicleParams, name: str, rel_step: float = 1e-4, t: float = 0.0) -> float:
    """Central finite difference of the envelope, dOmega_max/d(name) [rad/s per SI unit].

    Each side rebuilds the model from ``params`` with the value changed
    (:func:`~supercav_casadi.free_params.params_with`, re-validated): independent
    of p_free, the parametric NLP and its derivatives.
    """
    if name not in FREE_PARAMETERS:
        raise ValueError(f"unknown parameter {name!r}; allowed: {sorted(FREE_PARAMETERS)}")
    _refuse_scenario((name,))
    fp = FREE_PARAMETERS[name]
    v0 = float(getattr(params, fp.fields[0]))
    h = rel_step * abs(v0)
    out = []
    for v in (v0 + h, v0 - h):
        r = max_yaw_rate(VehicleModel.build(params_with(params, **{name: v})), t=t, check=False)
        if not r.trim.feasible:
            raise ValueError(f"finite difference of {name}: maximum infeasible at {v} ({r.status})")
        out.append(r.yaw_rate)
    return (out[0] - out[1]) / (2.0 * h)


def sensitivity_table(params: VehicleParams, names=SENSITIVITY_PARAMETERS, fd: bool = False,
                      sens: MaxYawRateSensitivity | None = None) -> dict:
    """Which parameter limits the turn and by how much, at the nominal parameters.

    Returns
    -------
    dict with ``max_yaw_rate_deg_s``, ``binding``, ``multipliers`` and
    ``rows``: one per parameter with ``parameter``, ``unit`` (shown),
    ``value`` (shown unit), ``d_yaw_rate`` (deg/s per shown unit),
    ``d_yaw_rate_si`` (rad/s per SI unit), ``elasticity`` ((p/Omega)
    dOmega/dp, dimensionless: % change of the maximum per % of the parameter),
    ``envelope_theorem`` (deg/s per shown unit), ``binds`` (for a limit:
    the deflections at it; None for a model parameter), and with ``fd`` also
    ``finite_difference`` (deg/s per shown unit), ``fd_rel_error`` (None
    where the derivative is 0) and ``fd_abs_error`` (deg/s per shown unit).
    """
    sens = sens or MaxYawRateSensitivity(params, names)
    res = sens.solve()
    der = sens.derivatives(res)
    Omega = res.yaw_rate
    th = sens.model.p_free_nominal
    rows = []
    for i, n in enumerate(sens.names):
        unit, k = _display(n)
        d = float(der["d_yaw_rate"][i])
        d = 0.0 if abs(d) < _ZERO_SENS else d
        row = {
            "parameter": n,
            "unit": unit,
            "value": float(th[i]) * k,
            "d_yaw_rate": math.degrees(d) / k,
            "d_yaw_rate_si": d,
            "elasticity": d * float(th[i]) / Omega,
            "envelope_theorem": math.degrees(float(der["envelope"][i])) / k,
            # a limit binds when one of its deflections is at it; a model parameter acts through every constraint
            "binds": [b for b in res.binding if b in _LIMITED.get(n, ())] if n in _LIMITED else None,
        }
        if fd:
            dfd = finite_difference(params, n)
            row["finite_difference"] = math.degrees(dfd) / k
            # a limit that does not bind has derivative 0: compare absolutely there
            row["fd_rel_error"] = abs(dfd - d) / abs(d) if abs(d) > _ZERO_SENS else None
            row["fd_abs_error"] = math.degrees(abs(dfd - d)) / k
        rows.append(row)
    return {
        "model_file": str(params.source),
        "max_yaw_rate_deg_s": math.degrees(Omega),
        "binding": list(res.binding),
        "active_constraints": der["active_constraints"],
        "multipliers": der["multipliers"],
        "method": "implicit-function theorem on the KKT system of the max-yaw-rate NLP (active set fixed), "
                  "exact CasADi derivatives; envelope theorem and central finite differences as checks",
        "rows": rows,
    }


def format_sensitivity_table(d: dict) -> str:
    """The table as text."""
    lines = [f"max steady yaw rate {d['max_yaw_rate_deg_s']:.4f} deg/s ({d['model_file']}); "
             f"binding: {', '.join(d['binding']) or 'none'}",
             f"{'parameter':<16s} {'value':>12s} {'unit':<6s} {'d(max yaw rate)/d(param)':>26s} {'elasticity':>11s}"
             f" {'binds':<18s}"
             + (f" {'finite diff.':>13s} {'rel. err.':>9s}" if d["rows"] and "finite_difference" in d["rows"][0] else "")]
    for r in d["rows"]:
        line = (f"{r['parameter']:<16s} {r['value']:12.6g} {r['unit']:<6s} "
                f"{r['d_yaw_rate']:14.6g} deg/s per {r['unit']:<6s} {r['elasticity']:11.4f}"
                f" {'(model)' if r['binds'] is None else (','.join(r['binds']) or 'no'):<18s}")
        if "finite_difference" in r:
            err = "-" if r["fd_rel_error"] is None else f"{r['fd_rel_error']:.1e}"
            line += f" {r['finite_difference']:13.6g} {err:>9s}"
        lines.append(line)
    return "\n".join(lines)
