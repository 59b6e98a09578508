"""Which rows of a stored robustness or tune study can the bridged saturation criterion change,
and what they become when re-run.

A row made before saturation gaps were bridged (``simulation.events.SATURATION_BRIDGE_S``)
carries the raw ``saturation_episodes``, ``saturation_time_s`` and ``longest_saturation_s``.
Its verdict can change only if it passed and its unmet steps could be bridged into an
episode longer than the limit: at least 2 episodes and
``saturation_time_s + (episodes - 1) x bridge > max_saturation_episode_s`` (every gap at most
the bridge). The screen lists those rows; ``--rerun`` re-runs them from their stored values
and noise seed with the current code (the rows' other metrics must come back as stored:
the script says when they do not) and prints the bridged episode and the new verdict;
``--figure PNG --run ID`` re-runs one row and draws its rudder, yaw rate and unmet and bridged
steps (docs/figures/saturation_chatter.png: run 475 of the fixed-gains search at 16-18 deg, docs/tuning.md).

Usage::

    python scripts/saturation_bridge_screen.py STORE [--scenario TOML] [--controller NAME] [--rerun]
        [--figure PNG --run ID]

``STORE``: a study folder with ``rows.jsonl`` (a robustness study, a tune run's
``validation/start``, ``validation/tuned``, ``actuator`` or ``train``); ``--scenario``: the
scenario the runs flew (a tune run's: the ``--scenario`` or the validated file; the row's
design-variable values are put in either way).
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import sys
from pathlib import Path

import numpy as np

from supercav_casadi.free_params import FREE_PARAMETERS
from supercav_casadi.model import VehicleModel
from supercav_casadi.simulation.events import SATURATION_BRIDGE_S, allocation_unmet, bridged, episodes
from supercav_casadi.simulation.scenario import load_scenario
from supercav_casadi.studies import robustness as rb
from supercav_casadi.studies.criteria import evaluate
from supercav_casadi.studies.store import read_study
from supercav_casadi.studies.uncertainty import Distribution, load_uncertainty

CHECKED = ("max_cross_track_m", "saturation_episodes", "longest_saturation_s", "saturation_time_s")


def rows_of(store: Path) -> list[dict]:
    """The rows in force of every run id, in id order, read through the study store (its manifest
    checked, only whole checksummed lines; a line set aside is said on stderr)."""
    st = read_study(store)
    for problem in st.problems:
        print(f"{store}: {problem}", file=sys.stderr)
    return [st.rows[k] for k in sorted(st.rows, key=lambda k: (str(type(k)), k))]


def could_move(row: dict, limit: float, gap: float) -> bool:
    n, total = int(row.get("saturation_episodes") or 0), float(row.get("saturation_time_s") or 0.0)
    return bool(row.get("passed")) and n >= 2 and total + (n - 1) * gap > limit


def worker_for(rows: list[dict], scenario_file: str | None, unc, controller: str | None = None):
    """A robustness worker whose free parameters are the rows' ``params.*`` in their order."""
    names = [k[len("params."):] for k in rows[0] if k.startswith("params.")]
    have = {d.name: d for d in unc.parameters}
    dists = tuple(have.get(n) or Distribution(n, "uniform", 0.0, 1.0, FREE_PARAMETERS[n].file_unit, "design")
                  for n in names)
    unc = dataclasses.replace(unc, parameters=dists)
    model = VehicleModel.from_file()
    sc = rb.robustness_scenario(model, load_scenario(scenario_file), "path", controller=controller)
    return rb.RobustnessWorker(model, sc, unc, known=False), names


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("store", type=Path)
    ap.add_argument("--scenario", default=None)
    ap.add_argument("--controller", default=None, help="the study's --controller (default rbfnn_robust)")
    ap.add_argument("--rerun", action="store_true")
    ap.add_argument("--figure", type=Path, default=None, help="draw run --run (re-run) into this PNG")
    ap.add_argument("--run", type=int, default=None)
    a = ap.parse_args(argv)
    unc = load_uncertainty()
    limit = unc.criteria.max_saturation_episode_s
    rows = rows_of(a.store)
    cand = [r for r in rows if could_move(r, limit, SATURATION_BRIDGE_S)]
    print(f"{a.store}: {len(rows)} rows, {sum(bool(r.get('passed')) for r in rows)} pass, "
          f"{sum(1 for r in rows if (r.get('saturation_episodes') or 0) > 0)} saturate; "
          f"{len(cand)} passing row(s) could be bridged past {limit:g} s (bridge {SATURATION_BRIDGE_S * 1e3:g} ms): "
          + ", ".join(str(r["run"]) for r in cand))
    if not ((a.rerun and cand) or a.figure is not None):
        return 0
    w, names = worker_for(rows, a.scenario, unc, a.controller)
    if a.figure is not None:
        r = next(r for r in rows if r["run"] == a.run)
        new, res = w.one_with_result(r["run"], r["seed"], [r["params." + n] for n in names])
        draw(res, new, a.figure, f"{a.store.name}, run {r['run']}")
        return 0
    flipped = 0
    for r in cand:
        new, res = w.one_with_result(r["run"], r["seed"], [r["params." + n] for n in names])
        same = all(math.isclose(float(new[k]), float(r[k]), rel_tol=1e-9, abs_tol=1e-12) for k in CHECKED)
        ok, why = evaluate(new, unc.criteria)
        flipped += not ok
        print(f"  run {r['run']}: {r['saturation_episodes']} episodes, {r['saturation_time_s']:.3f} s saturated, "
              f"longest {r['longest_saturation_s'] * 1e3:.0f} ms -> bridged {new['longest_bridged_saturation_s']:.3f} s: "
              f"{'pass' if ok else 'FAIL ' + ','.join(why)}" + ("" if same else "  (row NOT reproduced)"))
    print(f"  {flipped} of {len(cand)} re-run row(s) fail under the bridged criterion")
    return 0


