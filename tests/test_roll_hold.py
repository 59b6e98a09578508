"""The roll restriction over the zero-order hold.

The allocation is solved at the state predicted to the middle of the 1 ms
control interval (``ClosedLoop(roll_hold="mid")``, the default), so that the
fins' roll moment vanishes on average over the hold. On the 20 deg/s circle
spin-up the peak roll rate falls from 0.75 deg/s (``"sample"``, the loop before)
to below the target of 0.1 deg/s, and in a steady turn the prediction
is the state itself: the paper's equality (roll target 0) holds.
"""

from __future__ import annotations

import math
import shutil

import numpy as np
import pytest

from supercav_casadi.allocation.trim import TurnTrim
from supercav_casadi.layout import STATE
from supercav_casadi.simulation.closed_loop import ClosedLoop
from supercav_casadi.simulation.scenario import load_scenario
from supercav_casadi.studies.roll_hold import TARGETS_DEG_S, roll_hold_study

needs_cc = pytest.mark.skipif(shutil.which("gcc") is None and shutil.which("cc") is None,
                              reason="the compiled fast path and the C allocator need gcc or cc on PATH")


@needs_cc
def test_roll_rate_over_the_hold_on_the_20_deg_s_circle(model, build_dir, tmp_path):
    s = roll_hold_study(model, tmp_path, duration=1.5, maneuvers=("circle20",), build_dir=build_dir)["circle20"]
    assert s["sample"]["stopped"] == s["mid"]["stopped"] == ""
    # before: the roll moment drifts over the hold (measured 0.113 deg/s with the roll gains
    # k_p = 400 1/s, k_phi = 40000 1/s^2; 0.748 deg/s with the former 40 and 400); the test can fail
    assert s["sample"]["peak_roll_rate_deg_s"] > TARGETS_DEG_S["circle20"]
    # after: the target (measured 0.058 deg/s with the former gains)
    assert s["mid"]["peak_roll_rate_deg_s"] <= TARGETS_DEG_S["circle20"]
    # settled at the end: roll rate and angle tiny, the actuators' roll moment zero (scale 4856 N m)
    assert abs(s["mid"]["final_roll_rate_deg_s"]) < 2e-3 and abs(s["mid"]["final_roll_deg"]) < 1e-3
    assert s["mid"]["tail_max_abs_roll_moment_Nm"] < 1e-3
    png = tmp_path / "roll_rate_circle20.png"
    assert png.exists() and png.stat().st_size > 20_000


@pytest.mark.parametrize("yaw_rate_deg", [0.0, 20.0])
@needs_cc
def test_steady_turn_keeps_the_papers_equality(model, yaw_rate_deg):
    """At a steady-turn trim the predicted state gives the same actuator forces and a
    zero roll target: eq. (59) with M_x,d = 0 holds in the steady state."""
    tr = TurnTrim(model).solve(math.radians(yaw_rate_deg))
    sc = load_scenario().with_(yaw_rate=math.radians(yaw_rate_deg))
    cl = ClosedLoop(model, sc)
    x0 = STATE.pack(u=model.params.V, q=math.radians(yaw_rate_deg))
    P = np.array(cl.pre(cl.initial_state(x0=x0, delta0=tr.delta), 0.0, 0.0)[0]).ravel()
    x_mid, roll_d = P[:STATE.size], P[22]
    assert abs(roll_d) < 1e-12  # N m
    scale = cl.problem.moment_scale
    tau0, roll0 = (np.array(v).ravel() for v in model.actuators(x0, tr.delta, np.zeros(0)))
    tau1, roll1 = (np.array(v).ravel() for v in model.actuators(x_mid, tr.delta, np.zeros(0)))
    assert abs(roll1 - roll0)[0] / scale < 1e-11
    assert np.max(np.abs(tau1 - tau0) / cl.problem.scales) < 1e-9
    # the sampling-instant variant hands the allocation the measured state itself
    P_s = np.array(ClosedLoop(model, sc, roll_hold="sample").pre(
        cl.initial_state(x0=x0, delta0=tr.delta), 0.0, 0.0)[0]).ravel()
    np.testing.assert_array_equal(P_s[:STATE.size], x0)


def test_roll_hold_refuses_unknown(model):
    with pytest.raises(ValueError, match="roll_hold"):
        ClosedLoop(model, load_scenario(), roll_hold="end")


@needs_cc
def test_roll_rate_bound_on_the_section43_path(model, build_dir):
    """The first 6 s of the Section 4.3 Monte Carlo run of seed 0 (D_q1, 0.25 deg/s gyro
    noise, the first arc entry at t = 4 s), compiled: the peak roll rate is within 0.5 deg/s
    with the scenario's roll gains. The roll rate on the path is the gyro noise: the
    allocation balances the fins' roll moment at the measured yaw rate, and a yaw-rate error
    n moves it by dM_x/dq n (about 12 N m per rad/s), a kick of about 0.1 deg/s per step that
    the roll-damping target must remove. With the former gains (k_p = 40 1/s, k_phi = 400
    1/s^2) it accumulates to more than 0.5 deg/s (the test can fail)."""
    from supercav_casadi.simulation.runner import SimOptions, simulate
    from supercav_casadi.studies.presets import montecarlo_scenario

    sc = montecarlo_scenario(load_scenario(), model.params.V, duration=6.0)
    peaks = {}
    for name, gains in (("now", {}), ("before", dict(roll_kp=40.0, roll_kphi=400.0))):
        s = simulate(model, sc.with_(**gains), SimOptions(build_dir=build_dir)).summary
        assert s["stopped"] == "" and s["allocation_failures"] == 0
        peaks[name] = s["max_abs_roll_rate_deg_s"]
    assert peaks["now"] <= 0.5
    assert peaks["before"] > 0.5
