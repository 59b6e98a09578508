#!/usr/bin/env python3
"""The generated C controller driven from Python, step by step, against the simulator's fast path.

    python examples/controller_from_python.py [--steps 400] [--yaw-rate 20] [--out DIR]

Shows: ``generate_controller`` writes the whole controller (guidance, RBFNN sliding-mode
laws, adaptation, the bounded allocator) as C into a folder (default a temporary one);
``GeneratedController`` builds it with make and calls ``supercav_controller_step`` through
ctypes. The controller is fed the states of a noise-free fast-path circle (``sc.simulate``)
and its deflections are compared with those the loop applied: they are the same C
arithmetic, so they agree bit for bit (the largest difference printed is 0).
"""
import argparse
import math
import tempfile

import numpy as np

import supercav_casadi as sc
from supercav_casadi.codegen.controller import CTRL_STATUS_NAMES, GeneratedController, generate_controller


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=400, help="control steps (dt = 1 ms)")
    ap.add_argument("--yaw-rate", type=float, default=20.0, help="commanded yaw rate [deg/s]")
    ap.add_argument("--out", default=None, help="folder of the generated C (default: a temporary folder)")
    a = ap.parse_args(argv)
    model = sc.load_model()
    base = sc.load_scenario(yaw_rate=math.radians(a.yaw_rate))
    scenario = base.with_(duration=a.steps * base.dt)
    with tempfile.TemporaryDirectory() as tmp:
        out = generate_controller(model, scenario, a.out or tmp, steps=a.steps)
        gc = GeneratedController(out)  # make, then load the library
        res = sc.simulate(model, scenario)
        z, worst, statuses = gc.z0, 0.0, set()
        for k in range(len(res.log)):
            # the state the loop's controller measured at t_k (no noise: the plant state); the loop
            # applied its answer over the step that ends at t_{k+1}
            delta, z, status = gc.step(res.x[k], res.t[k], scenario.yaw_rate, z)
            worst = max(worst, float(np.max(np.abs(delta - res.delta[k + 1]))))
            statuses.add(CTRL_STATUS_NAMES[status])
    print(f"{len(res.log)} steps at {a.yaw_rate:g} deg/s: statuses {sorted(statuses)}, "
          f"largest |C - fast path| deflection difference {worst:.3g} rad")
    return worst


if __name__ == "__main__":
    main()
