"""The disturbance estimators on the Section 4.3 path, and the collapse diagnostic.

* the paper's network (``rbfnn``) collapses on the seed-0 Monte Carlo run, the
  estimator of ``control/robust_rbf.py`` (``rbfnn_robust``) never does, also with a
  gyro twice as noisy (0.5 deg/s) and on other seeds;
* unit properties of the new estimator: D-hat is a convex combination of the
  weights, the consensus leakage leaves D-hat unchanged at a fixed input, the
  projection bounds the weights, the estimate converges to a constant disturbance;
* the detector counts a fast drop once, and neither a slow decay, nor a drop of
  the true disturbance, nor a small estimate;
* the new controller runs the same on the Ipopt, the compiled and the parametric loop.

The first collapse of the paper's network on the seed-0 run comes at 1.08 s
(measured with this detector, docs/control.md); 5.5 s of the path (the first line,
the entry into the first arc at ~4.2 s and the collapse at 5.03 s that sends q to
33 deg/s) is enough to see several.
"""

from __future__ import annotations

import math
import shutil

import casadi as ca
import numpy as np
import pytest

from supercav_casadi.control.robust_rbf import NormalizedRBF, RobustRBFEstimator, RobustRBFGains, project
from supercav_casadi.control.gains import RBFGains, SMCGains
from supercav_casadi.guidance.path import PlanarPath
from supercav_casadi.simulation.closed_loop import ClosedLoop
from supercav_casadi.simulation.estimator_health import (collapse_times, estimator_collapses, health_totals,
                                                         yaw_rate_overshoot)
from supercav_casadi.simulation.runner import SimOptions, simulate
from supercav_casadi.simulation.scenario import load_scenario
from supercav_casadi.studies import presets

needs_cc = pytest.mark.skipif(shutil.which("gcc") is None and shutil.which("cc") is None,
                              reason="the compiled fast path needs a C compiler")
SHORT_S = 5.5


@pytest.fixture(scope="module")
def path_run(model, build_dir):
    """``path_run(controller, seed=0, noise_deg_s=0.25)``: the Section 4.3 run, first SHORT_S s, cached."""
    cache, loops = {}, {}

    def run(controller, seed=0, noise_deg_s=0.25):
        key = (controller, seed, noise_deg_s)
        if key not in cache:
            sc = presets.montecarlo_scenario(load_scenario(), model.params.V, noise_deg_s=noise_deg_s,
                                             duration=SHORT_S, controller=controller).with_(seed=seed)
            if controller not in loops:
                loops[controller] = ClosedLoop(model, sc)
            cache[key] = simulate(model, sc, SimOptions(build_dir=build_dir), closed_loop=loops[controller])
        return cache[key]

    return run


# =================================================================== the path runs
@needs_cc
def test_paper_network_collapses_on_the_seed0_path_run(path_run):
    s = path_run("rbfnn").summary
    assert s["estimator_collapses"] >= 5       # measured 9 in 5.5 s (29 over the whole path)
    assert s["first_collapse_s"] == pytest.approx(1.08, abs=0.05)


@needs_cc
@pytest.mark.parametrize("seed,noise", [(0, 0.25), (0, 0.5), (1, 0.5), (2, 0.5)])
def test_new_estimator_does_not_collapse(path_run, seed, noise):
    res = path_run("rbfnn_robust", seed=seed, noise_deg_s=noise)
    s = res.summary
    assert s["estimator_collapses"] == 0 and s["first_collapse_s"] is None
    # and it estimates: after 2 s on the first line D_q-hat is within 5 % of the true D_q
    k = res.t[: len(res.log)] >= 2.0
    err = np.abs(res.series("D_q_hat")[k] - res.series("D_q")[k])
    assert err.max() < 0.05 * np.abs(res.series("D_q")[k]).max()


@needs_cc
def test_new_estimator_removes_the_yaw_rate_spike_of_the_first_arc(path_run):
    """Paper's network: q overshoots the first arc's entry by ~9 deg/s (~12 without the
    curvature preview) when D_q-hat collapses; the new estimator only follows the guidance's own entry transient."""
    old, new = path_run("rbfnn").summary, path_run("rbfnn_robust").summary
    assert new["yaw_rate_overshoot_arc1_deg_s"] < old["yaw_rate_overshoot_arc1_deg_s"] - 2.0
    assert old["yaw_rate_overshoot_arc1_deg_s"] > 8.0     # measured 9.0 deg/s at 5.1 s (preview 10 m; 11.9 without)
    assert new["yaw_rate_overshoot_arc2_deg_s"] is None   # not reached in 5.5 s


