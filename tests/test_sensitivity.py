"""Exact sensitivity of the maximum steady yaw rate (implicit-function theorem on the KKT
system of the max-yaw-rate NLP) against central finite differences of the envelope
(models rebuilt from the parameter file with one value changed) and the envelope theorem.

Tolerance: 1 % relative (the issue's requirement); measured agreement is ~1e-8. Limits
that do not bind have derivative 0 (their finite difference is at round-off).
"""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from supercav_casadi.allocation.sensitivity import (
    MaxYawRateSensitivity,
    finite_difference,
    format_sensitivity_table,
    sensitivity_table,
)
from supercav_casadi.cli import main


@pytest.fixture(scope="module")
def table(model):
    return sensitivity_table(model.params, fd=True)


def _row(table, name):
    return next(r for r in table["rows"] if r["parameter"] == name)


@pytest.mark.parametrize("name", ["m0", "sigma", "C_x0", "delta_r_max"])
def test_sensitivity_agrees_with_finite_differences(table, name):
    r = _row(table, name)
    assert r["fd_rel_error"] is not None and r["fd_rel_error"] <= 1e-2, r
    assert r["d_yaw_rate"] == pytest.approx(r["finite_difference"], rel=1e-2)
    # the envelope theorem (multipliers only) agrees to the 1e-6 regularisation
    assert r["envelope_theorem"] == pytest.approx(r["d_yaw_rate"], rel=1e-4)


def test_signs_and_binding(table, model):
    """Rudders bind in the default vehicle: a larger rudder limit, a larger sigma (narrower
    cavity, deeper fins) raise the maximum; more mass (centripetal force m V q) and more drag
    coefficient (longer, wider cavity, shallower fins) lower it; limits that do not bind do nothing."""
    assert set(table["binding"]) == {"delta_r1", "delta_r2"}
    assert _row(table, "delta_r_max")["d_yaw_rate"] > 0 and _row(table, "delta_r_max")["binds"] == ["delta_r1", "delta_r2"]
    assert _row(table, "sigma")["d_yaw_rate"] > 0
    assert _row(table, "m0")["d_yaw_rate"] < 0 and _row(table, "C_x0")["d_yaw_rate"] < 0
    for n in ("delta_psi_max", "delta_theta_max", "delta_e_max"):
        r = _row(table, n)
        assert r["d_yaw_rate"] == 0.0 and r["binds"] == []
        assert abs(r["finite_difference"]) < 1e-6  # deg/s per deg
    # elasticity is (p/Omega) dOmega/dp
    r = _row(table, "m0")
    assert r["elasticity"] == pytest.approx(r["d_yaw_rate"] * r["value"] / table["max_yaw_rate_deg_s"], rel=1e-12)
    assert table["max_yaw_rate_deg_s"] == pytest.approx(35.1173, abs=1e-3)
    assert "delta_r_max" in format_sensitivity_table(table)


def test_sensitivity_where_planing_binds(model):
    """sigma = 0.033: the no-planing constraint and one rudder bind (an active inequality)."""
    p = model.params.replace(sigma=0.033)
    s = MaxYawRateSensitivity(p, ("sigma", "delta_r_max"))
    res = s.solve()
    der = s.derivatives(res)
    assert "no_planing (transom clearance)" in der["active_constraints"]
    for i, n in enumerate(s.names):
        fd = finite_difference(p, n)
        assert der["d_yaw_rate"][i] == pytest.approx(fd, rel=1e-2), n
    # here a larger sigma makes the maximum fall (the transom planes sooner)
    assert der["d_yaw_rate"][0] < 0


def test_sensitivity_at_another_theta_without_rebuilding(model):
    """The same built NLP gives the derivative at a 30 deg rudder limit (FD of rebuilt models)."""
    s = MaxYawRateSensitivity(model.params, ("delta_r_max", "m0"))
    th = s.p_free(delta_r_max=math.radians(30.0))
    der = s.derivatives(s.solve(th))
    fd = finite_difference(model.params.replace(delta_r_max=math.radians(30.0)), "delta_r_max")
    assert der["d_yaw_rate"][0] == pytest.approx(fd, rel=1e-2)


def test_no_sensitivity_at_an_infeasible_maximum(model):
    s = MaxYawRateSensitivity(model.params, ("delta_r_max",))
    res = s.solve()
    res.trim.feasible = False
    with pytest.raises(ValueError, match="infeasible"):
        s.derivatives(res)


def test_cli_sensitivity_json(capsys, table):
    rc = main(["sensitivity", "--json"])
    d = json.loads(capsys.readouterr().out)
    assert rc == 0
    assert [r["parameter"] for r in d["rows"]] == [r["parameter"] for r in table["rows"]]
    for a, b in zip(d["rows"], table["rows"]):
        assert a["d_yaw_rate"] == pytest.approx(b["d_yaw_rate"], rel=1e-9, abs=1e-15)
    assert np.isfinite(d["max_yaw_rate_deg_s"])


def test_scenario_entries_refused(model):
    with pytest.raises(ValueError, match="noise_q: closed-loop"):
        MaxYawRateSensitivity(model.params, ("sigma", "noise_q"))
    with pytest.raises(ValueError, match="dist_amplitude: closed-loop"):
        finite_difference(model.params, "dist_amplitude")
    with pytest.raises(ValueError, match="unknown parameter"):
        finite_difference(model.params, "V")
