#!/usr/bin/env python3
"""Regenerate tests/regression/reference.json (run after an intended model change,
and say why in the commit). The values come from the default vehicle and scenario."""
import json
import math
import platform
import time
from pathlib import Path

import casadi as ca

from supercav_casadi.allocation.trim import TurnTrim, max_yaw_rate
from supercav_casadi.layout import STATE
from supercav_casadi.model import VehicleModel
from supercav_casadi.simulation.runner import SimOptions, simulate
from supercav_casadi.simulation.scenario import load_scenario

OUT = Path(__file__).resolve().parent.parent / "tests" / "regression" / "reference.json"


def main():
    m = VehicleModel.from_file()
    d = m.derived()
    tt = TurnTrim(m)
    trims = {str(y): list(map(float, tt.solve(math.radians(y)).delta)) for y in (0, 10, 20, 30)}
    mx = max_yaw_rate(m, check=False)
    sc = load_scenario(yaw_rate=math.radians(20.0), duration=2.0)
    res = simulate(m, sc, SimOptions(backend="fast-vm"))
    ref = {
        "note": ("Produced by scripts/make_regression.py from models/yang2023.toml and "
                 "models/scenarios/paper.toml on " + time.strftime("%Y-%m-%d") + f", CasADi {ca.__version__}, "
                 f"Python {platform.python_version()}. Tolerances are relative unless marked abs; "
                 "the closed-loop values depend on Ipopt/SQP convergence and RK4, hence looser."),
        "derived": {"values": {k: d[k] for k in ("mass_kg", "Jxx_kgm2", "Jyy_kgm2", "cavity_max_radius_m",
                                                 "cavity_length_m", "cavity_radius_at_fins_m",
                                                 "cavity_radius_at_transom_m", "thrust_straight_N")},
                    "rtol": 1e-12},
        "fin_efficiency_straight": {"values": d["fin_efficiency_straight"], "rtol": 1e-12},
        "planing_onset_sway_m_s": {"value": m.planing_onset_sway(), "atol": 1e-7},
        "trim_deflections_rad": {"values": trims, "atol": 1e-7},
        "max_yaw_rate_rad_s": {"value": mx.yaw_rate, "atol": 1e-6},
        "circle20_2s_final_state": {"values": dict(zip(STATE.names, map(float, res.x[-1]))), "atol": 1e-6,
                                    "note": "fast-vm path, 2000 steps of 1 ms"},
    }
    OUT.write_text(json.dumps(ref, indent=2) + "\n")
    print(f"wrote {OUT}")


if __name__ == "__main__":
    main()
