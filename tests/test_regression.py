"""Regression against tests/regression/reference.json (see its note for how it was made).

A failure here means a number the closing notes and docs quote has moved: if the
change was intended, regenerate with scripts/make_regression.py and say why.
"""

import json
import math
from pathlib import Path

import numpy as np
import pytest

from supercav_casadi.allocation.trim import TurnTrim, max_yaw_rate
from supercav_casadi.layout import STATE
from supercav_casadi.simulation.runner import SimOptions, simulate
from supercav_casadi.simulation.scenario import load_scenario

REF = json.loads((Path(__file__).parent / "regression" / "reference.json").read_text())


def test_derived_quantities(model):
    d = model.derived()
    for k, v in REF["derived"]["values"].items():
        assert d[k] == pytest.approx(v, rel=REF["derived"]["rtol"]), k
    for k, v in REF["fin_efficiency_straight"]["values"].items():
        assert d["fin_efficiency_straight"][k] == pytest.approx(v, rel=REF["fin_efficiency_straight"]["rtol"]), k


def test_planing_onset(model):
    r = REF["planing_onset_sway_m_s"]
    assert model.planing_onset_sway() == pytest.approx(r["value"], abs=r["atol"])


def test_trims_and_max_yaw_rate(model):
    tt = TurnTrim(model)
    r = REF["trim_deflections_rad"]
    for y, d in r["values"].items():
        np.testing.assert_allclose(tt.solve(math.radians(float(y))).delta, d, atol=r["atol"], err_msg=y)
    r = REF["max_yaw_rate_rad_s"]
    assert max_yaw_rate(model, check=False).yaw_rate == pytest.approx(r["value"], abs=r["atol"])


def test_short_circle_final_state(model):
    r = REF["circle20_2s_final_state"]
    res = simulate(model, load_scenario(yaw_rate=math.radians(20.0), duration=2.0), SimOptions(backend="fast-vm"))
    got = dict(zip(STATE.names, res.x[-1]))
    for k, v in r["values"].items():
        assert got[k] == pytest.approx(v, abs=r["atol"]), k
