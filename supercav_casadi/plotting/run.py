"""Figures of one closed-loop run: every quantity, one PNG per group (:func:`plot_run`).

The time-series figures are the specifications of :data:`FIGURES`; the
trajectory seen from above is the one special figure.
"""

from __future__ import annotations

from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np

from ..control.registry import LAWS
from ..simulation.runner import REACH_TOL
from . import tracks
from .render import (DEG, Figure, Panel, Run, Series, check_result, draw_figure, healthy_count, lost_label,
                     parse_limits, save_all, series_data)

__all__ = ["plot_run", "FIGURES", "DEFLECTION_PANELS", "FIN_PANEL", "TARGETS", "run_title", "controller_name", "CONTROLLER_NAMES"]

#: The deflections by group: (name, legend label).
GROUPS = {
    "cavitator": (("delta_psi", r"$\delta_\psi$"), ("delta_theta", r"$\delta_\theta$")),
    "elevators": (("delta_e3", r"$\delta_{e3}$ (starboard)"), ("delta_e4", r"$\delta_{e4}$ (port)")),
    "rudders": (("delta_r1", r"$\delta_{r1}$ (upper)"), ("delta_r2", r"$\delta_{r2}$ (lower)")),
}
#: The fin efficiencies: (LOG name, label).
FINS = (("n_r1", "rudder r1 (upper)"), ("n_r2", "rudder r2 (lower)"),
        ("n_e3", "elevator e3 (starboard)"), ("n_e4", "elevator e4 (port)"))
#: The allocation targets: (LOG name of the achieved value, label, scale, unit); desired is name + "_d".
TARGETS = (
    ("F_h", r"lateral force $F_h$", 1.0, "N"),
    ("M_h", r"yaw moment $M_h$", 1.0, "N m"),
    ("F_L", r"longitudinal force $F_L$", 1.0, "N"),
    ("M_L", r"pitch moment $M_L$", 1.0, "N m"),
)

_CMD = {"color": "k", "ls": "--", "lw": 1.0}
_DEVIATION = Series("path_deviation")

#: One panel per deflection group, both deflections of the group in it.
DEFLECTION_PANELS = tuple(
    Panel(f"{grp} [deg]", tuple(Series(n, DEG, lab, {"color": f"C{i}"}) for i, (n, lab) in enumerate(items)),
          legend_loc="upper right", limits=tuple(n for n, _ in items))
    for grp, items in GROUPS.items())
#: The four fin efficiencies in one panel (rudders solid, elevators dashed).
FIN_PANEL = Panel("fin efficiency [-]", tuple(Series(n, 1.0, lab, {"color": f"C{i}", "ls": "-" if i < 2 else "--"})
                                               for i, (n, lab) in enumerate(FINS)))


def _one(name, ylabel, scale=1.0, label=None, legend=False):
    """A panel of one series."""
    return Panel(ylabel, (Series(name, scale, label),), legend=legend)


