"""Re-run held-out validation runs of a tuning folder with their series, and plot what drives them.

    python scripts/tune_series.py RUN/validation/tuned --scenario RUN/tuned.toml --runs 0 401 \
        [--out docs/figures/tune_tuned_runs.png] [--build-dir DIR]

Each run is re-made from its stored row (its sampled values and noise seed, the robustness study's
worker with the scenario's gains: the design variables at their scenario values give the tuning
loop's runs bit for bit) and must give the stored max cross-track again (else refused). Prints,
per run, the cross-track's peaks (local maxima over 0.5 s above half the run's maximum) and the
rudder's largest deflection against its limit; the figure shows the cross-track, the rudder,
the yaw disturbance D_q and its estimate, and the transom clearance over the first arc.
"""

from __future__ import annotations

import argparse
import math
from pathlib import Path

import matplotlib
import numpy as np

from supercav_casadi.layout import STATE
from supercav_casadi.model import VehicleModel
from supercav_casadi.simulation.closed_loop import LOG
from supercav_casadi.simulation.scenario import load_scenario
from supercav_casadi.studies import robustness as rb
from supercav_casadi.studies.store import read_study
from supercav_casadi.studies.uncertainty import load_uncertainty


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("store", help="a validation store of a tuning folder (RUN/validation/tuned)")
    ap.add_argument("--scenario", required=True, help="the design's scenario file (RUN/tuned.toml)")
    ap.add_argument("--runs", type=int, nargs="+", required=True)
    ap.add_argument("--out", default=None, help="the figure (PNG); default: none")
    ap.add_argument("--build-dir", default=None)
    ap.add_argument("--window", type=float, nargs=2, default=(3.0, 10.0), help="time window of the figure [s]")
    a = ap.parse_args(argv)

    st = read_study(a.store)
    cfg = st.manifest["config"]
    model = VehicleModel.from_file()
    unc = load_uncertainty(params=model.params)
    sc = rb.robustness_scenario(model, load_scenario(a.scenario), cfg.get("maneuver", "path"),
                                controller=cfg.get("controller", "rbfnn_robust"))
    w = rb.RobustnessWorker(model, sc, unc, bool(cfg.get("controller_knows_vehicle")), a.build_dir)
    runs = []
    for i in a.runs:
        r = st.rows[i]
        row, res = w.one_with_result(i, r["seed"], [r[f"params.{n}"] for n in unc.names])
        if not math.isclose(row["max_cross_track_m"], r["max_cross_track_m"], rel_tol=1e-9):
            raise SystemExit(f"run {i}: re-run max cross-track {row['max_cross_track_m']} is not the stored "
                             f"{r['max_cross_track_m']}: another scenario or code than the store's")
        x, t = res.x, res.t
        ct = w.cl.path_for(sc.with_(seed=r["seed"])).distance_to(x[:, STATE.index("x_E")], x[:, STATE.index("z_E")],
                                                                 extend_end=True)
        half = int(round(0.25 / sc.dt))
        peaks = [j for j in range(1, len(ct) - 1) if ct[j] == ct[max(0, j - half):j + half].max()
                 and ct[j] > 0.5 * ct.max()]
        dr = np.degrees(res.delta[:, 2])
        print(f"run {i} (sigma {r['params.sigma']:.4f}, m0 {r['params.m0']:.2f} kg): max cross-track "
              f"{ct.max():.4f} m at t = {t[int(np.argmax(ct))]:.2f} s; peaks (t, m): "
              + ", ".join(f"({t[j]:.2f}, {ct[j]:.4f})" for j in peaks[:10])
              + f"; rudder at most {np.abs(dr).max():.1f} deg of its {r['params.delta_r_max']:.1f} deg")
        runs.append((i, r, t, ct, dr, res.log))
    if a.out:
        matplotlib.use("Agg")
        import matplotlib.pyplot as plt  # after the backend is chosen

        fig, ax = plt.subplots(4, 1, figsize=(9, 9), sharex=True)
        for i, r, t, ct, dr, log in runs:
            lab = f"run {i}, sigma {r['params.sigma']:.4f}"
            line, = ax[0].plot(t, ct, label=lab)
            ax[1].plot(t, dr, lw=0.4, color=line.get_color())
            ax[2].plot(t[:-1], log[:, LOG.index("D_q")], lw=1.0, color=line.get_color(), label=f"D_q, {lab}")
            ax[2].plot(t[:-1], log[:, LOG.index("D_q_hat")], lw=0.5, ls="--", color=line.get_color(),
                       label=f"D_q estimate, {lab}")
            ax[3].plot(t[:-1], log[:, LOG.index("transom_clearance")], color=line.get_color())
        ax[0].set_ylabel("cross-track [m]")
        ax[0].legend(fontsize=8)
        ax[1].set_ylabel("rudder delta_r1 [deg]")
        ax[2].set_ylabel("D_q [rad/s^2]")
        ax[2].legend(fontsize=7, ncol=2)
        ax[3].set_ylabel("transom clearance [m]")
        ax[3].set_xlabel("t [s]")
        ax[3].set_xlim(*a.window)
        ax[0].set_title(f"design '{Path(a.store).name}': held-out runs re-made with their series")
        fig.tight_layout()
        fig.savefig(a.out, dpi=90)
        print(f"wrote {a.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