@needs_cc
def test_new_controller_on_the_ipopt_and_parametric_loops(model, path_run):
    """The Ipopt reference path and the parametric loop (fast-vm, p_free at nominal) give
    the compiled run's first 200 steps (allocator tolerances; the same expressions)."""
    ref = path_run("rbfnn_robust")
    sc = presets.montecarlo_scenario(load_scenario(), model.params.V, duration=0.2,
                                     controller="rbfnn_robust").with_(seed=0)
    ri = simulate(model, sc, SimOptions(backend="ipopt"))
    n = len(ri.x)
    assert np.abs(ri.x - ref.x[:n]).max() < 1e-6
    assert np.abs(ri.adaptive - ref.adaptive[:n]).max() < 1e-5
    rp = simulate(model, sc, SimOptions(backend="fast-vm"), free=("dist_amplitude",))
    np.testing.assert_allclose(rp.x, ref.x[:n], rtol=0, atol=1e-9)
    np.testing.assert_allclose(rp.adaptive, ref.adaptive[:n], rtol=0, atol=1e-9)


# =================================================================== the estimator's properties
def _fn(net, gains):
    x = ca.SX.sym("x", net.dim)
    return ca.Function("zeta", [x], [net.zeta(net.scaled(ca.vertsplit(x), gains))])


def test_normalized_basis_sums_to_one_and_clips_the_input():
    g = RobustRBFGains()
    net = NormalizedRBF(g.centers, g.width, 2)
    assert net.n == 25
    f = _fn(net, [g.e_q_scale, g.e_q_dot_scale])
    for x in ([0.0, 0.0], [0.03, -0.4], [5.0, -80.0], [-1e3, 1e3]):
        z = np.array(f(x)).ravel()
        assert z.sum() == pytest.approx(1.0, abs=1e-14) and z.min() > 0
    # far outside the operating range the input is clipped to the corner: same basis as at the corner
    np.testing.assert_allclose(np.array(f([5.0, -80.0])), np.array(f([g.e_q_scale, -g.e_q_dot_scale])), atol=1e-15)
    # at the corner the corner's own field dominates (exp(-0.5*4)... of its neighbours)
    z = np.array(f([g.e_q_scale, -g.e_q_dot_scale])).ravel()
    assert np.argmax(z) == list(map(tuple, net.grid)).index((1.0, -1.0))


def test_estimate_is_a_convex_combination_of_the_weights():
    """D-hat = W^T zeta-bar lies between the smallest and largest weight for any input:
    moving the input cannot take it to zero while the weights hold the disturbance."""
    g = RobustRBFGains()
    net = NormalizedRBF(g.centers, g.width, 2)
    f = _fn(net, [g.e_q_scale, g.e_q_dot_scale])
    rng = np.random.default_rng(1)
    W = 3.0 + 0.5 * rng.standard_normal(net.n)
    for _ in range(200):
        x = rng.normal(0.0, [0.3, 3.0])
        D = float(W @ np.array(f(x)).ravel())
        assert W.min() - 1e-12 <= D <= W.max() + 1e-12


def _estimator():
    return RobustRBFEstimator(RobustRBFGains())


def test_adaptation_gains_make_the_estimate_as_fast_as_its_surface():
    """gamma of [rbf_robust] from the error dynamics s^2 + k s + g, g = |zeta-bar(0)|^2 / gamma:
    g = k^2 (k = k_psi, k_w = 10 1/s; damping 1/2) within 0.5 %, for the grid of the scenario file.
    A change of centres or width must re-derive gamma (RobustRBFGains docstring)."""
    est, smc = RobustRBFEstimator(load_scenario().rbf_robust), load_scenario().smc
    zq, zw = (np.array(ca.evalf(b)).ravel() for b in est.basis(0.0, 0.0, 0.0))
    assert float(zq @ zq) == pytest.approx(0.08255, rel=1e-3) and float(zw @ zw) == pytest.approx(0.2873, rel=1e-3)
    assert float(zq @ zq) / est.g.gamma_q == pytest.approx(smc.k_psi**2, rel=5e-3)
    assert float(zw @ zw) / est.g.gamma_w == pytest.approx(smc.k_w**2, rel=5e-3)
    # the paper's D_q network at the same point: g = 1.2707 / 0.04 = 31.8 (slower, error k omega / g = 9 %)
    rb = RBFGains()
    c = np.asarray(rb.centers)
    assert float(np.sum(np.exp(-2 * c**2 / (2 * rb.width**2)) ** 2)) / rb.gamma_q == pytest.approx(31.77, abs=0.01)


