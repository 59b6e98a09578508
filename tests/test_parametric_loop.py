"""The closed loop with free parameters p_free at the closed-loop level.

One compiled loop, built with ``free=(...)``, runs every p_free of a study; p_free is a
block of the closed-loop state (constant over a run). What is checked:

* at the nominal values the parametric loop gives the nominal loop's run: bit for bit
  when only the scale entries (disturbance amplitude, noise level) are free; with the
  vehicle entries free too, the plant state to ~1e-13 and the achieved forces to
  ~1e-13 of their scale, the deflections differing only along the allocation's null
  direction (see ``test_all_free_at_nominal``);
* one build serves many p_free (counted), and each p_free reaches the compiled code;
* the physics: a rudder limit below what the steady 20 deg/s turn needs (the trim says
  12 deg holds at most 18.4 deg/s) saturates the allocation where the nominal 25 deg
  holds the turn, and the rudders never pass the run-time bound; a larger sigma
  shortens the cavity, so the closed loop's transom clearance falls to the trim's value
  at that sigma, and at sigma = 0.034 the transom planes at 20 deg/s where the nominal
  vehicle does not; a heavier vehicle starts from its own (heavier) trim; a larger
  disturbance amplitude gives a proportionally larger sway error; noise level 0 is the
  noise-free run;
* bad p_free is refused with the entry named.
"""

from __future__ import annotations

import math
import shutil

import numpy as np
import pytest
from helpers import regression_script

from supercav_casadi.allocation.problem import AllocationProblem
from supercav_casadi.allocation.trim import TurnTrim
from supercav_casadi.layout import DEFLECTIONS, STATE
from supercav_casadi.model import VehicleModel
from supercav_casadi.simulation import closed_loop as closed_loop_mod
from supercav_casadi.simulation import runner as runner_mod
from supercav_casadi.simulation.closed_loop import LOG, ClosedLoop
from supercav_casadi.simulation.runner import FastRunner, SimOptions, simulate
from supercav_casadi.simulation.scenario import load_scenario
from supercav_casadi.free_params import params_with

pytestmark = pytest.mark.skipif(not (shutil.which("gcc") or shutil.which("cc")),
                                reason="the compiled fast path needs a C compiler (gcc or cc) on PATH")

DEG = math.pi / 180.0
STUDY = ("m0", "sigma", "C_x0", "delta_r_max", "dist_amplitude", "noise_q")
ALL = ("m0", "sigma", "C_x0", "delta_psi_max", "delta_theta_max", "delta_r_max", "delta_e_max",
       "dist_amplitude", "noise_q")
RUDDERS = [DEFLECTIONS.index("delta_r1"), DEFLECTIONS.index("delta_r2")]


REF = regression_script()


def _run(model, cl, fr, sc, p_free=None):
    res = simulate(model, sc, p_free=p_free, closed_loop=cl, runner=fr)
    assert res.summary.get("theta") is not None or not cl.free_layout.size
    return res


@pytest.fixture(scope="module")
def circle(model, build_dir):
    """The 20 deg/s circle, 3 s: the study's parametric loop (built once) and runs of it, cached."""
    sc = load_scenario(duration=3.0, yaw_rate=20 * DEG)
    cl = ClosedLoop(model, sc, free=STUDY)
    fr = FastRunner(cl, chunk=1000, build_dir=build_dir)
    cache = {}

    def run(**values):
        key = tuple(sorted(values.items()))
        if key not in cache:
            cache[key] = _run(model, cl, fr, sc, values)
        return cache[key]

    run.cl, run.sc = cl, sc
    return run


@pytest.fixture(scope="module")
def ref_runs(model, build_dir):
    """Nominal-loop runs of tests/regression/make_closed_loop_npz.py, made here (the same machine)."""
    cache = {}

    def get(name):
        if name not in cache:
            cache[name] = REF.run(model, REF.scenarios()[name][0], "fast", build_dir)
        return cache[name]

    return get


