#!/usr/bin/env python3
"""Write tests/regression/closed_loop_300.npz: 300 closed-loop steps of two runs on two paths.

The file pins the closed loop's trajectories bit for bit, so that a restructuring of
``simulation/closed_loop.py`` (state layout, delay buffer, guidance, integrator) can be
shown to change no number. It was produced from the code of ``main`` at commit 1788742
(before that restructuring) with::

    git archive main | tar -x -C /tmp/h3_main
    PYTHONPATH=/tmp/h3_main python tests/regression/make_closed_loop_npz.py

Regenerated with this script when the
closed loop's allocation became the bounded C solver (``casadi.external``, converged mode)
instead of CasADi's sqpmethod, solved at the state predicted to the middle of the
control interval (``ClosedLoop(roll_hold="mid")``). The largest changes against the file
before: the roll rate p (up to 0.012 rad/s in the circle, 0.072 rad/s in the PID run: the
roll moment now vanishes on average over the hold), the other states by <= 7e-3 in their
units, the deflections by <= 1.4e-3 rad.

Regenerated with this script when the roll-damping target's gains of the default
scenario rose from k_p = 40 1/s, k_phi = 400 1/s^2 to 400 and 40000 (the gyro noise's roll
kicks on the Section 4.3 path, docs/control.md): the roll states and, through them, the
deflections and the rest change; the curvature preview added with it leaves these
300 steps (22.5 m of the first straight, farther than 10 m from any join) unchanged.

Regenerated with this script when the C allocator's converged mode kept its Gauss-Newton
Hessian from a closed loop's warm start (objective at most 1e-2) instead of switching to the
exact Hessian at 1e-6 (one SQP iteration fewer on most steps, docs/control.md "Runs per second
for tuning"): no physics changed, the allocation's answer moves within its KKT tolerance. The
largest changes against the file before: the deflections by <= 2.8e-7 rad, the states by
<= 1.7e-9 in their units, the log's columns by <= 6e-6; the Ipopt runs are unchanged.

Only public API is used (``ClosedLoop``, ``FastRunner``, ``simulate``), so the same script
runs on the code before and after. Runs (default vehicle ``models/yang2023.toml``, default
scenario ``models/scenarios/paper.toml``, RBFNN controller):

* ``circle``: yaw-rate guidance at 20 deg/s, no disturbance, no noise;
* ``los``: the Section 4.3 path (``models/paths/section43.toml``), disturbance ``dq1``,
  0.25 deg/s noise on the yaw-rate measurement, seed 3;

each on the ``fast`` path (compiled C, chunk of 1000 steps, 300 used) and the ``ipopt``
path; and, for the other two controllers' state updates, 100 steps on the ``fast`` path of

* ``pid``: the PID controller, 20 deg/s circle;
* ``smc``: plain sliding mode, 30 deg/s circle with the ``paper`` disturbance.

Keys ``<run>_<path>_<x|delta|adaptive|log>``; ``note`` says the above.
"""

from __future__ import annotations

import math
import platform
import sys
import tempfile
import time
from pathlib import Path

import casadi as ca
import numpy as np

from supercav_casadi.model import VehicleModel
from supercav_casadi.params import MODELS_DIR
from supercav_casadi.simulation.closed_loop import ClosedLoop
from supercav_casadi.simulation.runner import FastRunner, SimOptions, simulate
from supercav_casadi.simulation.scenario import load_scenario

OUT = Path(__file__).resolve().parent / "closed_loop_300.npz"
STEPS = 300
SHORT = 100
CHUNK = 1000  # the chunk length of the studies and tests: the compiled library is shared with them


def scenarios():
    """``{name: (scenario, paths)}``."""
    base = load_scenario(duration=STEPS * 0.001)
    short = base.with_(duration=SHORT * 0.001)
    assert base.dt == 0.001 and base.n_steps == STEPS and short.n_steps == SHORT
    return {
        "circle": (base.with_(yaw_rate=math.radians(20.0)), ("fast", "ipopt")),
        "los": (base.with_(guidance="los", path_file=str(MODELS_DIR / "paths" / "section43.toml"),
                           disturbance="dq1", noise_q=math.radians(0.25), seed=3), ("fast", "ipopt")),
        "pid": (short.with_(controller="pid", yaw_rate=math.radians(20.0)), ("fast",)),
        "smc": (short.with_(controller="smc", yaw_rate=math.radians(30.0), disturbance="paper"), ("fast",)),
    }


def run(model, sc, backend, build_dir):
    """One run of ``sc`` on ``path`` ("fast": chunk of 1000 steps, padded)."""
    cl = ClosedLoop(model, sc)
    runner = FastRunner(cl, chunk=CHUNK, compiled=True, build_dir=build_dir) if backend == "fast" else None
    return simulate(model, sc, SimOptions(backend=backend), closed_loop=cl, runner=runner)


def main(out: Path = OUT):
    model = VehicleModel.from_file()
    data = {}
    with tempfile.TemporaryDirectory() as tmp:
        for name, (sc, paths) in scenarios().items():
            for path in paths:
                res = run(model, sc, path, tmp)
                assert res.stopped == "" and len(res.log) == sc.n_steps, res.stopped
                for k in ("x", "delta", "adaptive", "log"):
                    data[f"{name}_{path}_{k}"] = getattr(res, k)
    import supercav_casadi

    data["note"] = np.array(
        f"{__doc__.strip()}\n\nMade on {time.strftime('%Y-%m-%d')} from {Path(supercav_casadi.__file__).parent} "
        f"with CasADi {ca.__version__}, Python {platform.python_version()}, NumPy {np.__version__}.")
    np.savez_compressed(out, **data)
    print(f"wrote {out} ({out.stat().st_size} bytes)")


if __name__ == "__main__":
    main(Path(sys.argv[1]) if len(sys.argv) > 1 else OUT)
