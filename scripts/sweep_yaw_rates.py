#!/usr/bin/env python3
"""Closed-loop maneuver sweep: which commanded yaw rates does the vehicle hold?

    python scripts/sweep_yaw_rates.py --from 20 --to 40 --step 1 [--controller rbfnn] [--duration 10]

Prints one line per yaw rate (final yaw rate, planing, allocation failures)
and writes sweep_yaw_rates.csv. One compiled loop serves every yaw rate (the
commanded yaw rate is a run-time input of the closed loop: it is built and
compiled once, before the first case); a case that fails is recorded and the
sweep goes on. The wall time of each case is printed.
"""
import argparse
import csv
import math
import time

import numpy as np

from supercav_casadi.model import VehicleModel
from supercav_casadi.simulation.scenario import load_scenario
from supercav_casadi.simulation.closed_loop import ClosedLoop
from supercav_casadi.simulation.runner import FastRunner, SimOptions, simulate


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--from", dest="lo", type=float, default=20.0)
    ap.add_argument("--to", dest="hi", type=float, default=40.0)
    ap.add_argument("--step", type=float, default=1.0)
    ap.add_argument("--controller", default="rbfnn", choices=("rbfnn", "smc", "pid"))
    ap.add_argument("--duration", type=float, default=10.0)
    ap.add_argument("--model", default=None)
    ap.add_argument("--out", default="sweep_yaw_rates.csv")
    a = ap.parse_args()
    model = VehicleModel.from_file(a.model)
    rows = []
    base = load_scenario(duration=a.duration, controller=a.controller)
    cl = ClosedLoop(model, base)
    runner = FastRunner(cl, chunk=min(1000, base.n_steps))
    for y in np.arange(a.lo, a.hi + 1e-9, a.step):
        sc = base.with_(yaw_rate=math.radians(y))
        t0 = time.perf_counter()
        try:
            s = simulate(model, sc, SimOptions(backend="fast"), closed_loop=cl, runner=runner).summary
        except (RuntimeError, ValueError) as exc:
            s = {"error": str(exc)}
        held = ("error" not in s and not s["stopped"] and abs(s["final_yaw_rate_deg_s"] - y) < 0.5
                and s["planing_time_fraction"] == 0.0)
        rows.append({"yaw_rate_deg_s": y, "held": held, **s})
        print(f"{y:6.2f} deg/s: {'held' if held else 'NOT held'}  "
              + (s.get("error") or f"final {s['final_yaw_rate_deg_s']:.3f}, planing {s['planing_time_fraction']:.4f}, "
                 f"allocation failures {s['allocation_failures']} {s['stopped']}")
              + f"  ({time.perf_counter() - t0:.2f} s)", flush=True)
    keys = sorted({k for r in rows for k in r}, key=lambda k: (k != "yaw_rate_deg_s", k != "held", k))
    with open(a.out, "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=keys)
        w.writeheader()
        w.writerows(rows)


if __name__ == "__main__":
    main()
