"""The closed loop's pieces (``supercav_casadi.simulation.closed_loop``), paper Sections 3-4.

What is checked, against the paper (Yang, Lu & Xu 2023) or against exact references built here:

* the delay buffer of cavity records returns the exact pose of t - tau (the cavity memory effect
  of eqs. 8-12), and the delay-buffer class against hand-computed interpolation;
* the disturbances of Section 4.2 as expressions, from one registry for the scenario and the loop;
* the closed-loop state, aux and log as composites of named blocks;
* one compiled loop serves every scenario of its loop shape, and refuses others.

The runs' physics are in test_run_physics.py, the back-ends' agreement in test_backends_agree.py.
"""

from __future__ import annotations

import math
from pathlib import Path

import casadi as ca
import numpy as np
import pytest
from sim_helpers import DEG, I

from supercav_casadi.allocation.trim import TurnTrim
from supercav_casadi.layout import MEMORY, STATE, Layout
from supercav_casadi.simulation import scenario as scenario_mod
from supercav_casadi.simulation.closed_loop import LOG, ClosedLoop, disturbance_expr
from supercav_casadi.simulation.delay_buffer import DelayBuffer
from supercav_casadi.simulation.disturbances import DISTURBANCES, REGISTRY
from supercav_casadi.simulation.runner import FastRunner, SimOptions, simulate
from supercav_casadi.simulation.scenario import RUNTIME, Scenario, load_scenario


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


# =================================================================== the disturbances (Section 4.2)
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


# =================================================================== the closed loop's composites
def test_log_layout_is_consistent():
    assert len(set(LOG.names)) == LOG.size
    for k in ("D_q_hat", "D_w_hat", "D_q", "D_w", "planing_force", "h_p", "alloc_ok", "alloc_residual"):
        assert k in LOG.names
    assert LOG.names[LOG.span("alloc")] == ("alloc_stationarity", "alloc_residual", "alloc_ok")
    assert LOG.units[LOG.index("D_q")] == "rad/s^2" and LOG.units[LOG.index("mass")] == "kg"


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
