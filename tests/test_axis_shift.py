"""The two readings of eq. (7), the cavity-axis shift (``[cavity] axis_shift``).

* Both readings' trims at 0/20/30 deg/s against pinned values
  (tests/regression/axis_shift_trims.json, produced by scripts/eq7_readings.py).
* The literal reading's fin offsets from the printed formula, by hand.
* Signs: in a q > 0 turn (centre on -Z_b) the literal axis lies towards the turn
  centre (term 1 beats term 2), Delta_z > 0; the independence axis lies outside
  (the cavitator's circle crosses the fin plane outside the body axis), Delta_z < 0,
  and its trail + arc is that circle exactly.
* Continuity through q = 0 and a finite-difference check of the Jacobian.
* The default reading and its rudder split (the written argument of docs/model.md:
  no physically signed reading of eq. (7) brings it under 0.2 deg).
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import casadi as ca
import numpy as np
import pytest

from supercav_casadi.allocation.trim import TurnTrim
from supercav_casadi.layout import DEFLECTIONS, STATE
from supercav_casadi.model import VehicleModel
from supercav_casadi.params import load_params
from supercav_casadi.physics.memory import fin_offsets

PINS = json.loads((Path(__file__).parent / "regression" / "axis_shift_trims.json").read_text())

# Table 1 and Section 2.4, written out (not read from the package)
V, SIGMA, C_X0, R_N = 75.0, 0.03, 0.83, 0.0191
L_B = 1.8
X_C, X_F = 17.0 / 28.0 * L_B, -L_B / 7.0
L_C = 2.0 * R_N / SIGMA * math.sqrt(C_X0 * (1.0 + SIGMA) * math.log(1.0 / SIGMA))


def c3(x):
    return R_N * C_X0 * (1.0 + SIGMA) * (0.23 - 0.5 * SIGMA + x / L_C)


@pytest.fixture(scope="module")
def params():
    return load_params()


@pytest.fixture(scope="module")
def models(params):
    return {r: VehicleModel.build(params.replace(axis_shift=r)) for r in ("independence", "literal")}


@pytest.fixture(scope="module")
def offsets(params):
    """(Delta_y, Delta_z) as a function of (v_b, omega_b, delta_psi, delta_theta), per reading."""
    v, om, dp, dt = ca.SX.sym("v", 3), ca.SX.sym("om", 3), ca.SX.sym("dp"), ca.SX.sym("dt")
    out = {}
    for r in ("independence", "literal"):
        dy, dz = fin_offsets(v, om, dp, dt, params.replace(axis_shift=r))
        out[r] = ca.Function(f"off_{r}", [ca.vertcat(v, om, dp, dt)], [ca.vertcat(dy, dz)])
    return out


def off(f, u=V, v=0.0, w=0.0, p=0.0, q=0.0, r=0.0, dpsi=0.0, dth=0.0):
    return np.array(f([u, v, w, p, q, r, dpsi, dth])).ravel()


# --------------------------------------------------------------------------- pinned trims
@pytest.mark.parametrize("reading", ["independence", "literal"])
@pytest.mark.parametrize("yaw", ["0", "20", "30"])
def test_trims_match_pinned(models, reading, yaw):
    pin = PINS["readings"][reading][yaw]
    res = TurnTrim(models[reading]).solve(math.radians(float(yaw)))
    assert res.feasible
    got = dict(zip(DEFLECTIONS.names, np.degrees(res.delta)))
    for k, want in pin["deflections_deg"].items():
        assert got[k] == pytest.approx(want, abs=PINS["tolerance_deg"]), k
    assert 1e3 * res.fin_offset == pytest.approx(pin["fin_offset_mm"], abs=PINS["tolerance_mm"])


def test_default_is_independence_and_its_rudder_split(params, models):
    """The default reading and its 20 deg/s rudder split (1.22 deg; docs/model.md says why it is
    not brought under 0.2 deg). The literal reading splits them the other way, by 0.63 deg."""
    assert params.axis_shift == "independence"
    split = {}
    for r, m in models.items():
        d = np.degrees(TurnTrim(m).solve(math.radians(20.0)).delta)
        split[r] = d[DEFLECTIONS.index("delta_r1")] - d[DEFLECTIONS.index("delta_r2")]
    assert split["independence"] == pytest.approx(1.2241, abs=1e-3)
    assert split["literal"] == pytest.approx(-0.6319, abs=1e-3)


# --------------------------------------------------------------------------- the printed formula
@pytest.mark.parametrize("q, w", [(0.3, 0.3), (-0.5, 0.1), (0.35, 0.0)])
def test_literal_offsets_are_the_printed_eq7(offsets, q, w):
    """Delta_z = -R_z(1.35 m) with R_z the printed eq. (7) and beta_c of eq. (11); Delta_y = 0."""
    x = X_C - X_F
    beta_c = math.atan((w - X_C * q) / V)
    term1 = V / q * (math.sqrt(1.0 - (q * x / V) ** 2) - 1.0)
    term2 = (1.0 + SIGMA) / 3.0 * q * x**2 / V
    term3 = c3(x) * math.sin(2.0 * beta_c)
    d_y, d_z = off(offsets["literal"], w=w, q=q)
    assert d_y == 0.0
    assert d_z == pytest.approx(-(term1 + term2 + term3), rel=1e-9)


def test_literal_lift_ignores_the_disk_deflection(offsets):
    """Term 3 as printed depends on the flow angle beta_c alone, not on the disk's incidence."""
    a = off(offsets["literal"], q=0.3, w=0.2)
    b = off(offsets["literal"], q=0.3, w=0.2, dpsi=math.radians(-5.0), dth=math.radians(3.0))
    assert b == pytest.approx(a, abs=0.0)