def draw(res, row: dict, png: Path, title: str) -> None:
    """The rudders against their limit, the yaw rate against its command and the unmet and bridged
    steps over the run, and a zoom of 0.3 s into the longest bridged episode."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    n = len(res.log)
    t, dt = res.t[:n], float(res.t[1] - res.t[0])
    unmet = allocation_unmet(res.log)
    joined = bridged(unmet, dt)
    ep = episodes(joined, dt)
    lim = float(row["params"]["delta_r_max"])
    rud = np.degrees(res.series("delta_r1")[1:n + 1])
    fig, ax = plt.subplots(3, 2, figsize=(12, 7.5), sharex="col", gridspec_kw={"width_ratios": [2, 1]})
    zoom = (t >= ep.longest_start_s) & (t < ep.longest_start_s + 0.3)
    for j, m in enumerate((np.ones(n, bool), zoom)):
        ax[0, j].plot(t[m], rud[m], lw=0.6, label="delta_r1")
        ax[0, j].axhline(lim, color="k", ls=":", lw=0.8, label=f"limit {lim:g} deg")
        ax[0, j].axhline(-lim, color="k", ls=":", lw=0.8)
        ax[1, j].plot(t[m], np.degrees(res.series("q")[:n][m]), lw=0.6, label="q")
        ax[1, j].plot(t[m], np.degrees(res.series("psi_d_dot")[m]), lw=0.6, label="command psi_d_dot")
        ax[2, j].step(t[m], unmet[m], where="post", lw=0.5, label="unmet step")
        ax[2, j].step(t[m], 0.6 * joined[m], where="post", lw=1.0, label="bridged (x 0.6)")
        for a in ax[:, j]:
            a.axvspan(ep.longest_start_s, ep.longest_start_s + ep.longest_s, color="tab:red", alpha=0.12)
    ax[2, 1].set_xlim(ep.longest_start_s, ep.longest_start_s + 0.3)
    ax[0, 1].set_ylim(lim - 1.5, lim + 0.3)
    ax[0, 0].set_ylabel("rudder [deg]")
    ax[1, 0].set_ylabel("yaw rate [deg/s]")
    ax[2, 0].set_ylabel("unmet")
    ax[2, 0].set_xlabel("t [s]")
    ax[2, 1].set_xlabel("t [s] (zoom)")
    for a in ax[:, 0]:
        a.legend(loc="upper right", fontsize=7)
    ax[0, 0].set_title(f"{title}: {row['saturation_episodes']} episodes, longest {row['longest_saturation_s'] * 1e3:.0f} "
                       f"ms; bridged {ep.longest_s:.3f} s (shaded)", fontsize=9)
    fig.tight_layout()
    fig.savefig(png, dpi=90)
    plt.close(fig)

if __name__ == "__main__":
    raise SystemExit(main())
