"""Free parameters as run-time inputs (p_free) of the model, trim and allocation.

Three kinds of check:

* the nominal model (no free parameter) is the model as it was: same function
  signatures, and the regression reference values;
* a model with free parameters set to their nominal values gives the nominal
  model's numbers (to round-off, <= 1e-12 relative);
* a changed free parameter gives exactly what a model rebuilt from the
  parameter file with that value gives (so every derived quantity, L_c, R_c,
  R(x), C_x, the wall angle, the inertias, follows p_free), and the physics
  moves the way it should (smaller rudder limit -> lower maximum yaw rate,
  larger sigma -> shorter, narrower cavity -> planing at a smaller sway).
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from supercav_casadi.allocation.ipopt_allocator import IpoptAllocator
from supercav_casadi.allocation.problem import AllocationProblem
from supercav_casadi.allocation.trim import TurnTrim
from supercav_casadi.layout import DEFLECTIONS, STATE
from supercav_casadi.model import VehicleModel
from supercav_casadi.free_params import FREE_PARAMETERS, check_p_free, params_with, free_layout_of

ALL_FREE = ("m0", "sigma", "C_x0", "delta_psi_max", "delta_theta_max", "delta_r_max", "delta_e_max",
            "dist_amplitude", "noise_q")
REF = json.loads((Path(__file__).parent / "regression" / "reference.json").read_text())
FUNCS = ("dynamics", "forces", "cavity_record", "steady_memory", "past_memory", "actuators")


@pytest.fixture(scope="module")
def free_model():
    return VehicleModel.from_file(free=ALL_FREE)


def _points(model, n=12, seed=3):
    """Random states, deflections, memory records, times and disturbances around a turn."""
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(n):
        x = rng.normal(size=12) * 0.05
        x[STATE.index("u")] = model.params.V * (1 + 0.01 * rng.normal())
        x[STATE.index("q")] = rng.uniform(-0.6, 0.6)
        d = rng.normal(size=6) * 0.1
        mem = np.array(model.steady_memory(x, d, model.p_free_nominal)).ravel() + rng.normal(size=9) * 2e-3
        out.append((x, d, mem, float(rng.uniform(0, 20)), rng.normal(size=5), float(rng.uniform(0.001, 0.03))))
    return out


def _args(name, pt):
    x, d, mem, t, dist, lag = pt
    return {"dynamics": (x, d, mem, t, dist), "forces": (x, d, mem, t), "cavity_record": (x, d),
            "steady_memory": (x, d), "past_memory": (x, d, lag), "actuators": (x, d)}[name]


def _outs(f, args):
    r = f(*args)
    return [np.array(v).ravel() for v in (r if isinstance(r, tuple) else (r,))]


def _assert_close(a_list, b_list, rtol, what):
    for i, (a, b) in enumerate(zip(a_list, b_list)):
        scale = np.maximum(np.abs(a), 1e-6 * max(np.max(np.abs(a)), 1e-300))
        err = np.max(np.abs(a - b) / scale) if a.size else 0.0
        assert err <= rtol, (what, i, err)


# --- the p_free layout ---------------------------------------------------------------
def test_theta_layout_by_name():
    lay = free_layout_of(("sigma", "delta_r_max"))
    assert lay.name == "p_free" and lay.names == ("sigma", "delta_r_max")
    assert lay.index("delta_r_max") == 1 and lay.units == ("1", "rad")
    for bad, msg in [(("mass",), "unknown free parameter"), (("sigma", "sigma"), "repeated"),
                     (("delta_f_max", "delta_r_max"), "both set delta_r_max")]:
        with pytest.raises(ValueError, match=msg):
            free_layout_of(bad)
    # every entry documented with its unit and where it enters
    for fp in FREE_PARAMETERS.values():
        assert fp.doc and fp.unit and fp.where in ("model", "bounds", "scenario", "controller", "guidance")


def test_check_theta_refuses_bad_values():
    lay = free_layout_of(("sigma", "delta_r_max", "m0"))
    with pytest.raises(ValueError, match="3"):
        check_p_free(lay, [0.03, 0.4])
    with pytest.raises(ValueError, match="sigma"):
        check_p_free(lay, [float("nan"), 0.4, 23.0])
    with pytest.raises(ValueError, match="delta_r_max"):
        check_p_free(lay, [0.03, 2.0, 23.0])
    with pytest.raises(ValueError, match="m0"):
        check_p_free(lay, [0.03, 0.4, -1.0])
    # p_free admits what a parameter file admits (params.PHYSICAL_RANGES), no more
    with pytest.raises(ValueError, match=r"p_free\[sigma\] = 0.8 1 is outside the physical range \[0.0001, 0.5\]"):
        check_p_free(lay, [0.8, 0.4, 23.0])
    with pytest.raises(ValueError, match=r"p_free\[delta_r_max\] = 0.0572958 deg is outside"):
        check_p_free(lay, [0.03, 1e-3, 23.0])
    with pytest.raises(ValueError, match="m0.*outside the physical range"):
        check_p_free(lay, [0.03, 0.4, 1e-3])
    check_p_free(lay, [0.5, math.radians(89.9), 1e5])  # the ends of the ranges are admitted
    m = VehicleModel.from_file(free=("sigma",))
    with pytest.raises(ValueError, match="has 1"):
        m.p_free_value([0.03, 0.1])


def test_nominal_model_takes_an_empty_p_free(model):
    """No free parameter: every function still takes p_free last, a (0,) vector (callers never branch)."""
    expect = {"dynamics": ["x", "delta", "memory", "t", "dist"], "forces": ["x", "delta", "memory", "t"],
              "cavity_record": ["x", "delta"], "steady_memory": ["x", "delta"],
              "past_memory": ["x", "delta", "lag"], "actuators": ["x", "delta"]}
    for name, ins in expect.items():
        f = getattr(model, name)
        assert f.name_in() == [*ins, "p_free"], name
        assert f.size_in(f.n_in() - 1) == (0, 1), name
    assert model.free_layout.size == 0 and model.free == ()
    assert model.p_free_value().shape == (0,)
    with pytest.raises(ValueError, match="no free parameters"):
        model.p_free_value([0.03])
    with pytest.raises(ValueError, match="no free parameters"):
        model.p_free_value({"sigma": 0.03})


def test_free_model_has_p_free_last(free_model):
    for name in FUNCS:
        f = getattr(free_model, name)
        assert f.name_in()[-1] == "p_free", name
        assert f.size1_in(f.n_in() - 1) == len(ALL_FREE), name
    th = free_model.p_free_nominal
    p = free_model.params
    assert th[free_model.free_layout.index("sigma")] == p.sigma
    assert th[free_model.free_layout.index("delta_r_max")] == p.delta_r_max
    assert th[free_model.free_layout.index("m0")] == p.m0


# --- free parameters at their nominal values ---------------------------------------------
def test_free_at_nominal_equals_nominal(model, free_model):
    th = free_model.p_free_nominal
    for pt in _points(model):
        for name in FUNCS:
            a = _outs(getattr(model, name), (*_args(name, pt), model.p_free_nominal))
            b = _outs(getattr(free_model, name), (*_args(name, pt), th))
            _assert_close(a, b, 1e-12, name)


def test_free_at_nominal_derived_and_regression(free_model):
    d = free_model.derived()
    for k, v in REF["derived"]["values"].items():
        assert d[k] == pytest.approx(v, rel=REF["derived"]["rtol"]), k
    r = REF["planing_onset_sway_m_s"]
    assert free_model.planing_onset_sway() == pytest.approx(r["value"], abs=r["atol"])


def test_free_at_nominal_trim_and_max(model, free_model):
    t0, tf = TurnTrim(model), TurnTrim(free_model)
    r = REF["trim_deflections_rad"]
    for y, ref in r["values"].items():
        a, b = t0.solve(math.radians(float(y))), tf.solve(math.radians(float(y)))
        assert b.feasible
        np.testing.assert_allclose(b.delta, a.delta, rtol=0, atol=1e-12 * np.max(np.abs(a.delta)))
        np.testing.assert_allclose(b.delta, ref, atol=r["atol"])
        assert b.thrust == pytest.approx(a.thrust, rel=1e-12)
    ma, mb = t0.solve_max(), tf.solve_max()
    assert mb.yaw_rate == pytest.approx(ma.yaw_rate, rel=1e-12)
    assert mb.yaw_rate == pytest.approx(REF["max_yaw_rate_rad_s"]["value"], abs=REF["max_yaw_rate_rad_s"]["atol"])
    assert mb.binding == ma.binding
    np.testing.assert_array_equal(tf.limits(), t0.ubx)


def test_scenario_entries_do_not_change_the_model(free_model):
    """dist_amplitude and noise_q are closed-loop entries: the model functions ignore them."""
    th0 = free_model.p_free_nominal
    th1 = free_model.p_free_of(dist_amplitude=3.0, noise_q=0.01)
    for pt in _points(free_model, n=3):
        a = _outs(free_model.dynamics, (*_args("dynamics", pt), th0))
        b = _outs(free_model.dynamics, (*_args("dynamics", pt), th1))
        np.testing.assert_array_equal(a[0], b[0])


# --- a changed free parameter is the rebuilt model ------------------------------------------
@pytest.mark.parametrize("name,value", [("sigma", 0.0325), ("sigma", 0.026), ("C_x0", 0.78), ("m0", 26.0)])
def test_changed_parameter_equals_rebuilt_model(model, free_model, name, value):
    """p_free[name] = value gives what the parameter file with that value gives: the cavity
    length and radii (sigma, C_x0), the mass and the inertias (m0) follow p_free."""
    rebuilt = VehicleModel.build(params_with(model.params, **{name: value}))
    th = free_model.p_free_of(**{name: value})
    for pt in _points(model, n=6, seed=7):
        for n in FUNCS:
            a = _outs(getattr(rebuilt, n), (*_args(n, pt), rebuilt.p_free_nominal))
            b = _outs(getattr(free_model, n), (*_args(n, pt), th))
            _assert_close(a, b, 1e-11, (name, n))
    # and the numbers did move
    pt = _points(model, n=1)[0]
    a = _outs(model.dynamics, (*_args("dynamics", pt), model.p_free_nominal))[0]
    b = _outs(free_model.dynamics, (*_args("dynamics", pt), th))[0]
    assert np.max(np.abs(a - b)) > 1e-6


def test_mass_scales_inertia():
    """A free m0 scales the density and hence J (Table 1's uniform body): the yaw acceleration
    under the same moment falls as 1/m0."""
    m = VehicleModel.from_file(free=("m0",))
    p = m.params
    x = STATE.pack(u=p.V)
    d = DEFLECTIONS.pack(delta_r1=0.1, delta_r2=0.1)
    mem = m.steady_memory(x, d, m.p_free_nominal)
    qd = [float(m.dynamics(x, d, mem, 0.0, np.zeros(5), [m0])[STATE.index("q")]) for m0 in (p.m0, 2 * p.m0)]
    assert qd[1] == pytest.approx(qd[0] / 2, rel=1e-12)
    assert abs(qd[0]) > 1.0


def test_smaller_rudder_limit_lowers_max_yaw_rate():
    m = VehicleModel.from_file(free=("delta_r_max",))
    tt = TurnTrim(m)
    rates = [tt.solve_max(p_free=[math.radians(v)]).yaw_rate for v in (15.0, 20.0, 25.0)]
    assert rates[0] < rates[1] < rates[2]
    res = tt.solve_max(p_free=[math.radians(20.0)])
    assert res.trim.feasible and set(res.binding) == {"delta_r1", "delta_r2"}
    np.testing.assert_allclose(np.abs(res.trim.delta[2:4]), math.radians(20.0), atol=1e-9)
    # the run-time bound is also the trim's: 30 deg/s needs more than 15 deg of rudder
    assert tt.solve(math.radians(30.0), p_free=[math.radians(25.0)]).feasible
    assert not tt.solve(math.radians(30.0), p_free=[math.radians(15.0)]).feasible


def test_larger_sigma_plans_earlier():
    """A larger sigma: shorter, narrower cavity, less clearance at the transom, planing at a smaller sway."""
    m = VehicleModel.from_file(free=("sigma",))
    onset = [m.planing_onset_sway(p_free=[s]) for s in (0.028, 0.030, 0.032)]
    assert onset[0] > onset[1] > onset[2]
    assert onset[1] == pytest.approx(REF["planing_onset_sway_m_s"]["value"], abs=1e-7)
    # beyond sigma ~ 0.0325 planing, not the rudders, sets the maximum yaw rate
    tt = TurnTrim(m)
    assert "no_planing (transom clearance)" not in tt.solve_max(p_free=[0.030]).binding
    assert "no_planing (transom clearance)" in tt.solve_max(p_free=[0.033]).binding


# --- allocation problem with run-time bounds --------------------------------------------------
def test_allocation_free_at_nominal_and_runtime_bounds(model):
    mf = VehicleModel.from_file(free=("sigma", "delta_r_max"))
    a0, af = IpoptAllocator(model), IpoptAllocator(mf)
    assert a0.problem.n_p == AllocationProblem.n_p == 23 and af.problem.n_p == 25
    x = STATE.pack(u=model.params.V, q=0.3)
    tau = np.array([-400.0, 0.0, 227.0, 0.0])
    r0, rf = a0.solve(x, tau, np.zeros(6)), af.solve(x, tau, np.zeros(6))
    assert r0.success and rf.success
    np.testing.assert_allclose(rf.delta, r0.delta, rtol=0, atol=1e-12)
    pr = af.problem
    lb, ub = pr.bounds_at(pr.pack(x, tau, np.zeros(6)))
    np.testing.assert_array_equal(ub, a0.problem.ubx)
    np.testing.assert_array_equal(lb, -a0.problem.ubx)
    # a 5 deg rudder limit as a run-time bound: the rudders stop there, the target is missed
    P = pr.pack(x, tau, np.zeros(6), 0.0, mf.p_free_of(delta_r_max=math.radians(5.0)))
    lb, ub = pr.bounds_at(P)
    assert ub[2] == ub[3] == pytest.approx(math.radians(5.0), rel=1e-15) and ub[0] == a0.problem.ubx[0]
    sol = af.solver(x0=np.zeros(6), p=P, lbx=lb, ubx=ub, lbg=0.0, ubg=0.0)
    d = np.array(sol["x"]).ravel()
    assert np.all(np.abs(d) <= ub + 1e-12)
    np.testing.assert_allclose(np.abs(d[2:4]), math.radians(5.0), atol=1e-9)
    _, resid, _ = (np.array(v).ravel() for v in pr.residuals(d, P))
    assert np.max(np.abs(resid) / pr.scales) > 1e-3
    # the KKT bound check uses the run-time bounds too
    kkt = pr.kkt_function()
    viol = float(kkt(np.r_[0, 0, math.radians(6.0), 0, 0, 0], 0.0, np.zeros(6), P)[2])
    assert viol == pytest.approx(math.radians(1.0), rel=1e-9)


def test_sqp_with_runtime_bounds_from_theta():
    """The SQP (sqpmethod + qrqp, the code-generated solver) fed the bounds of problem.bounds(P):
    one built solver, two rudder limits; the design the closed loop will use."""
    from supercav_casadi.allocation.sqp_allocator import sqp_solver

    mf = VehicleModel.from_file(free=("delta_r_max",))
    pr = AllocationProblem(mf)
    S = sqp_solver(pr)
    x = STATE.pack(u=mf.params.V, q=0.3)
    tau = np.array([-400.0, 0.0, 227.0, 0.0])
    out = {}
    for deg in (25.0, 5.0):
        P = pr.pack(x, tau, np.zeros(6), 0.0, [math.radians(deg)])
        lb, ub = pr.bounds_at(P)
        sol = S(x0=np.zeros(6), p=P, lbx=lb, ubx=ub, lbg=0.0, ubg=0.0)
        out[deg] = np.array(sol["x"]).ravel()
        assert np.all(np.abs(out[deg]) <= ub + 1e-12)
    # 25 deg: the target is met inside the bounds; 5 deg: the rudders stop at the run-time bound
    _, resid, _ = (np.array(v).ravel() for v in pr.residuals(out[25.0], pr.pack(x, tau, np.zeros(6))))
    assert np.max(np.abs(resid) / pr.scales) < 1e-4
    np.testing.assert_allclose(np.abs(out[5.0][2:4]), math.radians(5.0), atol=1e-9)


def test_the_study_vocabularies_are_views_of_the_one_declaration():
    """FILE_UNITS, RANGES, CALIBRATION_PARAMETERS and SENSITIVITY_PARAMETERS come from FREE_PARAMETERS:
    hand-checked entries, and a changed declaration would show in each."""
    from supercav_casadi.allocation.sensitivity import SENSITIVITY_PARAMETERS
    from supercav_casadi.params import PHYSICAL_RANGES
    from supercav_casadi.studies.calibrate import CALIBRATION_PARAMETERS
    from supercav_casadi.studies.uncertainty import FILE_UNITS, RANGES

    deg = math.pi / 180
    assert FILE_UNITS["noise_q"] == ("deg/s", deg) and FILE_UNITS["delta_r_max"] == ("deg", deg)
    assert FILE_UNITS["m0"] == ("kg", 1.0) and FILE_UNITS["sigma"] == ("1", 1.0)
    assert RANGES["delta_f_max"] == PHYSICAL_RANGES["limits.delta_r_max"]  # the rudders' range (deg)
    assert RANGES["m0"] == PHYSICAL_RANGES["vehicle.m0"] and RANGES["noise_q"] == (0.0, 20.0)
    assert CALIBRATION_PARAMETERS["m0"] == ("rel", 0.5, 2.0)
    assert CALIBRATION_PARAMETERS["delta_r_max"] == pytest.approx((5 * deg, 60 * deg), rel=1e-15)
    assert "noise_q" not in CALIBRATION_PARAMETERS and "dist_amplitude" not in CALIBRATION_PARAMETERS
    assert SENSITIVITY_PARAMETERS == ("m0", "sigma", "C_x0", "delta_psi_max", "delta_theta_max", "delta_r_max",
                                      "delta_e_max")
    for name, fp in FREE_PARAMETERS.items():
        assert (FILE_UNITS[name], RANGES[name]) == ((fp.file_unit, fp.to_si), fp.physical_range), name
        assert CALIBRATION_PARAMETERS.get(name) == fp.calibration, name
