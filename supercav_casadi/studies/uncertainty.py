"""The uncertainty file of a robustness study (``models/uncertainty/*.toml``): one
distribution per free parameter (:data:`~supercav_casadi.free_params.FREE_PARAMETERS`) with its
bounds, file unit and where the range comes from, and the pass/fail criteria
(:mod:`.criteria`). :func:`load_uncertainty` reads and checks one; the distributions'
quantile functions (:meth:`Distribution.ppf`) turn unit samples (:mod:`.sampling`) into
parameter values.
"""

from __future__ import annotations

import hashlib
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..inputs import show
from ..model import model_validity
from ..params import data_file, load_params
from ..schema import Key, Schema, SchemaError, Table, check, check_table, file_label, read_toml
from ..free_params import FREE_PARAMETERS, free_layout_of, params_with
from .criteria import Criteria, load_criteria
from .stats import norm_cdf, norm_ppf

__all__ = ["FILE_UNITS", "RANGES", "SCHEMA", "Distribution", "Uncertainty", "default_uncertainty_path", "load_uncertainty"]

#: The unit each free parameter has in an uncertainty file, and its factor to SI
#: (a view of :data:`~supercav_casadi.free_params.FREE_PARAMETERS`).
FILE_UNITS: dict[str, tuple[str, float]] = {n: (f.file_unit, f.to_si) for n, f in FREE_PARAMETERS.items()}

#: Physical range of each entry in the file's unit: the parameter file's
#: (:data:`~supercav_casadi.params.PHYSICAL_RANGES`) for vehicle entries (a view of
#: :data:`~supercav_casadi.free_params.FREE_PARAMETERS`).
RANGES: dict[str, tuple[float, float]] = {n: f.physical_range for n, f in FREE_PARAMETERS.items()}

_DIST_KEYS = {"uniform": ("low", "high"), "normal": ("mean", "std", "low", "high"),
              "triangular": ("low", "mode", "high")}


@dataclass(frozen=True)
class Distribution:
    """One uncertain parameter (values in the file's unit, :data:`FILE_UNITS`).

    Attributes
    ----------
    name : str, a :data:`~supercav_casadi.free_params.FREE_PARAMETERS` name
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

    def p_free(self, row) -> dict:
        """``{name: SI value}`` of one sample (file units, in :attr:`names` order)."""
        return {d.name: d.to_si(v) for d, v in zip(self.parameters, row)}


def default_uncertainty_path() -> Path:
    """``models/uncertainty/yang2023.toml``, shipped with the package."""
    return data_file("uncertainty", "yang2023.toml")


#: The uncertainty file's top level; ``[criteria]`` (:func:`.criteria.load_criteria`) and
#: ``[parameters.<name>]`` (:func:`_distribution`) are checked by the loader.
SCHEMA = Schema("uncertainty file", (
    Table("", (Key("name", "string", "the study's name", nonempty=True),
               Key("description", "string", "what is uncertain"))),
), extra=("criteria", "parameters"))
_DIST_DOC = {"low": "lower bound", "high": "upper bound", "mean": "the normal's mean (before truncation)",
             "std": "the normal's standard deviation", "mode": "the triangular's mode"}


def _dist_table(label: str, name: str, kind: str) -> Table:
    """The table ``[parameters.<name>]`` of a ``kind`` distribution, in the parameter's file unit."""
    unit, rng = FILE_UNITS[name][0], RANGES[name]
    # a design variable has no physical range, only a sign (its bounds: models/design/bounds.toml)
    num = {k: Key(k, "number", _DIST_DOC[k], unit=unit, range=rng if k in ("low", "high") else None,
                  gt=0.0 if k == "std" or rng is None else None) for k in _DIST_KEYS[kind]}
    return Table(label, (Key("distribution", "choice", "the distribution", choices=tuple(_DIST_KEYS)),
                         *num.values(), Key("unit", "string", f"the parameter's unit, {unit!r}"),
                         Key("source", "string", "where the range comes from", nonempty=True)))


def _distribution(file: str, name: str, entry) -> Distribution:
    label = f"parameters.{name}"
    if name not in FREE_PARAMETERS:
        raise SchemaError(file, label, "", "unknown parameter; [parameters] takes "
                                           f"{', '.join(sorted(FREE_PARAMETERS))}")
    if not isinstance(entry, dict):
        raise SchemaError(file, label, "", f"must be a table, got {show(entry, 60)}")
    kind = entry.get("distribution")
    if kind not in _DIST_KEYS:
        raise SchemaError(file, label, "distribution", f"must be one of {sorted(_DIST_KEYS)}, got {show(kind, 60)}")
    unit = FILE_UNITS[name][0]
    if "unit" in entry and entry["unit"] != unit:
        raise SchemaError(file, label, "unit", f"{show(entry['unit'], 40)} is not the expected {unit!r}")
    vals = check_table(_dist_table(label, name, kind), entry, file)
    lo, hi = vals["low"], vals["high"]
    if not lo < hi:
        raise SchemaError(file, label, "low", f"must be below high = {hi:g}, got {lo:g}")
    for k in ("mode", "mean"):
        if k in vals and not lo <= vals[k] <= hi:
            raise SchemaError(file, label, k, f"must lie in [low, high] = [{lo:g}, {hi:g}], got {vals[k]:g}")
    return Distribution(name, kind, lo, hi, unit, vals["source"], **{k: v for k, v in vals.items()
                                                                    if k in ("mean", "std", "mode")})


def load_uncertainty(path: str | Path | None = None, params=None) -> Uncertainty:
    """Read an uncertainty file (default :func:`default_uncertainty_path`); the
    corners are checked on ``params`` (default the nominal vehicle file).

    Refused in one line naming the file, the table and the key
    (:class:`~supercav_casadi.schema.SchemaError`): an unknown top-level key, parameter or entry key; a
    missing one; a wrong unit; a bound outside the parameter's physical range
    (:data:`RANGES`); low >= high, a mode or mean outside the bounds, std <= 0;
    two entries that set the same vehicle parameter (``delta_f_max`` with a
    fin limit); a vehicle at a corner of the ranges where the model does not
    hold (a sigma whose cavity is shorter than the body).
    """
    path = Path(path) if path is not None else default_uncertainty_path()
    data, raw = read_toml(path, "uncertainty file")
    file = file_label(path)
    top = check(SCHEMA, data, file)[""]
    for name in ("criteria", "parameters"):
        if name not in data:
            raise SchemaError(file, name, "", "missing table")
    if not isinstance(data["parameters"], dict) or not data["parameters"]:
        raise SchemaError(file, "parameters", "", "must hold at least one parameter table")
    dists = tuple(_distribution(file, n, e) for n, e in data["parameters"].items())
    try:
        free_layout_of([d.name for d in dists])
    except ValueError as exc:
        raise SchemaError(file, "parameters", "", str(exc)) from None
    nominal = params if params is not None else load_params()
    for d in dists:
        if not FREE_PARAMETERS[d.name].vehicle:
            continue
        for k, v in (("low", d.low), ("high", d.high)):
            try:
                model_validity(params_with(nominal, **{d.name: d.to_si(v)}))
            except ValueError as exc:
                raise SchemaError(file, f"parameters.{d.name}", k, f"the model does not hold at {v:g} {d.unit} "
                                  f"({exc})") from None
    return Uncertainty(top["name"], top["description"], dists, load_criteria(path, data["criteria"]),
                       source=str(path), digest=hashlib.sha256(raw).hexdigest())
