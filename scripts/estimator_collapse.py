"""Why the paper's RBFNN estimate collapses on the Section 4.3 path, and the estimator that does not.

Runs the seed-0 Section 4.3 Monte Carlo run (LOS path, D_q1, 0.25 deg/s gyro
noise, compiled fast path) with the paper's network (``rbfnn``) and with
``rbfnn_robust`` (control/robust_rbf.py), and writes

* ``docs/figures/estimator_collapse.png``: yaw rate q against the guidance's
  command, D_q-hat against the true D_q, and the coverage of each network's
  input (the sum of its Gaussian outputs: the paper's D-hat is proportional to
  it, the new network divides by it), over the path and around the collapse at
  5.03 s;
* with ``--ablation``, the input-jump experiment of the new estimator with and
  without its leakage, and a Markdown table of the collapses, the largest yaw-rate
  overshoot on the arcs and the cross-track of variants that change one cause
  at a time (noise, e_q-dot filter, width, and the new estimator's leakage,
  normalisation and scaling), printed on stdout.

Usage: ``python scripts/estimator_collapse.py [--out PNG] [--ablation]``.
"""

from __future__ import annotations

import argparse
import dataclasses
import math
from pathlib import Path

import numpy as np

from supercav_casadi.control.robust_rbf import RobustRBFGains
from supercav_casadi.layout import STATE
from supercav_casadi.model import VehicleModel
from supercav_casadi.simulation.estimator_health import collapse_times
from supercav_casadi.simulation.runner import simulate
from supercav_casadi.simulation.scenario import load_scenario
from supercav_casadi.studies.presets import montecarlo_scenario

ROOT = Path(__file__).resolve().parents[1]


def path_scenario(model, controller, noise_deg_s=0.25, **kw):
    sc = montecarlo_scenario(load_scenario(), model.params.V, noise_deg_s=noise_deg_s, controller=controller)
    return sc.with_(seed=0, **kw)


def coverage_paper(res, sc):
    """Sum of the paper's Gaussians at the input [e_q, e_q-dot] of each step."""
    rb = sc.rbf
    n = len(res.log)
    e_q = res.series("e_q")
    e_q_f = res.adaptive[:n, -1]                       # e_q_filt, last entry of the paper's state
    e_q_dot = (e_q - e_q_f) / rb.derivative_filter_s
    c = np.asarray(rb.centers)[:, None]
    d2 = (e_q[None] - c) ** 2 + (e_q_dot[None] - c) ** 2
    return np.exp(-d2 / (2 * rb.width**2)).sum(axis=0), e_q_dot


def coverage_robust(res, sc):
    """Sum of the new network's Gaussians (before normalising) at its scaled, clipped input."""
    g = sc.rbf_robust
    n = len(res.log)
    e_q = res.series("e_q")
    e_q_dot = (e_q - res.adaptive[:n, -1]) / g.derivative_filter_s
    lo, hi = min(g.centers), max(g.centers)
    x1 = np.clip(e_q / g.e_q_scale, lo, hi)
    x2 = np.clip(e_q_dot / g.e_q_dot_scale, lo, hi)
    c = np.asarray(g.centers)
    d2 = (x1[None, None] - c[:, None, None]) ** 2 + (x2[None, None] - c[None, :, None]) ** 2
    return np.exp(-d2 / (2 * g.width**2)).sum(axis=(0, 1)), e_q_dot


