"""Closed-loop simulation tests (``supercav_casadi.simulation``), paper Sections 3-4.

What is checked, against the paper (Yang, Lu & Xu 2023) or against exact
references built here:

* a steady turn at 20 deg/s (Section 4.1) is held: yaw rate to the command,
  no roll, no planing, sway/heave/pitch near zero, every allocation solved;
* the delay buffer of cavity records returns the exact pose of t - tau
  (the cavity memory effect of eqs. 8-12);
* the Ipopt reference path and the compiled fast path (SQP allocator inside)
  integrate the same trajectory;
* runs are pure functions of the seed;
* Section 4.2: with D_q = D_w = 6 sin(0.3 t) the RBFNN controller deviates
  much less than plain SMC and its estimates follow the disturbances;
* Section 4.1: the PID baseline cannot avoid planing, the sliding modes can;
* a run that leaves the model's range stops with a reason and keeps what it
  computed; a failed allocation never ends a run;
* the delay-buffer class against hand-computed interpolation; the closed-loop
  state, aux and log as composites of named blocks;
* bit-identity: 300 steps of the circle and of the Section 4.3 path (fast and
  ipopt paths) and 100 of PID and SMC equal those of the code before the
  restructuring (``tests/regression/closed_loop_300.npz``);
* one compiled loop serves every scenario of its loop shape, and refuses others.

The compiled tests share one build folder for the session (the library name
carries a hash of the generated code, so each controller/disturbance/guidance
combination and chunk length compiles once). Durations of at least 1 s keep
the chunk at 1000 steps, hence one library per combination.
"""

from __future__ import annotations

import math
import re
import shutil
from pathlib import Path

import casadi as ca
import numpy as np
import pytest
from helpers import regression_script

from supercav_casadi.allocation.trim import TurnTrim
from supercav_casadi.layout import MEMORY, STATE, Layout
from supercav_casadi.physics.rigid_body import inertia
from supercav_casadi.simulation import runner as runner_mod
from supercav_casadi.simulation import scenario as scenario_mod
from supercav_casadi.simulation.closed_loop import LOG, ClosedLoop, disturbance_expr
from supercav_casadi.simulation.delay_buffer import DelayBuffer
from supercav_casadi.simulation.disturbances import DISTURBANCES, REGISTRY
from supercav_casadi.simulation.runner import VALIDITY, FastRunner, SimOptions, simulate
from supercav_casadi.simulation.scenario import RUNTIME, Scenario, load_scenario

HAVE_CC = (shutil.which("gcc") or shutil.which("cc")) is not None
needs_cc = pytest.mark.skipif(not HAVE_CC, reason="the compiled fast path needs a C compiler (gcc or cc) on PATH")

DEG = math.pi / 180.0
I = STATE.index
VALIDITY_REASONS = ("NaN/inf", "body rate exceeded", "heave or sway velocity exceeded", "|pitch| exceeded",
                    "transom was immersed deeper")




@pytest.fixture(scope="module")
def run(model, build_dir):
    """``run(backend="fast", **scenario_overrides)``: simulate once per distinct input, cached."""
    cache = {}

    def _run(backend="fast", x0=None, **kw):
        key = (backend, None if x0 is None else tuple(np.asarray(x0, float)), tuple(sorted(kw.items())))
        if key not in cache:
            if backend == "fast" and not HAVE_CC:
                pytest.skip("the compiled fast path needs a C compiler (gcc or cc) on PATH")
            cache[key] = simulate(model, load_scenario(**kw), SimOptions(backend=backend, x0=x0, build_dir=build_dir))
        return cache[key]

    return _run


def stop_time(res):
    m = re.match(r"stopped at t = ([0-9.]+) s: ", res.stopped)
    assert m, res.stopped
    return float(m.group(1))