def test_literal_vertical_plane_is_the_same_formula(offsets):
    """Pitch rate r and heave v give along Y_b what q and w give along Z_b (Deviation 13)."""
    q, w = 0.3, 0.2
    d_z = off(offsets["literal"], q=q, w=w)[1]
    # omega = r Z_b: the arc (omega x X_b = r Y_b) and the drift are along +-Y_b with the signs of
    # -Z_b for q = r; the cavitator moves at v + x_c r along Y_b, so v = -w mirrors w - x_c q
    d_y = off(offsets["literal"], r=q, v=-w)[0]
    assert d_y == pytest.approx(-d_z, rel=1e-12)


# --------------------------------------------------------------------------- signs
def test_literal_axis_lies_towards_the_turn_centre(offsets):
    """q > 0: the centre of the turn is on -Z_b. Term 1 (the arc, -q x^2/2V) outweighs term 2
    (+0.343 q x^2/V): the cavity axis lies on the centre's side of the body, Delta_z > 0."""
    for q in (0.05, 0.35, 0.6):
        assert off(offsets["literal"], q=q)[1] > 0.0
        assert off(offsets["literal"], q=-q)[1] < 0.0


def test_independence_axis_is_the_cavitator_circle(offsets):
    """q > 0, w = 0: the CG turns on a circle of radius V/q about (0, 0, -V/q); the cavitator on
    the concentric circle through (x_c, 0, 0). That circle crosses the fin plane x = x_f at
    z = sqrt((V/q)^2 + x_c^2 - x_f^2) - V/q > 0: outside the body axis. Trail + arc of the
    independence reading is that circle; the drift and the lift of the undeflected disk (opposite
    to its lift) lie outside as well: Delta_z < 0."""
    q = math.radians(20.0)
    circle = math.sqrt((V / q) ** 2 + X_C**2 - X_F**2) - V / q
    x = X_C - X_F
    drift = (1.0 + SIGMA) / 3.0 * q * x**2 / V
    d_z = off(offsets["independence"], q=q)[1]
    assert d_z < 0.0
    # the disk lift: incidence beta_n = |beta_c|, 2 c3 cos^2 sin on Z_b, opposite to the disk's lift
    b = math.atan(X_C * q / V)
    lift = 2.0 * c3(x / math.cos(b)) * math.cos(b) ** 2 * math.sin(b)
    assert -d_z == pytest.approx(circle + drift + lift, rel=2e-4)


