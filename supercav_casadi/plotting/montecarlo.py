"""Figures of the Monte Carlo path following with noise (paper Section 4.3, Figs. 31-36): :func:`plot_montecarlo`.

The first run's time series are declared in :data:`FIGURES`; the paths of
all runs, the per-run errors and the segment changes are the special parts.
"""

from __future__ import annotations

import math
from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np

from . import tracks
from .render import (DEG, Figure, Panel, Run, Series, check_result, draw_figure, finish_axes, healthy_count,
                     lost_label, lost_note, parse_limits, save_all)
from .run import DEFLECTION_PANELS, FIN_PANEL, _one

__all__ = ["plot_montecarlo", "FIGURES"]



#: In file order after ``mc_paths`` and ``mc_errors``; ``{lost}`` is the first run's loss note, ``{first_run}``
#: "run N" with N its id in the study store (0 for the first run).
FIGURES = (
    Figure("mc_actuators", "Actuator control efforts, {first_run} (Fig. 32){lost}", DEFLECTION_PANELS, figsize=(8, 8)),
    Figure("mc_fin_efficiency", "Fin efficiency, {first_run} (Fig. 33){lost}", (FIN_PANEL,), figsize=(8, 4.5)),
    Figure("mc_velocities", "Linear and angular velocities, {first_run} (Fig. 34){lost}", (
        _one("u", "surge u [m/s]"), _one("p", "roll rate p [deg/s]", DEG, "p (true)"),
        _one("v", "heave v [m/s]"),
        Panel("yaw rate q [deg/s]", (
            Series("psi_d_dot", DEG, r"reference $\dot\psi_d$", {"color": "k", "ls": "--"}, command=True),
            Series("q", DEG, "q (true)"))),
        _one("w", "sway w [m/s]"), _one("r", "pitch rate r [deg/s]", DEG, "r (true)")),
        ncols=2, figsize=(12, 8), title_loc="suptitle", title_size=11),
    Figure("mc_disturbance", "Estimation of disturbance $D_{q1}$ (Fig. 35){lost}", (
        Panel(r"$D_{q1}$ [rad/s$^2$]", (
            Series("D_q", 1.0, r"true $D_{q1}$", {"color": "k", "lw": 2.2, "alpha": 0.45}),
            Series("D_q_hat", 1.0, r"estimate $\hat D_{q1}$"))),
        Panel(r"error [rad/s$^2$]", (Series("D_q_hat", minus="D_q"),), legend=False)),
        figsize=(8, 5.5), height_ratios=(2, 1)),
    Figure("mc_sliding_surface", "Sliding mode surface, {first_run} (Fig. 36){lost}", (
        Panel(r"$S_\psi$ [rad/s]", (Series("S_psi", 1.0, r"$S_\psi$"),), legend=False),
        Panel("cross-track error [m]", (Series("cross_track", 1.0, "LOS cross-track error", {"color": "C2"}),))),
        figsize=(8, 5.5)),
)


def _run_label(run_id) -> str:
    """A run as the study store and ``report`` name it: by its stored id (the first run is run 0)."""
    return f"run {run_id}"


def _paths(first, rows, others, first_id=0):
    """Fig. 31: the desired path, the other runs in grey, the first run (labelled by its stored id)."""
    fig, ax = plt.subplots(figsize=(7.5, 7))
    ext = tracks.Extents()
    tracks.draw_path(ax, ext, first.path_xz, label="desired path", upto=tracks.travel(first, *(others or [])))
    for i, tr in enumerate(others or []):
        X, Z = tracks.xz_pair(tr)
        tracks.draw_other(ax, ext, X, Z, color="0.55", lw=0.7, alpha=0.7, label="other runs" if i == 0 else None)
    tracks.draw_track(ax, ext, first, label=lost_label(first, _run_label(first_id)), color="C0", lw=1.4)
    nrun = len(rows) if rows else 1 + len(others or [])
    drawn = 1 + len(others or [])
    # the store keeps the series of only some runs (--keep-series): say how many are drawn
    what = f"{nrun} runs" if drawn == nrun else f"{drawn} of {nrun} runs drawn, the series kept in the store"
    tracks.finish_tracks(ax, ext, f"Desired path and actual paths ({what}) (Fig. 31)")
    return fig


def _histogram(ax, vals, mean, col, what, logy):
    v = vals[np.isfinite(vals)]
    if len(v):
        if logy and np.all(v > 0):
            bins = np.geomspace(v.min(), v.max(), 16) if v.max() > v.min() else 4
            ax.set_xscale("log")
        else:
            bins = 15 if v.max() > v.min() else np.linspace(v.min() - 0.05, v.max() + 0.05, 4)
        ax.hist(v, bins=bins, color=col, alpha=0.75, label=what)
        ax.axvline(mean, color="k", ls="--", lw=1.0, label=f"mean {mean:.4g} m")
        ax.yaxis.get_major_locator().set_params(integer=True)
    finish_axes(ax, f"{what} [m]", "runs", f"Histogram: {what}")


