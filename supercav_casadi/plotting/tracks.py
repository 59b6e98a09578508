"""Trajectories seen from above: reference paths, CG tracks and their extents.

Earth axes: X_E along the initial heading, Y_E up, Z_E to starboard of the
initial heading. Tracks are drawn as seen from above: Z_E to the right, X_E
up, so a port turn (psi increasing) bends to the left. A lost run is drawn
up to the loss (marked x), then thin and faded; the limits then come from
the healthy tracks and the path (:class:`Extents`).
"""

from __future__ import annotations

import math

import numpy as np

from ..guidance.path import first_loop
from ..simulation.runner import SimResult
from .render import LOST_TAIL_S, MAX_POINTS, finish_axes, healthy_count, tail_end

__all__ = ["Extents", "draw_path", "draw_track", "draw_other", "finish_tracks", "travel", "xz_pair", "decimate_xy"]

XLABEL = r"$z_E$ [m]  (right = starboard of initial heading)"
YLABEL = r"$x_E$ [m]  (up = initial heading)"


def decimate_xy(a, b, max_points=MAX_POINTS):
    """Stride decimation of a planar curve (keeps the last point)."""
    a = np.asarray(a, float)
    b = np.asarray(b, float)
    n = min(len(a), len(b))
    if n <= max_points:
        return a[:n], b[:n]
    step = int(math.ceil(n / max_points))
    idx = np.r_[np.arange(0, n, step), n - 1]
    return a[idx], b[idx]


class Extents:
    """Finite (Z, X) extents of what a trajectory axes drew: healthy and all."""

    def __init__(self):
        self.healthy = [np.inf, -np.inf, np.inf, -np.inf]
        self.all = [np.inf, -np.inf, np.inf, -np.inf]

    def add(self, zh, xh, za, xa) -> None:
        for r, (z, x) in ((self.healthy, (zh, xh)), (self.all, (za, xa))):
            z = np.asarray(z, float)
            x = np.asarray(x, float)
            m = np.isfinite(z) & np.isfinite(x)
            if m.any():
                r[0], r[1] = min(r[0], z[m].min()), max(r[1], z[m].max())
                r[2], r[3] = min(r[2], x[m].min()), max(r[3], x[m].max())


def xz_pair(tr):
    """(X, Z) arrays from an (X, Z) pair or an (M, 2) array of (X, Z)."""
    if isinstance(tr, (tuple, list)) and len(tr) == 2:
        return np.asarray(tr[0], float).ravel(), np.asarray(tr[1], float).ravel()
    a = np.asarray(tr, float)
    if a.ndim == 2 and a.shape[1] == 2:
        return a[:, 0], a[:, 1]
    if a.ndim == 2 and a.shape[0] == 2:
        return a[0], a[1]
    raise ValueError("others: each entry must be an (X, Z) pair of arrays or an (M, 2) array")


def travel(*tracks) -> float:
    """Longest distance travelled [m] along the given tracks (each (X, Z) or a SimResult, up to a loss)."""
    best = 0.0
    for tr in tracks:
        if isinstance(tr, SimResult):
            X, Z = tr.series("x_E"), tr.series("z_E")
            nh = healthy_count(tr, len(X))
            X, Z = X[:nh], Z[:nh]
        else:
            X, Z = xz_pair(tr)
        if len(X) > 1:
            d = np.hypot(np.diff(X), np.diff(Z))
            best = max(best, float(np.sum(d[np.isfinite(d)])))
    return best


def draw_path(ax, ext: Extents, path_xz, label="reference path", color="k", upto: float | None = None) -> list:
    """Draw the reference path dashed, its start as a dot; return the artists.

    A closed path (a circle of several turns) is drawn for one loop; with
    ``upto`` [m] only up to ``1.2 * upto + 20 m`` of arc length, so a short
    run is not lost against a long path.
    """
    if path_xz is None or len(path_xz) == 0:
        return []
    P = first_loop(np.asarray(path_xz, float))
    if upto is not None and len(P) > 1:
        s = np.r_[0.0, np.cumsum(np.hypot(*np.diff(P, axis=0).T))]
        P = P[: max(2, int(np.searchsorted(s, 1.2 * upto + 20.0, side="right")))]
    artists = ax.plot(P[:, 1], P[:, 0], "--", color=color, lw=1.0, label=label)
    artists += ax.plot([P[0, 1]], [P[0, 0]], "o", color=color, ms=4)
    ext.add(P[:, 1], P[:, 0], P[:, 1], P[:, 0])
    return artists


def draw_other(ax, ext: Extents, X, Z, **kw) -> list:
    """Draw a track that does not set the limits (e.g. the other Monte Carlo runs)."""
    zd, xd = decimate_xy(Z, X)
    artists = ax.plot(zd, xd, "-", **kw)
    ext.add([], [], Z, X)
    return artists


def draw_track(ax, ext: Extents, res, tail_s=LOST_TAIL_S, **style) -> list:
    """Draw one CG track (Z_E right, X_E up); return the artists.

    ``style``: the track's line keywords (``label``, ``color``, ``lw`` 1.4, ``ls`` "-",
    ``zorder`` 2, ``alpha`` 1, and any other of matplotlib's ``plot``). After a loss of control
    the track is drawn thin and faded for ``tail_s`` seconds (None: to the end), the loss marked
    x. ``zorder``, ``alpha``: what lies on top where tracks overlap (a dashed track above a solid one).
    """
    style = {"lw": 1.4, "ls": "-", "zorder": 2.0, "alpha": 1.0} | style
    color, zorder = style.get("color"), style["zorder"]
    X, Z = res.series("x_E"), res.series("z_E")
    n = len(X)
    nh = healthy_count(res, n)
    zd, xd = decimate_xy(Z[:nh], X[:nh])
    artists = ax.plot(zd, xd, **style)
    if 0 < nh < n:
        n = tail_end(np.asarray(res.t), nh, n, tail_s)
        zd, xd = decimate_xy(Z[nh - 1:n], X[nh - 1:n])
        artists += ax.plot(zd, xd, style["ls"], color=artists[0].get_color(), lw=0.6, alpha=0.35, zorder=0.5)
    ext.add(Z[:nh], X[:nh], Z[:n], X[:n])
    k = res.diagnostics.loss_index
    if k is not None and k < len(X) and np.isfinite(X[k]) and np.isfinite(Z[k]):
        artists += ax.plot([Z[k]], [X[k]], "x", color=color, ms=8, mew=2, zorder=zorder + 0.5)
    return artists


def finish_tracks(ax, ext: Extents, title, outside: bool = False) -> None:
    """Equal aspect, labels; limits from the healthy tracks and the path if tracks blew up;
    ``outside``: the legend right of the axes."""
    adjustable = "datalim"
    h, a = ext.healthy, ext.all
    if all(math.isfinite(v) for v in h):
        span = max(h[1] - h[0], h[3] - h[2], 20.0)
        pad = 0.06 * span
        far = not all(math.isfinite(v) for v in a) or (
            a[0] < h[0] - 3 * pad or a[1] > h[1] + 3 * pad or a[2] < h[2] - 3 * pad or a[3] > h[3] + 3 * pad)
        if far:
            ax.set_xlim(h[0] - pad, h[1] + pad)
            ax.set_ylim(h[2] - pad, h[3] + pad)
            adjustable = "box"  # keep these limits; the box takes the aspect
    ax.set_aspect("equal", adjustable=adjustable)
    finish_axes(ax, XLABEL, YLABEL, title, outside=outside)
