#!/usr/bin/env python3
"""The Octave MEX replay and build numbers that docs/matlab.md quotes.

    python scripts/mex_replay.py [--steps 1000] [--work DIR]

Writes the controller bundle with its MEX gateway (``generate_controller(..., mex=True)``,
the 20 deg/s circle, the default controller) and the allocator bundle (``mex=True``, 6
cases), builds both in GNU Octave (``build_mex.m``: wall time, and the CPU time of Octave
and the compilers it runs, the steadier number on a shared machine),
drives the controller over the recorded run in Octave (``example_replay.m``) and compares
its deflections and controller states with the Python fast path's. Prints one JSON object:
the machine (CPU, cores, load average, gcc, Octave), the build times, the largest
differences and Octave's time per call (the MEX function, the .m wrapper, and a no-op MEX
function with the same arguments: Octave's own share). Needs gcc and Octave with mkoctfile.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import platform
import resource
import subprocess
import tempfile
import time
from pathlib import Path

import numpy as np

from supercav_casadi.codegen.allocator import AllocatorTuning, generate_allocator
from supercav_casadi.codegen.controller import controller_layout, generate_controller
from supercav_casadi.codegen.mex import find_octave, run_octave
from supercav_casadi.model import VehicleModel
from supercav_casadi.simulation.closed_loop import ClosedLoop
from supercav_casadi.simulation.runner import SimOptions, simulate
from supercav_casadi.simulation.scenario import load_scenario
from supercav_casadi.studies.presets import PATH_CONTROLLER


NOP = """#include "mex.h"
/* copies its first nlhs arguments to its outputs: the cost of a call, without a controller */
void mexFunction(int nlhs, mxArray* plhs[], int nrhs, const mxArray* prhs[]) {
  int i;
  for (i = 0; i < nlhs && i < nrhs; ++i) plhs[i] = mxDuplicateArray(prhs[i]);
}
"""


def _first_line(cmd) -> str:
    try:
        return subprocess.run(cmd, capture_output=True, text=True, timeout=60).stdout.splitlines()[0]
    except (OSError, IndexError, subprocess.SubprocessError):
        return "unknown"


def machine() -> dict:
    cpu = next((ln.split(":", 1)[1].strip() for ln in Path("/proc/cpuinfo").read_text().splitlines()
                if ln.startswith("model name")), "unknown") if Path("/proc/cpuinfo").exists() else "unknown"
    return {"cpu": cpu, "cores": os.cpu_count(), "load_average_1min": os.getloadavg()[0],
            "system": platform.platform(), "libc": " ".join(platform.libc_ver()),
            "gcc": _first_line(["gcc", "--version"]), "octave": _first_line([find_octave(), "--version"])}


def _cpu_children() -> float:
    ru = resource.getrusage(resource.RUSAGE_CHILDREN)
    return ru.ru_utime + ru.ru_stime


def _octave(folder, code):
    """Octave's result, its wall time and the CPU time of Octave and what it ran (gcc)."""
    t0, c0 = time.perf_counter(), _cpu_children()
    r = run_octave(folder, code)
    if r.returncode != 0:
        raise SystemExit(f"octave failed in {folder}:\n{r.stdout}\n{r.stderr}")
    return r, (time.perf_counter() - t0, _cpu_children() - c0)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--steps", type=int, default=1000)
    ap.add_argument("--work", default=None, help="folder for the bundles (default: a temporary one)")
    args = ap.parse_args(argv)
    if find_octave() is None:
        raise SystemExit("GNU Octave with mkoctfile is not on PATH (apt-get install octave liboctave-dev)")
    work = Path(args.work or tempfile.mkdtemp(prefix="mex_replay_"))
    model = VehicleModel.from_file()
    sc = load_scenario(yaw_rate=math.radians(20.0), duration=args.steps * 0.001, controller=PATH_CONTROLLER)
    ctrl = generate_controller(model, sc, work / "ctrl", steps=args.steps, build_dir=work / "build", mex=True)
    alloc = generate_allocator(model, work / "alloc", n_cases=6, tuning=AllocatorTuning(cl_stride=None), mex=True)
    _, build_ctrl = _octave(ctrl, "build_mex")
    _, build_alloc = _octave(alloc, "build_mex")
    r, _ = _octave(ctrl, "tic; example_replay('replay_out.txt'); printf('loop_s %.6f\\n', toc);")
    loop_s = float(r.stdout.split("loop_s")[1])  # the whole example: read, loop, write
    # the gateway alone: the MEX function called directly, and through the .m wrapper
    r, _ = _octave(ctrl, "C = load('ctrl_cases.txt'); n = size(C, 1); t = zeros(1, 2);"
                         "for j = 1:2, f = {@supercav_controller_mex, @supercav_controller}{j}; z = f('z0'); tic;"
                         "for k = 1:n, [d, z, s] = f(C(k, 3:14), C(k, 1), C(k, 2), z); end; t(j) = toc / n; end;"
                         "printf('per_call %.9f %.9f\\n', t);")
    direct_s, wrapper_s = (float(v) for v in r.stdout.split("per_call")[1].split())
    # Octave's own cost of a MEX call with these arguments: a gateway that only copies them
    (ctrl / "nop_mex.c").write_text(NOP)
    _octave(ctrl, "mkoctfile('--mex', 'nop_mex.c');")
    r, _ = _octave(ctrl, "C = load('ctrl_cases.txt'); n = size(C, 1); z = supercav_controller_mex('z0'); tic;"
                         "for k = 1:n, [d, z2, s] = nop_mex(C(k, 3:14), C(k, 1), C(k, 2), z); end;"
                         "printf('per_call %.9f\\n', toc / n);")
    nop_s = float(r.stdout.split("per_call")[1])
    rows = np.loadtxt(ctrl / "replay_out.txt")
    cl = ClosedLoop(model, sc)
    Z = controller_layout(cl)
    ref = simulate(model, sc, SimOptions(build_dir=work / "build"), closed_loop=cl)
    n = args.steps
    d_diff = float(np.max(np.abs(rows[:, :6] - ref.delta[1:n + 1])))
    z_diff = float(np.max(np.abs(rows[:, 6:6 + Z.size][:, Z.span("controller")] - ref.adaptive[1:n + 1])))
    out = {"machine": machine(), "date_utc": time.strftime("%Y-%m-%d", time.gmtime()), "steps": n,
           "controller": sc.controller, "yaw_rate_deg_s": 20.0, "nz": Z.size,
           "max_delta_diff_rad": d_diff, "max_controller_state_diff": z_diff,
           "delta_bit_equal": bool(np.array_equal(rows[:, :6], ref.delta[1:n + 1])),
           "statuses": sorted({int(s) for s in rows[:, -1]}),
           "octave_us_per_step": {"example_replay": round(1e6 * loop_s / n, 1),
                                  "mex_direct": round(1e6 * direct_s, 1), "m_wrapper": round(1e6 * wrapper_s, 1),
                                  "nop_mex_same_arguments": round(1e6 * nop_s, 1)},
           "mex_build_s": {"controller": round(build_ctrl[0], 2), "allocator": round(build_alloc[0], 2)},
           "mex_build_cpu_s": {"controller": round(build_ctrl[1], 2), "allocator": round(build_alloc[1], 2)},
           "work": str(work)}
    print(json.dumps(out, indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
