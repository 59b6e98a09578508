"""Figures as data, and the one renderer that draws them.

A :class:`Series` names a column of a :class:`~supercav_casadi.simulation.runner.SimResult`
(read through ``SimResult.series``, or one of :data:`DERIVED`) with its scale
and style; a :class:`Panel` is an axes: its label, its series, its limits; a
:class:`Figure` is a file name, a title and panels. :func:`draw_figure` draws
a figure for one or more :class:`Run` objects on new axes or on the caller's
(``axes=``), and returns its artists; :func:`save_all` writes figures and
closes them.

Conventions of every figure
---------------------------
* Angles and angular rates in degrees, offsets and immersions in
  millimetres, thrust in kN; everything else SI (the ``scale`` of a series).
* Log quantities are drawn at the step start times ``t[:-1]``.
* Long series are decimated for drawing with a min/max envelope (spikes and
  chattering stay visible).
* A run that loses control (``SimResult.diagnostics.loss_index``, see
  :func:`~supercav_casadi.simulation.runner.loss_of_control_index`) is drawn
  up to the loss (marked x), then thin and faded for ``tail_s`` seconds;
  when its data span more than 1.5 times the range of the data before the
  loss, the y-limits of the panel are set from the latter so the other runs
  stay readable. Its legend entry says "lost at t = ...".
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np

from ..guidance.path import distance_to_polyline, first_loop
from ..layout import DEFLECTIONS, STATE
from ..simulation.closed_loop import LOG
from ..simulation.events import loss_time
from ..simulation.runner import SimResult

__all__ = ["Series", "Panel", "Figure", "Run", "Drawn", "DERIVED", "draw_figure", "draw_panel", "save_all",
           "series_data", "DEG", "DPI", "LOST_TAIL_S"]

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


# ---------------------------------------------------------------------------- series and lines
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


def decimate(t, y, max_points=MAX_POINTS):
    """Min/max-envelope decimation of one series to about ``max_points`` points."""
    t = np.asarray(t)
    y = np.asarray(y, float)
    n = min(len(t), len(y))
    t, y = t[:n], y[:n]
    if n <= max_points:
        return t, y
    nb = max(1, max_points // 2)
    w = int(math.ceil(n / nb))
    nb = int(math.ceil(n / w))
    yy = np.concatenate([y, np.full(nb * w - n, np.nan)]).reshape(nb, w)
    fin = np.isfinite(yy)
    lo = np.where(fin, yy, np.inf).argmin(axis=1)
    hi = np.where(fin, yy, -np.inf).argmax(axis=1)
    base = np.arange(nb) * w
    idx = np.unique(np.concatenate([base + lo, base + hi, [0, n - 1]]))
    idx = idx[idx < n]
    return t[idx], y[idx]


class Ranges:
    """Finite y-ranges of what a panel drew: before any loss ("healthy") and all."""

    def __init__(self):
        self.healthy = [np.inf, -np.inf]
        self.all = [np.inf, -np.inf]

    def add(self, y_healthy, y_all) -> None:
        for rec, y in ((self.healthy, y_healthy), (self.all, y_all)):
            y = np.asarray(y, float)
            y = y[np.isfinite(y)]
            if len(y):
                rec[0] = min(rec[0], float(y.min()))
                rec[1] = max(rec[1], float(y.max()))

    def apply(self, ax) -> None:
        """Clip the y-range to the healthy data when the drawn data span over 1.5x its range."""
        (hl, hh), (al, ah) = self.healthy, self.all
        if not (math.isfinite(hl) and math.isfinite(hh)):
            return
        span = hh - hl
        pad = 0.08 * span if span > 0 else max(abs(hh), 1.0) * 0.1
        lo, hi = hl - pad, hh + pad
        if not (math.isfinite(al) and math.isfinite(ah)) or (ah - al) > 1.5 * (hi - lo):
            ax.set_ylim(lo, hi)


def healthy_count(res, n: int) -> int:
    """Number of leading samples (of a series of length n) before the loss of control."""
    k = None if res is None else res.diagnostics.loss_index
    return n if k is None else min(n, k + 1)


def tail_end(t, nh, n, tail_s):
    """End index of the drawn tail after a loss at sample nh - 1 (tail_s None: to the end)."""
    if tail_s is None:
        return n
    return int(min(n, np.searchsorted(t[:n], t[nh - 1] + tail_s, side="right")))


def draw_line(ax, t, y, res=None, ranges: Ranges | None = None, tail_s=LOST_TAIL_S, **kw) -> list:
    """Draw a decimated series; return its artists.

    ``res`` dates the loss of control of the series (None: drawn whole);
    after a loss the series is drawn thin and faded, for ``tail_s`` seconds
    (None: to the end). ``ranges`` (if given) records what was drawn.
    """
    t = np.asarray(t)
    y = np.asarray(y, float)
    n = min(len(t), len(y))
    nh = healthy_count(res, n)
    if 0 < nh < n:
        # lost run: full line up to the loss (marked x), the tail thin and faded beneath the others
        td, yd = decimate(t[:nh], y[:nh])
        artists = ax.plot(td, yd, **kw)
        col = artists[0].get_color()
        artists += ax.plot([t[nh - 1]], [y[nh - 1]], "x", color=col, ms=6, mew=1.5)
        tail = dict(kw)
        tail.pop("label", None)
        tail.update(lw=0.6, alpha=0.35, zorder=0.5, color=col)
        ne = tail_end(t, nh, n, tail_s)
        td, yd = decimate(t[nh - 1:ne], y[nh - 1:ne])
        artists += ax.plot(td, yd, **tail)
        n = ne
    else:
        td, yd = decimate(t[:n], y[:n])
        artists = ax.plot(td, yd, **kw)
    if ranges is not None:
        ranges.add(y[:nh], y[:n])
    return artists


def lost_label(res, label: str) -> str:
    """``label``, with "(lost at t = ... s)" if the run lost control."""
    tl = loss_time(res.t, res.diagnostics.loss_index)
    return label if tl is None else f"{label} (lost at t = {tl:.2f} s)"


def lost_note(res) -> str:
    """A title's second line "(lost at t = ... s)", or "" for a run in control."""
    tl = loss_time(res.t, res.diagnostics.loss_index)
    return "" if tl is None else f"\n(lost at t = {tl:.2f} s)"


