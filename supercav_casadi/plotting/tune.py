"""Figures of ``supercav tune`` (:mod:`supercav_casadi.studies.tune_run`).

* ``tune_convergence.png``: each candidate's training fitness (CVaR of the metric, failures
  counted as the penalty) by evaluation, the best so far and each generation's median; beneath,
  each design variable (unit cube: its bounds, log-scaled where the search was) by evaluation;
* ``tune_validation_cdf.png``: the held-out distribution (empirical CDF) of the metric of the
  starting and the tuned design, the criterion's limit and each design's CVaR;
* ``tune_validation_scatter.png``: the metric against each sampled parameter, both designs,
  failed runs marked;
* ``tune_actuator.png`` (:func:`plot_actuator`): the success probability with its Wilson interval
  at each limit the bisection tried, the required success and the steady ``calibrate`` limit.
"""

from __future__ import annotations

import math

import matplotlib.pyplot as plt
import numpy as np

from .render import save_all

__all__ = ["plot_tune", "plot_actuator"]

_COLOURS = {"start": "tab:grey", "tuned": "tab:blue"}


def _unit(summ, n, x):
    b = summ["bounds"][n]
    lo, hi = b["low"], b["high"]
    if lo > 0 and hi >= 10 * lo:
        return (math.log(x) - math.log(lo)) / (math.log(hi) - math.log(lo))
    return (x - lo) / (hi - lo)


def _convergence(summ):
    hist = summ["history"]
    fig, (ax, bx) = plt.subplots(2, 1, figsize=(8, 7), sharex=True)
    k = [h["candidate"] for h in hist]
    f = np.array([h["fitness"] for h in hist])
    ax.plot(k, f, "o", ms=4, color="tab:blue", label="candidate")
    ax.plot(k, np.minimum.accumulate(f), "-", color="k", label="best so far")
    gens = summ["per_generation"]
    first = {g["generation"]: min(h["candidate"] for h in hist if h["generation"] == g["generation"]) for g in gens}
    ax.plot([first[g["generation"]] for g in gens], [g["median"] for g in gens], "s--", color="tab:orange",
            ms=4, label="generation median")
    ax.axhline(summ["failure_value"], color="tab:red", lw=0.8, ls=":", label="failure value")
    ax.set_ylabel(f"training {summ['risk']} of {summ['metric']}")
    ax.set_yscale("log")
    ax.legend(fontsize=8)
    ax.set_title(f"tuning: {summ['evaluations']} candidates x {summ['train']} training runs (CRN, seed {summ['seed']})")
    for n in summ["design_vars"]:
        bx.plot(k, [_unit(summ, n, h["design"][n]) for h in hist], ".-", lw=0.6, ms=4, label=n)
    bx.set_ylim(-0.03, 1.03)
    bx.set_xlabel("evaluation (candidate)")
    bx.set_ylabel("design in its bounds (0 = low, 1 = high)")
    bx.legend(fontsize=7, ncol=2)
    return fig


def _cdf(summ, val):
    fig, ax = plt.subplots(figsize=(7, 4.5))
    series = summ["_series"]
    for label, v in series.items():
        v = np.sort(np.asarray(v, float)[np.isfinite(v)])
        rep = val[label]
        lo, hi = rep["ci95_wilson"]
        ax.step(v, np.arange(1, v.size + 1) / len(series[label]), where="post", color=_COLOURS.get(label),
                label=f"{label}: {rep['passed']}/{rep['runs']} pass (Wilson {lo:.3f}-{hi:.3f}), "
                      f"CVaR90 {rep['cvar']:.3f}")
        ax.axvline(rep["cvar"], color=_COLOURS.get(label), ls="--", lw=0.8)
    limit = summ.get("failure_value", 6.0) / 2.0
    ax.axvline(limit, color="tab:red", lw=1.0, label=f"criterion {limit:g} m")
    ax.set_xscale("log")
    ax.set_xlabel(f"held-out {summ.get('metric', 'max_cross_track_m')}")
    ax.set_ylabel("fraction of runs")
    ax.set_title(f"held-out validation: {val['runs']} runs (seed {val['seed']}), the same samples for both")
    ax.legend(fontsize=8, loc="lower right")
    return fig


