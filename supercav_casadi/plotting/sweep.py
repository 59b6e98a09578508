"""Figures of a yaw-rate sweep (paper Figs. 5-14) and its PID baseline (Figs. 15-17): :func:`plot_sweep`.

Overlays of one run per yaw rate, one colour each, declared in
:data:`FIGURES` and :data:`PID_VELOCITIES`; the trajectories and the PID's
planing force are the special figures.
"""

from __future__ import annotations

from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np

from . import tracks
from .render import (DEG, Figure, Panel, Ranges, Run, Series, check_result, draw_figure, draw_line, finish_axes,
                     lost_label, parse_limits, save_all)
from .run import FINS, GROUPS, controller_name

__all__ = ["plot_sweep", "FIGURES", "PID_VELOCITIES", "overlay", "deflection_overlay", "colors"]

_DOTTED = {"ls": ":", "lw": 1.0}


def overlay(name, title, panels, **kw) -> Figure:
    """An overlay figure: panels of (ylabel, Series...), one legend of the runs, a suptitle."""
    return Figure(name, title, tuple(Panel(ylabel, tuple(series), legend=False) for ylabel, *series in panels),
                  title_loc="suptitle", title_size=11, legend="first", **kw)


def deflection_overlay(name, grp, title) -> Figure:
    """One panel per deflection of a group, overlaid across runs, with the limits."""
    return Figure(name, title, tuple(Panel(f"{lab} [deg]", (Series(n, DEG),), legend=False, limits=(n,))
                                     for n, lab in GROUPS[grp]),
                  figsize=(8, 6), title_loc="suptitle", title_size=11, legend="first")


def _cmd(name, scale=1.0):
    return Series(name, scale, style=_DOTTED, command=True)


POSITIONS = ((r"$x_E$ [m]", Series("x_E")), (r"$y_E$ (up) [m]", Series("y_E")), (r"$z_E$ [m]", Series("z_E")))
ORIENTATIONS = ((r"roll $\varphi$ [deg]", Series("phi", DEG)),
                (r"yaw $\psi$ [deg]", Series("psi", DEG), _cmd("psi_d", DEG)),
                (r"pitch $\theta$ [deg]", Series("theta", DEG)))
RATES = (("roll rate p [deg/s]", Series("p", DEG)),
         ("yaw rate q [deg/s]", Series("q", DEG), _cmd("psi_d_dot", DEG)),
         ("pitch rate r [deg/s]", Series("r", DEG)))
VELOCITIES = (("surge u [m/s]", Series("u")), ("heave v [m/s]", Series("v")), ("sway w [m/s]", Series("w")))
CENTRELINE = ((r"$\Delta_y$ (longitudinal plane) [mm]", Series("Delta_y", 1e3)),
              (r"$\Delta_z$ (lateral plane) [mm]", Series("Delta_z", 1e3)))
FIN_EFFICIENCY = tuple((f"{lab} [-]", Series(n)) for n, lab in FINS)

FIGURES = (
    overlay("sweep_positions", "Positions at different yaw rates (Fig. 5)", POSITIONS),
    overlay("sweep_orientations", "Orientations at different yaw rates (Fig. 6)", ORIENTATIONS),
    overlay("sweep_angular_velocities", "Angular velocity tracking (Fig. 7; commands p = r = 0)", RATES),
    overlay("sweep_linear_velocities", "Linear velocity tracking (Fig. 8; commands v = w = 0)", VELOCITIES),
    deflection_overlay("sweep_cavitator", "cavitator", "Cavitator deflection angles (Fig. 9)"),
    deflection_overlay("sweep_elevators", "elevators", "Elevators deflection angles (Fig. 10)"),
    deflection_overlay("sweep_rudders", "rudders", "Rudders deflection angles (Fig. 11)"),
    overlay("sweep_thrust", "Thrust at different yaw rates (Fig. 12)", (("thrust [kN]", Series("thrust", 1e-3)),),
            figsize=(8, 4)),
    overlay("sweep_centreline_offsets", "Supercavity centre-line offsets at the fins (Fig. 13)", CENTRELINE,
            figsize=(8, 5.5)),
    overlay("sweep_fin_efficiency", "Fin efficiency at different yaw rates (Fig. 14)", FIN_EFFICIENCY,
            figsize=(11, 6.5), ncols=2),
)