def test_leakage_does_not_change_the_estimate_at_a_fixed_input():
    """sum_j zeta-bar_j sigma (W_j - D-hat) = 0: at a fixed input dD-hat/dt = S |zeta-bar|^2 / gamma."""
    c = _estimator()
    W, z, S = ca.SX.sym("W", c.nq), ca.SX.sym("z", c.nq), ca.SX.sym("S")
    Wdot, D = c.weight_rates(W, z, S, c.g.gamma_q, c.g.weight_bound_q)
    f = ca.Function("f", [W, z, S], [ca.dot(z, Wdot), D])
    rng = np.random.default_rng(2)
    zb = rng.random(c.nq)
    zb /= zb.sum()
    Wv = rng.normal(2.0, 1.0, c.nq)
    for Sv in (0.0, 0.05, -0.3):
        dD, _ = f(Wv, zb, Sv)
        assert float(dD) == pytest.approx(Sv * float(zb @ zb) / c.g.gamma_q, abs=1e-12)


def test_weights_stay_bounded_under_a_constant_input():
    """A surface that never goes to zero (a disturbance the actuators cannot reject) drives
    eq. (46) without bound; the projection holds every weight within one Euler step of W_max."""
    c = _estimator()
    W, z, S = ca.SX.sym("W", c.nq), ca.SX.sym("z", c.nq), ca.SX.sym("S")
    f = ca.Function("f", [W, z, S], [c.weight_rates(W, z, S, c.g.gamma_q, c.g.weight_bound_q)[0]])
    zq, _ = c.basis(0.02, 0.1, 0.0)
    zq = np.array(ca.evalf(zq)).ravel()
    Wv, dt = np.zeros(c.nq), 1e-3
    for _ in range(20000):  # 20 s at S = 0.5 rad/s: unbounded, W would reach ~ 0.5 * 20 / gamma_q >> the bound
        Wv = Wv + dt * np.array(f(Wv, zq, 0.5)).ravel()
    step = dt * 0.5 / c.g.gamma_q
    assert np.abs(Wv).max() <= c.g.weight_bound_q + step
    assert np.abs(Wv).max() >= c.g.weight_bound_q  # it did reach the bound
    assert np.all(np.isfinite(Wv))


def test_estimate_converges_to_a_constant_disturbance():
    """Scalar error dynamics of the yaw law, ``S-dot = -k S + D - D-hat`` (k = 10 1/s, cos p_free = 1),
    with the network at a fixed operating point: D-hat -> D = 3 rad/s^2."""
    c = _estimator()
    W, z, S = ca.SX.sym("W", c.nq), ca.SX.sym("z", c.nq), ca.SX.sym("S")
    Wdot, D = c.weight_rates(W, z, S, c.g.gamma_q, c.g.weight_bound_q)
    f = ca.Function("f", [W, z, S], [Wdot, D])
    zq = np.array(ca.evalf(c.basis(0.01, -0.05, 0.0)[0])).ravel()
    Wv, Sv, dt, D_true = np.zeros(c.nq), 0.0, 1e-3, 3.0
    for _ in range(10000):
        Wd, Dh = f(Wv, zq, Sv)
        Sv += dt * (-10.0 * Sv + D_true - float(Dh))
        Wv = Wv + dt * np.array(Wd).ravel()
    assert float(f(Wv, zq, Sv)[1]) == pytest.approx(D_true, abs=1e-3)
    assert abs(Sv) < 1e-3


