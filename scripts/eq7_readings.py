#!/usr/bin/env python3
"""The two readings of eq. (7) side by side: trims, steady maximum, calibrated rudder limit.

    python scripts/eq7_readings.py [--model models/yang2023.toml] [--json out.json]

Prints the markdown tables of docs/model.md ("Eq. (7): the two readings"):
for ``[cavity] axis_shift = "independence"`` and ``"literal"`` the steady
level-turn trims at 0/10/20/30 deg/s (six deflections, the rudder split
delta_r1 - delta_r2, the fin offsets), the steady maximum yaw rate
(``supercav max-yaw-rate``: NLP and bisection) and the rudder limit that puts
it at 42 deg/s (``supercav calibrate --param delta_r_max --target-yaw-rate 42``).

Two more rows are *not* model options, shown for the argument of
docs/model.md: ``literal, mirrored`` is eq. (7) with R_z read as body axis
minus cavity axis, the sign that puts term 1 (the cavitator's arc) on the
outside of the turn (the one reading that gives equal rudders), and ``no
shift`` has the cavity coaxial with the body at the fins (Delta_y = Delta_z =
0). The model is built with the literal centre-line replaced for those rows
only.

``--pins PATH`` writes the trims of the two model options at 0/20/30 deg/s
for tests/test_axis_shift.py.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import math
from unittest import mock

import casadi as ca
import numpy as np

from supercav_casadi.allocation.trim import TurnTrim, max_yaw_rate
from supercav_casadi.layout import DEFLECTIONS
from supercav_casadi.model import VehicleModel
from supercav_casadi.params import load_params
from supercav_casadi.physics import memory
from supercav_casadi.studies.calibrate import calibrate

YAW_RATES_DEG_S = (0.0, 10.0, 20.0, 30.0)
READINGS = ("independence", "literal", "literal, mirrored", "no shift")
PIN_READINGS = ("independence", "literal")  # the model options, pinned by tests/test_axis_shift.py
PIN_YAW_RATES_DEG_S = (0.0, 20.0, 30.0)
PIN_TOL_DEG = 1e-6


@contextlib.contextmanager
def _reading(name: str):
    """Context in which models built from ``params.replace(axis_shift=...)`` use ``name``."""
    if name in PIN_READINGS:
        yield name
        return
    orig = memory._fin_centre_literal

    def mirrored(v_b, omega_b, p):
        c = orig(v_b, omega_b, p)
        return ca.vertcat(c[0], -c[1], -c[2])

    def coaxial(v_b, omega_b, p):
        return ca.DM([p.x_f, 0.0, 0.0])

    with mock.patch.object(memory, "_fin_centre_literal", mirrored if name == "literal, mirrored" else coaxial):
        yield "literal"


def evaluate(params, name: str) -> dict:
    with _reading(name) as key:
        p = params.replace(axis_shift=key)
        model = VehicleModel.build(p)
        tt = TurnTrim(model)
        trims = []
        for y in YAW_RATES_DEG_S:
            r = tt.solve(math.radians(y))
            d = dict(zip(DEFLECTIONS.names, map(math.degrees, r.delta)))
            trims.append({"yaw_rate_deg_s": y, "feasible": r.feasible, "deflections_deg": d,
                          "rudder_split_deg": d["delta_r1"] - d["delta_r2"],
                          "fin_offset_mm": [1e3 * float(v) for v in r.fin_offset],
                          "fin_efficiency": [float(v) for v in r.fin_efficiency]})
        mx = max_yaw_rate(model, check=True)
        cal = calibrate(p, "delta_r_max", 42.0)
    return {"reading": name, "trims": trims,
            "max_yaw_rate_deg_s": math.degrees(mx.yaw_rate), "bisection_deg_s": math.degrees(mx.bisection),
            "binding": mx.binding,
            "delta_r_max_for_42_deg": cal["value_shown"], "calibration_achieved_deg_s": cal["achieved_deg_s"]}


def table(results: list[dict]) -> str:
    head = "| yaw rate | reading | δ_ψ | δ_θ | δ_r1 | δ_r2 | δ_e3 | δ_e4 | δ_r1 − δ_r2 | Δy, Δz [mm] |"
    lines = [head, "|" + " --- |" * 10]
    for i, y in enumerate(YAW_RATES_DEG_S):
        for res in results:
            t = res["trims"][i]
            d = t["deflections_deg"]
            flag = "" if t["feasible"] else " (not feasible)"
            lines.append(f"| {y:g} deg/s | {res['reading']}{flag} | "
                         + " | ".join(f"{d[k]:.4f}" for k in DEFLECTIONS.names)
                         + f" | {t['rudder_split_deg']:+.4f} | {t['fin_offset_mm'][0]:+.3f}, {t['fin_offset_mm'][1]:+.3f} |")
    lines += ["", "| reading | max steady yaw rate [deg/s] (bisection) | binding | δ_r,max for 42 deg/s [deg] |",
              "| --- | --- | --- | --- |"]
    for res in results:
        lines.append(f"| {res['reading']} | {res['max_yaw_rate_deg_s']:.3f} ({res['bisection_deg_s']:.3f}) | "
                     f"{', '.join(res['binding'])} | {res['delta_r_max_for_42_deg']:.4f} |")
    return "\n".join(lines)


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--model", default=None, help="vehicle file (default models/yang2023.toml)")
    ap.add_argument("--json", default=None, help="also write the numbers to this JSON file")
    ap.add_argument("--pins", default=None, help="write the pinned trims of the two model options to this JSON file")
    a = ap.parse_args()
    params = load_params(a.model)
    results = [evaluate(params, name) for name in READINGS]
    print(table(results))
    if a.json:
        with open(a.json, "w") as fh:
            json.dump(results, fh, indent=1)
    if a.pins:
        with open(a.pins, "w") as fh:
            json.dump(pins(results), fh, indent=1)
            fh.write("\n")


def pins(results: list[dict]) -> dict:
    """The pinned trims of the model options (deflections in deg, offsets in mm)."""
    out = {"note": "Steady level-turn trims (TurnTrim.solve, nominal models/yang2023.toml, t = 0) under both "
                   "readings of eq. (7), [cavity] axis_shift. Produced by: python scripts/eq7_readings.py "
                   "--pins tests/regression/axis_shift_trims.json. Tolerance: deflections to tolerance_deg "
                   "(the trim NLP converges to 1e-12), offsets to tolerance_mm.",
           "tolerance_deg": PIN_TOL_DEG, "tolerance_mm": 1e-6, "readings": {}}
    for res in results:
        if res["reading"] not in PIN_READINGS:
            continue
        out["readings"][res["reading"]] = {
            f"{t['yaw_rate_deg_s']:g}": {"deflections_deg": t["deflections_deg"], "fin_offset_mm": t["fin_offset_mm"]}
            for t in res["trims"] if t["yaw_rate_deg_s"] in PIN_YAW_RATES_DEG_S}
        out["readings"][res["reading"]]["max_yaw_rate_deg_s"] = res["max_yaw_rate_deg_s"]
    return out


if __name__ == "__main__":
    main()
