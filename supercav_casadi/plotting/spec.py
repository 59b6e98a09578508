"""Figures as data: a :class:`Series` names a column of a
:class:`~supercav_casadi.simulation.runner.SimResult` (read through ``SimResult.series``, or one of
:data:`DERIVED`) with its scale and style; a :class:`Panel` is an axes: its label, its series, its
limits; a :class:`Figure` is a file name, a title and panels; a :class:`Run` a result as drawn.
A misspelt series name is refused when the specification is made. :mod:`.render` draws them.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from ..guidance.path import distance_to_polyline, first_loop
from ..layout import DEFLECTIONS, STATE
from ..simulation.closed_loop import LOG
from ..simulation.runner import SimResult

__all__ = ["Series", "Panel", "Figure", "Run", "Drawn", "DERIVED", "series_data", "DEG", "DPI", "LOST_TAIL_S",
           "MAX_POINTS"]

DPI = 120
MAX_POINTS = 4000  # points per drawn line (min/max envelope decimation)
LOST_TAIL_S = 0.5  # s of a lost run drawn after the loss in the overlays
DEG = 180.0 / math.pi


def _path_deviation(res) -> tuple[np.ndarray, np.ndarray]:
    """Distance of the CG track to (one loop of) the sampled reference path, at ``res.t`` [m]."""
    t = np.asarray(res.t)
    if res.path_xz is None or len(res.path_xz) == 0:
        return t, np.full(len(t), np.nan)
    X, Z = res.series("x_E"), res.series("z_E")
    return t, distance_to_polyline(X, Z, first_loop(np.asarray(res.path_xz, float)))


def _allocation_failed(res) -> tuple[np.ndarray, np.ndarray]:
    fail = res.diagnostics.failed
    return np.asarray(res.t)[: len(fail)], fail.astype(float)


def _allocation_saturated(res) -> tuple[np.ndarray, np.ndarray]:
    sat = res.diagnostics.saturated
    if sat is None:
        sat = np.zeros(len(res.diagnostics.failed), bool)
    return np.asarray(res.t)[: len(sat)], sat.astype(float)


#: Series computed from a result rather than stored in it: name -> res -> (t, y).
DERIVED: dict[str, Callable] = {
    "allocation_failed": _allocation_failed,  # 1 where the allocation failed (SimResult.diagnostics)
    "allocation_saturated": _allocation_saturated,  # 1 at a saturated best fit (SimResult.diagnostics)
    "path_deviation": _path_deviation,  # distance to the reference path [m]
}

_NAMES = frozenset(STATE.names) | frozenset(LOG.names) | frozenset(DEFLECTIONS.names)


def _known(name: str, what: str) -> None:
    if name not in _NAMES and name not in DERIVED:
        raise ValueError(f"{what}: no series named {name!r}; a series is a STATE name {list(STATE.names)}, "
                         f"a DEFLECTIONS name {list(DEFLECTIONS.names)}, a LOG name {list(LOG.names)} "
                         f"or one of {sorted(DERIVED)}")


@dataclass(frozen=True)
class Series:
    """One drawn quantity: ``scale * (res.series(name) - res.series(minus))``.

    Attributes
    ----------
    name : str
        STATE, DEFLECTIONS or LOG name, or a key of :data:`DERIVED`.
    scale : float
        Factor to the drawn unit (e.g. :data:`DEG`).
    label : str or None
        Legend entry; None: the run's label (overlays), or no entry.
    style : dict
        Line keyword arguments over the run's style.
    minus : str or None
        A series subtracted before scaling (errors: estimate - true).
    floor : float or None
        Lower bound applied after scaling (a log axis).
    command : bool
        A command or reference: drawn without loss marks, up to the end of
        the time axis (``xmax``); never named by the run's label; in overlays
        dotted in the run's colour and named by one "command (dotted)" entry.
    whole : bool
        Drawn whole, without loss marks (flags such as allocation failures).
    """

    name: str
    scale: float = 1.0
    label: str | None = None
    style: dict = field(default_factory=dict)
    minus: str | None = None
    floor: float | None = None
    command: bool = False
    whole: bool = False

    def __post_init__(self):
        _known(self.name, "Series")
        if self.minus is not None:
            _known(self.minus, f"Series({self.name!r}).minus")


@dataclass(frozen=True)
class Panel:
    """One axes: y label, series and limits.

    Attributes
    ----------
    ylabel : str
    series : tuple of Series
    title : str or None
        Axes title; ``{run}`` is replaced by the label of the panel's run.
    legend : bool
        Draw this panel's legend (figures with ``legend="panels"``).
    legend_loc, legend_size : legend location and font size
    yscale : "log" or None
    ylim : (lo, hi) or None
        Fixed limits; otherwise matplotlib's, clipped after a loss of control.
    hlines : tuple of (y, style dict)
        Horizontal lines (not counted in the limits clipping).
    limits : tuple of str
        DEFLECTIONS names whose +-limits are drawn dotted (when given).
    clip : bool
        Clip the y-range to the data before a loss (see the module docstring).
    run : int or None
        Index of the one run drawn in this panel (None: every run).
    """

    ylabel: str | None
    series: tuple = ()
    title: str | None = None
    legend: bool = True
    legend_loc: str = "best"
    legend_size: float = 8
    yscale: str | None = None
    ylim: tuple | None = None
    hlines: tuple = ()
    limits: tuple = ()
    clip: bool = True
    run: int | None = None


@dataclass(frozen=True)
class Figure:
    """A figure file: name, title and panels (in rows of ``ncols``).

    Attributes
    ----------
    name : str
        File stem (``{name}.png``).
    title : str
        Figure title; ``{key}`` fields are filled from the renderer's ``context``.
    panels : tuple of Panel
    ncols : int
    figsize : (w, h) inches
    height_ratios : tuple or None
    title_loc : "axes" (title of the first panel) or "suptitle"
    title_size : float
    legend : "panels" (each panel its own, per ``Panel.legend``) or "first"
        (one legend of the runs on the first panel, font 7)
    xlabel : str, of the bottom row
    """

    name: str
    title: str
    panels: tuple
    ncols: int = 1
    figsize: tuple = (8, 7)
    height_ratios: tuple | None = None
    title_loc: str = "axes"
    title_size: float = 10
    legend: str = "panels"
    xlabel: str = "t [s]"

    @property
    def nrows(self) -> int:
        return int(math.ceil(len(self.panels) / self.ncols))


@dataclass(frozen=True)
class Run:
    """A result as drawn: its legend label (or None) and its line style."""

    label: str | None
    res: SimResult
    style: dict = field(default_factory=dict)


@dataclass
class Drawn:
    """What :func:`draw_figure` drew: the figure, its axes and, per panel, the artists."""

    figure: object
    axes: list
    artists: list


def series_data(res, s: Series) -> tuple[np.ndarray, np.ndarray]:
    """Times and values of a series for one result, scaled as drawn."""
    if s.name in DERIVED:
        t, y = DERIVED[s.name](res)
    else:
        y = np.asarray(res.series(s.name), float)
        t = np.asarray(res.t)[: len(res.log)] if s.name in LOG.names else np.asarray(res.t)
    if s.minus is not None:
        y = y - np.asarray(res.series(s.minus), float)
    if s.scale != 1.0:
        y = s.scale * y
    if s.floor is not None:
        y = np.maximum(y, s.floor)
    return t, y