# =================================================================== nominal values: the nominal loop
@pytest.mark.parametrize("name", ["circle", "los"])
def test_scale_entries_at_nominal_give_the_nominal_run_bit_for_bit(model, build_dir, ref_runs, name):
    """Disturbance amplitude 1 and the scenario's noise level (standard-normal samples times the
    level: numpy's normal(0, s) is s * standard_normal bit for bit) change no number; nor do the
    design variables of the scenario's laws at the scenario's values, compiled (the same loop: no
    extra build; tests/test_design_vars.py checks every kind in the VM)."""
    from supercav_casadi.free_params import FREE_PARAMETERS

    sc = REF.scenarios()[name][0]
    reads = {"rbfnn": ("smc", "rbf")}[sc.controller]
    design = tuple(n for n, f in FREE_PARAMETERS.items() if (f.where == "controller" and f.target.split(".")[0]
                                                               in reads) or (f.where == "guidance" and name == "los"))
    cl = ClosedLoop(model, sc, free=("dist_amplitude", "noise_q", *design))
    res = _run(model, cl, FastRunner(cl, chunk=REF.CHUNK, build_dir=build_dir), sc)
    ref = ref_runs(name)
    for k in ("x", "delta", "adaptive", "log"):
        np.testing.assert_array_equal(getattr(res, k), getattr(ref, k), err_msg=k)
    theta = res.summary["theta"]
    assert {k: theta.pop(k) for k in ("dist_amplitude", "noise_q")} == {"dist_amplitude": 1.0, "noise_q": sc.noise_q}
    assert len(theta) == len(design) >= 17 and theta["smc_k_psi"] == sc.smc.k_psi


@pytest.mark.parametrize("allocator", ["c", "sqpmethod"])
@pytest.mark.parametrize("name", ["circle", "los"])
def test_all_free_at_nominal(model, build_dir, ref_runs, name, allocator):
    """Every free parameter, at its nominal value, against the nominal loop (300 steps), with
    each allocator (the C, default, takes the model entries as its run-time p_free; sqpmethod
    reads them from P).

    The vehicle entries enter the expressions as symbols instead of folded constants, so
    round-off differs (1e-17 at the first step). The allocation amplifies it along its null
    direction only: 6 deflections for 4 targets and the roll equality leave one direction
    that produces no force, fixed by the 1e-6 regularisation, hence ~1e-17/1e-6 = 1e-11 rad
    there (sqpmethod, measured: 4e-11 rad on the circle, 8e-11 on the LOS run, all of it
    along the null vector of the actuator Jacobian). The plant state and the forces do not
    see it: measured 1.5e-14 (circle) and 2e-13 (LOS) on the state, 3e-14 and 1e-13 of the
    allocation's force and moment scales on the achieved forces, 1.3e-14 and 1e-13 on the
    adaptive states. The C (converged to its KKT tolerance by exact active-set QPs) shows
    far less of that amplification, measured: 4e-15 rad (circle) and 1.2e-14 (LOS) on the
    deflections, 4e-15 and 2e-15 on the state, 2.5e-16 and 7e-17 on the forces, 2.2e-16 on
    the adaptive states; its tolerances below are about 100 times those (a p_free entry
    that reached the C's model wrongly moves the deflections by 1e-3 to 4e-2 rad:
    tests/test_alloc_theta.py)."""
    tol = {"c": dict(x=1e-13, delta=1e-12, forces=1e-14, adaptive=1e-14),
           "sqpmethod": dict(x=1e-12, delta=1e-9, forces=1e-12, adaptive=1e-12)}[allocator]
    sc = REF.scenarios()[name][0]
    cl = ClosedLoop(model, sc, free=ALL, allocator=None if allocator == "c" else allocator)
    assert cl.allocator == allocator
    res = _run(model, cl, FastRunner(cl, chunk=REF.CHUNK, build_dir=build_dir), sc)
    if allocator == "c":
        ref = ref_runs(name)  # the regression's nominal loop allocates with the C
    else:
        cln = ClosedLoop(model, sc, allocator="sqpmethod")
        ref = simulate(model, sc, closed_loop=cln, runner=FastRunner(cln, chunk=REF.CHUNK, build_dir=build_dir))
    assert res.stopped == ref.stopped == "" and res.x.shape == ref.x.shape
    scale = np.maximum(np.abs(ref.x).max(axis=0), 1.0)
    achieved = LOG.span("achieved")  # (F_h, M_h, F_L, M_L) over the allocation's scales (2698 N, 4857 N m)
    scales = AllocationProblem(model).scales
    assert np.max(np.abs(res.x - ref.x) / scale) <= tol["x"]
    assert np.max(np.abs(res.delta - ref.delta)) <= tol["delta"]
    assert np.max(np.abs(res.log[:, achieved] - ref.log[:, achieved]) / scales) <= tol["forces"]
    assert np.max(np.abs(res.adaptive - ref.adaptive) / np.maximum(np.abs(ref.adaptive).max(axis=0), 1.0)) <= tol["adaptive"]