FIGURES = (
    Figure("positions", "{head}: positions",
           (_one("x_E", r"$x_E$ [m]"), _one("y_E", r"$y_E$ (up) [m]"), _one("z_E", r"$z_E$ [m]"))),
    Figure("orientations", "{head}: orientations", (
        Panel(r"roll $\varphi$ [deg]", (Series("phi", DEG, r"$\varphi$"),)),
        Panel(r"yaw $\psi$ [deg]", (Series("psi_d", DEG, r"$\psi_d$ (command)", _CMD, command=True),
                                    Series("psi", DEG, r"$\psi$"))),
        Panel(r"pitch $\theta$ [deg]", (Series("theta", DEG, r"$\theta$"),)))),
    Figure("angular_velocities", "{head}: angular velocities (commands p = r = 0)", (
        Panel("roll rate p [deg/s]", (Series("p", DEG, "p"),)),
        Panel("yaw rate q [deg/s]", (Series("psi_d_dot", DEG, r"command $\dot\psi_d$", _CMD, command=True),
                                     Series("q", DEG, "q"))),
        Panel("pitch rate r [deg/s]", (Series("r", DEG, "r"),)))),
    Figure("linear_velocities", "{head}: linear velocities (commands v = w = 0)",
           (_one("u", "surge u [m/s]"), _one("v", "heave v [m/s] (up)"), _one("w", "sway w [m/s] (starboard)"))),
    Figure("deflections", "{head}: deflections", DEFLECTION_PANELS, figsize=(8, 8)),
    Figure("thrust_mass", "{head}: thrust and mass",
           (Panel("thrust [kN]", (Series("thrust", 1e-3),), legend=False), _one("mass", "mass [kg]")), figsize=(8, 5.5)),
    Figure("centreline_offsets", "{head}: cavity centre-line offsets", (
        Panel("offset at the fins [mm]", (
            Series("Delta_y", 1e3, r"$\Delta_y$ (longitudinal plane, up)", {"color": "C0"}),
            Series("Delta_z", 1e3, r"$\Delta_z$ (lateral plane)", {"color": "C1"}))),), figsize=(8, 4)),
    Figure("fin_efficiency", "{head}: fin efficiencies (immersed span fraction)", (FIN_PANEL,), figsize=(8, 4)),
    Figure("planing", "{head}: planing", (
        _one("planing_force", "planing force [N]"),
        Panel(r"immersion $h_p$ [mm]", (Series("h_p", 1e3),), legend=False),
        Panel("transom clearance [mm]", (Series("transom_clearance", 1e3),), legend=False,
              hlines=((0.0, {"color": "k", "lw": 0.8}),)))),
    Figure("forces_moments", "{head}: desired and achieved control forces and moments", tuple(
        Panel(f"{lab} [{unit}]", (Series(n + "_d", 1.0 / sc, "desired", {"color": "k", "lw": 2.6, "alpha": 0.3}),
                                  Series(n, 1.0 / sc, "achieved", {"lw": 1.1, "ls": "--"})))
        for n, lab, sc, unit in TARGETS), ncols=2, figsize=(11, 6.5), title_loc="suptitle"),
    Figure("allocation", "{head}: allocation ({failed} of {steps} steps failed, {saturated} saturated)", (
        Panel("residual [-]", (Series("alloc_residual", 1.0, "max scaled residual", floor=1e-16),), yscale="log",
              hlines=((REACH_TOL, {"color": "C3", "ls": "--", "lw": 0.9, "label": f"target met below {REACH_TOL:g}"}),)),
        Panel("roll moment [N m]", (Series("roll_moment", 1.0, "actuator roll moment"),)),
        Panel("failure, saturation (1/0)", (
            Series("allocation_saturated", 1.0, "saturated best fit", {"color": "C1", "drawstyle": "steps-post",
                                                                      "lw": 2.0, "alpha": 0.6}, whole=True),
            Series("allocation_failed", 1.0, "failed step", {"color": "C3", "drawstyle": "steps-post"}, whole=True)),
            ylim=(-0.1, 1.1)))),
    Figure("controller", "{head}: controller", (
        Panel("[rad/s]", (Series("S_psi", 1.0, r"$S_\psi$"), Series("e_q", 1.0, r"$e_q$", {"color": "C1", "lw": 0.9}))),
        Panel("sway error [m/s]", (Series("e_w", 1.0, r"$e_w$"),)),
        Panel(r"disturbance [rad/s$^2$, m/s$^2$]", (
            Series("D_q", 1.0, r"$D_q$ true", {"color": "k", "lw": 2.0, "alpha": 0.4}),
            Series("D_q_hat", 1.0, r"$\hat D_q$", {"lw": 1.0}),
            Series("D_w", 1.0, r"$D_w$ true [m/s$^2$]", {"color": "C1", "lw": 2.0, "alpha": 0.4}),
            Series("D_w_hat", 1.0, r"$\hat D_w$ [m/s$^2$]", {"color": "C1", "lw": 1.0, "ls": "--"})),
            legend_size=7))),
)


#: The name a figure gives each controller of a scenario (``controller``; the labels of the law
#: registry at import); any other is shown as it is.
CONTROLLER_NAMES = {k: e.label for k, e in LAWS.items()}


def controller_name(res) -> str:
    """The name of the controller a run was made with (its summary's ``controller``: its registry
    label, :data:`~supercav_casadi.control.registry.LAWS`), or "run"."""
    c = (getattr(res, "summary", None) or {}).get("controller")
    return LAWS[c].label if c in LAWS else c if c else "run"