def assert_clean_prefix(res):
    """Everything kept is finite and consistently sized."""
    n = len(res.log)
    assert res.x.shape == (n + 1, STATE.size)
    assert res.delta.shape == (n + 1, 6)
    assert len(res.t) == n + 1 and len(res.adaptive) == n + 1
    assert np.all(np.isfinite(res.x)) and np.all(np.isfinite(res.delta)) and np.all(np.isfinite(res.log))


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


# =================================================================== delay buffer
def test_buffer_straight_flight_at_the_initial_state(model):
    sc = load_scenario()
    cl = ClosedLoop(model, sc)
    p = model.params
    assert cl.n_tau == pytest.approx(p.L_b / p.V / sc.dt, abs=1e-9)
    assert cl.K >= math.ceil(cl.n_tau)
    xc = cl.initial_state()
    x0, d0 = xc[: STATE.size], xc[STATE.size: STATE.size + 6]
    assert np.array_equal(x0, STATE.pack(u=p.V))
    assert np.allclose(d0, TurnTrim(model).solve(0.0).delta, atol=1e-12)
    B = cl.buffer(xc)
    assert B.shape == (cl.K + 1, 9)
    for j in range(cl.K + 1):
        np.testing.assert_array_equal(B[j], np.array(model.past_memory(x0, d0, j * sc.dt, np.zeros(0))).ravel())
        # straight flight along X_E: the cavitator was V j dt further back, moving along X_E
        assert B[j][:3] == pytest.approx([p.x_c - p.V * j * sc.dt, 0.0, 0.0], abs=1e-12)
        assert B[j][3:6] == pytest.approx([1.0, 0.0, 0.0], abs=1e-12)
    np.testing.assert_allclose(cl.memory_now(xc), np.array(model.steady_memory(x0, d0, np.zeros(0))).ravel(), rtol=0, atol=1e-14)


@pytest.fixture(scope="module")
def trimmed_turn_history(model):
    """60 steps of the closed loop started on the trim of a 20 deg/s level turn, full states kept."""
    Om = 20 * DEG
    sc = load_scenario(yaw_rate=Om, duration=1.0)
    cl = ClosedLoop(model, sc)
    trim = TurnTrim(model).solve(Om)
    assert trim.feasible
    x0 = STATE.pack(u=model.params.V, q=Om)
    xc = cl.initial_state(x0=x0, delta0=trim.delta)
    step = cl.step_function()
    H = [xc]
    for k in range(60):
        xn, _ = step(xc, ca.DM([k * sc.dt, 0.0]))
        xc = np.array(xn).ravel()
        H.append(xc)
    return cl, trim, np.array(H)


def test_buffer_starts_with_the_exact_steady_turn_past(model, trimmed_turn_history):
    cl, trim, H = trimmed_turn_history
    xc0 = H[0]
    x0 = xc0[: STATE.size]
    np.testing.assert_array_equal(xc0[STATE.size: STATE.size + 6], trim.delta)
    np.testing.assert_allclose(cl.memory_now(xc0), np.array(model.steady_memory(x0, trim.delta, np.zeros(0))).ravel(),
                               rtol=0, atol=1e-13)


def test_buffer_entries_are_the_records_of_the_past_states(model, trimmed_turn_history):
    """Entry j of the state after step k is cavity_record(x_{k-j}, delta_{k-j}): once the initial
    records are pushed out (k > K), every entry is one the run itself laid down."""
    cl, _, H = trimmed_turn_history
    sd = slice(STATE.size, STATE.size + 6)
    j_tau = int(round(cl.n_tau))
    for k in (cl.K + 1, 45, 60):
        B = cl.buffer(H[k])
        for j in range(cl.K + 1):
            rec = np.array(model.cavity_record(H[k - j][: STATE.size], H[k - j][sd], np.zeros(0))).ravel()
            np.testing.assert_allclose(B[j], rec, rtol=0, atol=1e-12, err_msg=f"k={k} j={j}")
        # tau = L_b / V = 24 ms is a whole number of 1 ms steps: t - tau is exactly entry 24
        assert j_tau == 24 and cl.n_tau == pytest.approx(24.0, abs=1e-9)
        np.testing.assert_array_equal(cl.memory_now(H[k]), B[j_tau])