def test_free_parameters_leave_the_delay_buffer_unchanged(model):
    """tau = L_b/V depends on none of p_free (sigma moves the cavity, not the transom's distance)."""
    sc = load_scenario(duration=0.01)
    a, b = ClosedLoop(model, sc), ClosedLoop(model, sc, free=ALL)
    assert a.K == b.K and a.n_tau == b.n_tau
    assert b.layout.size == a.layout.size + 2 * len(ALL)  # the plant's p_free and the controller's
    assert b.kept.size == a.kept.size  # p_free is not a kept row


# =================================================================== one build, many p_free
def test_one_build_runs_many_theta_without_recompiling(model, build_dir, monkeypatch):
    counts = {"step_function": 0, "FastRunner": 0}
    step_function, runner_init = ClosedLoop.step_function, FastRunner.__init__

    def counted_step(self, *a, **k):
        counts["step_function"] += 1
        return step_function(self, *a, **k)

    def counted_init(self, *a, **k):
        counts["FastRunner"] += 1
        runner_init(self, *a, **k)

    monkeypatch.setattr(closed_loop_mod.ClosedLoop, "step_function", counted_step)
    monkeypatch.setattr(runner_mod.FastRunner, "__init__", counted_init)
    sc = load_scenario(duration=0.3, yaw_rate=20 * DEG)
    cl = ClosedLoop(model, sc, free=STUDY)
    fr = FastRunner(cl, chunk=300, build_dir=build_dir)
    lib = fr.library
    p_free_list = [cl.p_free_for(), cl.p_free_for({"m0": 25.0, "delta_r_max": 20 * DEG}),
              cl.p_free_for({"sigma": 0.032, "C_x0": 0.85})]
    runs = [simulate(model, sc, p_free=th, closed_loop=cl, runner=fr) for th in p_free_list]
    assert counts == {"step_function": 1, "FastRunner": 1} and fr.library == lib
    for th, r in zip(p_free_list, runs):
        assert r.stopped == "" and list(r.summary["theta"].values()) == list(th)
    # each p_free reached the compiled code: three different trajectories
    assert not np.array_equal(runs[0].x, runs[1].x) and not np.array_equal(runs[0].x, runs[2].x)
    assert not np.array_equal(runs[1].x, runs[2].x)


