#!/usr/bin/env python3
"""Measure how far the rows of a robustness study of the Section 4.3 path move when the
allocation runs in real-time iteration (1 and 2 SQP iterations a step) instead of converged:
the provenance of supercav_casadi/studies/rti_rows.py's RTI_ROW_TOLERANCE.

Usage: python scripts/rti_rows.py RUNS [FIRST] [OUT.json]   (samples FIRST..FIRST+RUNS-1 of the
1000-sample Latin hypercube of seed 0 of models/uncertainty/yang2023.toml; two processes on
halves and scripts/rti_rows.py --merge A.json B.json to join them). Prints the per-metric maxima,
the verdict flips (the real-time steps judged by allocation/rti_verdict.py), the failed
allocation steps and the CPU seconds a run of each mode took (medians).
"""
import json
import sys
import time

import numpy as np

from supercav_casadi.model import VehicleModel
from supercav_casadi.simulation.scenario import load_scenario
from supercav_casadi.studies import robustness as rb
from supercav_casadi.studies.rti_rows import row_differences
from supercav_casadi.studies.sampling import sample
from supercav_casadi.studies.uncertainty import load_uncertainty

MODES = (0, 1, 2)


def measure(runs: int, first: int) -> dict:
    model = VehicleModel.from_file()
    unc = load_uncertainty(params=model.params)
    sc = rb.robustness_scenario(model, load_scenario(), "path")
    workers = {r: rb.RobustnessWorker(model, sc, unc, False, rti_iter=r) for r in MODES}
    S = sample(unc, 1000, seed=0)
    rows, cpu = {r: [] for r in MODES}, {r: [] for r in MODES}
    for i in range(first, first + runs):
        for r, w in workers.items():
            c0 = time.process_time()
            rows[r].append(w.one(i, i, S[i]))
            cpu[r].append(time.process_time() - c0)
    return {"rows": rows, "cpu": cpu}


def report(data: dict) -> dict:
    rows = {int(k): v for k, v in data["rows"].items()}
    cpu = {int(k): v for k, v in data["cpu"].items()}
    return {"runs": len(rows[0]),
            "pass_fraction": {r: float(np.mean([x["passed"] for x in rows[r]])) for r in MODES},
            "max_difference_vs_converged": {r: row_differences(rows[0], rows[r]) for r in MODES[1:]},
            # the real-time steps judged by allocation.rti_verdict (KKT residuals at physical tolerances)
            "verdicts_agreeing": {r: sum(a["passed"] == b["passed"] for a, b in zip(rows[0], rows[r]))
                                  for r in MODES[1:]},
            "disagreeing_runs": {r: [a["run"] for a, b in zip(rows[0], rows[r]) if a["passed"] != b["passed"]][:20]
                                 for r in MODES[1:]},
            "allocation_failures_median_max": {r: [float(np.median([x["allocation_failures"] for x in rows[r]])),
                                                   max(x["allocation_failures"] for x in rows[r])] for r in MODES},
            "cpu_s_per_run_median": {r: float(np.median(cpu[r])) for r in MODES}}


if __name__ == "__main__":
    if sys.argv[1] == "--merge":
        parts = [json.load(open(f)) for f in sys.argv[2:]]
        data = {k: {r: sum((p[k][r] for p in parts), []) for r in parts[0][k]} for k in ("rows", "cpu")}
    else:
        data = measure(int(sys.argv[1]), int(sys.argv[2]) if len(sys.argv) > 2 else 0)
        if len(sys.argv) > 3:
            json.dump(data, open(sys.argv[3], "w"))
    print(json.dumps(report(data), indent=1))