def test_buffer_record_of_t_minus_tau_is_the_steady_turn_record(model, trimmed_turn_history):
    """In the held turn the record the buffer returns for t - tau is the exact steady record of the
    current state. The motion is steady up to the slow trim drift as the mass falls (the deflections
    move ~1e-6 rad per step): measured differences are ~1e-8 m in position, ~1e-7 m in the shift.
    1e-6 m is far below the 75 mm that one buffer entry of lag would make."""
    cl, _, H = trimmed_turn_history
    sd = slice(STATE.size, STATE.size + 6)
    for k in (cl.K + 1, 45, 60):
        x, d = H[k][: STATE.size], H[k][sd]
        assert abs(x[I("q")] - 20 * DEG) < 1e-8
        mem = cl.memory_now(H[k])
        st = np.array(model.steady_memory(x, d, np.zeros(0))).ravel()
        np.testing.assert_allclose(mem[:3], st[:3], rtol=0, atol=1e-6)    # cavitator position [m]
        np.testing.assert_allclose(mem[3:6], st[3:6], rtol=0, atol=1e-7)  # unit direction
        np.testing.assert_allclose(mem[6:], st[6:], rtol=0, atol=1e-6)    # section shift [m]
        B = cl.buffer(H[k])
        for j in (23, 25):  # one step off is ~V dt away: the tolerance above is discriminating
            assert np.linalg.norm(B[j][:3] - st[:3]) > 0.05


@pytest.mark.parametrize("dt", [0.0009, 0.0013])
def test_buffer_interpolates_between_entries(model, dt):
    """tau / dt not a whole number: the record of t - tau is interpolated linearly between entries.
    On the cavitator's circle (speed ~V, acceleration ~V Omega) linear interpolation between points
    dt apart errs by at most V Omega dt^2 / 8 (a few um); the direction is renormalised."""
    Om = 30 * DEG
    sc = load_scenario(dt=dt, yaw_rate=Om)
    cl = ClosedLoop(model, sc)
    assert abs(cl.n_tau - round(cl.n_tau)) > 0.1
    trim = TurnTrim(model).solve(Om)
    x0 = STATE.pack(u=model.params.V, q=Om)
    xc = cl.initial_state(x0=x0, delta0=trim.delta)
    mem = cl.memory_now(xc)
    st = np.array(model.steady_memory(x0, trim.delta, np.zeros(0))).ravel()
    bound = 1.01 * model.params.V * Om * dt * dt / 8.0
    err = np.linalg.norm(mem[:3] - st[:3])
    assert err <= bound
    assert err > 0.1 * bound  # it is interpolating, not returning a neighbour (that would be ~V dt off)
    assert np.linalg.norm(mem[3:6]) == pytest.approx(1.0, abs=1e-14)
    np.testing.assert_allclose(mem[3:6], st[3:6], rtol=0, atol=1e-9)
    np.testing.assert_allclose(mem[6:], st[6:], rtol=0, atol=1e-8)


def test_delay_buffer_length_push_and_fill():
    assert DelayBuffer(MEMORY, 24.0, 0.001).K == 25
    assert DelayBuffer(MEMORY, 23.4, 0.001).K == 25
    assert DelayBuffer(MEMORY, 0.0, 0.001).K == 1
    rec = Layout("r", ("a", "b"), ("1", "1"), ("", ""))
    db = DelayBuffer(rec, 2.5, 0.01)
    assert db.K == 4 and db.block.count == 5 and db.block.size == 10
    B = db.fill(lambda age: [age, -2 * age])
    np.testing.assert_array_equal(B[:, 0], [0.0, 0.01, 0.02, 0.03, 0.04])
    np.testing.assert_array_equal(B[:, 1], -2 * B[:, 0])
    pushed = db.push(list(B), np.array([9.0, 9.0]))
    assert len(pushed) == 5
    np.testing.assert_array_equal(pushed[0], [9.0, 9.0])
    np.testing.assert_array_equal(np.array(pushed[1:]), B[:4])  # the oldest entry is dropped