def finish_axes(ax, xlabel=None, ylabel=None, title=None, legend=True, fontsize=8, loc="best", outside=False):
    """Labels, title, grid and (if anything is labelled) the legend of one axes; ``outside``: the
    legend right of the axes, where it covers no data."""
    if xlabel:
        ax.set_xlabel(xlabel)
    if ylabel:
        ax.set_ylabel(ylabel)
    if title:
        ax.set_title(title, fontsize=10)
    ax.grid(True, alpha=0.3)
    if legend:
        h, _ = ax.get_legend_handles_labels()
        if h and outside:
            ax.legend(fontsize=fontsize, loc="upper left", bbox_to_anchor=(1.02, 1.0), borderaxespad=0.0)
        elif h:
            ax.legend(fontsize=fontsize, loc=loc)


def parse_limits(limits) -> dict:
    """Deflection limits as {name: deg} from None, a dict or a 6-sequence."""
    if limits is None:
        return {}
    if isinstance(limits, dict):
        unknown = set(limits) - set(DEFLECTIONS.names)
        if unknown:
            raise ValueError(f"limits_deg: unknown deflection(s) {sorted(unknown)}; names {DEFLECTIONS.names}")
        return {k: float(v) for k, v in limits.items()}
    vals = list(limits)
    if len(vals) != DEFLECTIONS.size:
        raise ValueError(f"limits_deg needs {DEFLECTIONS.size} values in order {DEFLECTIONS.names}, got {len(vals)}")
    return {k: float(v) for k, v in zip(DEFLECTIONS.names, vals)}


def _limit_lines(ax, names, lim: dict) -> list:
    """Dotted +-limit lines and a corner note of the limits."""
    vals = sorted({lim[n] for n in names if n in lim})
    artists = []
    for v in vals:
        artists.append(ax.axhline(v, color="k", ls=":", lw=0.9))
        artists.append(ax.axhline(-v, color="k", ls=":", lw=0.9))
    if vals:
        txt = ", ".join(f"{v:g}" for v in vals)
        artists.append(ax.text(0.01, 0.04, f"limits $\\pm${txt} deg (dotted)", transform=ax.transAxes, fontsize=7,
                               color="0.3", ha="left", va="bottom",
                               bbox=dict(boxstyle="round,pad=0.2", fc="white", ec="none", alpha=0.8)))
    return artists


def check_result(res, what="result"):
    """Raise ValueError unless ``res`` is a SimResult with at least one step."""
    t = getattr(res, "t", None)
    x = getattr(res, "x", None)
    log = getattr(res, "log", None)
    if t is None or x is None or log is None:
        raise ValueError(f"{what}: not a SimResult (needs t, x, log)")
    if len(t) < 2 or len(x) < 2 or len(log) < 1:
        raise ValueError(
            f"{what}: empty simulation result (t has {len(t)} entries, log {len(log)} rows); "
            "nothing to plot (a run needs at least one step)")


def _fill(text, context: dict):
    """Replace ``{key}`` by ``context[key]`` (only known keys: titles hold LaTeX braces)."""
    if text is None:
        return None
    for k, v in context.items():
        text = text.replace("{" + k + "}", str(v))
    return text


