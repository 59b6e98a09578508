#!/usr/bin/env python3
"""Closed-loop maneuver sweep through the top-level API: which commanded yaw rates does the vehicle hold?

    python examples/sweep_yaw_rates.py --from 20 --to 40 --step 1 [--controller rbfnn] [--duration 10] [--backend fast-vm]

Shows: one closed loop built and compiled once (``sc.ClosedLoop``, ``sc.FastRunner``) and
flown at every yaw rate (the commanded yaw rate is a run-time input of the compiled loop);
each run's summary and the steady-turn limit of the trim (``sc.max_yaw_rate``) beside it.
"Held" means: the run did not stop, the final yaw rate is within 0.5 deg/s of the command
and the transom never planed. Prints one line a yaw rate and writes the table as CSV
(``--out``, default sweep_yaw_rates.csv); a case that fails is recorded and the sweep goes on.
"""
import argparse
import math
import time

import numpy as np

import supercav_casadi as sc


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--from", dest="lo", type=float, default=20.0, help="first yaw rate [deg/s]")
    ap.add_argument("--to", dest="hi", type=float, default=40.0, help="last yaw rate [deg/s]")
    ap.add_argument("--step", type=float, default=1.0, help="yaw-rate step [deg/s]")
    ap.add_argument("--controller", default="rbfnn", choices=("rbfnn", "rbfnn_robust", "smc", "pid"))
    ap.add_argument("--duration", type=float, default=10.0, help="simulated time a case [s]")
    ap.add_argument("--model", default=None, help="vehicle parameter file (default: the paper's)")
    ap.add_argument("--backend", default="fast", choices=("fast", "fast-vm"),
                    help="fast: compiled with gcc (once); fast-vm: CasADi's virtual machine (no compiler, slower)")
    ap.add_argument("--out", default="sweep_yaw_rates.csv")
    a = ap.parse_args(argv)
    if not a.step > 0:
        ap.error(f"--step must be > 0 deg/s, got {a.step:g}")
    model = sc.load_model(a.model)
    limit = math.degrees(sc.max_yaw_rate(model, check=False).yaw_rate)
    print(f"steady-turn limit of the trim: {limit:.2f} deg/s")
    base = sc.load_scenario(duration=a.duration, controller=a.controller)
    cl = sc.ClosedLoop(model, base)
    runner = sc.FastRunner(cl, chunk=min(1000, base.n_steps), compiled=a.backend == "fast")
    rows = []
    for y in np.arange(a.lo, a.hi + 1e-9, a.step):
        t0 = time.perf_counter()
        try:
            s = sc.simulate(model, base.with_(yaw_rate=math.radians(y)), sc.SimOptions(backend=a.backend),
                            closed_loop=cl, runner=runner).summary
        except (RuntimeError, ValueError) as exc:
            s = {"error": str(exc)}
        held = ("error" not in s and not s["stopped"] and abs(s["final_yaw_rate_deg_s"] - y) < 0.5
                and s["planing_time_fraction"] == 0.0)
        rows.append({"yaw_rate_deg_s": float(y), "held": held, "above_trim_limit": bool(y > limit), **s})
        print(f"{y:6.2f} deg/s: {'held' if held else 'NOT held'}  "
              + (s.get("error") or f"final {s['final_yaw_rate_deg_s']:.3f} deg/s, planing "
                 f"{s['planing_time_fraction']:.4f}, allocation failures {s['allocation_failures']} {s['stopped']}")
              + f"  ({time.perf_counter() - t0:.2f} s)", flush=True)
    _write_csv(rows, a.out)
    print(f"wrote {a.out}")


def _write_csv(rows, path):
    import csv

    keys = sorted({k for r in rows for k in r}, key=lambda k: (k != "yaw_rate_deg_s", k != "held", k))
    with open(path, "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=keys)
        w.writeheader()
        w.writerows(rows)


if __name__ == "__main__":
    main()