def figure(out: Path, runs: dict):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(4, 2, figsize=(12, 11), sharex="col", gridspec_kw={"width_ratios": [2.2, 1]})
    colors = {"rbfnn": "tab:red", "rbfnn_robust": "tab:blue"}
    labels = {"rbfnn": "paper's network (rbfnn)", "rbfnn_robust": "new estimator (rbfnn_robust)"}
    for col, (t0, t1) in enumerate(((0.0, None), (4.8, 5.8))):
        for name, (res, sc, cov, edot) in runs.items():
            n = len(res.log)
            t = res.t[:n]
            k = (t >= t0) & (t <= (t1 if t1 is not None else t[-1]))
            q = np.degrees(res.x[:n, STATE.index("q")])
            ax[0, col].plot(t[k], q[k], color=colors[name], lw=0.8, label=f"q, {labels[name]}")
            ax[1, col].plot(t[k], res.series("D_q_hat")[k], color=colors[name], lw=0.8,
                            label=f"D_q-hat, {labels[name]}")
            ax[2, col].plot(t[k], edot[k], color=colors[name], lw=0.6, label=f"filtered e_q-dot, {name}")
            ax[3, col].semilogy(t[k], np.maximum(cov[k], 1e-12), color=colors[name], lw=0.8,
                                label=f"sum of Gaussian outputs, {name}")
        res0 = runs["rbfnn_robust"][0]
        n = len(res0.log)
        t = res0.t[:n]
        k = (t >= t0) & (t <= (t1 if t1 is not None else t[-1]))
        ax[0, col].plot(t[k], np.degrees(res0.series("psi_d_dot"))[k], "k--", lw=0.8, label="guidance psi_d-dot")
        ax[1, col].plot(t[k], res0.series("D_q")[k], "k--", lw=1.0, label="true D_q")
        for c in runs["rbfnn"][1].rbf.centers:
            ax[2, col].axhline(c, color="0.8", lw=0.5, zorder=0)
        tc = runs["rbfnn"][0].summary
        rp = runs["rbfnn"][0]
        for tt in collapse_times(rp.t[: len(rp.log)], rp.series("D_q_hat"), rp.series("D_q")):
            if t0 <= tt <= (t1 if t1 is not None else 1e9):
                ax[1, col].axvline(tt, color="tab:red", lw=0.4, alpha=0.5)
    ax[0, 0].set_ylabel("yaw rate [deg/s]")
    ax[1, 0].set_ylabel("D_q [rad/s^2]")
    ax[2, 0].set_ylabel("e_q-dot [rad/s^2]")
    ax[2, 0].set_ylim(-1.5, 1.5)
    ax[2, 1].set_ylim(-1.5, 1.5)
    ax[3, 0].set_ylabel("input coverage")
    ax[3, 0].set_ylim(1e-6, 30)
    ax[3, 1].set_ylim(1e-6, 30)
    ax[3, 0].set_xlabel("t [s]")
    ax[3, 1].set_xlabel("t [s] (zoom)")
    for a in ax[:, 0]:
        a.legend(fontsize=7, loc="lower left")
    ax[1, 0].set_title(f"vertical lines: the {tc['estimator_collapses']} collapses of the paper's D_q-hat "
                       "(estimator_health.py)", fontsize=8)
    ax[2, 0].set_title("grey: the paper's centres (width 0.1); the new network scales e_q-dot by 1 rad/s^2, "
                       "centres every 0.5, width 0.5", fontsize=8)
    fig.suptitle("Section 4.3 path, seed 0 (D_q1, 0.25 deg/s gyro noise), compiled fast path", fontsize=10)
    fig.tight_layout()
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=110)
    plt.close(fig)


def row(name, res):
    s = res.summary
    return (f"| {name} | {s['estimator_collapses']} | {s['max_yaw_rate_overshoot_deg_s']:.2f} | "
            f"{s['max_cross_track_m']:.3f} | {s['rmse_cross_track_m']:.3f} |")


