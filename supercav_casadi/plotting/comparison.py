"""Figures of two controllers on the same maneuver (paper Section 4.2, Figs. 18-30): :func:`plot_comparison`.

Overlays and the per-controller force panels are declared in
:data:`FIGURES`; the disturbance estimates and the trajectories are the
special figures.
"""

from __future__ import annotations

from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np

from . import tracks
from .render import (DEG, Figure, Panel, Ranges, Run, Series, check_result, draw_figure, draw_line, finish_axes,
                     healthy_count, lost_label, parse_limits, save_all, series_data)
from .run import TARGETS, controller_name
from .sweep import CENTRELINE, FIN_EFFICIENCY, RATES, VELOCITIES, deflection_overlay, overlay

__all__ = ["plot_comparison", "FIGURES", "targets_figure"]


def targets_figure(name, items, what, fig_no) -> Figure:
    """Desired and actual targets, one column per run (``Panel.run``), the allocation errors beneath."""
    panels = []
    for row, (n, lab, sc, unit) in enumerate(items):
        for c in range(2):
            panels.append(Panel(f"{lab} [{unit}]", (
                Series(n + "_d", 1.0 / sc, "desired", {"color": "k", "lw": 2.6, "alpha": 0.3}),
                Series(n, 1.0 / sc, "actual", {"lw": 1.1, "ls": "--"})),
                title="{run}" if row == 0 else None, run=c))
    units = ", ".join(sorted({it[3] for it in items}))
    errors = tuple(Series(n, 1.0 / sc, f"${n}$: actual - desired", {"color": f"C{4 + row}", "lw": 1.0}, minus=n + "_d")
                   for row, (n, _, sc, _) in enumerate(items))
    for c in range(2):
        panels.append(Panel(f"allocation error [{units}]", errors, legend_size=7, run=c))
    return Figure(name, f"Desired and actual {what} (Fig. {fig_no})", tuple(panels), ncols=2, figsize=(12, 8),
                  height_ratios=(1, 1, 0.7), title_loc="suptitle", title_size=11)


#: In file order; a name stands for a special figure (``_SPECIAL``).
FIGURES = (
    overlay("cmp_linear_velocities", "Linear velocity comparison (Fig. 18; commands v = w = 0)", VELOCITIES),
    overlay("cmp_angular_velocities", "Angular velocity comparison (Fig. 19)", RATES),
    "cmp_disturbance_Dq",
    "cmp_disturbance_Dw",
    deflection_overlay("cmp_cavitator", "cavitator", "Cavitator deflection angles (Fig. 22)"),
    deflection_overlay("cmp_elevators", "elevators", "Elevators deflection angles (Fig. 23)"),
    deflection_overlay("cmp_rudders", "rudders", "Rudders deflection angles (Fig. 24)"),
    targets_figure("cmp_forces", (TARGETS[0], TARGETS[2]), "control forces", 25),
    targets_figure("cmp_torques", (TARGETS[1], TARGETS[3]), "control torques", 26),
    Figure("cmp_roll_rate", "Roll rates (Fig. 27)", (
        Panel("roll rate p [deg/s]", (Series("p", DEG),)),
        Panel(r"roll angle $\varphi$ [deg]", (Series("phi", DEG),), legend=False)), figsize=(8, 5.5)),
    overlay("cmp_centreline", "Centre-line deviation between vehicle and supercavity at the fins (Fig. 28)",
            CENTRELINE, figsize=(8, 5.5)),
    overlay("cmp_fin_efficiency", "Fin efficiency (Fig. 29)", FIN_EFFICIENCY, figsize=(11, 6.5), ncols=2),
    "cmp_trajectory",
)

_UNITS = {"D_q": r"rad/s$^2$", "D_w": r"m/s$^2$"}
_FIG_NO = {"D_q": 20, "D_w": 21}


def _disturbance(n, runs: list[Run]):
    """Fig. 20/21: true disturbance, the estimates (of the second run only if not all zero) and their errors."""
    first = runs[0].res
    unit = _UNITS[n]
    fig, axs = plt.subplots(2, 1, figsize=(8, 5.5), sharex=True, height_ratios=(2, 1))
    rng = [Ranges(), Ranges()]
    t, y = series_data(first, Series(n))
    draw_line(axs[0], t, y, first, rng[0], color="k", lw=2.2, alpha=0.45, label=f"true ${n}$")
    for i, run in enumerate(runs):
        t, est = series_data(run.res, Series(n + "_hat"))
        if i == 0 or np.any(np.abs(est[np.isfinite(est)]) > 0):
            draw_line(axs[0], t, est, run.res, rng[0], color=run.style["color"], lw=1.0,
                      label=lost_label(run.res, f"estimate, {run.label}"))
            t, err = series_data(run.res, Series(n + "_hat", minus=n))
            draw_line(axs[1], t, err, run.res, rng[1], color=run.style["color"], lw=1.0)
    finish_axes(axs[0], None, f"${n}$ [{unit}]", f"Estimation of disturbance ${n}$ (Fig. {_FIG_NO[n]})")
    finish_axes(axs[1], "t [s]", f"error [{unit}]", legend=False)
    for ax, r in zip(axs, rng):
        r.apply(ax)
    return fig


