#!/usr/bin/env python3
"""The integration error of each study's numbers: the fast path's fixed-step RK4 against CVODES.

    nice python scripts/integration_error.py [--cases circle20,sweep40,disturbed,path] [--json FILE]

For each maneuver (the default vehicle and scenario; each study's own duration
and controller) the closed loop is run with its plant advanced by the
``rk`` plugin at h = 1 ms and 0.5 ms (``substeps`` 1 and 2; the control step
stays 1 ms) and by CVODES (abstol 1e-16, reltol 1e-10 on the increment over
a step; CasADi's virtual machine). Prints a Markdown table (the one in
docs/control.md) and the machine; ``--json`` writes the numbers.

Cases:

* ``circle20``: the 20 deg/s circle, 5 s, and ``disturbed1``: the disturbed
  circle's first second (the cases tests/test_plant_step.py pins);
* ``sweep40``: the Section 4.1 sweep's fastest case, the 40 deg/s circle, 20 s;
* ``disturbed``: the Section 4.2 disturbed circle (RBFNN-SMC), 30 s;
* ``path``: the Section 4.3 path (the default controller, D_q1, 0.25 deg/s
  noise, seed 0), its whole length.

The CVODES runs take ~10 ms a control step: the four cases ~20 min on a
2-core VM.
"""
import argparse
import json
import math
import platform
import time

from supercav_casadi.model import VehicleModel
from supercav_casadi.simulation.scenario import load_scenario
from supercav_casadi.studies import presets
from supercav_casadi.studies.integration_error import integration_error


def cases(model, base):
    from supercav_casadi.allocation.trim import default_disturbed_yaw_rate

    return {
        "circle20": ("20 deg/s circle, 5 s", lambda: base.with_(yaw_rate=math.radians(20.0), duration=5.0)),
        "disturbed1": ("Section 4.2 disturbed circle, its first 1 s (the planing contact)",
                       lambda: presets.disturbed_scenario(base, default_disturbed_yaw_rate(model), 1.0)),
        "sweep40": ("Section 4.1 sweep, 40 deg/s circle, 20 s",
                    lambda: base.with_(yaw_rate=math.radians(40.0), duration=presets.SWEEP_DURATION_S)),
        "disturbed": ("Section 4.2 disturbed circle (RBFNN-SMC), 30 s",
                      lambda: presets.disturbed_scenario(base, default_disturbed_yaw_rate(model))),
        "path": ("Section 4.3 path (default controller, seed 0)",
                 lambda: presets.montecarlo_scenario(base, model.params.V)),
    }


def cpu_name() -> str:
    try:
        for line in open("/proc/cpuinfo"):
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cases", default="circle20,sweep40,disturbed,path")
    ap.add_argument("--json", default=None, metavar="FILE")
    a = ap.parse_args()
    model = VehicleModel.from_file()
    table = cases(model, load_scenario())
    out = {"machine": f"{cpu_name()}, {len(__import__('os').sched_getaffinity(0))} CPU(s), {platform.system()}",
           "cases": {}}
    lines = ["| maneuver | max position error, h = 1 ms [m] | at t [s] | h = 0.5 ms [m] | ratio | "
             "max cross-track change [m] | max yaw-rate error [deg/s] | max roll-rate error [deg/s] |",
             "|---|---|---|---|---|---|---|---|"]
    for key in a.cases.split(","):
        label, make = table[key]
        t0 = time.perf_counter()
        r = integration_error(model, make())
        one, two = r["rows"][1], r["rows"][2]
        out["cases"][key] = {"label": label, "rows": {str(k): v for k, v in r["rows"].items()}, "ratio": r["ratio"],
                             "wall_s": time.perf_counter() - t0}
        lines.append(f"| {label} | {one['max_position_error_m']:.2g} | {one['at_s']:.3f} | "
                     f"{two['max_position_error_m']:.2g} | {r['ratio']:.1f} | "
                     f"{one['max_cross_track_difference_m']:.2g} | {one['max_q_error_deg_s']:.2g} | "
                     f"{one['max_p_error_deg_s']:.2g} |")
        print(lines[-1], f"({out['cases'][key]['wall_s']:.0f} s){' ' + one['stopped'] if one['stopped'] else ''}",
              flush=True)
    print(f"\nmachine: {out['machine']}\n")
    print("\n".join(lines))
    if a.json:
        with open(a.json, "w") as fh:
            json.dump(out, fh, indent=1)


if __name__ == "__main__":
    main()