def _records(K):
    """K+1 MEMORY records by hand: position (j, 2j, -j), direction at angle 0.1 j in the X-Z plane, shift j/10."""
    out = []
    for j in range(K + 1):
        a = 0.1 * j
        out.append(np.array([j, 2.0 * j, -j, math.cos(a), 0.0, math.sin(a), 0.1 * j, 0.0, 0.0]))
    return out


def test_delay_buffer_reads_entries_and_interpolates_by_hand():
    db = DelayBuffer(MEMORY, 3.0, 0.001, unit=("ex_E", "ez_E"))
    recs = [ca.DM(r) for r in _records(db.K)]
    # on an entry: that entry, bit for bit (no renormalisation)
    for j in range(db.K + 1):
        np.testing.assert_array_equal(np.array(db.read(recs, float(j))).ravel(), _records(db.K)[j])
    # lag 1.25: 0.75 r1 + 0.25 r2, direction renormalised; by hand:
    m = np.array(db.read(recs, 1.25)).ravel()
    np.testing.assert_allclose(m[:3], [1.25, 2.5, -1.25], rtol=0, atol=1e-15)
    e = 0.75 * np.array([math.cos(0.1), 0, math.sin(0.1)]) + 0.25 * np.array([math.cos(0.2), 0, math.sin(0.2)])
    np.testing.assert_allclose(m[3:6], e / np.linalg.norm(e), rtol=0, atol=1e-15)
    # the chord is shorter than the arc: unnormalised it would be 1 - 0.75 * 0.25 * 0.1^2 / 2 long
    assert np.linalg.norm(e) == pytest.approx(1 - 0.75 * 0.25 * 0.01 / 2, abs=1e-6)
    assert math.atan2(m[5], m[3]) == pytest.approx(0.125, abs=1e-3)  # between the two angles, nearer 0.1
    np.testing.assert_allclose(m[6:], [0.125, 0.0, 0.0], rtol=0, atol=1e-16)
    with pytest.raises(ValueError, match="lag 4.5 outside"):
        db.read(recs, 4.5)


def test_delay_buffer_read_at_a_run_time_lag_equals_the_constant_lag():
    """A symbolic lag (hat weights over every entry) gives the build-time interpolation to round-off."""
    db = DelayBuffer(MEMORY, 3.0, 0.001, unit=("ex_E", "ez_E"))
    recs = [ca.DM(r) for r in _records(db.K)]
    lag = ca.SX.sym("lag")
    f = ca.Function("read", [lag], [db.read(recs, lag)])
    for L in (0.0, 0.3, 1.0, 1.25, 2.999, 4.0):
        np.testing.assert_allclose(np.array(f(L)).ravel(), np.array(db.read(recs, L)).ravel(), rtol=0, atol=1e-15)


def test_closed_loop_refuses_a_control_step_longer_than_the_delay(model):
    with pytest.raises(ValueError, match="exceeds the cavity delay tau"):
        ClosedLoop(model, load_scenario(dt=0.03))


# =================================================================== paths agree
@needs_cc
def test_ipopt_reference_and_compiled_fast_path_agree(run):
    """Same scenario, two allocators (Ipopt from Python; the SQP inside the compiled step).
    Measured: ~1e-9 on the plant state, ~5e-7 rad on the deflections (allocator tolerances)."""
    kw = dict(controller="rbfnn", yaw_rate=20 * DEG, duration=1.0)
    ri, rf = run("ipopt", **kw), run("fast", **kw)
    assert ri.stopped == rf.stopped == ""
    assert ri.x.shape == rf.x.shape
    d = np.abs(ri.x - rf.x)
    assert d[:, STATE.slice("x_E", "z_E")].max() < 1e-6          # m
    assert d[:, STATE.slice("phi", "theta")].max() < 1e-7        # rad
    assert d[:, STATE.slice("u", "w")].max() < 1e-6              # m/s
    assert d[:, STATE.slice("p", "r")].max() < 1e-7              # rad/s
    assert np.abs(ri.delta - rf.delta).max() < 1e-5              # rad
    assert np.abs(ri.adaptive - rf.adaptive).max() < 1e-6
    assert ri.summary["allocation_failures"] == rf.summary["allocation_failures"] == 0
    assert ri.summary["max_cross_track_m"] == pytest.approx(rf.summary["max_cross_track_m"], abs=1e-6)
    # the trajectory is not trivial: it turned through ~20 degrees
    assert np.degrees(rf.x[-1, I("psi")]) == pytest.approx(20.0, abs=2.0)


