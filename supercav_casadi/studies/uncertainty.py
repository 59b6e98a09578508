"""The uncertainty file of a robustness study (``models/uncertainty/*.toml``): one
distribution per free parameter (:data:`~supercav_casadi.theta.FREE_PARAMETERS`) with its
bounds, file unit and where the range comes from, and the pass/fail criteria
(:mod:`.criteria`). :func:`load_uncertainty` reads and checks one; the distributions'
quantile functions (:meth:`Distribution.ppf`) turn unit samples (:mod:`.sampling`) into
parameter values.
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..params import PHYSICAL_RANGES, data_file
from ..theta import FREE_PARAMETERS
from .criteria import Criteria, load_criteria
from .stats import norm_cdf, norm_ppf

__all__ = ["FILE_UNITS", "RANGES", "Distribution", "Uncertainty", "default_uncertainty_path", "load_uncertainty"]

#: The unit each free parameter has in an uncertainty file, and its factor to SI.
FILE_UNITS: dict[str, tuple[str, float]] = {
    "m0": ("kg", 1.0), "sigma": ("1", 1.0), "C_x0": ("1", 1.0),
    "delta_psi_max": ("deg", math.pi / 180), "delta_theta_max": ("deg", math.pi / 180),
    "delta_r_max": ("deg", math.pi / 180), "delta_e_max": ("deg", math.pi / 180),
    "delta_f_max": ("deg", math.pi / 180),
    "dist_amplitude": ("1", 1.0), "noise_q": ("deg/s", math.pi / 180),
}

#: Physical range of each entry in the file's unit: the parameter file's
#: (:data:`~supercav_casadi.params.PHYSICAL_RANGES`) for vehicle entries.
RANGES: dict[str, tuple[float, float]] = {
    "m0": PHYSICAL_RANGES["vehicle.m0"], "sigma": PHYSICAL_RANGES["cavity.sigma"],
    "C_x0": PHYSICAL_RANGES["cavitator.C_x0"],
    "delta_psi_max": PHYSICAL_RANGES["limits.delta_psi_max"],
    "delta_theta_max": PHYSICAL_RANGES["limits.delta_theta_max"],
    "delta_r_max": PHYSICAL_RANGES["limits.delta_r_max"], "delta_e_max": PHYSICAL_RANGES["limits.delta_e_max"],
    "delta_f_max": PHYSICAL_RANGES["limits.delta_r_max"],
    "dist_amplitude": (1e-6, 100.0),  # a factor on the scenario's disturbance
    "noise_q": (0.0, 20.0),  # deg/s rms: a gyro worse than 20 deg/s is no gyro
}

_DIST_KEYS = {"uniform": ("low", "high"), "normal": ("mean", "std", "low", "high"),
              "triangular": ("low", "mode", "high")}


@dataclass(frozen=True)
class Distribution:
    """One uncertain parameter (values in the file's unit, :data:`FILE_UNITS`).

    Attributes
    ----------
    name : str, a :data:`~supercav_casadi.theta.FREE_PARAMETERS` name
    kind : "uniform", "normal" (truncated to [low, high]) or "triangular"
    low, high : float, the bounds (every sample lies in [low, high])
    mean, std : float, the normal's (before truncation); NaN otherwise
    mode : float, the triangular's; NaN otherwise
    unit : str, the file's unit
    source : str, where the range comes from
    """

    name: str
    kind: str
    low: float
    high: float
    unit: str
    source: str
    mean: float = math.nan
    std: float = math.nan
    mode: float = math.nan

    def ppf(self, u) -> np.ndarray:
        """The inverse CDF at u in [0, 1) (file units)."""
        u = np.asarray(u, float)
        a, b = self.low, self.high
        if self.kind == "uniform":
            return a + u * (b - a)
        if self.kind == "triangular":
            c = self.mode
            fc = (c - a) / (b - a)
            left = a + np.sqrt(u * (b - a) * (c - a))
            right = b - np.sqrt((1.0 - u) * (b - a) * (b - c))
            return np.where(u < fc, left, right)
        lo, hi = norm_cdf((a - self.mean) / self.std), norm_cdf((b - self.mean) / self.std)
        x = self.mean + self.std * norm_ppf(lo + u * (hi - lo))
        return np.clip(x, a, b)  # round-off at the tails

    def to_si(self, v: float) -> float:
        return float(v) * FILE_UNITS[self.name][1]


@dataclass(frozen=True)
class Uncertainty:
    """An uncertainty file: its distributions (in file order) and criteria."""

    name: str
    description: str
    parameters: tuple[Distribution, ...]
    criteria: Criteria
    source: str = ""
    digest: str = field(default="", compare=False)

    @property
    def names(self) -> tuple[str, ...]:
        return tuple(d.name for d in self.parameters)

    def theta(self, row) -> dict:
        """``{name: SI value}`` of one sample (file units, in :attr:`names` order)."""
        return {d.name: d.to_si(v) for d, v in zip(self.parameters, row)}


def default_uncertainty_path() -> Path:
    """``models/uncertainty/yang2023.toml``, shipped with the package."""
    return data_file("uncertainty", "yang2023.toml")


def _num(where: str, key: str, v) -> float:
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
        raise ValueError(f"{where}: {key} must be a finite number, got {v!r}")
    return float(v)


def _distribution(path, name: str, entry) -> Distribution:
    where = f"{path}: [parameters.{name}]"
    if name not in FREE_PARAMETERS:
        raise ValueError(f"{path}: unknown parameter [parameters.{name}]; allowed: {sorted(FREE_PARAMETERS)}")
    if not isinstance(entry, dict):
        raise ValueError(f"{where} must be a table")
    kind = entry.get("distribution")
    if kind not in _DIST_KEYS:
        raise ValueError(f"{where}: distribution must be one of {sorted(_DIST_KEYS)}, got {kind!r}")
    need = set(_DIST_KEYS[kind]) | {"distribution", "unit", "source"}
    unknown, missing = set(entry) - need, need - set(entry)
    if unknown:
        raise ValueError(f"{where}: unknown key(s) {sorted(unknown)} for a {kind} distribution; "
                         f"expected {sorted(need)}")
    if missing:
        raise ValueError(f"{where}: missing key(s) {sorted(missing)}")
    unit = FILE_UNITS[name][0]
    if entry["unit"] != unit:
        raise ValueError(f"{where}: unit must be {unit!r}, got {entry['unit']!r}")
    if not isinstance(entry["source"], str) or not entry["source"].strip():
        raise ValueError(f"{where}: source must say where the range comes from")
    vals = {k: _num(where, k, entry[k]) for k in _DIST_KEYS[kind]}
    lo, hi = vals["low"], vals["high"]
    if not lo < hi:
        raise ValueError(f"{where}: low = {lo:g} must be below high = {hi:g}")
    plo, phi = RANGES[name]
    for k in ("low", "high"):
        if not plo <= vals[k] <= phi:
            raise ValueError(f"{where}: {k} = {vals[k]:g} {unit} is outside the physical range "
                             f"[{plo:g}, {phi:g}] {unit}")
    if kind == "triangular" and not lo <= vals["mode"] <= hi:
        raise ValueError(f"{where}: mode = {vals['mode']:g} must lie in [low, high] = [{lo:g}, {hi:g}]")
    if kind == "normal":
        if not vals["std"] > 0:
            raise ValueError(f"{where}: std = {vals['std']:g} must be > 0")
        if not lo <= vals["mean"] <= hi:
            raise ValueError(f"{where}: mean = {vals['mean']:g} must lie in [low, high] = [{lo:g}, {hi:g}]")
    return Distribution(name, kind, lo, hi, unit, entry["source"], **{k: v for k, v in vals.items()
                                                                      if k in ("mean", "std", "mode")})


def load_uncertainty(path: str | Path | None = None, params=None) -> Uncertainty:
    """Read an uncertainty file (default :func:`default_uncertainty_path`); the
    corners are checked on ``params`` (default the nominal vehicle file).

    Refused, the key named: an unknown top-level key, parameter or entry key; a
    missing one; a wrong unit; a bound outside the parameter's physical range
    (:data:`RANGES`); low >= high, a mode or mean outside the bounds, std <= 0;
    two entries that set the same vehicle parameter (``delta_f_max`` with a
    fin limit); a vehicle at a corner of the ranges where the model does not
    hold (a sigma whose cavity is shorter than the body).
    """
    import hashlib

    from ..model import model_validity
    from ..params import load_params
    from ..theta import params_with, theta_layout

    path = Path(path) if path is not None else default_uncertainty_path()
    from ..inputs import read_input

    raw = read_input(path, "uncertainty file")
    try:
        data = tomllib.loads(raw.decode())
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        raise ValueError(f"{path}: not a TOML file ({exc})") from None
    top = {"name", "description", "criteria", "parameters"}
    unknown, missing = set(data) - top, top - set(data)
    if unknown:
        raise ValueError(f"{path}: unknown key(s) {sorted(unknown)}; expected {sorted(top)}")
    if missing:
        raise ValueError(f"{path}: missing key(s) {sorted(missing)}")
    if not isinstance(data["parameters"], dict) or not data["parameters"]:
        raise ValueError(f"{path}: [parameters] must hold at least one parameter")
    dists = tuple(_distribution(path, n, e) for n, e in data["parameters"].items())
    try:
        theta_layout([d.name for d in dists])
    except ValueError as exc:
        raise ValueError(f"{path}: [parameters]: {exc}") from None
    nominal = params if params is not None else load_params()
    for d in dists:
        if FREE_PARAMETERS[d.name].where == "scenario":
            continue
        for k, v in (("low", d.low), ("high", d.high)):
            try:
                model_validity(params_with(nominal, **{d.name: d.to_si(v)}))
            except ValueError as exc:
                raise ValueError(f"{path}: [parameters.{d.name}] {k} = {v:g} {d.unit}: the model does not "
                                 f"hold there ({exc})") from None
    return Uncertainty(str(data["name"]), str(data["description"]), dists, load_criteria(path, data["criteria"]),
                       source=str(path), digest=hashlib.sha256(raw).hexdigest())