def test_adaptation_gate_is_one_inside_the_operating_range_and_closes_outside():
    """A saturated spin-up (e_q of tens of deg/s, metres per second of sway) is kept out of
    the weights: the gate is exp(-excess^2 / 2b^2) of the scaled input beyond the centres' hull."""
    c = _estimator()
    g = c.g
    gq = lambda e, ed: float(ca.evalf(c.gates(e, ed, 0.0)[0]))  # noqa: E731
    assert gq(0.0, 0.0) == 1.0 and gq(g.e_q_scale, -g.e_q_dot_scale) == 1.0
    assert gq(2 * g.e_q_scale, 0.0) == pytest.approx(math.exp(-1.0 / (2 * g.width**2)), rel=1e-12)
    assert gq(math.radians(16.0), 5.0) < 1e-10   # the 34 deg/s spin-up of Section 4.2
    gw = float(ca.evalf(c.gates(0.0, 0.0, 2.0)[1]))
    assert gw < 1e-100
    # a closed gate stops eq. (46) but not the leakage, which leaves D-hat unchanged
    W, z, S = ca.SX.sym("W", c.nq), ca.SX.sym("z", c.nq), ca.SX.sym("S")
    Wdot, _ = c.weight_rates(W, z, S, g.gamma_q, g.weight_bound_q, gate=0.0)
    f = ca.Function("f", [W, z, S], [ca.dot(z, Wdot)])
    zb = np.full(c.nq, 1.0 / c.nq)
    assert float(f(np.linspace(1, 3, c.nq), zb, 0.7)) == pytest.approx(0.0, abs=1e-12)


def test_projection_drops_only_the_outward_rate():
    W = ca.DM([20.0, 20.0, -20.0, 5.0])
    Wd = ca.DM([1.0, -1.0, -1.0, 1.0])
    np.testing.assert_array_equal(np.array(ca.evalf(project(W, Wd, 20.0))).ravel(), [0.0, -1.0, 0.0, 1.0])


# =================================================================== the detector
T = np.arange(0, 2.0, 0.001)


def test_detector_counts_a_fast_drop_once():
    d_true = np.full_like(T, 3.0)
    d_hat = np.where((T >= 1.0) & (T < 1.3), 0.2, 3.0)   # lost within 1 ms, held at 0.2 for 0.3 s
    assert estimator_collapses(T, d_hat, d_true) == 1
    assert collapse_times(T, d_hat, d_true)[0] == pytest.approx(1.0, abs=0.002)


def test_detector_ignores_a_slow_decay_a_true_drop_and_a_small_estimate():
    slow = 3.0 * np.exp(-T / 0.2)            # halves in 0.14 s, never within 20 ms
    assert estimator_collapses(T, slow, np.full_like(T, 3.0)) == 0
    step = np.where(T < 1.0, 3.0, 0.0)       # the disturbance itself switched off
    assert estimator_collapses(T, step, step) == 0
    small = np.where(T < 1.0, 0.1, 0.0)      # below the floor (0.2, and 20 % of max |D| = 0.6)
    assert estimator_collapses(T, small, np.full_like(T, 3.0)) == 0


def test_detector_ignores_an_estimate_settling_to_a_zero_true_disturbance():
    """A D-hat_w transient of 1 m/s^2 that falls to 0 within 1 ms while the true D_w is 0
    (the robustness study's "collapses" before the floor applied to the truth too), and a
    true D of 0.15 (below the floor 0.2) that D-hat overshot: corrections, not losses."""
    d_hat = np.where((T >= 0.4) & (T < 1.0), 1.0, 0.0)
    assert estimator_collapses(T, d_hat, np.zeros_like(T)) == 0
    assert estimator_collapses(T, d_hat, np.full_like(T, 0.15)) == 0
    # the same drop while a true D of 0.25 (above the floor, and 20 % of its own max) is there counts
    assert estimator_collapses(T, d_hat, np.full_like(T, 0.25)) == 1


def test_detector_counts_a_flickering_loss_once_and_separate_losses_separately():
    rng = np.random.default_rng(0)
    d_hat = np.full_like(T, 3.0)
    lost = (T >= 0.5) & (T < 0.8)
    d_hat[lost] = np.where(rng.random(lost.sum()) < 0.2, 1.0, 0.0)  # flickers below half while lost
    d_hat[(T >= 1.4) & (T < 1.6)] = 0.0
    assert estimator_collapses(T, d_hat, np.full_like(T, 3.0)) == 2