def _scatter(summ, rows):
    metric = summ.get("metric", "max_cross_track_m")
    names = [n for n in next(iter(rows.values()))[0]["params"] if n not in summ["design_vars"]]
    cols = 3
    fig, axes = plt.subplots(math.ceil(len(names) / cols), cols, figsize=(11, 3.2 * math.ceil(len(names) / cols)),
                             squeeze=False)
    for ax, n in zip(axes.flat, names):
        for label, rs in rows.items():
            x = np.array([r["params"][n] for r in rs], float)
            y = np.array([np.nan if r.get(metric) is None else r[metric] for r in rs], float)
            bad = np.array([not r["passed"] for r in rs])
            ax.plot(x[~bad], y[~bad], ".", ms=2, alpha=0.5, color=_COLOURS.get(label), label=label)
            ax.plot(x[bad], y[bad], "x", ms=5, color="tab:red" if label == "tuned" else "tab:purple",
                    label=f"{label} failed")
        ax.set_xlabel(n)
        ax.set_ylabel(metric)
        ax.set_yscale("log")
    for ax in list(axes.flat)[len(names):]:
        ax.axis("off")
    axes.flat[0].legend(fontsize=7)
    return fig


def plot_tune(summ: dict, out_dir) -> list:
    """The figures of a tuning run (and its validation, when it has one) into ``out_dir``."""
    def figs():
        if "history" in summ:
            yield "tune_convergence", _convergence(summ)
        val = summ.get("validation")
        if val and summ.get("_series"):
            yield "tune_validation_cdf", _cdf(summ, val)
        if summ.get("_rows"):
            yield "tune_validation_scatter", _scatter(summ, summ["_rows"])
    return save_all(figs(), out_dir)


def plot_actuator(res: dict, out_dir) -> list:
    """The actuator search's figure into ``out_dir``."""
    def figs():
        fig, ax = plt.subplots(figsize=(7, 4.5))
        steps = sorted(res["steps"], key=lambda s: s["value"])
        x = [s["value"] for s in steps]
        p = [s["passed"] / s["runs"] for s in steps]
        # the interval's ends are computed in floating point: an end a rounding inside p is p
        lo = [max(0.0, p_ - s["ci95_wilson"][0]) for p_, s in zip(p, steps)]
        hi = [max(0.0, s["ci95_wilson"][1] - p_) for p_, s in zip(p, steps)]
        ax.errorbar(x, p, yerr=[lo, hi], fmt="o", capsize=3, label=f"{res['runs_per_step']} runs a step (Wilson 95 %)")
        ax.axhline(res["success_required"], color="tab:red", ls="--", lw=0.8,
                   label=f"required lower bound {res['success_required']:g}")
        cal = res.get("calibrate") or {}
        if "value" in cal:
            ax.axvline(cal["value"], color="tab:green", lw=1.0,
                       label=f"steady calibrate: {cal['value']:.2f} {res['unit']} at {cal['target_yaw_rate_deg_s']:.1f} deg/s")
        if res.get("minimum") is not None:
            ax.axvline(res["minimum"], color="k", lw=1.0, ls=":", label=f"minimum holding: {res['minimum']:.2f}")
        ax.set_xlabel(f"{res['variable']} [{res['unit']}]")
        ax.set_ylabel("success probability")
        how = "gains re-tuned at each step" if res.get("retuned") else "gains fixed"
        ax.set_title(f"smallest {res['variable']} ({how}): {res['verdict']}")
        ax.legend(fontsize=8, loc="lower right")
        yield "tune_actuator", fig
    return save_all(figs(), out_dir)