@needs_cc
def test_fast_vm_and_compiled_fast_path_agree(run):
    """The same chunk function, CasADi's VM vs generated C: equal to round-off."""
    kw = dict(controller="rbfnn", yaw_rate=20 * DEG, duration=1.0)
    rv, rf = run("fast-vm", **kw), run("fast", **kw)
    assert rv.x.shape == rf.x.shape
    np.testing.assert_allclose(rv.x, rf.x, rtol=0, atol=1e-9)
    np.testing.assert_allclose(rv.delta, rf.delta, rtol=0, atol=1e-9)
    np.testing.assert_allclose(rv.log, rf.log, rtol=1e-9, atol=1e-9)


# =================================================================== determinism
@needs_cc
def test_same_seed_same_run_different_seed_different_run(model, build_dir, run):
    """Two separate simulate() calls with noise on and the same seed are bitwise equal;
    another seed, or no noise, gives another run."""
    kw = dict(controller="rbfnn", yaw_rate=20 * DEG, duration=1.0, noise_q=0.25 * DEG)
    a = simulate(model, load_scenario(seed=7, **kw), SimOptions(backend="fast", build_dir=build_dir))
    b = simulate(model, load_scenario(seed=7, **kw), SimOptions(backend="fast", build_dir=build_dir))
    c = run(seed=8, **kw)
    clean = run(controller="rbfnn", yaw_rate=20 * DEG, duration=1.0)
    for name in ("t", "x", "delta", "adaptive", "log"):
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name), err_msg=name)
    assert a.summary["max_cross_track_m"] == b.summary["max_cross_track_m"]
    assert not np.array_equal(a.x, c.x)
    assert np.abs(a.x[:, I("q")] - c.x[:, I("q")]).max() > 1e-9
    assert not np.array_equal(a.x, clean.x)  # the noise does reach the loop
    assert a.summary["seed"] == 7 and c.summary["seed"] == 8


@needs_cc
def test_summary_reports_the_scenario_that_was_run(model, build_dir):
    sc = load_scenario(controller="rbfnn", yaw_rate=20 * DEG, duration=1.0, noise_q=0.25 * DEG, seed=0)
    cl = ClosedLoop(model, sc)
    res = simulate(model, sc.with_(seed=5), SimOptions(backend="fast", build_dir=build_dir), closed_loop=cl)
    assert res.summary["seed"] == 5


# =================================================================== Section 4.2
def test_disturbance_expressions():
    t, m, J = 2.5, 20.0, 4.0
    Dw, Dq = disturbance_expr("paper", t, "acceleration")
    assert (float(Dw), float(Dq)) == pytest.approx((6 * math.sin(0.75), 6 * math.sin(0.75)))
    Dw, Dq = disturbance_expr("paper", t, "force", m=m, J_yy=J)
    assert (float(Dw), float(Dq)) == pytest.approx((6 * math.sin(0.75) / m, 6 * math.sin(0.75) / J))
    Dw, Dq = disturbance_expr("dq1", t, "acceleration")
    assert (float(Dw), float(Dq)) == pytest.approx((0.0, 3 + 5 * math.sin(0.5) + 10 * math.cos(0.5)))
    Dw, Dq = disturbance_expr("none", t, "force", m=m, J_yy=J)
    assert (float(Dw), float(Dq)) == (0.0, 0.0)
    with pytest.raises(ValueError, match="gust"):
        disturbance_expr("gust", t)
    with pytest.raises(ValueError, match="units"):
        disturbance_expr("paper", t, "newton")