def test_yaw_rate_overshoot_per_arc_and_circle():
    V = 100.0
    path = PlanarPath.from_spec((0, 0), 0.0, [{"type": "line", "length": 100}, {"type": "arc", "radius": 250,
                                                                              "angle_deg": 90},
                                              {"type": "line", "length": 100}, {"type": "arc", "radius": 500,
                                                                              "angle_deg": -90}])
    t = np.arange(0, 4.0, 0.001)
    seg = np.minimum(np.floor(t), 3)
    need = {1: V / 250, 3: -V / 500}
    rd = np.array([need.get(int(s), 0.0) for s in seg])
    q = rd.copy()
    q[(t > 1.2) & (t < 1.21)] += math.radians(3.0)
    q[(t > 3.5) & (t < 3.51)] -= math.radians(1.0)   # overshoot of a turn to negative rates
    ov = yaw_rate_overshoot(t, q, seg, rd, path=path, speed=V)
    np.testing.assert_allclose(ov, [3.0, 1.0], atol=1e-9)
    # a circle: after the transient only
    qc = np.full_like(t, math.radians(20.0))
    qc[t < 1.0] = math.radians(30.0)
    qc[t > 3.2] = math.radians(21.0)
    assert yaw_rate_overshoot(t, qc, 0 * t, qc, yaw_rate=math.radians(20.0)) == [pytest.approx(1.0)]


def test_health_totals_sum_and_max():
    rows = [{"estimator_collapses": 0, "max_yaw_rate_overshoot_deg_s": 4.0},
            {"estimator_collapses": 5, "max_yaw_rate_overshoot_deg_s": 12.0},
            {"estimator_collapses": 2, "max_yaw_rate_overshoot_deg_s": None}, {"run": 3}]
    assert health_totals(rows) == {"estimator_collapses": 7, "max_estimator_collapses": 5,
                                   "runs_with_collapses": 2, "max_yaw_rate_overshoot_deg_s": 12.0}


# =================================================================== the scenario table
def test_scenario_table_defaults_and_unknown_key(tmp_path):
    assert load_scenario().rbf_robust == RobustRBFGains()   # paper.toml writes the dataclass defaults
    bad = tmp_path / "s.toml"
    bad.write_text("[rbf_robust]\nleek = 1.0\n")
    with pytest.raises(ValueError, match=r"\[rbf_robust\] leek: unknown key"):
        load_scenario(bad)
    bad.write_text("[rbf_robust]\nleak = -1.0\n")
    with pytest.raises(ValueError, match=r"\[rbf_robust\] leak: must be > 0"):
        load_scenario(bad)


def test_cli_controller_choices_are_the_controllers():
    from supercav_casadi.control.laws import CONTROLLERS

    assert set(presets.CONTROLLERS) == set(CONTROLLERS)
    assert presets.PATH_CONTROLLER in CONTROLLERS and presets.PAPER_CONTROLLER == "rbfnn"


def test_the_study_scenarios_fly_the_controller_asked_for(model):
    from supercav_casadi.studies import robustness as rb

    base = load_scenario()
    assert presets.montecarlo_scenario(base, model.params.V).controller == "rbfnn_robust"
    assert presets.montecarlo_scenario(base, model.params.V, controller="rbfnn").controller == "rbfnn"
    for maneuver, y in (("path", None), ("circle", 20.0), ("disturbed-circle", 30.0)):
        assert rb.robustness_scenario(model, base, maneuver, y, 1.0).controller == "rbfnn_robust"
        assert rb.robustness_scenario(model, base, maneuver, y, 1.0, controller="rbfnn").controller == "rbfnn"


# =================================================================== one law, two estimators
def test_one_rbfnn_law_with_two_estimators_and_no_import_circle():
    """Both RBFNN kinds are the same controller class around their estimator, and the robust
    estimator's module imports nothing of the laws (a fresh interpreter: no import circle)."""
    import subprocess
    import sys

    from supercav_casadi.control.laws import PaperRBFEstimator, RBFNNController, make_controller

    c = {k: make_controller(k, SMCGains(), RBFGains(), None) for k in ("rbfnn", "rbfnn_robust")}
    assert all(type(v) is RBFNNController for v in c.values())
    assert isinstance(c["rbfnn"].est, PaperRBFEstimator) and isinstance(c["rbfnn_robust"].est, RobustRBFEstimator)
    assert [v.kind for v in c.values()] == ["rbfnn", "rbfnn_robust"]
    # the paper's layout: 7 + 7 weights, the robust one's 25 + 5, then the same four states
    assert c["rbfnn"].state_layout.size == 18 and c["rbfnn_robust"].state_layout.size == 34
    assert c["rbfnn"].state_layout.names[-4:] == c["rbfnn_robust"].state_layout.names[-4:] == (
        "eps_psi_hat", "eps_w_hat", "tau_hat", "e_q_filt")
    code = ("import sys, supercav_casadi.control.robust_rbf; "
            "print('supercav_casadi.control.laws' in sys.modules)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip() == "False"