def _trajectory(runs: list[Run]):
    """Fig. 30: tracks and deviation from the reference path, the maxima (before any loss) marked."""
    fig, (ax0, ax1) = plt.subplots(1, 2, figsize=(13, 5.8), gridspec_kw={"width_ratios": (1, 1.25)})
    ext = tracks.Extents()
    tracks.draw_path(ax0, ext, runs[0].res.path_xz, upto=tracks.travel(*(r.res for r in runs)))
    for r in runs:
        tracks.draw_track(ax0, ext, r.res, label=lost_label(r.res, r.label), color=r.style["color"],
                          lw=r.style["lw"], ls=r.style.get("ls", "-"))
    tracks.finish_tracks(ax0, ext, "Trajectories (seen from above)")
    rng = Ranges()
    for r in runs:
        t, dev = series_data(r.res, Series("path_deviation"))
        draw_line(ax1, t, dev, r.res, rng, label=r.label, **r.style)
        nh = healthy_count(r.res, len(dev))
        seg = dev[:nh] if nh > 0 else dev
        if np.isfinite(seg).any():
            k = int(np.nanargmax(seg))
            ax1.plot([t[k]], [seg[k]], "v", color=r.style["color"], ms=9,
                     label=f"max {r.label}: {seg[k]:.4g} m at t = {t[k]:.2f} s"
                     + (" (before loss)" if nh < len(dev) else ""))
    finish_axes(ax1, "t [s]", "distance to the reference path [m]", "Deviation from the reference path (Fig. 30)")
    rng.apply(ax1)
    return fig


_SPECIAL = {
    "cmp_disturbance_Dq": lambda runs: _disturbance("D_q", runs),
    "cmp_disturbance_Dw": lambda runs: _disturbance("D_w", runs),
    "cmp_trajectory": _trajectory,
}


def plot_comparison(res_a, res_b, out_dir, labels=None, limits_deg=None) -> list[Path]:
    """Two controllers on the same maneuver (paper Section 4.2, Figs. 18-30).

    Parameters
    ----------
    res_a, res_b : SimResult
        Runs to compare (``res_a`` the adaptive controller with disturbance
        estimates; estimates of ``res_b`` are drawn too if not all zero).
    out_dir : str or Path
        Output folder (created if missing).
    labels : (str, str), optional
        Legend names of ``res_a`` and ``res_b`` (default: the controllers that were run, from
        their summaries, :func:`~.run.controller_name`).
    limits_deg : dict or sequence of 6 floats, optional
        Deflection limits [deg] (see :func:`~supercav_casadi.plotting.run.plot_run`).

    Returns
    -------
    list of Path
        ``cmp_linear_velocities`` (Fig. 18), ``cmp_angular_velocities`` (19),
        ``cmp_disturbance_Dq`` (20), ``cmp_disturbance_Dw`` (21),
        ``cmp_cavitator`` (22), ``cmp_elevators`` (23), ``cmp_rudders`` (24),
        ``cmp_forces`` (25), ``cmp_torques`` (26), ``cmp_roll_rate`` (27),
        ``cmp_centreline`` (28), ``cmp_fin_efficiency`` (29),
        ``cmp_trajectory`` (30: tracks and deviation from the reference path
        with the maxima marked).
    """
    la, lb = labels if labels is not None else (controller_name(res_a), controller_name(res_b))
    if la == lb:
        raise ValueError("plot_comparison: the two labels must differ")
    check_result(res_a, f"plot_comparison: {la}")
    check_result(res_b, f"plot_comparison: {lb}")
    lim = parse_limits(limits_deg)
    runs = [Run(la, res_a, {"color": "C0", "lw": 1.3}), Run(lb, res_b, {"color": "C3", "lw": 1.1, "ls": "--"})]
    # the per-run force columns draw their own styles over the run's colour only
    colour_only = [Run(r.label, r.res, {"color": r.style["color"]}) for r in runs]

    def figures():
        for spec in FIGURES:
            if isinstance(spec, str):
                yield spec, _SPECIAL[spec](runs)
            else:
                per_run = any(p.run is not None for p in spec.panels)
                yield spec.name, draw_figure(spec, colour_only if per_run else runs, limits=lim).figure

    return save_all(figures(), out_dir)