#: Fig. 17: the PID runs (solid) and the reference controller's (dotted), two columns.
PID_VELOCITIES = overlay("pid_velocities", "Linear and angular velocities, PID (solid) and {ref} (dotted) (Fig. 17)",
                         (("surge u [m/s]", Series("u")), ("roll rate p [deg/s]", Series("p", DEG)),
                          ("heave v [m/s]", Series("v")), ("yaw rate q [deg/s]", Series("q", DEG)),
                          ("sway w [m/s]", Series("w")), ("pitch rate r [deg/s]", Series("r", DEG))),
                         figsize=(12, 8), ncols=2)


def colors(labels) -> dict:
    """One colour of the property cycle per label, in order."""
    cyc = plt.rcParams["axes.prop_cycle"].by_key().get("color", ["C0", "C1", "C2", "C3"])
    return {lab: cyc[i % len(cyc)] for i, lab in enumerate(labels)}


def _trajectories(R, col):
    fig, ax = plt.subplots(figsize=(7, 6.5))
    ext = tracks.Extents()
    for res in R.values():
        tracks.draw_path(ax, ext, res.path_xz, label=None, color="0.5", upto=tracks.travel(res))
    for lab, res in R.items():
        tracks.draw_track(ax, ext, res, label=lost_label(res, lab), color=col[lab])
    ax.plot([], [], "--", color="0.5", label="reference circles")
    tracks.finish_tracks(ax, ext, "Trajectories at different yaw rates (seen from above)")
    return fig


def _pid_trajectories(R, P, col, ref):
    fig, ax = plt.subplots(figsize=(9.5, 6.5))
    ext = tracks.Extents()
    for lab, res in P.items():
        tracks.draw_path(ax, ext, res.path_xz, label=None, color="0.6",
                         upto=tracks.travel(res, *([R[lab]] if lab in R else [])))
    ax.plot([], [], "--", color="0.6", label="reference circles")
    for lab, res in P.items():
        # the solid tracks beneath and half transparent, the PID dashes on top: every line stays visible
        if lab in R:
            tracks.draw_track(ax, ext, R[lab], label=lost_label(R[lab], f"{ref} {lab}"), color=col[lab], lw=2.4,
                              zorder=2.0, alpha=0.4)
        tracks.draw_track(ax, ext, res, label=lost_label(res, f"PID {lab}"), color=col[lab], lw=1.3, ls="--",
                          zorder=3.0)
    tracks.finish_tracks(ax, ext, f"Trajectories at different yaw rates: {ref} (solid) vs PID (dashed) (Fig. 15)",
                         outside=True)
    ax.title.set_fontsize(9)
    return fig


def _pid_planing(R, P, col, ref):
    """Fig. 16: the full run (left) and the first second (right), where the transient planes."""
    tmax = max(float(r.t[-1]) for r in P.values())
    tz = min(1.0, tmax)
    fig, axs = plt.subplots(2, 2, figsize=(12, 6), sharex="col", gridspec_kw={"width_ratios": (1.6, 1)})
    ranges = [[Ranges() for _ in range(2)] for _ in range(2)]

    def part(res, col_i):
        tl = np.asarray(res.t)[: len(res.log)]
        keep = slice(None) if col_i == 0 else slice(0, int(np.searchsorted(tl, tz, side="right")))
        return tl[keep], keep

    for c in range(2):
        for lab, res in P.items():
            tl, keep = part(res, c)
            draw_line(axs[0, c], tl, res.series("planing_force")[keep], res, ranges[0][c], color=col[lab],
                      label=lost_label(res, f"PID {lab}"))
            draw_line(axs[1, c], tl, 1e3 * res.series("h_p")[keep], res, ranges[1][c], color=col[lab])
        for lab in P:
            if lab in R:
                tl, keep = part(R[lab], c)
                draw_line(axs[0, c], tl, R[lab].series("planing_force")[keep], R[lab], ranges[0][c],
                          color=col[lab], ls=":", lw=1.0)
    axs[0, 0].plot([], [], ":", color="0.3", label=f"{ref} (dotted)")
    finish_axes(axs[0, 0], None, "planing force [N]", "Planing force at different yaw rates, PID (Fig. 16)",
                fontsize=7)
    finish_axes(axs[0, 1], None, None, f"first {tz:g} s", legend=False)
    finish_axes(axs[1, 0], "t [s]", r"transom immersion $h_p$ [mm]", legend=False)
    finish_axes(axs[1, 1], "t [s]", None, legend=False)
    for r in range(2):
        for c in range(2):
            ranges[r][c].apply(axs[r, c])
    return fig