def test_one_disturbance_registry_for_the_scenario_and_the_loop():
    assert DISTURBANCES == tuple(REGISTRY) == scenario_mod.DISTURBANCES
    assert set(DISTURBANCES) == {"none", "paper", "dq1"}
    for kind in DISTURBANCES:
        assert Scenario(disturbance=kind).disturbance == kind
        assert REGISTRY[kind].doc
        disturbance_expr(kind, ca.SX.sym("t"))
    with pytest.raises(ValueError, match="disturbance must be one of"):
        Scenario(disturbance="gust")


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
def _nan_noise_at(k):
    orig = runner_mod._noise

    def noise(scenario, n):
        z = np.array(orig(scenario, n), float)
        z[k] = np.nan
        return z

    return noise


NAN_PATHS = [
    pytest.param("fast", marks=needs_cc),
    "ipopt",
    "fast-vm",
]


@pytest.mark.parametrize("backend", NAN_PATHS)
def test_nan_stops_the_run_and_keeps_what_was_computed(run, model, build_dir, monkeypatch, backend):
    kw = dict(controller="rbfnn", yaw_rate=20 * DEG, duration=1.0)
    clean = run(backend, **kw)
    monkeypatch.setattr(runner_mod, "_noise", _nan_noise_at(100))  # NaN measurement at step 100 (t = 0.1 s)
    res = simulate(model, load_scenario(**kw), SimOptions(backend=backend, build_dir=build_dir))
    assert "NaN" in res.stopped
    assert stop_time(res) == pytest.approx(0.101, abs=1e-9)
    assert len(res.log) == 100 and res.t[-1] == pytest.approx(0.1)
    assert_clean_prefix(res)
    # everything before the NaN is the clean run's
    np.testing.assert_array_equal(res.x, clean.x[:101])
    np.testing.assert_array_equal(res.delta, clean.delta[:101])
    np.testing.assert_array_equal(res.log, clean.log[:100])
    assert res.summary["stopped"] == res.stopped
    assert res.summary["sim_time_s"] == pytest.approx(0.1)
    assert math.isfinite(res.summary["max_cross_track_m"])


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


def test_unknown_backend_is_refused(model):
    with pytest.raises(ValueError, match="backend must be"):
        simulate(model, load_scenario(duration=0.01), SimOptions(backend="turbo"))


def test_log_layout_is_consistent():
    assert len(set(LOG.names)) == LOG.size
    for k in ("D_q_hat", "D_w_hat", "D_q", "D_w", "planing_force", "h_p", "alloc_ok", "alloc_residual"):
        assert k in LOG.names
    assert LOG.names[LOG.span("alloc")] == ("alloc_stationarity", "alloc_residual", "alloc_ok")
    assert LOG.units[LOG.index("D_q")] == "rad/s^2" and LOG.units[LOG.index("mass")] == "kg"


# =================================================================== the closed loop's composites
SECTION43 = str(Path(__file__).resolve().parent.parent / "models" / "paths" / "section43.toml")


@pytest.mark.parametrize("kw", [dict(), dict(controller="smc"), dict(controller="pid"),
                                dict(guidance="los", path_file=SECTION43)])