def ablation(model):
    base = load_scenario()
    G = RobustRBFGains()
    variants = [
        ("paper's network, 0.25 deg/s noise", "rbfnn", {}, 0.25),
        ("paper's network, no noise", "rbfnn", {}, 0.0),
        ("paper's network, e_q-dot filter 0.5 s", "rbfnn",
         {"rbf": dataclasses.replace(base.rbf, derivative_filter_s=0.5)}, 0.25),
        ("paper's network, width 0.5", "rbfnn", {"rbf": dataclasses.replace(base.rbf, width=0.5)}, 0.25),
        ("new estimator", "rbfnn_robust", {}, 0.25),
        ("new estimator, 0.5 deg/s noise", "rbfnn_robust", {}, 0.5),
        ("new estimator, leakage off (1e-9 1/s)", "rbfnn_robust",
         {"rbf_robust": dataclasses.replace(G, leak=1e-9)}, 0.25),
        ("new estimator, unscaled inputs (scales 1)", "rbfnn_robust",
         {"rbf_robust": dataclasses.replace(G, e_q_scale=1.0, e_q_dot_scale=1.0, e_w_scale=1.0)}, 0.25),
        ("plain SMC (no estimate)", "smc", {}, 0.25),
    ]
    lines = ["| variant (seed-0 Section 4.3 run) | collapses | max yaw-rate overshoot on an arc [deg/s] | "
             "max cross-track [m] | RMSE [m] |", "| --- | --- | --- | --- | --- |"]
    for name, ctrl, kw, noise in variants:
        res = simulate(model, path_scenario(model, ctrl, noise, **kw))
        lines.append(row(name, res))
        print(lines[-1], flush=True)
    return "\n".join(lines)


def jump_experiment(leak: float) -> tuple:
    """Learn D = 3 rad/s^2 for 5 s at the input (0, 0) (scalar yaw error dynamics S-dot = -10 S + D - D-hat),
    then move the input to the corner (e_q, e_q-dot) = (0.1 rad/s, 1 rad/s^2): (D-hat before, after,
    smallest and largest weight)."""
    import casadi as ca

    from supercav_casadi.control.robust_rbf import RobustRBFEstimator

    c = RobustRBFEstimator(dataclasses.replace(RobustRBFGains(), leak=leak))
    W, z, S = ca.SX.sym("W", c.nq), ca.SX.sym("z", c.nq), ca.SX.sym("S")
    f = ca.Function("f", [W, z, S], list(c.weight_rates(W, z, S, c.g.gamma_q, c.g.weight_bound_q)))
    z0 = np.array(ca.evalf(c.basis(0.0, 0.0, 0.0)[0])).ravel()
    z1 = np.array(ca.evalf(c.basis(0.1, 1.0, 0.0)[0])).ravel()
    Wv, Sv, dt = np.zeros(c.nq), 0.0, 1e-3
    for _ in range(5000):
        Wd, Dh = f(Wv, z0, Sv)
        Sv += dt * (-10.0 * Sv + 3.0 - float(Dh))
        Wv = Wv + dt * np.array(Wd).ravel()
    return float(f(Wv, z0, 0.0)[1]), float(f(Wv, z1, 0.0)[1]), float(Wv.min()), float(Wv.max())


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default=str(ROOT / "docs" / "figures" / "estimator_collapse.png"))
    ap.add_argument("--ablation", action="store_true")
    args = ap.parse_args()
    model = VehicleModel.from_file()
    runs = {}
    for ctrl, cov in (("rbfnn", coverage_paper), ("rbfnn_robust", coverage_robust)):
        sc = path_scenario(model, ctrl)
        res = simulate(model, sc)
        c, edot = cov(res, sc)
        runs[ctrl] = (res, sc, c, edot)
        s = res.summary
        print(f"{ctrl}: collapses {s['estimator_collapses']} (first {s['first_collapse_s']}), overshoot per arc "
              f"{[round(s[k], 2) for k in s if k.startswith('yaw_rate_overshoot_arc')]} deg/s, "
              f"max cross-track {s['max_cross_track_m']:.3f} m, coverage < 1e-3 for "
              f"{100 * np.mean(c < 1e-3):.1f} % of the steps, min {c.min():.2e}", flush=True)
    figure(Path(args.out), runs)
    print(f"wrote {args.out}")
    if args.ablation:
        for leak in (RobustRBFGains().leak, 1e-9):
            b, a, lo, hi = jump_experiment(leak)
            print(f"input jump after learning D = 3 at (0, 0), leak {leak:g} 1/s: D-hat {b:.4f} -> {a:.4f} "
                  f"rad/s^2, weights {lo:.4f}..{hi:.4f}")
        print(ablation(model))


if __name__ == "__main__":
    main()
