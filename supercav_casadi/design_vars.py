"""Bounds of the design variables, each with its stability or hardware reason.

The design variables are the entries of
:data:`~supercav_casadi.free_params.FREE_PARAMETERS` that a tuner may move:
the controller gains and guidance settings (``where`` ``"controller"`` and
``"guidance"``, run-time inputs of the compiled loop) and the deflection limits
(``"bounds"``, run-time NLP bounds). A bounds file
(``models/design/bounds.toml`` by default) holds one table per variable::

    [smc_k_psi]
    low = 0.5
    high = 100.0
    unit = "1/s"
    source = "S_psi decays at k_psi ... above 100 1/s the bandwidth bound"

in the variable's file unit (:attr:`~supercav_casadi.free_params.FreeParameter.file_unit`:
degrees for the limits, SI for the gains). :func:`load_design_bounds` gives the
ranges in SI; :func:`check_design` refuses a value outside them, naming the key.
A file may bound any subset of the variables; the shipped one bounds all of them
(tests/test_design_vars.py).
"""

from __future__ import annotations

from pathlib import Path
from typing import NamedTuple

from .free_params import DESIGN_WHERE, FREE_PARAMETERS
from .params import data_file
from .schema import Key, SchemaError, Table, check_table, file_label, read_toml

__all__ = ["DESIGN_VARIABLES", "DesignBound", "default_bounds_path", "read_design_bounds", "load_design_bounds",
           "check_design"]

DESIGN_VARIABLES = tuple(n for n, f in FREE_PARAMETERS.items() if f.where in DESIGN_WHERE or f.where == "bounds")
"""The names a bounds file may bound: the gains, the guidance settings and the deflection limits."""


class DesignBound(NamedTuple):
    """One variable's bounds as the file gives them."""

    low: float
    high: float
    unit: str
    source: str

    def si(self, name: str) -> tuple[float, float]:
        """(low, high) in SI."""
        k = FREE_PARAMETERS[name].to_si
        return self.low * k, self.high * k


def default_bounds_path() -> Path:
    return data_file("design", "bounds.toml")


def _table(name: str) -> Table:
    fp = FREE_PARAMETERS[name]
    rng = fp.physical_range if fp.vehicle else None  # a limit stays inside the parameter file's range
    lo = {"range": rng} if rng else {"gt": 0.0}
    return Table(name, (Key("low", "number", "lowest value", unit=fp.file_unit, **lo),
                        Key("high", "number", "highest value", unit=fp.file_unit, **lo),
                        Key("unit", "string", f"the variable's unit, {fp.file_unit!r}"),
                        Key("source", "string", "the stability or hardware reason", nonempty=True)),
                 f"bounds of {name} ({fp.doc})")


def read_design_bounds(path: str | Path | None = None) -> dict[str, DesignBound]:
    """``{name: DesignBound}`` of a bounds file, in its units, in file order.

    Raises
    ------
    SchemaError
        In one line naming the file, the table and the key: an unknown variable or key, a missing
        key, a unit other than the variable's, low >= high, a bound <= 0 (a gain or setting) or
        outside the parameter file's physical range (a deflection limit).
    """
    path = Path(path) if path is not None else default_bounds_path()
    data, _ = read_toml(path, "design bounds file")
    file = file_label(path)
    out = {}
    for name, entry in data.items():
        if name not in DESIGN_VARIABLES:
            raise SchemaError(file, name, "", f"not a design variable; a design bounds file takes "
                                              f"{', '.join(DESIGN_VARIABLES)}")
        vals = check_table(_table(name), entry, file)
        unit = FREE_PARAMETERS[name].file_unit
        if vals["unit"] != unit:
            raise SchemaError(file, name, "unit", f"{vals['unit']!r} is not the expected {unit!r}")
        if not vals["low"] < vals["high"]:
            raise SchemaError(file, name, "low", f"must be below high = {vals['high']:g}, got {vals['low']:g}")
        out[name] = DesignBound(vals["low"], vals["high"], unit, vals["source"])
    return out


def load_design_bounds(path: str | Path | None = None) -> dict[str, tuple[float, float]]:
    """``{name: (low, high)}`` in SI of a bounds file (default ``models/design/bounds.toml``)."""
    return {n: b.si(n) for n, b in read_design_bounds(path).items()}


def check_design(values: dict, bounds: dict[str, tuple[float, float]]) -> None:
    """ValueError naming the key for a design value (SI) outside its ``bounds`` (SI, from
    :func:`load_design_bounds`) or one that the bounds do not cover."""
    for name, v in values.items():
        if name not in bounds:
            raise ValueError(f"design variable {name!r} has no bounds; bounded: {', '.join(bounds)}")
        lo, hi = bounds[name]
        if not lo <= v <= hi:
            k = FREE_PARAMETERS[name].to_si
            raise ValueError(f"design variable {name} = {v / k:g} {FREE_PARAMETERS[name].file_unit} is outside "
                             f"its bounds [{lo / k:g}, {hi / k:g}] (design bounds file)")