# ---------------------------------------------------------------------------- the renderer
def draw_panel(ax, panel: Panel, runs: list[Run], limits: dict | None = None, tail_s=LOST_TAIL_S,
               xmax: float | None = None, context: dict | None = None) -> list:
    """Draw one panel for the runs on ``ax``; return its artists.

    Runs are drawn one after the other, each with all the panel's series.
    ``xmax`` is where the time axis will end (a lost run: ``tail_s`` after
    the loss; :func:`draw_figure` sets it once all panels are drawn);
    commands are drawn up to it.
    """
    ranges = Ranges()
    artists = []
    sel = runs if panel.run is None else [runs[panel.run]]
    for run in sel:
        for s in panel.series:
            t, y = series_data(run.res, s)
            kw = {**run.style, **s.style}
            if s.label is not None:
                kw["label"] = s.label
            elif run.label is not None and not s.command:
                kw["label"] = lost_label(run.res, run.label)
            if s.command:
                if xmax is not None:
                    n = int(np.searchsorted(t, xmax, side="right"))
                    t, y = t[:n], y[:n]
                artists += draw_line(ax, t, y, None, ranges, tail_s, **kw)
            elif s.whole:
                artists += draw_line(ax, t, y, None, ranges, tail_s, **kw)
            else:
                artists += draw_line(ax, t, y, run.res, ranges, tail_s, **kw)
    for y, style in panel.hlines:
        artists.append(ax.axhline(y, **style))
    if panel.limits and limits:
        artists += _limit_lines(ax, panel.limits, limits)
    if panel.yscale:
        ax.set_yscale(panel.yscale)
    if panel.ylim is not None:
        ax.set_ylim(*panel.ylim)
    title = panel.title
    if title and panel.run is not None:
        r = runs[panel.run]
        title = title.replace("{run}", lost_label(r.res, r.label) if r.label else "")
    finish_axes(ax, None, panel.ylabel, _fill(title, context or {}), legend=panel.legend,
                fontsize=panel.legend_size, loc=panel.legend_loc)
    if panel.clip and panel.ylim is None and not panel.yscale:
        ranges.apply(ax)
    return artists


def draw_figure(spec: Figure, runs: list[Run], axes=None, limits: dict | None = None, tail_s=LOST_TAIL_S,
                xmax: float | None = None, context: dict | None = None) -> Drawn:
    """Draw a figure for the runs, on new axes or on ``axes`` (one per panel, in order).

    Parameters
    ----------
    spec : Figure
    runs : list of Run
    axes : sequence of matplotlib Axes, optional
        Axes from the caller (e.g. ``fig.subplots(...)``); the title goes to
        the first axes, or the figure of the first axes (``title_loc``).
    limits : dict {deflection name: deg}, optional
        Deflection limits for the panels that name some.
    tail_s, xmax : see :func:`draw_panel`
    context : dict, optional
        Values of the ``{key}`` fields of the titles.

    Returns
    -------
    Drawn
        The figure, the axes and the artists of each panel.
    """
    ctx = context or {}
    if axes is None:
        kw = {"height_ratios": spec.height_ratios} if spec.height_ratios else {}
        fig, grid = plt.subplots(spec.nrows, spec.ncols, figsize=spec.figsize, sharex=True, squeeze=False,
                                 gridspec_kw=kw)
        axl = list(grid.ravel())
        bottom = list(grid[-1])
        for ax in axl[len(spec.panels):]:
            ax.set_visible(False)
    else:
        axl = list(np.ravel(axes))
        if len(axl) < len(spec.panels):
            raise ValueError(f"draw_figure({spec.name!r}): {len(spec.panels)} panels need as many axes, "
                             f"got {len(axl)}")
        fig = axl[0].figure
        bottom = axl[len(spec.panels) - 1:len(spec.panels)]
    if spec.legend == "first":
        panels = [dataclasses.replace(p, legend=False) for p in spec.panels]
    else:
        panels = list(spec.panels)
    artists = [draw_panel(ax, p, runs, limits, tail_s, xmax, ctx) for ax, p in zip(axl, panels)]
    if xmax is not None:  # after all panels: shared axes autoscale their left end from all data
        for ax in axl[:len(spec.panels)]:
            ax.set_xlim(right=xmax)
    for ax in bottom:
        ax.set_xlabel(spec.xlabel)
    if spec.legend == "first":
        h, lab = axl[0].get_legend_handles_labels()
        if any(s.command for p in spec.panels for s in p.series):
            h.append(plt.Line2D([], [], color="0.3", ls=":"))
            lab.append("command (dotted)")
        axl[0].legend(h, lab, fontsize=7, loc="best")
    title = _fill(spec.title, ctx)
    if spec.title_loc == "suptitle":
        fig.suptitle(title, fontsize=spec.title_size)
    else:
        axl[0].set_title(title, fontsize=spec.title_size)
    return Drawn(fig, axl[:len(spec.panels)], artists)


def save_all(figures: Iterable, out_dir, prefix: str = "") -> list[Path]:
    """Write figures as PNG and close them; return the paths in order.

    ``figures`` yields ``(name, matplotlib figure)`` pairs (a generator draws
    one figure at a time); each is written to ``out_dir/{prefix}{name}.png``.
    """
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    paths = []
    for name, fig in figures:
        try:
            fig.tight_layout()
        except Exception:  # pragma: no cover - tight_layout can fail on odd layouts
            pass
        path = out / f"{prefix}{name}.png"
        fig.savefig(path, dpi=DPI)
        plt.close(fig)
        paths.append(path)
    return paths