# =================================================================== physics
def test_smaller_rudder_limit_saturates_where_the_nominal_holds_the_turn(circle):
    cl, trim = circle.cl, circle.cl.trim
    # the steady envelope (trim at p_free): 25 deg (nominal) holds 35.1 deg/s, 15 deg 22.7, 12 deg 18.4
    max_at = {r: math.degrees(trim.solve_max(p_free=cl.p_free_for({"delta_r_max": r * DEG})).yaw_rate)
              for r in (25, 15, 12)}
    assert max_at[25] > max_at[15] > 20.0 > max_at[12]
    nominal, r15, r12 = circle(), circle(delta_r_max=15 * DEG), circle(delta_r_max=12 * DEG)
    last = slice(-1000, None)  # the last second
    for res in (nominal, r15):  # the limit allows the steady turn: held, no failure once in it
        q = np.degrees(res.x[last, STATE.index("q")])
        assert np.max(np.abs(q - 20.0)) < 0.05
        assert not res.diagnostics.failed[last].any()
    assert nominal.summary["allocation_failures"] == 0
    # 12 deg cannot hold 20 deg/s: the allocation saturates (its best fit misses the target) in
    # most steps of the last second, the rudders sit at their run-time bound and never pass it
    assert r12.diagnostics.saturated[last].mean() > 0.5
    rud = np.abs(r12.delta[:, RUDDERS])
    assert rud.max() <= 12 * DEG + 1e-12
    assert np.mean(np.any(rud[last] > 12 * DEG - 1e-6, axis=1)) > 0.5
    assert np.abs(nominal.delta[:, RUDDERS]).max() > 12 * DEG  # the nominal turn uses more than 12 deg


def test_larger_sigma_lowers_the_transom_clearance_as_the_trim_says(circle):
    """sigma 0.030 -> 0.033 shortens the cavity (L_c 2.21 -> 1.98 m for L_b = 1.8 m): the steady
    clearance at 20 deg/s falls from 27.3 mm to 4.4 mm (trim); the closed loop settles on it."""
    cl = circle.cl
    ends = {}
    for s in (0.030, 0.033):
        th = cl.p_free_for({"sigma": s})
        want = cl.trim.solve(20 * DEG, p_free=th).transom_clearance
        res = circle(sigma=s)
        assert res.stopped == "" and res.summary["planing_time_fraction"] == 0.0
        ends[s] = res.series("transom_clearance")[-1]
        assert ends[s] == pytest.approx(want, abs=2e-4)
    assert ends[0.030] - ends[0.033] == pytest.approx(0.0229, abs=1e-3)


def test_larger_sigma_planes_at_a_yaw_rate_the_nominal_does_not(circle):
    cl = circle.cl
    th = cl.p_free_for({"sigma": 0.034})
    # the steady prediction: planing onset at 0.10 m/s of sway instead of 1.46 m/s,
    # and no trim at 20 deg/s without touching the wall
    assert cl.model.planing_onset_sway(p_free=th) < 0.1 < 1.4 < cl.model.planing_onset_sway(p_free=cl.p_free_for())
    assert not cl.trim.solve(20 * DEG, p_free=th).feasible
    assert circle().summary["planing_time_fraction"] == 0.0
    res = circle(sigma=0.034)
    assert res.summary["planing_time_fraction"] > 0.1
    assert np.min(res.series("transom_clearance")) < 0.0


def test_heavier_vehicle_starts_from_its_own_trim(model, circle):
    """m0 + 10 %: the initial deflections are the straight trim of the heavier vehicle (rebuilt
    model), the pitch-plane deflections that carry the weight 10 % larger (linear to 0.2 %)."""
    cl = circle.cl
    m0 = 1.1 * model.params.m0
    d_nom = cl.layout.split(cl.initial_state())["applied"]
    d_hvy = cl.layout.split(cl.initial_state(p_free={"m0": m0}))["applied"]
    want = TurnTrim(VehicleModel.build(params_with(model.params, m0=m0))).solve(0.0).delta
    np.testing.assert_allclose(d_hvy, want, rtol=0, atol=1e-9)
    pitch = [DEFLECTIONS.index(n) for n in ("delta_theta", "delta_e3", "delta_e4")]
    np.testing.assert_allclose(d_hvy[pitch] / d_nom[pitch], 1.1, rtol=2e-3)


