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
from collections.abc import Iterable
from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np

# the specification and the line drawing live in their own rooms; named here too, where every figure
# module has always found them
from .lines import (Ranges, _limit_lines, check_result, decimate, draw_line, finish_axes,  # noqa: F401
                    healthy_count, lost_label, lost_note, parse_limits, tail_end)
from .spec import (DEG, DERIVED, DPI, LOST_TAIL_S, MAX_POINTS, Drawn, Figure, Panel, Run, Series,  # noqa: F401
                   series_data)

__all__ = ["Series", "Panel", "Figure", "Run", "Drawn", "DERIVED", "draw_figure", "draw_panel", "save_all",
           "series_data", "DEG", "DPI", "LOST_TAIL_S"]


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
