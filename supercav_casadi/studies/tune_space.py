"""The design space of ``supercav tune``: which free parameters are designed, their bounds, their
starting values, and the map to the unit cube the optimiser searches.

A design variable is a :data:`~supercav_casadi.free_params.FREE_PARAMETERS` entry that the designer
chooses rather than the sea (:data:`~supercav_casadi.design_vars.DESIGN_VARIABLES`): a deflection
limit (``where = "bounds"``, a run-time NLP bound), or a controller gain or guidance setting
(``where`` ``"controller"`` or ``"guidance"``). Values are in the entry's file unit (degrees for limits), as in the uncertainty
files; SI = file value x ``to_si``.

Bounds come from the design-bounds file (each with its stability or hardware reason) when the
package has one, else, for a deflection limit, from the entry's calibration search range; a
bound given on the command line (``--var NAME=LOW:HIGH``) may only narrow the file's.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..design_vars import DESIGN_VARIABLES, read_design_bounds
from ..free_params import FREE_PARAMETERS

__all__ = ["LOG_RATIO", "DesignSpace", "design_bounds", "parse_var", "make_space"]

#: A variable whose bounds span this ratio or more (high/low, both > 0) is searched on a log scale:
#: a gain bounded by [0.5, 100] 1/s is as likely to want halving as doubling.
LOG_RATIO = 10.0


@dataclass(frozen=True)
class DesignSpace:
    """The design variables of a tuning run.

    Attributes
    ----------
    names : tuple of str, FREE_PARAMETERS names, in the optimiser's order
    low, high : tuple of float, the bounds (file units)
    start : tuple of float, the starting design (file units: the scenario's or vehicle file's value)
    sources : tuple of str, where each bound comes from
    """

    names: tuple[str, ...]
    low: tuple[float, ...]
    high: tuple[float, ...]
    start: tuple[float, ...]
    sources: tuple[str, ...] = ()

    def __post_init__(self):
        for n, lo, hi, x in zip(self.names, self.low, self.high, self.start):
            if not lo < hi:
                raise ValueError(f"design variable {n}: low {lo:g} must be below high {hi:g}")
            if not lo <= x <= hi:
                raise ValueError(f"design variable {n}: the starting value {x:g} "
                                 f"{FREE_PARAMETERS[n].file_unit} is outside its bounds [{lo:g}, {hi:g}]")

    @property
    def dim(self) -> int:
        return len(self.names)

    @property
    def log(self) -> np.ndarray:
        """True where a variable is searched on a log scale (:data:`LOG_RATIO`)."""
        lo, hi = np.array(self.low), np.array(self.high)
        return (lo > 0) & (hi >= LOG_RATIO * lo)

    def _ends(self):
        lo, hi, lg = np.array(self.low), np.array(self.high), self.log
        return np.where(lg, np.log(np.where(lg, lo, 1.0)), lo), np.where(lg, np.log(np.where(lg, hi, 1.0)), hi), lg

    def to_unit(self, x) -> np.ndarray:
        """File values -> the unit cube: ``(x - low) / (high - low)``, of the logarithms on a log scale."""
        a, b, lg = self._ends()
        x = np.asarray(x, float)
        return (np.where(lg, np.log(np.where(lg, x, 1.0)), x) - a) / (b - a)

    def from_unit(self, u) -> np.ndarray:
        """The unit cube -> file values, clipped into the bounds (the optimiser's
        boundary handling may return a point a rounding off the cube)."""
        a, b, lg = self._ends()
        y = a + np.clip(np.asarray(u, float), 0.0, 1.0) * (b - a)
        return np.clip(np.where(lg, np.exp(y), y), np.array(self.low), np.array(self.high))

    def as_dict(self, x) -> dict[str, float]:
        return {n: float(v) for n, v in zip(self.names, x)}


def design_bounds(names, bounds_file=None) -> dict[str, tuple[float, float, str]]:
    """``{name: (low, high, source)}`` (file units) of the design variables ``names``, from the
    design-bounds file (``bounds_file``, default the package's). Refused in one line: a name that
    is not a free parameter, one that is not a design variable (a vehicle or sea parameter is
    sampled, not designed), one the file does not bound.
    """
    out: dict[str, tuple[float, float, str]] = {}
    table = _bounds_table(bounds_file)
    for n in names:
        fp = FREE_PARAMETERS.get(n)
        if fp is None:
            raise ValueError(f"--design-vars: {n!r} is not a free parameter; the design variables are the "
                             f"{len(DESIGN_VARIABLES)} tables of models/design/bounds.toml (smc_k_psi, "
                             "guidance_lookahead_m, delta_r_max, ...)")
        if n not in DESIGN_VARIABLES:
            raise ValueError(f"--design-vars: {n!r} is a {fp.where} parameter (the vehicle or the sea: sampled by "
                             "the uncertainty file, not designed)")
        if n not in table:
            raise ValueError(f"--design-vars: {n!r} has no bounds in the design-bounds file")
        out[n] = table[n]
    return out


def _bounds_table(bounds_file) -> dict[str, tuple[float, float, str]]:
    """The design-bounds file (:func:`supercav_casadi.design_vars.read_design_bounds`), file units."""
    return {n: (b.low, b.high, b.source) for n, b in read_design_bounds(bounds_file).items()}


def parse_var(text: str) -> tuple[str, float, float]:
    """``NAME=LOW:HIGH`` (file units) -> ``(name, low, high)``; a malformed one refused in one line."""
    name, eq, rng = str(text).partition("=")
    lo, colon, hi = rng.partition(":")
    try:
        if not (eq and colon and name):
            raise ValueError
        vals = float(lo), float(hi)
    except ValueError:
        raise ValueError(f"--var {text!r}: expected NAME=LOW:HIGH (file units, e.g. delta_r_max=15:30)") from None
    if not all(math.isfinite(v) for v in vals):
        raise ValueError(f"--var {text!r}: the bounds must be finite numbers")
    return name.strip(), vals[0], vals[1]


def make_space(names, start: dict[str, float], narrower=(), bounds_file=None) -> DesignSpace:
    """The design space of ``names`` starting at ``start`` (file units), the bounds of
    :func:`design_bounds` narrowed by ``narrower`` (``(name, low, high)`` triples, each inside
    the file's bounds: a bound outside them is refused naming the variable)."""
    names = tuple(names)
    if not names:
        raise ValueError("--design-vars: at least one design variable")
    if len(set(names)) != len(names):
        raise ValueError(f"--design-vars: repeated names in {list(names)}")
    bounds = design_bounds(names, bounds_file)
    for n, lo, hi in narrower:
        if n not in bounds:
            raise ValueError(f"--var {n}: not one of the design variables {list(names)}")
        flo, fhi, src = bounds[n]
        if not (flo <= lo < hi <= fhi):
            raise ValueError(f"--var {n}={lo:g}:{hi:g} is outside the bounds [{flo:g}, {fhi:g}] "
                             f"{FREE_PARAMETERS[n].file_unit} ({src})")
        bounds[n] = (lo, hi, f"--var (inside {src})")
    return DesignSpace(names, tuple(bounds[n][0] for n in names), tuple(bounds[n][1] for n in names),
                       tuple(float(start[n]) for n in names), tuple(bounds[n][2] for n in names))