def test_closed_loop_state_blocks(model, kw):
    cl = ClosedLoop(model, load_scenario(**kw))
    L = cl.layout
    # the plant's and the controller's free-parameter vectors are always blocks, empty when nominal
    assert L.block_names == ("plant", "applied", "controller", "guidance", "buffer", "alloc", "p_free",
                             "p_free_ctrl")
    assert L.size == 12 + 6 + cl.ctrl.state_layout.size + cl.guidance.state_layout.size + 9 * (cl.K + 1) + 3
    xc = cl.initial_state(yaw_rate=0.1)
    B = L.split(xc)
    assert B["alloc"].tolist() == [0.0, 0.0, 1.0]
    assert B["p_free"].shape == B["p_free_ctrl"].shape == (0,)
    np.testing.assert_array_equal(B["controller"], cl.ctrl.initial_state())
    np.testing.assert_array_equal(B["buffer"], cl.buffer(xc))
    if cl.guidance.kind == "yaw_rate":
        assert B["guidance"].tolist() == [0.1]
    else:
        assert B["guidance"].tolist() == [0.0, 0.0, 0.0]  # filter at rest on the initial heading, segment 0
    # the kept rows are every block but the buffer, and the views read them by name
    kept = xc[cl.keep_rows][None, :]
    assert cl.kept.size == L.size - 9 * (cl.K + 1)
    np.testing.assert_array_equal(cl.plant(kept)[0], B["plant"])
    np.testing.assert_array_equal(cl.deflections(kept)[0], B["applied"])
    np.testing.assert_array_equal(cl.adaptive(kept)[0], B["controller"])
    assert cl.pre.size_out("aux") == (cl.aux.size, 1)
    assert cl.post.size_out("log") == (LOG.size, 1) and cl.post.size_out("xc_next") == (L.size, 1)


# =================================================================== bit-identity with the code before
REF = regression_script()
REF_RUNS = [pytest.param(name, path, marks=[needs_cc] if path == "fast" else [])
            for name, (_, paths) in REF.scenarios().items() for path in paths]


@pytest.mark.parametrize("name, backend", REF_RUNS)
def test_trajectories_equal_those_before_the_restructuring(model, build_dir, name, backend):
    """The runs of tests/regression/make_closed_loop_npz.py, made from main's code before the
    closed loop was rebuilt from named blocks (see the file's note). Measured: equal bit for bit
    on the machine that made them; the tolerance only allows for another CPU's libm."""
    ref = np.load(REF.OUT)
    sc, _ = REF.scenarios()[name]
    res = REF.run(model, sc, backend, build_dir)
    assert res.stopped == ""
    for k in ("x", "delta", "adaptive", "log"):
        want, got = ref[f"{name}_{backend}_{k}"], getattr(res, k)
        assert got.shape == want.shape, k
        np.testing.assert_allclose(got, want, rtol=1e-12, atol=1e-12, err_msg=f"{name} {backend} {k}")


# =================================================================== one loop, many runs
def test_run_time_fields_do_not_change_the_compiled_loop(model):
    """Two loops built from scenarios differing in every RUNTIME field are the same functions."""
    a = load_scenario(duration=1.0)
    b = a.with_(duration=3.0, yaw_rate=0.3, noise_q=0.01, seed=9, source="elsewhere")
    assert {k for k in RUNTIME if getattr(a, k) != getattr(b, k)} == set(RUNTIME)
    assert a.loop_shape() == b.loop_shape()
    la, lb = ClosedLoop(model, a), ClosedLoop(model, b)
    for fn in ("pre", "post", "h_p_fn"):
        assert getattr(la, fn).serialize() == getattr(lb, fn).serialize(), fn
    la.check_fits(b)


def test_a_loop_of_another_shape_is_refused_naming_the_field(model):
    sc = load_scenario(duration=0.01)
    cl = ClosedLoop(model, sc)
    with pytest.raises(ValueError, match=r"differs in \['controller', 'dt'\]"):
        simulate(model, sc.with_(controller="smc", dt=0.0005), SimOptions(backend="fast-vm"), closed_loop=cl)
    with pytest.raises(ValueError, match=r"differs in \['roll_kp'\]"):
        cl.check_fits(sc.with_(roll_kp=41.0))
    res = simulate(model, sc.with_(seed=4, noise_q=0.001, yaw_rate=0.2), SimOptions(backend="fast-vm"),
                   closed_loop=cl, runner=FastRunner(cl, chunk=10, compiled=False))
    assert res.stopped == "" and len(res.log) == 10