def run_title(res) -> str:
    """A run's name from its summary (controller, command or path, disturbance, noise)."""
    s = getattr(res, "summary", None) or {}
    parts = []
    if s.get("controller"):
        parts.append(controller_name(res))
    if s.get("guidance") == "los":
        parts.append("LOS path")
    elif s.get("yaw_rate_command_deg_s") is not None:
        parts.append(f"{s['yaw_rate_command_deg_s']:.0f} deg/s")
    if s.get("disturbance") and s["disturbance"] != "none":
        parts.append(f"dist. {s['disturbance']}")
    if s.get("noise_q_deg_s"):
        parts.append(f"noise {s['noise_q_deg_s']:.2f} deg/s")
    return ", ".join(parts) if parts else "run"


def _trajectory(res, head, tail_s):
    fig, ax = plt.subplots(figsize=(6.5, 6.0))
    ext = tracks.Extents()
    tracks.draw_path(ax, ext, res.path_xz, upto=tracks.travel(res))
    tracks.draw_track(ax, ext, res, label="CG track", color="C0", tail_s=tail_s)
    _, dev = series_data(res, _DEVIATION)
    nh = healthy_count(res, len(dev))
    if nh > 0 and np.isfinite(dev[:nh]).any():
        note = " before the loss" if nh < len(dev) else ""
        ax.plot([], [], " ", label=f"max deviation{note} {np.nanmax(dev[:nh]):.4g} m")
    tracks.finish_tracks(ax, ext, f"{head}\ntrajectory seen from above")
    return fig


def plot_run(res, out_dir, prefix: str = "", limits_deg=None, title: str | None = None,
             lost_tail_s: float | None = 1.0) -> list[Path]:
    """Every quantity of one closed-loop run, one PNG per group.

    Parameters
    ----------
    res : SimResult
        The run (at least one step).
    out_dir : str or Path
        Output folder (created if missing).
    prefix : str
        Prepended to every file name (e.g. ``"rbfnn34_"``).
    limits_deg : dict or sequence of 6 floats, optional
        Deflection limits [deg] (``{name: deg}`` or DEFLECTIONS order, e.g.
        ``np.degrees(model.params.deflection_limits)``), drawn as +-limit lines.
    title : str, optional
        Figure title prefix (default: from ``res.summary``).
    lost_tail_s : float or None
        If the vehicle is lost (``res.diagnostics.loss_index``), how many
        seconds after the loss to draw (thin, faded); None draws to the end.

    Returns
    -------
    list of Path
        ``trajectory``, then the :data:`FIGURES` in order: ``positions``,
        ``orientations``, ``angular_velocities``, ``linear_velocities``,
        ``deflections``, ``thrust_mass``, ``centreline_offsets``,
        ``fin_efficiency``, ``planing``, ``forces_moments``, ``allocation``,
        ``controller`` (each ``.png``, with ``prefix``).

    Raises
    ------
    ValueError
        If ``res`` has no step, or ``limits_deg`` is malformed.
    """
    check_result(res, "plot_run")
    lim = parse_limits(limits_deg)
    head = lost_label(res, title if title is not None else run_title(res))
    k = res.diagnostics.loss_index
    t = np.asarray(res.t)
    xmax = None  # a lost run: the time axes end lost_tail_s after the loss
    if k is not None and lost_tail_s is not None:
        xmax = min(float(t[-1]), float(t[min(k, len(t) - 1)]) + lost_tail_s)
    sat = res.diagnostics.saturated
    context = {"head": head, "failed": res.diagnostics.n_failed, "steps": len(res.diagnostics.failed),
               "saturated": "n/a" if sat is None else int(np.sum(sat))}
    runs = [Run(None, res, {"color": "C0"})]

    def figures():
        yield "trajectory", _trajectory(res, head, lost_tail_s)
        for spec in FIGURES:
            yield spec.name, draw_figure(spec, runs, limits=lim, tail_s=lost_tail_s, xmax=xmax,
                                         context=context).figure

    return save_all(figures(), out_dir, prefix)