def test_independence_sideslip_moves_the_fins_off_the_axis(offsets):
    """Straight flight with sway w: the cavity was laid along the cavitator's velocity, so the fins
    sit ~1.35 m tan(beta) off its axis (the transom's geometry of eqs. 10-11); the literal reading
    leaves only term 3 there, two orders of magnitude less."""
    w = 1.0
    b = math.atan(w / V)
    d_ind = off(offsets["independence"], w=w)[1]
    d_lit = off(offsets["literal"], w=w)[1]
    # trail 1.35 tan(b), lift of the undeflected disk c3 sin(2b) cos(b) at the trail length 1.35/cos(b)
    assert d_ind == pytest.approx(1.35 * math.tan(b) + c3(1.35 / math.cos(b)) * math.sin(2 * b) * math.cos(b),
                                  rel=1e-9)
    assert d_lit == pytest.approx(-c3(1.35) * math.sin(2.0 * b), rel=1e-9)
    assert abs(d_lit) < 0.03 * abs(d_ind)


@pytest.mark.parametrize("reading, lift_sign", [("independence", 1.0), ("literal", -1.0)])
def test_transom_in_sideslip_sits_off_the_laid_section_in_both_readings(models, reading, lift_sign):
    """Straight sway w = 1 m/s, steady memory: the transom is L_b sin(beta) = 24 mm off the axis of
    the section the cavitator laid L_b behind (the trail of eqs. 10-11, in both readings); the lift
    term moves that axis by 2 c3(L_b) sin(beta) cos(beta) further away (independence: opposite to
    the disk's lift) or closer (literal: the printed +c3 sin 2 beta_c)."""
    from supercav_casadi.physics.cavity import cavity_radius

    m = models[reading]
    b = math.atan(1.0 / V)
    x = STATE.pack(u=V, w=1.0)
    d = np.zeros(DEFLECTIONS.size)
    clearance = float(m.forces(x=x, delta=d, memory=m.steady_memory(x, d, np.zeros(0)), t=0.0)["transom_clearance"])
    gap = float(cavity_radius(L_B, m.params)) - m.params.R_b
    want = L_B * math.sin(b) + lift_sign * 2.0 * c3(L_B) * math.sin(b) * math.cos(b)
    assert gap - clearance == pytest.approx(want, rel=1e-4)


# --------------------------------------------------------------------------- smoothness
@pytest.mark.parametrize("reading", ["independence", "literal"])
def test_continuous_and_smooth_through_q_zero(offsets, reading):
    f = offsets[reading]
    at0 = off(f, w=0.2)
    assert np.all(np.isfinite(at0))
    h = 1e-6
    left = (at0 - off(f, w=0.2, q=-h)) / h
    right = (off(f, w=0.2, q=h) - at0) / h
    assert right == pytest.approx(left, rel=1e-5, abs=1e-12)
    for eps in (1e-12, -1e-12):
        assert off(f, w=0.2, q=eps) == pytest.approx(at0, abs=1e-12)


@pytest.mark.parametrize("reading", ["independence", "literal"])
@pytest.mark.parametrize("point", [
    (V, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0),
    (V, 0.05, 0.4, 0.1, 0.35, -0.05, -0.04, 0.015),
    (74.9, -0.1, -0.8, -0.2, -0.6, 0.2, 0.06, -0.02),
])
def test_jacobian_against_central_differences(offsets, reading, point):
    f = offsets[reading]
    z = ca.SX.sym("z", 8)
    J = ca.Function("J", [z], [ca.jacobian(f(z), z)])
    x0 = np.array(point, float)
    Ja = np.array(J(x0))
    Jn = np.zeros_like(Ja)
    for i in range(8):
        h = 1e-5 * max(1.0, abs(x0[i]))
        e = np.zeros(8)
        e[i] = h
        Jn[:, i] = (np.array(f(x0 + e)).ravel() - np.array(f(x0 - e)).ravel()) / (2 * h)
    assert np.all(np.isfinite(Ja))
    assert Ja == pytest.approx(Jn, rel=1e-6, abs=1e-10)


# --------------------------------------------------------------------------- the parameter file
def test_axis_shift_key_refused_with_its_name(tmp_path):
    from supercav_casadi.params import default_model_path

    text = default_model_path().read_text().replace('axis_shift = { value = "independence"',
                                                   'axis_shift = { value = "printed"')
    bad = tmp_path / "m.toml"
    bad.write_text(text)
    with pytest.raises(ValueError, match=r"\[cavity\] axis_shift: must be one of .*independence.*literal.*got 'printed'"):
        load_params(bad)
    with pytest.raises(ValueError, match=r"\[cavity\] axis_shift:"):
        load_params(default_model_path()).replace(axis_shift="Literal")
