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
``--series DIR`` keeps each re-run's rudder deflections and yaw rate as ``.npz`` there.

Usage::

    python scripts/saturation_bridge_screen.py STORE [--scenario TOML] [--controller NAME] [--rerun] [--series DIR]

``STORE``: a study folder with ``rows.jsonl`` (a robustness study, a tune run's
``validation/start``, ``validation/tuned``, ``actuator`` or ``train``); ``--scenario``: the
scenario the runs flew (a tune run's: the ``--scenario`` or the validated file; the row's
design-variable values are put in either way).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
from pathlib import Path

import numpy as np

from supercav_casadi.free_params import FREE_PARAMETERS
from supercav_casadi.model import VehicleModel
from supercav_casadi.simulation.events import SATURATION_BRIDGE_S, allocation_unmet, bridged, episodes
from supercav_casadi.simulation.scenario import load_scenario
from supercav_casadi.studies import robustness as rb
from supercav_casadi.studies.criteria import evaluate
from supercav_casadi.studies.uncertainty import Distribution, load_uncertainty

CHECKED = ("max_cross_track_m", "saturation_episodes", "longest_saturation_s", "saturation_time_s")


def rows_of(store: Path) -> list[dict]:
    """The last stored row of every run id, in id order."""
    by_id = {}
    for line in (store / "rows.jsonl").read_text().splitlines():
        if line.strip():
            d = json.loads(line)
            by_id[d["id"]] = d.get("row") or {}
    return [by_id[k] for k in sorted(by_id, key=lambda k: (str(type(k)), k))]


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
    ap.add_argument("--series", type=Path, default=None)
    a = ap.parse_args(argv)
    unc = load_uncertainty()
    limit = unc.criteria.max_saturation_episode_s
    rows = rows_of(a.store)
    cand = [r for r in rows if could_move(r, limit, SATURATION_BRIDGE_S)]
    print(f"{a.store}: {len(rows)} rows, {sum(bool(r.get('passed')) for r in rows)} pass, "
          f"{sum(1 for r in rows if (r.get('saturation_episodes') or 0) > 0)} saturate; "
          f"{len(cand)} passing row(s) could be bridged past {limit:g} s (bridge {SATURATION_BRIDGE_S * 1e3:g} ms): "
          + ", ".join(str(r["run"]) for r in cand))
    if not (a.rerun and cand):
        return 0
    w, names = worker_for(rows, a.scenario, unc, a.controller)
    flipped = 0
    for r in cand:
        new, res = w.one_with_result(r["run"], r["seed"], [r["params." + n] for n in names])
        same = all(math.isclose(float(new[k]), float(r[k]), rel_tol=1e-9, abs_tol=1e-12) for k in CHECKED)
        ok, why = evaluate(new, unc.criteria)
        flipped += not ok
        print(f"  run {r['run']}: {r['saturation_episodes']} episodes, {r['saturation_time_s']:.3f} s saturated, "
              f"longest {r['longest_saturation_s'] * 1e3:.0f} ms -> bridged {new['longest_bridged_saturation_s']:.3f} s: "
              f"{'pass' if ok else 'FAIL ' + ','.join(why)}" + ("" if same else "  (row NOT reproduced)"))
        if a.series is not None and res is not None:
            a.series.mkdir(parents=True, exist_ok=True)
            unmet = allocation_unmet(res.log)
            dt = float(res.t[1] - res.t[0])
            ep = episodes(bridged(unmet, dt), dt)
            n = len(res.log)
            np.savez(a.series / f"run_{r['run']}.npz", t=res.t[:n], q=res.series("q")[:n], unmet=unmet,
                     M_L_d=res.series("M_L_d"), M_L=res.series("M_L"),
                     delta_r1=res.series("delta_r1")[1:n + 1], delta_r2=res.series("delta_r2")[1:n + 1],
                     psi_d_dot=res.series("psi_d_dot"), limit_deg=float(new["params"].get("delta_r_max", np.nan)),
                     bridged_start_s=ep.longest_start_s if ep.longest_start_s is not None else np.nan)
    print(f"  {flipped} of {len(cand)} re-run row(s) fail under the bridged criterion")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
