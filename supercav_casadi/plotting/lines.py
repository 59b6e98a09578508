"""Drawing one series on an axes: min/max decimation, the loss of control (drawn up to the loss,
then thin and faded), the y-range kept readable beside a lost run, the deflection limits, the
finishing of an axes (labels, grid, legend). Used by :mod:`.render` and by the figure modules that
draw by hand."""

from __future__ import annotations

import math

import numpy as np

from ..layout import DEFLECTIONS
from ..simulation.events import loss_time
from .spec import LOST_TAIL_S, MAX_POINTS

__all__ = ["decimate", "Ranges", "healthy_count", "tail_end", "draw_line", "lost_label", "lost_note",
           "finish_axes", "parse_limits", "check_result"]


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
