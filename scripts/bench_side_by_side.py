"""Runs per second of two checkouts side by side: the same robustness runs of the Section 4.3
path, one process per checkout, the runs interleaved (one at a time, A then B), CPU time.

    python scripts/bench_side_by_side.py BEFORE_PYTHON [MIDDLE_PYTHON ...] AFTER_PYTHON [--runs 6]
        [--repeats 2] [--rti 0,1] [--build-dir DIR]

Each ``*_PYTHON`` is the interpreter of a checkout's own environment (``/tmp/before/.venv/bin/python``);
the factors are over the first; a middle checkout is named ``mid1``, ``mid2``, ...
The children run in an empty working directory (``python -c`` puts the working directory first on
``sys.path``: started inside a checkout, every child would import that checkout's code); each
says which package it imported, and two interpreters that import the same one are refused.
A child builds the study's worker once (model mismatch, the shipped uncertainty file, samples
of seed 1, ``RobustnessWorker.one`` as the study calls it) and then runs sample i when told, so
the two checkouts share every change of the machine's load. ``--rti``: the allocation modes of
the second checkout to time as well (0 converged; n >= 1 real-time iteration, n SQP iterations
a step), each in its own child. Prints one JSON line: per checkout and mode the median CPU
seconds per run, µs per step and runs per CPU second, and the factor over the first checkout.
A benchmark, not a test: nothing here is asserted.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile

# The child: the two checkouts' robustness APIs differ (the worker's arguments and module of
# the sampling), so it asks for what each has.
CHILD = r'''
import sys, time, inspect
import supercav_casadi
from supercav_casadi.model import VehicleModel
from supercav_casadi.simulation.scenario import load_scenario
from supercav_casadi.studies import robustness as rb
try:
    from supercav_casadi.studies.sampling import sample
    from supercav_casadi.studies.uncertainty import load_uncertainty
except ImportError:
    sample, load_uncertainty = rb.sample, rb.load_uncertainty
rti, runs, build_dir = int(sys.argv[1]), int(sys.argv[2]), sys.argv[3]
model = VehicleModel.from_file()
unc = load_uncertainty(params=model.params)
sc = rb.robustness_scenario(model, load_scenario(), "path")
args = inspect.signature(rb.RobustnessWorker).parameters
if "criteria" in args:
    w = rb.RobustnessWorker(model, sc, unc, unc.criteria, False, build_dir)
else:
    w = rb.RobustnessWorker(model, sc, unc, False, build_dir, **({"rti_iter": rti} if rti else {}))
S = sample(unc, runs, seed=1)
w.one(0, 0, S[0])  # the first run loads the library and fills the trim cache
print("ready", sc.n_steps, supercav_casadi.__file__, flush=True)
for line in sys.stdin:
    i = int(line)
    c0 = time.process_time()
    w.one(i, i, S[i])
    print(time.process_time() - c0, flush=True)
'''


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("pythons", nargs="+", metavar="PYTHON")
    ap.add_argument("--runs", type=int, default=6)
    ap.add_argument("--repeats", type=int, default=2)
    ap.add_argument("--rti", default="0")
    ap.add_argument("--build-dir", default="/tmp/supercav-side-by-side")
    a = ap.parse_args(argv)
    if len(a.pythons) < 2:
        ap.error("give at least two interpreters: before and after")
    kids = {"before": (a.pythons[0], 0)}
    kids.update({f"mid{k}": (py, 0) for k, py in enumerate(a.pythons[1:-1], 1)})
    kids.update({("after" if r == 0 else f"after_rti{r}"): (a.pythons[-1], r) for r in map(int, a.rti.split(","))})
    procs, steps, code = {}, 0, {}
    build_dir = os.path.abspath(a.build_dir)
    empty = tempfile.mkdtemp(prefix="bench-side-by-side-")
    for name, (py, r) in kids.items():
        p = subprocess.Popen([py, "-c", CHILD, str(r), str(a.runs), f"{build_dir}/{name}"], stdin=subprocess.PIPE,
                             stdout=subprocess.PIPE, text=True, cwd=empty)
        head = p.stdout.readline().rstrip("\n").split(maxsplit=2)
        if len(head) != 3 or head[0] != "ready":
            raise SystemExit(f"{name}: the child did not start")
        procs[name], steps = p, int(head[1])
        if r == 0 and head[2] in code.values():
            other = next(k for k, v in code.items() if v == head[2])
            raise SystemExit(f"{name} and {other} import the same package ({head[2]}): nothing to compare")
        code[name] = head[2]
        print(f"{name}: {py} runs {head[2]}", file=sys.stderr, flush=True)
    cpu = {k: [] for k in procs}
    for _ in range(a.repeats):
        for i in range(a.runs):
            for k, p in procs.items():
                p.stdin.write(f"{i}\n")
                p.stdin.flush()
                cpu[k].append(float(p.stdout.readline()))
    for p in procs.values():
        p.stdin.close()
        p.wait()
    base = statistics.median(cpu["before"])
    out = {k: {"cpu_s_per_run": statistics.median(v), "cpu_us_per_step": statistics.median(v) * 1e6 / steps,
               "cpu_runs_per_s": 1.0 / statistics.median(v), "factor_over_before": base / statistics.median(v),
               "n": len(v)} for k, v in cpu.items()}
    print(json.dumps({"runs": a.runs, "repeats": a.repeats, "steps_per_run": steps, "code": code, "loops": out}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