def plot_sweep(results: dict, out_dir, pid_results: dict | None = None, limits_deg=None,
               pid_reference_label: str | None = None) -> list[Path]:
    """Overlays across commanded yaw rates (paper Figs. 5-14, and 15-17 with PID).

    Parameters
    ----------
    results : dict {label: SimResult}
        One run per yaw rate (e.g. ``{"10 deg/s": res, ...}``), drawn in one
        colour each, in dict order.
    out_dir : str or Path
        Output folder (created if missing).
    pid_results : dict {label: SimResult}, optional
        The PID baseline at (up to) the same yaw rates; labels matching
        ``results`` share its colour.
    limits_deg : dict or sequence of 6 floats, optional
        Deflection limits [deg] (see :func:`~supercav_casadi.plotting.run.plot_run`).
    pid_reference_label : str, optional
        Name of the controller of ``results`` in the PID comparison legends
        (default: the controller that was run, from the runs' summaries,
        :func:`~.run.controller_name`).

    Returns
    -------
    list of Path
        ``sweep_positions`` (Fig. 5), ``sweep_orientations`` (6),
        ``sweep_angular_velocities`` (7), ``sweep_linear_velocities`` (8),
        ``sweep_cavitator`` (9), ``sweep_elevators`` (10), ``sweep_rudders``
        (11), ``sweep_thrust`` (12), ``sweep_centreline_offsets`` (13),
        ``sweep_fin_efficiency`` (14), ``sweep_trajectories`` (all runs from
        above); with ``pid_results`` also ``pid_trajectories`` (15),
        ``pid_planing_force`` (16), ``pid_velocities`` (17).
    """
    if not results:
        raise ValueError("plot_sweep: results is empty")
    for lab, r in results.items():
        check_result(r, f"plot_sweep: results[{lab!r}]")
    for lab, r in (pid_results or {}).items():
        check_result(r, f"plot_sweep: pid_results[{lab!r}]")
    lim = parse_limits(limits_deg)
    R, P = results, pid_results or {}
    col = colors(list(R) + [k for k in P if k not in R])
    ref = pid_reference_label or "/".join(dict.fromkeys(controller_name(r) for r in R.values()))
    runs = [Run(lab, res, {"color": col[lab], "lw": 1.2}) for lab, res in R.items()]

    def figures():
        for spec in FIGURES:
            yield spec.name, draw_figure(spec, runs, limits=lim).figure
        yield "sweep_trajectories", _trajectories(R, col)
        if P:
            yield "pid_trajectories", _pid_trajectories(R, P, col, ref)
            yield "pid_planing_force", _pid_planing(R, P, col, ref)
            both = [Run(f"PID {lab}", res, {"color": col[lab], "lw": 1.2}) for lab, res in P.items()]
            both += [Run(f"{ref} {lab}", R[lab], {"color": col[lab], "lw": 0.9, "ls": ":"}) for lab in P if lab in R]
            yield PID_VELOCITIES.name, draw_figure(PID_VELOCITIES, both, context={"ref": ref}).figure

    return save_all(figures(), out_dir)
