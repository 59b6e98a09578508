"""Figures of a robustness study (:mod:`supercav_casadi.studies.robustness`): :func:`plot_robustness`.

* ``robustness_metrics.png``: histograms of the per-run metrics over the runs
  that finished (a stopped run's values stop at its stop: excluded, counted in
  the title, as in the report's metrics), the criterion's limit drawn where there is one;
* ``robustness_scatter.png``: each sampled parameter against the worst metric
  (max cross-track), failed runs marked, stopped runs drawn at the top (the
  Spearman correlation in the title ranks them worst, +inf);
* ``robustness_failure_map.png``: the two most influential parameters, pass and fail.
"""

from __future__ import annotations

import math

import matplotlib.pyplot as plt
import numpy as np
from matplotlib.ticker import MaxNLocator

from .render import finish_axes, save_all

__all__ = ["plot_robustness"]

_HIST = (("max_cross_track_m", "max cross-track [m]", "max_cross_track_m"),
         ("rmse_cross_track_m", "RMS cross-track [m]", None),
         ("max_abs_roll_rate_deg_s", "max |roll rate| [deg/s]", None),
         ("max_abs_sway_m_s", "max |sway w| [m/s]", None),
         ("planing_time_fraction", "planing fraction of steps", "max_planing_fraction"),
         ("longest_saturation_s", "longest saturation episode [s]", "max_saturation_episode_s"))


def _values(rows, key):
    return np.array([math.nan if r.get(key) is None else r[key] for r in rows], float)


def _stopped(rows):
    """The runs that did not finish: stopped early (left the model's validity) or refused."""
    return np.array([bool(r.get("stopped") or r.get("error")) for r in rows], bool)


def _param_label(name, summ):
    unit = summ["parameters"][name]["unit"]
    return f"{name} [{unit}]" if unit != "1" else name


def _metrics(rows, summ):
    fig, axes = plt.subplots(2, 3, figsize=(12, 6.5))
    failed = np.array([not r["passed"] for r in rows])
    stopped = _stopped(rows)
    crit = summ["criteria"]
    for ax, (key, label, ckey) in zip(axes.ravel(), _HIST):
        v = _values(rows, key)
        ok = np.isfinite(v) & ~stopped  # a stopped run's value is truncated at the stop
        bins = 30 if len(np.unique(v[ok])) > 1 else 3
        ax.hist([v[ok & ~failed], v[ok & failed]], bins=bins, stacked=True, color=["tab:blue", "tab:red"],
                label=["passed", "failed (finished)"])
        if key == "max_cross_track_m" and np.any(stopped):
            ax.plot([], [], " ", label=f"{int(np.sum(stopped))} stopped: not shown")
        if ckey is not None and isinstance(crit.get(ckey), (int, float)) and math.isfinite(crit[ckey]):
            ax.axvline(crit[ckey], color="k", ls="--", lw=1, label="criterion")
        finish_axes(ax, label, "runs", legend=(key == "max_cross_track_m"))
    p, (lo, hi) = summ["success_probability"], summ["ci95_wilson"]
    strict = summ.get("strict")
    also = (f"; strict criteria {strict['passed']}/{strict['runs']}" if strict else "")
    fig.suptitle(f"Robustness: {summ['passed']}/{summ['runs']} runs pass, P = {p:.3f} "
                 f"(95 % Wilson [{lo:.3f}, {hi:.3f}]){also}\nhistograms over the {int(np.sum(~stopped))} finished runs; "
                 f"{int(np.sum(stopped))} stopped or refused runs excluded (their values stop at the stop)", fontsize=11)
    return fig


def _scatter(rows, summ):
    names = [d["parameter"] for d in summ["drivers"]]
    n = len(names)
    if n == 0:  # every sampled parameter is without effect in this maneuver
        fig, ax = plt.subplots(figsize=(6.5, 3))
        ax.text(0.5, 0.5, "no parameter with an effect in this maneuver", ha="center", transform=ax.transAxes)
        ax.axis("off")
        return fig
    ncols = min(3, n)
    nrows = math.ceil(n / ncols)
    fig, axes = plt.subplots(nrows, ncols, figsize=(4.2 * ncols, 3.4 * nrows), squeeze=False)
    worst = _values(rows, summ["worst_metric"])
    failed = np.array([not r["passed"] for r in rows])
    stopped = _stopped(rows)
    top = np.nanmax(np.where(stopped, np.nan, worst)) if np.any(~stopped) else 1.0
    shown = np.where(stopped | ~np.isfinite(worst), top * 1.05, worst)
    by = {d["parameter"]: d for d in summ["drivers"]}
    for ax, name in zip(axes.ravel(), names):
        x = np.array([r["params"][name] for r in rows], float)
        ax.plot(x[~failed], shown[~failed], "o", ms=3, color="tab:blue", alpha=0.6, label="passed")
        ax.plot(x[failed & ~stopped], shown[failed & ~stopped], "x", ms=4, color="tab:red", label="failed")
        if np.any(stopped):
            ax.plot(x[stopped], shown[stopped], "^", ms=4, color="k", label="stopped (ranked worst)")
        ax.axhline(summ["criteria"]["max_cross_track_m"], color="k", ls="--", lw=1)
        d = by[name]
        rho_f = d["spearman_failure"]
        extra = f", vs failure {rho_f:+.2f}" if rho_f is not None else ""
        rho_w = "n/a" if d["spearman_worst"] is None else f"{d['spearman_worst']:+.2f}"
        finish_axes(ax, _param_label(name, summ), "max cross-track [m]",
                    f"Spearman (stopped = worst) {rho_w}{extra}", legend=(name == names[0]))
        ax.xaxis.set_major_locator(MaxNLocator(5))
    for ax in axes.ravel()[n:]:
        ax.axis("off")
    inert = ", ".join(summ.get("no_effect") or {})
    fig.suptitle("Each parameter against the worst metric; stopped runs drawn at the top and ranked worst "
                 "(+inf) in Spearman" + (f"\nnot shown, no effect in this maneuver: {inert}" if inert else ""),
                 fontsize=11)
    return fig


def _failure_map(rows, summ):
    names = [d["parameter"] for d in summ["drivers"]][:2]
    fig, ax = plt.subplots(figsize=(6.5, 5))
    failed = np.array([not r["passed"] for r in rows])
    if len(names) < 2:
        ax.text(0.5, 0.5, "one parameter only: see the scatter figure", ha="center", transform=ax.transAxes)
        return fig
    x = np.array([r["params"][names[0]] for r in rows], float)
    y = np.array([r["params"][names[1]] for r in rows], float)
    ax.plot(x[~failed], y[~failed], "o", ms=3, color="tab:blue", alpha=0.6, label=f"passed ({np.sum(~failed)})")
    ax.plot(x[failed], y[failed], "x", ms=5, color="tab:red", label=f"failed ({np.sum(failed)})")
    ax.xaxis.set_major_locator(MaxNLocator(6))
    finish_axes(ax, _param_label(names[0], summ), _param_label(names[1], summ),
                f"Failure map: the two most influential parameters ({summ['drivers_ranked_by']})")
    return fig


def plot_robustness(rows: list[dict], summ: dict, out_dir) -> list:
    """Write the three figures of a study (rows and summary as in its folder) into ``out_dir``."""
    def figs():
        yield "robustness_metrics", _metrics(rows, summ)
        yield "robustness_scatter", _scatter(rows, summ)
        yield "robustness_failure_map", _failure_map(rows, summ)
    return save_all(figs(), out_dir)
