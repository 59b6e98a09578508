"""Free parameters: the run-time input ``p_free`` of a parametric model.

``VehicleModel.build(params, free=("sigma", "delta_r_max"))`` turns the named
parameters into the entries of one symbolic vector ``p_free`` (a
:class:`~supercav_casadi.layout.Layout` named ``"p_free"``, entries in the
order given), appended as the last input of every named model function. One
built (or compiled, or generated) function then serves every value of those
parameters. The nominal model (``free=()``) has no ``p_free`` input and is
bit-identical to a model built without this module.

Every parameter that may be free is declared once in :data:`FREE_PARAMETERS`
with everything about it: its SI unit, its unit in the study files (uncertainty
files, shown values) and the factor to SI, its physical range (the parameter
file's, :data:`~supercav_casadi.params.PHYSICAL_RANGES`, for a vehicle entry),
its calibration search range, whether the maximum-yaw-rate sensitivity table
offers it, and where it enters:

* ``model``: an input of the model functions (mass, cavity, drag);
* ``bounds``: a deflection limit, i.e. a bound of the allocation and trim
  NLPs (a run-time bound ``lbx/ubx``; the model functions carry the entry but
  do not depend on it);
* ``scenario``: a closed-loop quantity (disturbance amplitude, sensor noise),
  declared here so that one ``p_free`` layout covers a whole study; the model
  functions carry the entry and ignore it, the closed loop reads it;
* ``controller`` and ``guidance``: a design variable, a gain of a control law
  or a setting of the LOS guidance (:attr:`FreeParameter.target`: the
  :class:`~supercav_casadi.simulation.scenario.Scenario` field it replaces).
  The plant ignores it; the flight computer builds its law with the entry of
  the controller's vector ``p_free_ctrl`` in place of the scenario's number,
  so one compiled loop serves a whole tuning run. Its nominal is the loop's
  scenario value (:attr:`FreeParameter.nominal` is the default scenario's, the
  gains dataclass default, used where no scenario is at hand); its bounds,
  each with its stability or hardware reason, are in
  ``models/design/bounds.toml`` (:mod:`supercav_casadi.design_vars`). Names are
  ``<scenario table>_<scenario-file key>`` (``smc_k_psi``, ``rbf_robust_leak``,
  ``guidance_lookahead_m``): bare TOML keys and row-column suffixes, no dots.

Derived quantities follow the free parameters exactly as they follow the
parameter file (docs/model.md, "Free parameters"): ``m0`` free scales the body
density (``rho_b = rho_b,nom m0/m0,nom``, Table 1's uniform body) and with it
the inertias, J proportional to m0; ``sigma`` and ``C_x0`` free make
``C_x``, ``k``, ``L_c``, ``R_c``, the section radii at fins and transom, the
wall angle of eq. (9) and the cavity-shift coefficients of eq. (7)
expressions of p_free. The cavity-memory delay ``tau = L_b/V`` depends on
neither (the transom is L_b behind the cavitator), so a free sigma leaves the
delay buffer's length unchanged. The speed ``V`` is not a free parameter: it
sets ``tau`` and hence the buffer length of the closed loop.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields

import numpy as np

from .checks import real_array, real_scalar
from .layout import Layout
from .params import PHYSICAL_RANGES, VehicleParams

__all__ = ["FreeParameter", "FREE_PARAMETERS", "DESIGN_WHERE", "free_layout_of", "EMPTY_FREE", "symbolic_params",
           "nominal_p_free", "params_with", "check_p_free"]


@dataclass(frozen=True)
class FreeParameter:
    """One parameter that may be made a run-time input.

    Attributes
    ----------
    name : str
        Entry name in p_free.
    unit : str
        SI unit of the entry (radians for limits).
    doc : str
        What it is.
    where : str
        ``"model"``, ``"bounds"``, ``"scenario"``, ``"controller"`` or ``"guidance"`` (see the module
        docstring).
    fields : tuple of str
        The :class:`VehicleParams` fields it sets (empty for scenario entries).
    file_unit : str
        Its unit in the study files (uncertainty files; degrees for limits, deg/s for the noise).
    to_si : float
        SI value = file value * to_si.
    file_range : tuple of float, optional
        Its physical range in ``file_unit`` for a scenario entry; a vehicle entry's is its
        parameter-file range (:attr:`physical_range`).
    calibration : tuple, optional
        The calibration search range (:mod:`supercav_casadi.studies.calibrate`): ``(low, high)``
        in SI or ``("rel", low, high)`` factors of the nominal value; None: not calibrated.
    sensitivity : bool
        Offered by the max-yaw-rate sensitivity table (a vehicle entry that enters a steady turn).
    target : str
        A design variable's :class:`~supercav_casadi.simulation.scenario.Scenario` field, dotted
        into a gains table (``"smc.k_psi"``, ``"lookahead"``); empty for the other entries.
    nominal : float, optional
        A design variable's value in the default scenario (the gains dataclass default; a loop
        takes its own scenario's value instead).
    """

    name: str
    unit: str
    doc: str
    where: str
    fields: tuple[str, ...] = ()
    file_unit: str = "1"
    to_si: float = 1.0
    file_range: tuple[float, float] | None = None
    calibration: tuple | None = None
    sensitivity: bool = False
    target: str = ""
    nominal: float | None = None

    @property
    def vehicle(self) -> bool:
        """True for an entry that sets vehicle parameters (``model`` and ``bounds``)."""
        return self.where in ("model", "bounds")

    @property
    def physical_range(self) -> tuple[float, float]:
        """(low, high) in :attr:`file_unit`: the parameter file's range
        (:data:`~supercav_casadi.params.PHYSICAL_RANGES`, of the first field it sets) for a vehicle
        entry, :attr:`file_range` for a scenario entry."""
        if not self.fields:
            return self.file_range
        return next(r for k, r in PHYSICAL_RANGES.items() if k.split(".", 1)[1] == self.fields[0])


_DEG = math.pi / 180.0
_LIMIT = {"file_unit": "deg", "to_si": _DEG}

FREE_PARAMETERS: dict[str, FreeParameter] = {f.name: f for f in (
    FreeParameter("m0", "kg", "initial mass; scales rho_b and the inertias (J proportional to m0)", "model",
                  ("m0", "rho_b"), "kg", calibration=("rel", 0.5, 2.0), sensitivity=True),
    FreeParameter("sigma", "1", "cavitation number: C_x, L_c, R_c, R(x), eq. (7) coefficients", "model",
                  ("sigma",), calibration=(0.020, 0.034), sensitivity=True),
    FreeParameter("C_x0", "1", "cavitator drag coefficient at sigma = 0: C_x, L_c, R_c, eq. (7) term 3",
                  "model", ("C_x0",), calibration=(0.5, 1.2), sensitivity=True),
    FreeParameter("delta_psi_max", "rad", "cavitator yaw deflection limit (NLP bound)", "bounds",
                  ("delta_psi_max",), **_LIMIT, calibration=(1 * _DEG, 45 * _DEG), sensitivity=True),
    FreeParameter("delta_theta_max", "rad", "cavitator pitch deflection limit (NLP bound)", "bounds",
                  ("delta_theta_max",), **_LIMIT, calibration=(1 * _DEG, 45 * _DEG), sensitivity=True),
    FreeParameter("delta_r_max", "rad", "rudder deflection limit, both rudders (NLP bound)", "bounds",
                  ("delta_r_max",), **_LIMIT, calibration=(5 * _DEG, 60 * _DEG), sensitivity=True),
    FreeParameter("delta_e_max", "rad", "elevator deflection limit, both elevators (NLP bound)", "bounds",
                  ("delta_e_max",), **_LIMIT, calibration=(5 * _DEG, 60 * _DEG), sensitivity=True),
    # the four fins together: the table offers the rudders and elevators separately
    FreeParameter("delta_f_max", "rad", "all four fin limits together (rudders and elevators; NLP bound)",
                  "bounds", ("delta_r_max", "delta_e_max"), **_LIMIT, calibration=(5 * _DEG, 60 * _DEG)),
    FreeParameter("dist_amplitude", "1", "disturbance amplitude factor (1 = the scenario's), closed loop only",
                  "scenario", file_range=(1e-6, 100.0)),  # a factor on the scenario's disturbance
    FreeParameter("noise_q", "rad/s", "std of the yaw-rate sensor noise, closed loop only", "scenario",
                  file_unit="deg/s", to_si=_DEG, file_range=(0.0, 20.0)),  # a gyro worse than 20 deg/s is no gyro
)}


def _design(table: str, key: str, unit: str, doc: str, nominal: float, field: str | None = None,
            where: str = "controller") -> FreeParameter:
    """A design variable: the key ``key`` of the scenario table ``[table]`` (Scenario field ``field``)."""
    target = field if where == "guidance" else f"{table}.{field or key}"
    return FreeParameter(f"{table}_{key}", unit, doc, where, file_unit=unit, target=target, nominal=nominal)


# design variables (values: the paper's, Section 4, or ours where control/gains.py says so); the
# units are those the laws give them (gamma, lambda: [S] / [W-dot] = s^2)
FREE_PARAMETERS.update({f.name: f for f in (
    _design("smc", "C_psi", "1/s", "yaw sliding-surface slope, eq. (25)", 10.0),
    _design("smc", "k_psi", "1/s", "yaw reaching-law gain, eq. (28)", 10.0),
    _design("smc", "eps_psi", "rad/s^2", "yaw switching gain, eq. (28) (RBFNN: the initial eps_psi-hat)", 0.01),
    _design("smc", "k_w", "1/s", "sway gain, eq. (31)", 10.0),
    _design("smc", "eps_w", "m/s^2", "sway switching gain (RBFNN: the initial eps_w-hat)", 0.01),
    _design("smc", "C_theta", "1/s", "pitch sliding-surface slope, eq. (33)", 10.0),
    _design("smc", "k_theta", "1/s", "pitch reaching-law gain", 10.0),
    _design("smc", "eps_theta", "rad/s^2", "pitch switching gain", 0.01),
    _design("smc", "k_v", "1/s", "heave gain, eq. (40)", 10.0),
    _design("smc", "boundary_layer", "1", "thickness of sat, in the surface's unit (rad/s; m/s for sway)", 0.01),
    _design("rbf", "gamma_q", "s^2", "weight-law constant of eq. (46), D_q", 0.04),
    _design("rbf", "gamma_w", "s^2", "weight-law constant of eq. (46), D_w", 0.04),
    _design("rbf", "lambda_q", "s^2", "switching-gain-law constant of eq. (49), D_q", 80.0),
    _design("rbf", "lambda_w", "s^2", "switching-gain-law constant of eq. (49), D_w", 80.0),
    _design("rbf", "rho", "m^2/kg^2", "gain of the mass-rate estimate, eq. (53)", 0.008),
    _design("rbf", "width", "1", "Gaussian width b_j of eq. (45), on the raw inputs", 0.1),
    _design("rbf", "derivative_filter_s", "s", "time constant of the e_q-dot filter", 0.1),
    _design("rbf_robust", "gamma_q", "s^2", "weight-law constant on the normalised basis, D_q", 0.000825),
    _design("rbf_robust", "gamma_w", "s^2", "weight-law constant on the normalised basis, D_w", 0.00287),
    _design("rbf_robust", "leak", "1/s", "consensus leakage of the weights", 2.0),
    _design("rbf_robust", "e_q_scale", "rad/s", "e_q mapped to 1", 0.1),
    _design("rbf_robust", "e_q_dot_scale", "rad/s^2", "e_q-dot mapped to 1", 1.0),
    _design("rbf_robust", "e_w_scale", "m/s", "e_w = w mapped to 1", 0.05),
    _design("rbf_robust", "width", "1", "Gaussian width in scaled units", 0.5),
    _design("rbf_robust", "derivative_filter_s", "s", "time constant of the e_q-dot filter", 0.1),
    _design("pid", "K_p", "1/s", "PID proportional gain", 10.0),
    _design("pid", "K_i", "1/s^2", "PID integral gain", 20.0),
    _design("pid", "K_d", "1", "PID derivative gain", 0.05),
    _design("guidance", "lookahead_m", "m", "LOS lookahead distance", 60.0, "lookahead", "guidance"),
    _design("guidance", "filter_omega", "rad/s", "heading reference filter natural frequency", 3.0,
            "filter_omega", "guidance"),
    _design("guidance", "filter_zeta", "1", "heading reference filter damping", 1.0, "filter_zeta", "guidance"),
    _design("guidance", "preview_m", "m", "curvature preview distance (a scenario with preview_m > 0)", 10.0,
            "preview", "guidance"),
)})
DESIGN_WHERE = ("controller", "guidance")

EMPTY_FREE = Layout("p_free", (), (), ())


def free_layout_of(free) -> Layout:
    """The p_free layout of the free parameters ``free`` (names, in that order).

    Raises
    ------
    ValueError
        For an unknown name, a repeated one, or two names that set the same
        parameter (``delta_f_max`` with ``delta_r_max`` or ``delta_e_max``).
    """
    if isinstance(free, str):
        free = (free,)
    names = tuple(free)
    unknown = [n for n in names if n not in FREE_PARAMETERS]
    if unknown:
        raise ValueError(f"unknown free parameter(s) {unknown}; allowed: {sorted(FREE_PARAMETERS)}")
    if len(set(names)) != len(names):
        raise ValueError(f"free parameters repeated: {list(names)}")
    seen: dict[str, str] = {}
    for n in names:
        for f in FREE_PARAMETERS[n].fields:
            if f in seen:
                raise ValueError(f"free parameters {seen[f]!r} and {n!r} both set {f}; choose one")
            seen[f] = n
    return Layout(
        "p_free", names, tuple(FREE_PARAMETERS[n].unit for n in names), tuple(FREE_PARAMETERS[n].doc for n in names)
    )


def nominal_p_free(p: VehicleParams, layout: Layout, scenario_defaults: dict | None = None) -> np.ndarray:
    """p_free at the values of the parameter file (scenario entries: 1 and 0 unless given; design
    variables: :attr:`FreeParameter.nominal` unless given)."""
    defaults = {"dist_amplitude": 1.0, "noise_q": 0.0,
                **{n: f.nominal for n, f in FREE_PARAMETERS.items() if f.where in DESIGN_WHERE},
                **(scenario_defaults or {})}
    out = np.zeros(layout.size)
    for i, n in enumerate(layout.names):
        fp = FREE_PARAMETERS[n]
        out[i] = getattr(p, fp.fields[0]) if fp.fields else float(defaults[n])
    return out


def check_p_free(layout: Layout, p_free, nominal=None) -> np.ndarray:
    """p_free as a float vector of the layout's size; refuse NaN/inf, wrong size, impossible values.

    ``p_free`` is a vector in the layout's order, or a mapping ``{name: value}``:
    those entries changed from ``nominal`` (every entry named when no nominal is
    given). Values that are not real numbers (None, bool, complex, strings,
    10**400) are refused naming the entry (:mod:`supercav_casadi.checks`).
    """
    if isinstance(p_free, dict):
        unknown = [k for k in p_free if k not in layout.names]
        if unknown:
            raise ValueError(f"p_free: {unknown} not free parameters; free: {list(layout.names)}")
        if nominal is None and set(p_free) != set(layout.names):
            raise ValueError(f"p_free: a mapping must name every free parameter {list(layout.names)}, "
                             f"missing {[n for n in layout.names if n not in p_free]}")
        th = np.array(nominal, dtype=float).ravel() if nominal is not None else np.zeros(layout.size)
        for k, v in p_free.items():
            th[layout.index(k)] = real_scalar(f"p_free[{k}]", v, finite=False)
        p_free = th
    th = real_array("p_free", p_free, finite=False).ravel()
    if th.size != layout.size:
        raise ValueError(f"p_free has {th.size} entries, the layout {layout.names} has {layout.size}")
    for n, v in zip(layout.names, th):
        if not math.isfinite(v):
            raise ValueError(f"p_free[{n}] = {v} must be finite")
        rng = _THETA_RANGES.get(n)
        if rng is not None:  # the parameter file's physical range, so p_free admits what a file admits
            lo, hi, unit = rng
            shown = math.degrees(v) if unit == "deg" else v
            if not lo <= shown <= hi:
                raise ValueError(f"p_free[{n}] = {shown:g} {unit} is outside the physical range [{lo:g}, {hi:g}] "
                                 f"{unit} (params.PHYSICAL_RANGES)")
        if n == "dist_amplitude" and not v > 0.0:
            raise ValueError(f"p_free[{n}] = {v} must be > 0")
        if n == "noise_q" and v < 0.0:
            raise ValueError(f"p_free[{n}] = {v} must be >= 0")
        if FREE_PARAMETERS[n].where in DESIGN_WHERE and not v > 0.0:  # as the scenario file's gt = 0
            raise ValueError(f"p_free[{n}] = {v} must be > 0 (a design variable; bounds: models/design/bounds.toml)")
    return th


def _free_ranges() -> dict:
    """Vehicle free parameter -> (low, high, file unit) of its physical range (the parameter file's)."""
    return {n: (*fp.physical_range, fp.file_unit) for n, fp in FREE_PARAMETERS.items() if fp.fields}


_THETA_RANGES = _free_ranges()


def _field_values(p: VehicleParams, name: str, value) -> dict:
    """The parameter-file fields that free parameter ``name`` sets to ``value`` (a number or a symbol)."""
    if name == "m0":
        # Table 1's uniform body: a heavier vehicle of the same shape is denser
        return {"m0": value, "rho_b": p.rho_b * (value / p.m0)}
    return {f: value for f in FREE_PARAMETERS[name].fields}


def symbolic_params(p: VehicleParams, layout: Layout, p_free) -> VehicleParams:
    """A copy of ``p`` whose free fields are entries of ``p_free`` (a symbol or numbers).

    Not validated (its fields may be symbols): the numeric model validity is
    checked on the nominal ``p`` and, for numbers, by :func:`params_with`.
    """
    data = {f.name: getattr(p, f.name) for f in fields(p)}
    for i, n in enumerate(layout.names):
        data.update(_field_values(p, n, p_free[i]))
    return VehicleParams(**data)


def params_with(p: VehicleParams, **values) -> VehicleParams:
    """Numeric parameters with free-parameter values changed (validated), the
    same mapping as :func:`symbolic_params`: used to rebuild a model for a check.

    >>> params_with(p, sigma=0.031, delta_r_max=math.radians(30))
    """
    changes: dict[str, float] = {}
    for n, v in values.items():
        if n not in FREE_PARAMETERS:
            raise ValueError(f"unknown free parameter {n!r}; allowed: {sorted(FREE_PARAMETERS)}")
        fp = FREE_PARAMETERS[n]
        if not fp.vehicle:
            raise ValueError(f"{n!r} is a closed-loop ({fp.where}) quantity, not a vehicle parameter")
        changes.update(_field_values(p, n, float(v)))
    return p.replace(**changes)

