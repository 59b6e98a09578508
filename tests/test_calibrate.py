"""Calibration of one parameter to a target maximum steady yaw rate, and the paper-calibrated
rudder limit (models/yang2023_calibrated.toml).

Round trips: set a value, compute the steady maximum with a model rebuilt from the
parameter file (independent of the parametric NLP), calibrate back from that maximum.
Tolerance: the calibration stops at |Omega_max - target| <= 1e-7 deg/s; with
dOmega/d(delta_r_max) ~ 1 (deg/s)/deg that is 1e-7 deg, and Ipopt's optimality
tolerance (1e-12) adds less; asserted: 1e-5 deg and 1e-6 relative for sigma.
"""

from __future__ import annotations

import json
import math

import pytest

from supercav_casadi.allocation.trim import max_yaw_rate
from supercav_casadi.cli import main
from supercav_casadi.model import VehicleModel, model_validity
from supercav_casadi.params import default_model_path, load_params
from supercav_casadi.free_params import params_with
from supercav_casadi.studies.calibrate import (
    CALIBRATION_PARAMETERS,
    _range,
    calibrate,
    calibrated_model_path,
    format_limit_sets_table,
    limit_sets_table,
    paper_calibration,
)


@pytest.mark.parametrize("deg", [18.0, 28.0])
def test_calibrate_recovers_a_rudder_limit(model, deg):
    p = model.params.replace(delta_r_max=math.radians(deg))
    target = math.degrees(max_yaw_rate(VehicleModel.build(p), check=False).yaw_rate)
    c = calibrate(model.params, "delta_r_max", target)
    assert c["value_shown"] == pytest.approx(deg, abs=1e-5)
    assert c["achieved_deg_s"] == pytest.approx(target, abs=1e-7)
    assert c["iterations"] <= 10 and set(c["binding"]) == {"delta_r1", "delta_r2"}


def test_calibrate_recovers_sigma(model):
    p = model.params.replace(sigma=0.029)
    target = math.degrees(max_yaw_rate(VehicleModel.build(p), check=False).yaw_rate)
    c = calibrate(model.params, "sigma", target, lo=0.025, hi=0.031)
    assert c["value"] == pytest.approx(0.029, rel=1e-6)


def test_unreachable_target_is_refused_with_the_range(model):
    with pytest.raises(ValueError, match=r"not reachable by varying delta_r_max in \[5, 60\] deg.*ranges from"):
        calibrate(model.params, "delta_r_max", 80.0)
    # elevators do not bind: they cannot move the maximum
    with pytest.raises(ValueError, match="not reachable by varying delta_e_max"):
        calibrate(model.params, "delta_e_max", 38.0)
    with pytest.raises(ValueError, match="cannot calibrate 'V'"):
        calibrate(model.params, "V", 38.0)
    with pytest.raises(ValueError, match="positive number"):
        calibrate(model.params, "delta_r_max", float("nan"))
    with pytest.raises(ValueError, match="low < high"):
        calibrate(model.params, "delta_r_max", 30.0, lo=0.5, hi=0.4)


@pytest.mark.parametrize("name", sorted(CALIBRATION_PARAMETERS))
def test_every_default_range_lies_where_the_model_holds(model, name):
    """The default search range never ends in "the model refuses" (C_x0 = 0.5 gave a cavity shorter than the
    body): both ends pass model_validity and a calibration either finds a value or says the target is outside."""
    lo, hi = _range(model.params, name, None, None)
    for v in (lo, hi):
        model_validity(params_with(model.params, **{name: v}))  # raises if the model refuses
    try:
        c = calibrate(model.params, name, 34.5)
    except ValueError as exc:
        assert "not reachable" in str(exc) and name in str(exc)
    else:
        assert lo <= c["value"] <= hi and c["achieved_deg_s"] == pytest.approx(34.5, abs=1e-6)
    with pytest.raises(ValueError, match=f"not reachable by varying {name} in"):
        calibrate(model.params, name, 200.0)  # far above any steady turn


def test_cli_calibrate_default_c_x0_and_a_reversed_range_in_degrees(capsys):
    """`calibrate --param C_x0 --target-yaw-rate 34.5` works with its default range; a reversed range is
    reported in the units it was given in (deg for limits), not radians."""
    assert main(["calibrate", "--param", "C_x0", "--target-yaw-rate", "34.5", "--json"]) == 0
    c = json.loads(capsys.readouterr().out)
    assert c["achieved_deg_s"] == pytest.approx(34.5, abs=1e-6) and 0.5 < c["value"] < 0.83
    assert main(["calibrate", "--param", "delta_r_max", "--target-yaw-rate", "34.5", "--low", "30",
                 "--high", "20"]) == 2
    err = capsys.readouterr().err
    assert "[30, 20] deg" in err and "0.52" not in err


