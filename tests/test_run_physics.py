"""Closed-loop runs against the paper (``supercav_casadi.simulation``), Sections 4.1-4.2.

What is checked, against the paper (Yang, Lu & Xu 2023):

* a steady turn at 20 deg/s (Section 4.1) is held: yaw rate to the command, no roll, no planing,
  sway/heave/pitch near zero, every allocation solved;
* Section 4.2: with D_q = D_w = 6 sin(0.3 t) the RBFNN controller deviates much less than plain SMC
  and its estimates follow the disturbances;
* Section 4.1: the PID baseline cannot avoid planing, the sliding modes can;
* a run that leaves the model's range stops with a reason and keeps what it computed; a failed
  allocation never ends a run.

The compiled tests share one build folder for the session (the library name carries a hash of the
generated code, so each controller/disturbance/guidance combination and chunk length compiles once).
Durations of at least 1 s keep the chunk at 1000 steps, hence one library per combination.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from sim_helpers import DEG, VALIDITY_REASONS, I, assert_clean_prefix, needs_cc, stop_time

from supercav_casadi.layout import STATE
from supercav_casadi.physics.rigid_body import inertia
from supercav_casadi.simulation.runner import VALIDITY, SimOptions, simulate
from supercav_casadi.simulation.scenario import load_scenario


# =================================================================== steady turn
@needs_cc
def test_circle_20_deg_s_rbfnn_holds_the_turn(run, model):
    res = run(controller="rbfnn", yaw_rate=20 * DEG, duration=5.0)
    s = res.summary
    assert res.stopped == ""
    assert s["sim_time_s"] == pytest.approx(5.0)
    assert abs(s["final_yaw_rate_deg_s"] - 20.0) < 0.05
    p = np.degrees(np.abs(res.x[:, I("p")]))
    half = len(p) // 2
    # the roll-damping moment target keeps roll at rest once the turn is entered
    assert p[half:].max() < 0.05
    assert p.max() < 2.0 and s["max_abs_roll_rate_deg_s"] == pytest.approx(p.max())
    assert np.degrees(np.abs(res.x[:, I("phi")])).max() < 0.5
    # no planing at all
    assert s["planing_time_fraction"] == 0.0
    assert np.all(res.series("planing_force") == 0.0)
    assert np.all(res.series("transom_clearance") > 0.0)
    # every allocation solved, to the target
    assert s["allocation_failures"] == 0
    assert s["max_allocation_residual"] <= 1e-4
    assert np.all(res.series("alloc_ok") == 1.0)
    # sway, heave, pitch: held at zero (Section 4.1: "pitch stays zero, longitudinal velocity stays zero")
    assert np.abs(res.x[:, I("w")]).max() < 0.05
    assert np.abs(res.x[:, I("v")]).max() < 1e-3
    assert s["max_abs_pitch_deg"] < 0.01
    assert np.degrees(np.abs(res.x[:, I("r")])).max() < 0.1
    # the speed is held (Assumption 1) and the achieved forces are the desired ones
    assert np.abs(res.x[:, I("u")] - model.params.V).max() < 1e-9
    n = len(res.log) // 2
    for k in ("F_h", "M_h", "F_L", "M_L"):
        d, a = res.series(k + "_d")[n:], res.series(k)[n:]
        assert np.abs(a - d).max() <= 1e-3 * max(1.0, np.abs(d).max()), k
    # the circle of radius V/Omega is flown: the entry transient is the whole deviation
    assert s["max_cross_track_m"] < 1.0
    x, z = res.x[-1, I("x_E")], res.x[-1, I("z_E")]
    R = model.params.V / (20 * DEG)
    assert math.hypot(x, z + R) == pytest.approx(R, abs=1.0)  # port turn: centre at (0, -R)


# =================================================================== Section 4.2

DIST = dict(yaw_rate=30 * DEG, duration=15.0, disturbance="paper")


@needs_cc
def test_disturbed_circle_rbfnn_deviates_less_than_smc(run):
    """Section 4.2 (paper: 1.43 m with the RBFNN, 10.99 m without). Measured here over 15 s:
    0.50 m against 3.77 m (default disturbance_units 'force')."""
    rb, sm = run(controller="rbfnn", **DIST), run(controller="smc", **DIST)
    for r in (rb, sm):
        assert r.stopped == ""
        assert r.summary["allocation_failures"] == 0
        assert r.summary["planing_time_fraction"] == 0.0
    assert rb.summary["max_cross_track_m"] < 0.5 * sm.summary["max_cross_track_m"]
    assert sm.summary["max_cross_track_m"] > 1.0  # the disturbance does push plain SMC off the circle


@needs_cc
def test_disturbed_circle_logs_the_true_disturbance(run, model):
    r = run(controller="rbfnn", **DIST)
    t = r.t[:-1]
    m = model.params.m0 + model.params.mdot * t
    np.testing.assert_allclose(r.series("D_w") * m, 6 * np.sin(0.3 * t), rtol=0, atol=1e-9)
    np.testing.assert_allclose(r.series("mass"), m, rtol=0, atol=1e-9)
    J_yy = float(inertia(model.params)[1])
    np.testing.assert_allclose(r.series("D_q") * J_yy, 6 * np.sin(0.3 * t), rtol=0, atol=1e-9)


@needs_cc
def test_rbfnn_estimates_follow_the_disturbances(run):
    """RMS estimation error over the second half well below the RMS of the disturbance
    (measured ratios: 0.14 for D_q, 0.10 for D_w); plain SMC estimates nothing."""
    rb, sm = run(controller="rbfnn", **DIST), run(controller="smc", **DIST)
    n = len(rb.log) // 2
    rms = lambda a: float(np.sqrt(np.mean(a**2)))  # noqa: E731
    for est, true in (("D_q_hat", "D_q"), ("D_w_hat", "D_w")):
        D = rb.series(true)[n:]
        assert rms(D) > 0
        assert rms(rb.series(est)[n:] - D) < 0.3 * rms(D), est
        assert np.all(sm.series(est) == 0.0), est


# =================================================================== Section 4.1: PID
@needs_cc
def test_pid_planes_sliding_modes_do_not(run, model):
    onset = model.planing_onset_sway()
    pid = run(controller="pid", yaw_rate=20 * DEG, duration=5.0)
    assert pid.stopped == ""
    assert pid.summary["planing_time_fraction"] > 0.0
    assert pid.summary["max_planing_force_N"] > 0.0
    assert pid.summary["max_abs_sway_m_s"] > onset
    for ctrl in ("smc", "rbfnn"):
        r = run(controller=ctrl, yaw_rate=20 * DEG, duration=5.0)
        assert r.summary["planing_time_fraction"] == 0.0, ctrl
        assert r.summary["max_planing_force_N"] == 0.0, ctrl
        assert r.summary["max_abs_sway_m_s"] < 0.1 * onset, ctrl
        assert r.summary["allocation_failures"] == 0, ctrl


# =================================================================== stops
@needs_cc
def test_nan_initial_state_stops_without_raising(model, build_dir):
    x0 = STATE.pack(u=model.params.V)
    x0[I("w")] = np.nan
    res = simulate(model, load_scenario(duration=1.0), SimOptions(backend="fast", x0=x0, build_dir=build_dir))
    assert "NaN" in res.stopped
    assert len(res.log) == 0 and len(res.x) == 1


STOP_PATHS = [pytest.param("fast", marks=needs_cc), "ipopt"]


@pytest.mark.parametrize("backend", STOP_PATHS)
def test_huge_initial_sway_stops_by_the_validity_check(model, build_dir, backend):
    x0 = STATE.pack(u=model.params.V, w=20.0)
    res = simulate(model, load_scenario(controller="smc", yaw_rate=0.0, duration=1.0),
                   SimOptions(backend=backend, x0=x0, build_dir=build_dir))
    assert f"sway velocity exceeded {VALIDITY['max_abs_vw_m_s']}" in res.stopped
    assert stop_time(res) == pytest.approx(res.t[-1] + 0.001, abs=1e-9)
    assert len(res.x) == len(res.log) + 1
    assert res.summary["stopped"] == res.stopped


BURIED_PATHS = [
    pytest.param("fast", marks=needs_cc),
    "ipopt",
]


@pytest.mark.parametrize("backend", BURIED_PATHS)
def test_buried_transom_stops_by_the_validity_check(model, build_dir, backend):
    """Straight flight with 5 m/s sway buries the transom deeper than R_b at once (planing onset
    is ~1.5 m/s): every path must stop with the planing-range reason."""
    x0 = STATE.pack(u=model.params.V, w=5.0)
    res = simulate(model, load_scenario(controller="smc", yaw_rate=0.0, duration=1.0),
                   SimOptions(backend=backend, x0=x0, build_dir=build_dir))
    assert "transom was immersed deeper than the body radius" in res.stopped
    if len(res.log):
        assert np.all(res.series("h_p") <= VALIDITY["max_h_p_over_R_b"] * model.params.R_b)


def test_buried_transom_stop_does_not_depend_on_the_chunk(model):
    x0 = STATE.pack(u=model.params.V, w=5.0)
    res = simulate(model, load_scenario(controller="smc", yaw_rate=0.0, duration=0.02),
                   SimOptions(backend="fast-vm", x0=x0, chunk=1))
    assert "transom was immersed deeper than the body radius" in res.stopped


@needs_cc
def test_beyond_the_steady_maximum_allocation_fails_but_the_run_goes_on(run):
    """40 deg/s is beyond the steady maximum (35.1 deg/s): allocations fail, the run does not end
    because of it (it completes, or only the validity check stops it)."""
    res = run(controller="rbfnn", yaw_rate=40 * DEG, duration=3.0)
    assert res.summary["allocation_failures"] + res.summary["saturated_steps"] > 0  # targets not met
    if res.stopped:
        assert any(r in res.stopped for r in VALIDITY_REASONS), res.stopped
        assert res.summary["sim_time_s"] < 3.0
    else:
        assert res.summary["sim_time_s"] == pytest.approx(3.0)
        assert res.summary["allocation_steps"] == 3000
    assert_clean_prefix(res)
    # the failures are steps the run went on from, not a premature end
    assert res.summary["allocation_failures"] + res.summary["saturated_steps"] < res.summary["allocation_steps"]


@needs_cc
@pytest.mark.parametrize("ctrl, yaw_deg", [("smc", 90.0), ("pid", 60.0)])
def test_far_outside_the_envelope_stops_or_fails_never_raises(run, ctrl, yaw_deg):
    res = run(controller=ctrl, yaw_rate=yaw_deg * DEG, duration=2.0)
    assert res.stopped or res.summary["allocation_failures"] + res.summary["saturated_steps"] > 0
    if res.stopped:
        assert any(r in res.stopped for r in VALIDITY_REASONS), res.stopped
        assert stop_time(res) == pytest.approx(res.t[-1] + 0.001, abs=1e-9)
    assert_clean_prefix(res)
    assert np.abs(res.x[:, STATE.slice("p", "r")]).max() <= VALIDITY["max_abs_rate_rad_s"]
    assert np.abs(res.x[:, STATE.slice("v", "w")]).max() <= VALIDITY["max_abs_vw_m_s"]