def _errors(rows):
    """Per-run max and RMS cross-track errors with their means, and one histogram of each."""
    fig, axs = plt.subplots(1, 3, figsize=(15, 4.5), gridspec_kw={"width_ratios": (1.6, 1, 1)})
    if not rows:
        for ax in axs:
            ax.text(0.5, 0.5, "no Monte Carlo rows", ha="center", va="center", transform=ax.transAxes)
            ax.set_axis_off()
        return fig
    run = np.array([r.get("run", i) for i, r in enumerate(rows)])  # the stored ids
    mx = np.array([r["max_cross_track_m"] for r in rows], float)
    rm = np.array([r["rmse_cross_track_m"] for r in rows], float)
    allv = np.r_[mx, rm]
    pos = allv[np.isfinite(allv) & (allv > 0)]
    logy = len(pos) > 0 and pos.max() / pos.min() > 1e3  # some run lost: errors over decades
    xpos = np.arange(len(rows))
    wbar = 0.4
    axs[0].bar(xpos - wbar / 2, mx, wbar, color="C0", label="max error")
    axs[0].bar(xpos + wbar / 2, rm, wbar, color="C1", label="RMSE")
    mmx, mrm = np.nanmean(mx), np.nanmean(rm)
    axs[0].axhline(mmx, color="C0", ls="--", lw=1.0, label=f"mean max {mmx:.4g} m")
    axs[0].axhline(mrm, color="C1", ls="--", lw=1.0, label=f"mean RMSE {mrm:.4g} m")
    if logy:
        axs[0].set_yscale("log")
    step = max(1, int(math.ceil(len(rows) / 25)))
    axs[0].set_xticks(xpos[::step])
    axs[0].set_xticklabels([str(v) for v in run[::step]], fontsize=7)
    finish_axes(axs[0], "run", "cross-track error [m]", f"Per-run path-following errors ({len(rows)} runs)")
    _histogram(axs[1], mx, mmx, "C0", "maximum error", logy)
    _histogram(axs[2], rm, mrm, "C1", "RMSE", logy)
    return fig


def _mark_segments(first, axs) -> None:
    """Dotted lines where the guidance switches path segment (before any loss: after it they mean nothing)."""
    seg = first.series("segment")
    tl = np.asarray(first.t)[: len(seg)]
    ch = np.nonzero(np.diff(seg) != 0)[0]
    ch = ch[ch + 1 < healthy_count(first, len(seg))]
    for i, k in enumerate(ch[:50]):
        for ax in axs:
            ax.axvline(tl[k + 1], color="0.5", ls=":", lw=0.8, label="segment change" if (i == 0 and ax is axs[1]) else None)
    if len(ch):
        axs[1].legend(fontsize=8)


def plot_montecarlo(first, rows: list[dict], out_dir, others=None, limits_deg=None,
                    first_id: int = 0) -> list[Path]:
    """Piecewise path following with noise, Monte Carlo (paper Section 4.3, Figs. 31-36).

    Parameters
    ----------
    first : SimResult
        The first Monte Carlo run (analysed in detail).
    rows : list of dict
        One per run with keys ``run``, ``max_cross_track_m``,
        ``rmse_cross_track_m``.
    out_dir : str or Path
        Output folder (created if missing).
    others : list of (X, Z) array pairs or (M, 2) arrays, optional
        CG tracks of the other runs, overlaid on the desired path.
    limits_deg : dict or sequence of 6 floats, optional
        Deflection limits [deg] (see :func:`~supercav_casadi.plotting.run.plot_run`).
    first_id : int
        The stored id of ``first`` (the study store numbers runs from 0, and the
        first run's series is run 0's): legends and titles say "run 0", as
        ``supercav report`` and the rows do.

    Returns
    -------
    list of Path
        ``mc_paths`` (Fig. 31), ``mc_errors`` (per-run max and RMS cross-track
        error with the means), ``mc_actuators`` (32), ``mc_fin_efficiency`` (33),
        ``mc_velocities`` (34), ``mc_disturbance`` (35), ``mc_sliding_surface`` (36).
    """
    check_result(first, "plot_montecarlo: first")
    lim = parse_limits(limits_deg)
    runs = [Run(None, first, {"color": "C0", "lw": 1.0})]
    context = {"lost": lost_note(first), "first_run": _run_label(first_id)}

    def figures():
        yield "mc_paths", _paths(first, rows, others, first_id)
        yield "mc_errors", _errors(rows)
        for spec in FIGURES:
            drawn = draw_figure(spec, runs, limits=lim, context=context)
            if spec.name == "mc_sliding_surface":
                _mark_segments(first, drawn.axes)
            yield spec.name, drawn.figure

    return save_all(figures(), out_dir)