def test_calibrated_model_file():
    """The shipped file: yang2023.toml with only the rudder limit changed, maximum at 42 deg/s."""
    base, cal = load_params(default_model_path()), load_params(calibrated_model_path())
    diff = {k for k in vars(base) if getattr(base, k) != getattr(cal, k)}
    assert diff == {"delta_r_max", "source"}
    res = max_yaw_rate(VehicleModel.build(cal), check=False)
    assert math.degrees(res.yaw_rate) == pytest.approx(42.0, abs=1e-3)
    assert set(res.binding) == {"delta_r1", "delta_r2"}


def test_paper_calibration_matches_the_file_and_band():
    d = paper_calibration()
    cal = load_params(calibrated_model_path())
    assert math.degrees(cal.delta_r_max) == pytest.approx(d["value_deg"], abs=1e-5)
    lo, hi = d["band_deg"]
    assert 25.0 < lo < hi == d["value_deg"]
    assert d["uncertainty_deg"]["minus"] == pytest.approx(hi - lo, rel=1e-12)
    assert d["calibration_40"]["achieved_deg_s"] == pytest.approx(40.0, abs=1e-6)
    # the elevators never bind, so all four fin limits together give the same limit
    assert d["all_fins_deg"] == pytest.approx(d["value_deg"], abs=1e-5)
    assert d["numerical_uncertainty_deg"] < 1e-5


def test_limit_sets_table():
    d = limit_sets_table()
    a, c = d["sets"]
    assert (a["name"], c["name"]) == ("assumed", "paper-calibrated")
    assert a["max_yaw_rate_deg_s"] == pytest.approx(35.117, abs=1e-3)
    assert c["max_yaw_rate_deg_s"] == pytest.approx(42.0, abs=1e-3)
    fa = [t["feasible"] for t in a["trims"]]
    fc = [t["feasible"] for t in c["trims"]]
    assert fa == [True, True, True, True, False] and fc == [True] * 5
    # straight flight needs no rudder, so the rudder limit cannot change it
    for k, v in a["trims"][0]["deflections_deg"].items():
        assert c["trims"][0]["deflections_deg"][k] == pytest.approx(v, abs=1e-9)
    # in a turn the minimum-norm trim, sum (delta/delta_max)^2, weighs the rudders less when their
    # limit is larger: another member of the one-parameter family of trims (rudders and elevators
    # trade roll), with the same immersions and nearly the same thrust
    for ta, tc in zip(a["trims"][1:4], c["trims"][1:4]):
        assert tc["deflections_deg"]["delta_r1"] > ta["deflections_deg"]["delta_r1"]
        for k in ta["fin_efficiency"]:
            assert tc["fin_efficiency"][k] == pytest.approx(ta["fin_efficiency"][k], abs=1e-3)
        assert tc["thrust_N"] == pytest.approx(ta["thrust_N"], rel=1e-3)
    r40 = c["trims"][4]["deflections_deg"]
    assert abs(r40["delta_r1"]) > 25.0  # beyond the assumed limit, within the calibrated one
    text = format_limit_sets_table(d)
    assert "infeasible" in text and "42.00 deg/s" in text


def test_cli_calibrate_json_and_write(capsys, tmp_path):
    out = tmp_path / "r30.toml"
    rc = main(["calibrate", "--param", "delta_r_max", "--target-yaw-rate", "30", "--json", "--write", str(out)])
    d = json.loads(capsys.readouterr().out)
    assert rc == 0 and d["achieved_deg_s"] == pytest.approx(30.0, abs=1e-6)
    p = load_params(out)
    assert math.degrees(p.delta_r_max) == pytest.approx(d["value_shown"], abs=1e-6)
    assert math.degrees(max_yaw_rate(VehicleModel.build(p), check=False).yaw_rate) == pytest.approx(30.0, abs=1e-4)
    rc = main(["calibrate", "--param", "delta_r_max", "--target-yaw-rate", "80"])
    assert rc == 2 and "not reachable" in capsys.readouterr().err