def test_larger_disturbance_amplitude_larger_deviation(model, build_dir):
    sc = load_scenario(duration=3.0, yaw_rate=20 * DEG, disturbance="paper")
    cl = ClosedLoop(model, sc, free=("dist_amplitude",))
    fr = FastRunner(cl, chunk=1000, build_dir=build_dir)
    runs = {a: simulate(model, sc, p_free=[a], closed_loop=cl, runner=fr) for a in (1.0, 2.0, 4.0)}
    for a in (2.0, 4.0):  # the true disturbance is scaled exactly (a power of two)
        for k in ("D_w", "D_q"):
            np.testing.assert_array_equal(runs[a].series(k), a * runs[1.0].series(k))
    after = slice(500, None)  # past the turn entry
    e_w = {a: np.max(np.abs(r.series("e_w")[after])) for a, r in runs.items()}
    assert e_w[1.0] < e_w[2.0] < e_w[4.0]
    # the disturbance dominates the error: doubling it doubles the sway error (superposition)
    assert e_w[4.0] / e_w[2.0] == pytest.approx(2.0, rel=0.15)
    assert all(r.summary["allocation_failures"] == 0 for r in runs.values())


def test_noise_level_is_a_run_time_input(model, build_dir):
    """p_free's noise level 0 is the noise-free run, and any level is the nominal loop's run
    with that noise level in the scenario: bit for bit."""
    sc = load_scenario(duration=0.3, yaw_rate=20 * DEG, noise_q=0.25 * DEG, seed=3)
    cl = ClosedLoop(model, sc, free=("noise_q",))
    fr = FastRunner(cl, chunk=300, build_dir=build_dir)
    nom = ClosedLoop(model, sc)
    fn = FastRunner(nom, chunk=300, build_dir=build_dir)
    for level in (0.0, 0.25 * DEG, 1.0 * DEG):
        a = simulate(model, sc, p_free={"noise_q": level}, closed_loop=cl, runner=fr)
        b = simulate(model, sc.with_(noise_q=level), closed_loop=nom, runner=fn)
        np.testing.assert_array_equal(a.x, b.x)
        np.testing.assert_array_equal(a.log, b.log)
        assert a.summary["noise_q_deg_s"] == pytest.approx(math.degrees(level))
    quiet = simulate(model, sc.with_(noise_q=0.0, seed=0), closed_loop=nom, runner=fn)
    np.testing.assert_array_equal(simulate(model, sc, p_free=[0.0], closed_loop=cl, runner=fr).x, quiet.x)


# =================================================================== bad input
def test_bad_theta_is_refused_naming_the_entry(model):
    sc = load_scenario(duration=0.01)
    nominal = ClosedLoop(model, sc)
    with pytest.raises(ValueError, match="no free parameters"):
        nominal.p_free_for([0.03])
    with pytest.raises(ValueError, match="no free parameters"):
        simulate(model, sc, SimOptions(backend="fast-vm"), p_free={"sigma": 0.03}, closed_loop=nominal)
    cl = ClosedLoop(model, sc, free=("sigma", "delta_r_max"))
    with pytest.raises(ValueError, match="'m0' is not a free parameter"):
        cl.p_free_for({"m0": 20.0})
    with pytest.raises(ValueError, match="p_free has 1 entries"):
        cl.p_free_for([0.03])
    with pytest.raises(ValueError, match=r"p_free\[delta_r_max\]"):
        cl.p_free_for({"delta_r_max": 2.0})
    with pytest.raises(ValueError, match="sigma.*not supercavitating"):
        cl.p_free_for({"sigma": 0.04})
    with pytest.raises(ValueError, match="backend='ipopt' does not take free parameters"):
        simulate(model, sc, SimOptions(backend="ipopt"), p_free={"sigma": 0.031}, closed_loop=cl)


def test_simulate_builds_a_parametric_loop_from_free_or_from_the_model(model):
    sc = load_scenario(duration=0.01)
    a = simulate(model, sc, SimOptions(backend="fast-vm"), free=("sigma",), p_free={"sigma": 0.031})
    b = simulate(VehicleModel.build(model.params, free=("sigma",)), sc, SimOptions(backend="fast-vm"),
                 p_free=[0.031])
    assert a.summary["theta"] == b.summary["theta"] == {"sigma": 0.031}
    np.testing.assert_array_equal(a.x, b.x)
    c = simulate(model, sc, SimOptions(backend="fast-vm"))  # another sigma, another run
    assert not np.array_equal(a.log, c.log) and "theta" not in c.summary
