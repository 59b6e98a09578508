"""Robustness studies: model mismatch, the uncertainty file, the sampler,
the statistics, and a small study that is reproducible, resumable and reads back exactly.

Hand values:

* Wilson 95 % interval of 8/10: (0.4902, 0.9433); of 0/10: (0, z^2/(n + z^2)) = (0, 0.2775).
* Clopper-Pearson 95 % of 8/10: (0.4439, 0.9748); of 0/10 the upper bound solves
  (1 - U)^10 = 0.025, U = 1 - 0.025^(1/10) = 0.30850; of 10/10 the lower is 0.025^(1/10).
* Spearman of x = 1..5, y = (2, 1, 4, 3, 5): d = (-1, 1, -1, 1, 0), 1 - 6*4/(5*24) = 0.8;
  with ties, x = 1..4, y = (1, 2, 2, 3): ranks (1, 2.5, 2.5, 4), rho = 4.5/sqrt(5*4.5) = 3/sqrt(10).
* Model mismatch, plant 10 % heavier on the 20 deg/s circle: the controller's sway law
  (eq. 31/52) computes F_h = -m_c (u q) - ... - m_c D_w-hat with its nominal mass m_c while the
  plant needs -m_t (u q): in the steady turn the estimate must absorb
  D_w-hat = (m_t - m_c) u q / m_c (2.65 m/s^2 at u q = 26.2 m/s^2), and the force the plant
  receives is the one the controller that knows the vehicle commands.
"""

from __future__ import annotations

import json
import math
import os
import shutil
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

from supercav_casadi.layout import STATE
from supercav_casadi.simulation.closed_loop import ClosedLoop
from supercav_casadi.simulation.runner import FastRunner, simulate
from supercav_casadi.simulation.scenario import load_scenario
from supercav_casadi.studies import criteria, robustness as rb, robustness_report, sampling, stats, uncertainty
from supercav_casadi.studies.criteria import STRICT
from supercav_casadi.studies.engine import WALL_TIME
from supercav_casadi.studies.options import RunOptions
from supercav_casadi.studies.store import ROWS, read_study

from helpers import fast_or_full

# the store and criteria tests were measured on the paper's network (its runs of 1 s of the path
# fail a 1.5 m limit; rbfnn_robust, the path default, passes them all)
PAPER = "rbfnn"

DEG = math.pi / 180.0
STUDY = ("m0", "sigma", "C_x0", "delta_r_max", "dist_amplitude", "noise_q")
needs_cc = pytest.mark.skipif(not (shutil.which("gcc") or shutil.which("cc")),
                              reason="the compiled fast path needs a C compiler (gcc or cc) on PATH")
SHIPPED = uncertainty.default_uncertainty_path().read_text()


def _write(tmp_path, text, name="u.toml"):
    p = tmp_path / name
    p.write_text(text)
    return p


# =================================================================== model mismatch
@pytest.fixture(scope="module")
def mm(model, build_dir):
    """The 20 deg/s circle, 3 s, on the parametric loop of the study's free parameters."""
    sc = load_scenario(duration=3.0, yaw_rate=20 * DEG)
    cl = ClosedLoop(model, sc, free=STUDY)
    return {"sc": sc, "cl": cl, "fr": FastRunner(cl, build_dir=build_dir)}


@needs_cc
def test_the_controller_assumes_the_plants_values_unless_told_otherwise(model, mm):
    """No p_free_ctrl is p_free_ctrl = p_free (no mismatch) bit for bit; the nominal design vehicle
    (controller_p_free) is another run."""
    cl = mm["cl"]
    th = cl.p_free_for({"m0": 25.0, "sigma": 0.031, "delta_r_max": 22 * DEG})
    a = simulate(model, mm["sc"], p_free=th, p_free_ctrl=th, closed_loop=cl, runner=mm["fr"])
    b = simulate(model, mm["sc"], p_free=th, closed_loop=cl, runner=mm["fr"])
    for k in ("x", "delta", "adaptive", "log"):
        np.testing.assert_array_equal(getattr(a, k), getattr(b, k), err_msg=k)
    c = simulate(model, mm["sc"], p_free=th, p_free_ctrl=cl.controller_p_free(th), closed_loop=cl, runner=mm["fr"])
    assert not np.array_equal(a.x, c.x)


def test_controller_theta_nominal_vehicle_known_limits_plant_noise(model, mm):
    cl = mm["cl"]
    th = cl.p_free_for({"m0": 25.0, "sigma": 0.031, "C_x0": 0.8, "delta_r_max": 22 * DEG,
                       "dist_amplitude": 1.3, "noise_q": 0.4 * DEG})
    tc = dict(zip(cl.free_layout.names, cl.controller_p_free(th)))
    p = model.params
    assert (tc["m0"], tc["sigma"], tc["C_x0"]) == (p.m0, p.sigma, p.C_x0)
    assert (tc["delta_r_max"], tc["dist_amplitude"], tc["noise_q"]) == (22 * DEG, 1.3, 0.4 * DEG)
    np.testing.assert_array_equal(cl.controller_p_free(th, known=True), th)
    xc = cl.layout.split(cl.initial_state(p_free=th, p_free_ctrl=cl.controller_p_free(th)))
    np.testing.assert_array_equal(xc["p_free"], th)
    np.testing.assert_array_equal(xc["p_free_ctrl"], cl.controller_p_free(th))
    np.testing.assert_array_equal(cl.layout.split(cl.initial_state(p_free=th))["p_free_ctrl"], th)


def test_a_bad_controller_vector_is_refused_by_name(model, mm):
    with pytest.raises(ValueError, match="'mass' is not a free parameter"):
        mm["cl"].initial_state(p_free_ctrl={"mass": 25.0})
    with pytest.raises(ValueError, match="this closed loop has no free parameters"):
        ClosedLoop(model, mm["sc"]).initial_state(p_free_ctrl=[25.0])


@needs_cc
def test_heavier_plant_the_D_w_estimate_absorbs_the_mass_difference(model, mm):
    cl = mm["cl"]
    m_t0 = 1.1 * model.params.m0
    th = cl.p_free_for({"m0": m_t0})
    runs = {known: simulate(model, mm["sc"], p_free=th, p_free_ctrl=cl.controller_p_free(th, known=known),
                            closed_loop=cl, runner=mm["fr"]) for known in (False, True)}
    mis, kn = runs[False], runs[True]
    assert mis.summary["allocation_failures"] == kn.summary["allocation_failures"] == 0
    end = -1
    t_end = mis.t[-2]  # the log row's time
    m_t = mis.series("mass")[end]  # the plant's mass at that time (log)
    m_c = model.params.m0 + model.params.mdot * t_end  # the controller's
    assert m_t == pytest.approx(m_t0 + model.params.mdot * t_end, rel=1e-12)
    uq = mis.x[-2, STATE.index("u")] * mis.x[-2, STATE.index("q")]
    want = (m_t - m_c) * uq / m_c
    assert want == pytest.approx(2.65, abs=0.02)
    assert mis.series("D_w_hat")[end] == pytest.approx(want, rel=0.01)
    assert abs(kn.series("D_w_hat")[end]) < 1e-3  # nothing to absorb
    # the sway error is removed either way, and the plant receives the same force
    assert abs(mis.series("e_w")[end]) < 2e-3 and abs(kn.series("e_w")[end]) < 2e-3
    assert mis.series("F_h")[end] == pytest.approx(kn.series("F_h")[end], rel=1e-3)
    # the controller that does not know the mass starts from the wrong feed-forward: a transient
    assert np.max(np.abs(mis.series("e_w"))) > 2 * np.max(np.abs(kn.series("e_w")))


# =================================================================== the uncertainty file
def test_shipped_file_loads_with_every_source_stated():
    u = uncertainty.load_uncertainty()
    assert u.names == STUDY
    assert all(d.source for d in u.parameters)
    c = u.criteria
    assert (c.max_cross_track_m, c.max_planing_fraction, c.max_allocation_failures, c.require_valid,
            c.max_saturation_episode_s, c.max_unmet_steps) == (3.0, 0.0, 0, True, 0.25, None)
    assert set(c.sources) == {"max_cross_track_m", "max_planing_fraction", "max_allocation_failures",
                              "max_saturation_episode_s", "require_valid"} and all(c.sources.values())
    assert u.p_free([23.0, 0.03, 0.82, 25.0, 1.0, 0.25]) == pytest.approx(
        {"m0": 23.0, "sigma": 0.03, "C_x0": 0.82, "delta_r_max": 25 * DEG, "dist_amplitude": 1.0,
         "noise_q": 0.25 * DEG})


@pytest.mark.parametrize("old, new, match", [
    ('name = "yang2023"', 'name = "yang2023"\nfoo = 1', r"u.toml: foo: unknown key"),
    ('description = ', 'descr = ', r"u.toml: descr: unknown key"),
    ("[parameters.C_x0]", "[parameters.C_y0]", r"\[parameters.C_y0\]: unknown parameter"),
    ('unit = "kg"', 'unit = "kg"\nmode = 23.0', r"\[parameters.m0\] mode: unknown key"),
    ('unit = "kg"\n', "", r"\[parameters.m0\] unit: missing key"),
    ('source = "Table 1 gives 23.1545', 'sauce = "Table 1 gives 23.1545', r"\[parameters.m0\] sauce: unknown key"),
    ('unit = "deg"', 'unit = "rad"', r"\[parameters.delta_r_max\] unit: 'rad' is not the expected 'deg'"),
    ("low = 22.0", "low = 0.001", r"\[parameters.m0\] low: must lie in the physical range \[0.01, 100000\], got 0.001 \(in kg\)"),
    ("low = 20.0", "low = -5.0", r"\[parameters.delta_r_max\] low: must lie in the physical range \[0.1, 89.9\], got -5 \(in deg\)"),
    ("high = 0.032", "high = 0.06", r"\[parameters.sigma\] high: the model does not hold at 0.06 1"),
    ("std = 0.001", "std = 0.0", r"\[parameters.sigma\] std: must be > 0, got 0"),
    ("mode = 0.83", "mode = 0.9", r"\[parameters.C_x0\] mode: must lie in \[low, high\] = \[.*\], got 0.9"),
    ("low = 22.0", "low = 24.5", r"\[parameters.m0\] low: must be below high = 24.3, got 24.5"),
    ('distribution = "uniform"\nlow = 22.0', 'distribution = "lognormal"\nlow = 22.0',
     r"\[parameters.m0\] distribution: must be one of"),
    ("[criteria.max_planing_fraction]\nvalue = 0.0", "[criteria.max_planing_fractions]\nvalue = 0.0",
     r"\[criteria.max_planing_fractions\]: unknown criterion"),
    ("[criteria.require_valid]\nvalue = true", "[criteria.require_valid]\nvalue = 1",
     r"\[criteria.require_valid\] value: must be true or false, got 1"),
    ("[criteria.max_allocation_failures]\nvalue = 0", "[criteria.max_allocation_failures]\nvalue = 0.5",
     r"\[criteria.max_allocation_failures\] value: must be an integer, got 0.5"),
    ("[parameters.dist_amplitude]", '[parameters.delta_f_max]\ndistribution = "uniform"\nlow = 20.0\nhigh = 30.0\n'
     'unit = "deg"\nsource = "x"\n\n[parameters.dist_amplitude]', r"u.toml: \[parameters\]: .*both set delta_r_max"),
])
def test_uncertainty_file_refusals_name_the_key(tmp_path, old, new, match):
    assert old in SHIPPED
    with pytest.raises(ValueError, match=match):
        uncertainty.load_uncertainty(_write(tmp_path, SHIPPED.replace(old, new, 1)))


# =================================================================== sampling
def _stratified(u):
    n = len(u)
    return all(sorted(np.floor(u[:, j] * n).astype(int)) == list(range(n)) for j in range(u.shape[1]))


def test_lhs_one_sample_per_stratum_in_every_dimension():
    u = sampling.lhs_unit(40, 5, np.random.default_rng(7))
    assert u.min() >= 0 and u.max() < 1 and _stratified(u)
    # plain random samples are not stratified (20!/20^20 = 2e-8 chance that they are)
    assert not _stratified(sampling.random_unit(20, 3, np.random.default_rng(7)))


def test_samples_seeded_and_stratified_through_the_distributions():
    u = uncertainty.load_uncertainty()
    a, b, c = sampling.sample(u, 30, seed=4), sampling.sample(u, 30, seed=4), sampling.sample(u, 30, seed=5)
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(a, c)
    assert not np.array_equal(sampling.sample(u, 30, 4, "random"), a)
    for j, d in enumerate(u.parameters):
        assert np.all((a[:, j] >= d.low) & (a[:, j] <= d.high)), d.name
        if d.kind == "uniform":  # the strata of the uniform ones, in parameter units
            k = np.floor((a[:, j] - d.low) / (d.high - d.low) * 30).astype(int)
            assert sorted(k) == list(range(30)), d.name
    with pytest.raises(ValueError, match="sampler must be"):
        sampling.sample(u, 3, sampler="sobol")


def test_inverse_cdfs_hand_values():
    assert stats.norm_ppf(0.975) == pytest.approx(1.959963984540054, abs=1e-13)
    assert stats.norm_ppf(0.001) == pytest.approx(-3.090232306167813, abs=1e-12)
    assert stats.norm_ppf(0.5) == pytest.approx(0.0, abs=1e-15)
    tri = uncertainty.Distribution("C_x0", "triangular", 0.0, 3.0, "1", "x", mode=1.0)  # F = x^2/3 below the mode
    assert tri.ppf(1 / 3) == pytest.approx(1.0) and tri.ppf(0.25) == pytest.approx(math.sqrt(0.75))
    assert tri.ppf(1 - 1 / 6) == pytest.approx(2.0)  # 1 - (3 - x)^2/6 above it
    nrm = uncertainty.Distribution("sigma", "normal", 0.028, 0.032, "1", "x", mean=0.030, std=0.001)
    assert nrm.ppf(0.5) == pytest.approx(0.030, abs=1e-15)
    # truncation at +-2 std: the 75 % point of the truncated normal
    lo, hi = stats.norm_cdf(-2.0), stats.norm_cdf(2.0)
    assert nrm.ppf(0.75) == pytest.approx(0.030 + 0.001 * stats.norm_ppf(lo + 0.75 * (hi - lo)), abs=1e-15)
    # by hand: Phi(-2) = 0.02275, u' = 0.02275 + 0.75 * 0.9545 = 0.7386, Phi^-1(u') = 0.6391 std,
    # inside the untruncated 0.6745 std (truncation pulls the quartiles in)
    assert (nrm.ppf(0.75) - 0.030) / 0.001 == pytest.approx(0.6391, abs=2e-4)


# =================================================================== statistics
def test_wilson_and_clopper_pearson_hand_values():
    assert stats.wilson_interval(8, 10) == pytest.approx((0.4902, 0.9433), abs=1e-4)
    assert stats.wilson_interval(0, 10) == pytest.approx((0.0, 3.8414588 / 13.8414588), abs=1e-6)
    assert stats.clopper_pearson_interval(8, 10) == pytest.approx((0.4439, 0.9748), abs=1e-4)
    assert stats.clopper_pearson_interval(0, 10) == pytest.approx((0.0, 1 - 0.025 ** 0.1), abs=1e-12)
    assert stats.clopper_pearson_interval(10, 10) == pytest.approx((0.025 ** 0.1, 1.0), abs=1e-12)
    lo, hi = stats.clopper_pearson_interval(950, 1000)
    wl, wh = stats.wilson_interval(950, 1000)
    assert lo < wl < 0.95 < wh < hi  # the exact interval is the wider


def test_spearman_hand_values():
    assert stats.spearman([1, 2, 3, 4, 5], [2, 1, 4, 3, 5]) == pytest.approx(0.8, abs=1e-15)
    assert stats.spearman([1, 2, 3, 4], [1, 2, 2, 3]) == pytest.approx(3 / math.sqrt(10), abs=1e-15)
    np.testing.assert_array_equal(stats.rankdata([10, 30, 20, 20]), [1, 4, 2.5, 2.5])
    assert stats.spearman([1, 2, 3], [3, 2, 1]) == -1.0
    assert stats.spearman([1, 2, 3], [np.nan, 1, 2]) == pytest.approx(-0.5)  # NaN ranks worst
    assert math.isnan(stats.spearman([1, 2, 3], [5, 5, 5]))


def test_binned_failure_rates_see_what_a_rank_correlation_misses():
    x = np.arange(10.0)[::-1]  # any order: the bins follow x
    failed = np.array([1, 1, 0, 0, 0, 0, 0, 0, 1, 1])[::-1]  # both ends fail
    np.testing.assert_array_equal(stats.binned_failure_rates(x, failed, 5), [1, 0, 0, 0, 1])
    assert stats.spearman(x, failed) == pytest.approx(0.0, abs=1e-15)
    np.testing.assert_array_equal(stats.binned_failure_rates(np.arange(7.0), [0, 0, 0, 1, 0, 1, 1], 3),
                                  [0, 0.5, 1])  # bins of 3, 2, 2 runs (j * 3 // 7)
    # in a report: the U-shaped parameter is ranked first, the monotone one second
    u = uncertainty.load_uncertainty()
    # sigma: the failures at both ends (range 1); the others: a permutation i -> 3i mod 10 that
    # spreads them (bins by value: 0.5 0.5 0.5 0.5 0, range 0.5)
    rows = [{"params": {n: float(i if n == "sigma" else i * 3 % 10) for n in u.names},
             "passed": not f, "reasons": [] if not f else ["cross-track 9 m > 3 m"], "stopped": "", "error": "",
             "max_cross_track_m": 9.0 if f else 1.0} for i, f in enumerate([1, 1, 0, 0, 0, 0, 0, 0, 1, 1])]
    rep = robustness_report.report(rows, u, u.criteria)
    assert rep["drivers_ranked_by"] == "failure_rate_range"
    assert rep["drivers"][0]["parameter"] == "sigma" and rep["drivers"][0]["failure_rate_range"] == 1.0
    assert [d["failure_rate_range"] for d in rep["drivers"][1:]] == [0.5] * 5
    assert rep["passed"] == 6 and rep["failure_reasons"] == {"cross_track": 4}


def test_evaluate_names_every_reason():
    c = criteria.Criteria(3.0, 0.0, 0, True, max_saturation_episode_s=0.25)
    row = {"max_cross_track_m": 2.0, "planing_time_fraction": 0.0, "allocation_failures": 0, "saturated_steps": 0,
           "longest_saturation_s": 0.0, "stopped": ""}
    assert criteria.evaluate(row, c) == (True, [])
    ok, why = criteria.evaluate(row | {"max_cross_track_m": 3.5, "planing_time_fraction": 0.02, "allocation_failures": 4,
                                 "saturated_steps": 400, "longest_saturation_s": 0.4,
                                 "stopped": "stopped at t = 1 s: x"}, c)
    assert not ok and why == ["stopped", "cross_track", "planing", "allocation_failed", "saturation_episode"]
    ok, why = criteria.evaluate(row | {"max_cross_track_m": float("nan")}, c)
    assert not ok and why == ["cross_track"]  # NaN never passes


# =================================================================== a small study
@pytest.fixture(scope="module")
def small(model, build_dir, tmp_path_factory):
    """6 runs of 2 s of the Section 4.3 path, 2 workers."""
    from supercav_casadi.simulation.scenario import load_scenario as ls

    unc = uncertainty.load_uncertainty()
    sc = rb.robustness_scenario(model, ls(), "path", controller=PAPER, duration=2.0)
    out = tmp_path_factory.mktemp("rob") / "study"
    summ = rb.robustness(model, sc, RunOptions(out, workers=2, build_dir=build_dir),
                         rb.RobustnessStudy(unc, runs=6, seed=3))
    return {"unc": unc, "sc": sc, "out": out, "summ": summ}


# the wall times of a summary (engine.WallClock): this call's differ between a study and its resume
WALL_KEYS = ("wall_time_s", "wall_time_this_call_s", "runs_this_call")


def _no_wall(rows):
    return [{k: v for k, v in r.items() if k != "wall_time_s"} for r in rows]


@needs_cc
def test_small_study_reads_back_exactly_and_is_reproducible_by_seed(model, build_dir, small):
    back = robustness_report.read_robustness(small["out"])
    assert back["summary"] == json.loads(json.dumps(small["summ"]))
    rows = back["rows"]
    assert [r["run"] for r in rows] == list(range(6)) and [r["seed"] for r in rows] == list(range(3, 9))
    # every row is the pure per-run function of its sample and seed (one worker, in this process)
    unc, sc = small["unc"], small["sc"]
    w = rb.RobustnessWorker(model, sc, unc, False, build_dir)
    S = sampling.sample(unc, 6, seed=3)
    again = [w.one(i, 3 + i, S[i]) for i in range(6)]
    assert _no_wall(rows) == _no_wall(json.loads(json.dumps(again)))
    assert back["summary"]["runs"] == 6 and back["summary"]["complete"]
    assert sorted(p.name for p in small["out"].glob("*.png")) == [
        "robustness_failure_map.png", "robustness_metrics.png", "robustness_scatter.png"]
    # the same command again does no run (resumed, all done) and gives the same summary
    s2 = rb.robustness(model, sc, RunOptions(small["out"], workers=2, build_dir=build_dir, figures=False),
                       rb.RobustnessStudy(unc, runs=6, seed=3))
    assert {k: v for k, v in s2.items() if k not in WALL_KEYS} == \
        {k: v for k, v in small["summ"].items() if k not in WALL_KEYS}
    assert s2["wall_time_s"] == small["summ"]["wall_time_s"] and s2["runs_this_call"] == 0
    assert len((small["out"] / ROWS).read_text().splitlines()) == 6
    assert sorted(read_study(small["out"]).rows) == list(range(6))
    # another seed: another study, refused in the same folder with the difference named
    with pytest.raises(ValueError, match="seed"):
        rb.robustness(model, sc, RunOptions(small["out"], workers=1, build_dir=build_dir),
                      rb.RobustnessStudy(unc, runs=6, seed=4))


KILLED_RUNS = fast_or_full(12, 30)


@needs_cc
def test_killed_study_resumes_with_no_run_lost_or_doubled(model, tmp_path, build_dir, small):
    """A study of KILLED_RUNS runs of 2 s of the path (12 by default, 30 under
    ``SUPERCAV_FULL_TESTS=1``; seed 3), SIGKILLed once 4 rows are written and a row torn: the same
    command again runs each missing run once, and the whole equals an uninterrupted study's."""
    n = KILLED_RUNS
    out = tmp_path / "killed"
    cmd = [sys.executable, "-m", "supercav_casadi", "robustness", "--controller", PAPER, "--runs", str(n), "--duration", "2",
           "--seed", "3", "--workers", "1", "--out", str(out), "--build-dir", str(build_dir), "--no-figures"]
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)
    rows_path = out / ROWS
    t0 = time.monotonic()
    while time.monotonic() - t0 < 240:
        if rows_path.exists() and len(rows_path.read_text().splitlines()) >= 4:
            break
        time.sleep(0.02)
    os.killpg(proc.pid, signal.SIGKILL)
    proc.wait()
    kept = read_study(out).rows  # the whole rows at the kill
    done = rows_path.read_text().splitlines()
    assert 4 <= len(kept) < n and len(done) == len(kept), "the study must be killed in the middle"
    with open(rows_path, "a") as f:  # a row torn by the kill
        f.write(done[-1][: len(done[-1]) // 2])
    r = subprocess.run(cmd + ["--json"], capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr[-2000:]
    assert f"resuming, {len(kept)} of {n} runs already done" in r.stderr
    ids = [json.loads(line)["id"] for line in rows_path.read_text().splitlines()]
    assert sorted(ids) == list(range(n))  # none lost, none doubled
    # the runs before the kill are kept as they were, and equal those of the uninterrupted study
    by_run = read_study(out).rows
    assert all(by_run[i] == kept[i] for i in kept)
    rows = robustness_report.read_robustness(out)["rows"]
    # and the whole equals the uninterrupted study
    ref = rb.robustness(model, small["sc"],
                        RunOptions(tmp_path / "whole", workers=1, build_dir=build_dir, figures=False),
                        rb.RobustnessStudy(small["unc"], runs=n, seed=3))
    whole = robustness_report.read_robustness(tmp_path / "whole")["rows"]
    assert _no_wall(rows) == _no_wall(whole)
    summ = json.loads(r.stdout)
    assert summ["runs"] == n and summ["complete"]
    assert {k: v for k, v in summ.items() if k not in WALL_KEYS + ("uncertainty",)} == \
        {k: v for k, v in ref.items() if k not in WALL_KEYS + ("uncertainty",)}


@needs_cc
def test_tiny_rudder_limit_fails_with_the_allocation_reason(model, build_dir, tmp_path):
    text = SHIPPED.replace("low = 20.0\nhigh = 30.0", "low = 1.0\nhigh = 2.0")
    unc = uncertainty.load_uncertainty(_write(tmp_path, text))
    sc = rb.robustness_scenario(model, load_scenario(), "circle", yaw_rate_deg=20.0, duration=1.0)
    w = rb.RobustnessWorker(model, sc, unc, False, build_dir)
    S = sampling.sample(unc, 2, seed=0)
    for i in range(2):
        row = w.one(i, i, S[i])
        # the rudders saturate (best fits, not failures) until the vehicle is lost: it fails on that
        # under the file's criteria, and on the unmet steps as well under the strict ones
        assert not row["passed"] and row["saturated_steps"] + row["allocation_failures"] > 100
        assert "target_unmet" in criteria.evaluate(row, STRICT)[1]
    nominal = w.one(0, 0, [23.1545, 0.03, 0.83, 25.0, 1.0, 0.0])  # the same loop at the nominal limit
    assert nominal["passed"] and nominal["reasons"] == []


# =================================================================== the command line
@pytest.mark.parametrize("args, words", [
    (["--runs", "0"], "--runs: 0 must be >= 1"),
    (["--sampler", "sobol"], "--sampler: invalid choice"),
    (["--maneuver", "spiral"], "--maneuver: invalid choice"),
    (["--yaw-rate", "10"], "--yaw-rate applies to --maneuver circle or disturbed-circle"),
    (["--max-cross-track", "0"], "--max-cross-track: 0 m must be > 0"),
    (["--duration", "nan"], "--duration"),
    (["--workers", "0"], "--workers: 0 must be >= 1"),
    (["--uncertainty", "/nonexistent/u.toml"], "--uncertainty '/nonexistent/u.toml': cannot read it"),
])
def test_bad_flags_are_refused_before_any_work(tmp_path, capsys, args, words):
    from supercav_casadi.cli import main

    out = tmp_path / "o"
    assert main(["robustness", "--out", str(out), *args]) == 2
    err = capsys.readouterr().err
    assert words in err and "Traceback" not in err
    assert not (out / ROWS).exists()


def test_bad_uncertainty_file_is_refused_by_the_cli_naming_the_key(tmp_path, capsys):
    from supercav_casadi.cli import main

    bad = _write(tmp_path, SHIPPED.replace('unit = "kg"', 'unit = "g"'))
    assert main(["robustness", "--uncertainty", str(bad), "--out", str(tmp_path / "o")]) == 2
    assert "[parameters.m0] unit: 'g' is not the expected 'kg'" in capsys.readouterr().err


# =================================================================== the store and the batch executor
@needs_cc
def test_same_rows_on_local_processes_and_a_dask_cluster_of_2_and_report_reads_the_store(model, tmp_path, build_dir,
                                                                                           capsys):
    """The study's rows are bit-identical wherever the runs ran (the wall time is the one column that
    varies); the series kept follow --keep-series; ``supercav report DIR`` recomputes the study's
    success probability and drivers from the stored rows."""
    pytest.importorskip("distributed")  # part of the test extra: CI has it
    from supercav_casadi.cli import main

    base = ["robustness", "--runs", "4", "--duration", "1", "--seed", "5", "--no-figures", "--json",
            "--build-dir", str(build_dir), "--max-cross-track", "0.4"]
    got = {}
    for name, extra in {"processes": ["--workers", "2"], "local2": ["--scheduler", "local:2"],
                        "none": ["--workers", "1", "--keep-series", "none"]}.items():
        out = tmp_path / name
        assert main(base + ["--out", str(out), *extra]) == 0, name
        summ = json.loads(capsys.readouterr().out)
        st = read_study(out)
        rows = {i: {k: v for k, v in r.items() if k != "wall_time_s"} for i, r in st.rows.items()}
        got[name] = (rows, sorted(st.series_ids), summ)
    ref_rows, ref_series, ref_summ = got["processes"]
    assert sorted(ref_rows) == [0, 1, 2, 3] and len({r["max_cross_track_m"] for r in ref_rows.values()}) == 4
    failed = [i for i, r in ref_rows.items() if not r["passed"]]
    assert 0 < len(failed) < 4, "the 0.4 m criterion must split the runs (1 s of the path: 0.25 to 0.55 m)"
    assert ref_series == sorted({0, *failed})  # first,failed
    assert got["local2"][0] == ref_rows and got["local2"][1] == ref_series
    assert got["none"][0] == ref_rows and got["none"][1] == []
    for name, (_, _, summ) in got.items():
        assert summ["success_probability"] == (4 - len(failed)) / 4, name
        assert summ["drivers"] == ref_summ["drivers"], name
    assert main(["report", str(tmp_path / "local2"), "--json"]) == 0
    rep = json.loads(capsys.readouterr().out)
    assert rep["study"] == "robustness" and rep["rows"] == 4 and rep["series"] == len(ref_series)
    s = rep["summary"]
    assert s["success_probability"] == got["local2"][2]["success_probability"]
    assert s["ci95_wilson"] == got["local2"][2]["ci95_wilson"] and s["drivers"] == got["local2"][2]["drivers"]
    assert s["complete"] and s["kept_series"] == ref_series
    # the kept series is the run's: the max cross-track computed from it is the row's
    d = read_study(tmp_path / "local2").series(failed[-1])
    assert d["t"][-1] == pytest.approx(1.0)
    sc = rb.robustness_scenario(model, load_scenario(), "path", controller=PAPER, duration=1.0)
    ct = ClosedLoop(model, sc).path_for(sc).distance_to(d["x"][:, STATE.index("x_E")], d["x"][:, STATE.index("z_E")])
    assert float(np.max(ct)) == ref_rows[failed[-1]]["max_cross_track_m"]


def test_report_recomputes_from_the_rows_not_the_summary(tmp_path):
    """A robustness folder whose summary.json is gone (a study killed before its end): report still
    gives the success probability of the rows the store holds."""
    from supercav_casadi.studies.summary import study_summary

    model_rows = []
    unc = uncertainty.load_uncertainty()
    for i, ok in enumerate([True, False, True]):
        model_rows.append({"run": i, "seed": i, "params": dict(zip(unc.names, [float(i)] * len(unc.names))),
                           "passed": ok, "reasons": [] if ok else ["cross-track 9.000 m > 3 m"], "stopped": "",
                           "error": "", "max_cross_track_m": 1.0 if ok else 9.0, "wall_time_s": 0.1})
    from supercav_casadi.studies import runfolder as rf
    from supercav_casadi.studies.store import StudyStore

    man = rf.manifest("robustness", {"runs": 5, "criteria": rf.jsonable(unc.criteria),
                                     "uncertainty": {"distributions": rf.jsonable(list(unc.parameters))}})
    with StudyStore.open(tmp_path / "s", man) as st:
        for r in model_rows:
            st.append(r["run"], robustness_report.store_row(r))
    assert robustness_report.read_robustness(tmp_path / "s")["rows"] == model_rows  # reasons and params back as written
    s = study_summary(tmp_path / "s")["summary"]
    assert s["runs"] == 3 and s["passed"] == 2 and s["success_probability"] == 2 / 3
    assert s["failure_reasons"] == {"cross_track": 1} and not s["complete"]
    assert s == s | robustness_report.report(model_rows, unc, unc.criteria)


# =================================================================== the bound on the kept series
def _tight(unc, ct=1.5):
    """The file's criteria with a cross-track limit that fails runs of 1 s of the path (1.07 to 2.43 m)."""
    import dataclasses

    return dataclasses.replace(unc.criteria, max_cross_track_m=ct)


@needs_cc
def test_the_failed_runs_kept_are_the_smallest_ids_on_any_number_of_workers(model, tmp_path, build_dir):
    """8 runs, 4 or more failing, at most 3 series: run 0 and the 2 failed runs with the smallest ids,
    the same ids and the same arrays on 1 and 2 workers; each kept series is its run's (a metric
    recomputed from it is the row's); a failed run not kept never sent its series."""
    unc = uncertainty.load_uncertainty()
    sc = rb.robustness_scenario(model, load_scenario(), "path", controller=PAPER, duration=1.0)
    got = {}
    for w in (1, 2):
        out = tmp_path / f"w{w}"
        s = rb.robustness(model, sc, RunOptions(out, workers=w, build_dir=build_dir, max_series=3, figures=False),
                          rb.RobustnessStudy(unc, runs=8, seed=5, criteria=_tight(unc)))
        got[w] = (s, read_study(out))
    s, st = got[1]
    failed = sorted(i for i, r in st.rows.items() if not r["passed"])
    assert len([i for i in failed if i != 0]) >= 3, f"the bound must bind: failed {failed}"
    want = [0] + [i for i in failed if i != 0][:2]
    assert s["kept_series"] == want and s["max_series"] == 3 and s["keep_series"] == "first,failed"
    assert got[2][0]["kept_series"] == want and sorted(got[2][1].series_ids) == want
    assert sorted(p.name for p in (tmp_path / "w2" / "series").iterdir()) == [f"run_{i:06d}.npz" for i in want]
    for i in want:
        a, b = st.series(i), got[2][1].series(i)
        assert set(a) == set(b) and all(a[k].dtype == b[k].dtype and a[k].tobytes() == b[k].tobytes() for k in a)
        ct = ClosedLoop(model, sc).path_for(sc).distance_to(a["x"][:, STATE.index("x_E")],
                                                             a["x"][:, STATE.index("z_E")])
        assert float(np.max(ct)) == st.rows[i]["max_cross_track_m"]
    # the rows are the same wherever they ran: only which series are kept depends on the bound
    assert _no_wall(list(st.rows[i] for i in range(8))) == _no_wall(list(got[2][1].rows[i] for i in range(8)))


@needs_cc
def test_a_rerun_that_gives_another_row_is_a_loud_error(model, tmp_path, build_dir):
    """The failed runs are re-run for their series; a row that differs from the stored one stops the
    study naming the run (here the stored row is tampered with), and no series is added."""
    from supercav_casadi.studies.records import line
    from supercav_casadi.studies.store import SeriesMismatch

    unc = uncertainty.load_uncertainty()
    sc = rb.robustness_scenario(model, load_scenario(), "path", controller=PAPER, duration=1.0)
    out = tmp_path / "s"
    study = rb.RobustnessStudy(unc, runs=4, seed=5, criteria=_tight(unc))
    opts = RunOptions(out, workers=1, figures=False, build_dir=build_dir)
    s = rb.robustness(model, sc, opts.with_(keep="first"), study)
    assert s["kept_series"] == [0] and any(not r["passed"] for i, r in read_study(out).rows.items() if i)
    st = read_study(out)
    bad = min(i for i, r in st.rows.items() if not r["passed"] and i != 0)
    lines = (out / ROWS).read_text().splitlines(keepends=True)
    k = next(n for n, ln in enumerate(lines) if json.loads(ln)["id"] == bad)
    rec = json.loads(lines[k])
    del rec["sha256"]
    rec["row"]["max_cross_track_m"] += 1e-9
    lines[k] = line(rec).decode()  # with its checksum made anew: else the line is set aside and the run redone
    (out / ROWS).write_text("".join(lines))
    with pytest.raises(SeriesMismatch, match=f"run {bad} re-run for its series gave another row .*max_cross_track_m"):
        rb.robustness(model, sc, opts, study)  # the default first,failed: re-runs run `bad`
    assert read_study(out).series_ids == [0] and not (out / "series" / f"run_{bad:06d}.npz").exists()


@needs_cc
def test_killed_while_rerunning_for_the_series_resumes_with_none_lost_or_doubled(model, tmp_path, build_dir):
    """12 runs that all fail (a 0.5 m criterion), every series kept (--max-series 12): the study is
    SIGKILLed once the re-runs have added a series; the same command again re-runs only the series
    not recorded, and the folder equals an uninterrupted study's."""
    out = tmp_path / "killed"
    cmd = [sys.executable, "-m", "supercav_casadi", "robustness", "--controller", PAPER, "--runs", "12", "--duration", "2",
           "--seed", "3", "--workers", "1", "--max-cross-track", "0.5", "--max-series", "12", "--out", str(out),
           "--build-dir", str(build_dir), "--no-figures"]
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)
    rows_path = out / ROWS
    t0 = time.monotonic()
    while time.monotonic() - t0 < 240 and proc.poll() is None:
        if rows_path.exists() and '"kind":"series"' in rows_path.read_text():
            break
        time.sleep(0.01)
    os.killpg(proc.pid, signal.SIGKILL)
    proc.wait()
    st = read_study(out)
    assert sorted(st.rows) == list(range(12)) and not any(r["passed"] for r in st.rows.values())
    assert 2 <= len(st.series_ids) < 12, f"the kill must come during the re-runs: {st.series_ids}"
    before = {i: st.series(i) for i in st.series_ids}
    r = subprocess.run(cmd + ["--json"], capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr[-2000:]
    assert "resuming, 12 of 12 runs already done" in r.stderr
    assert f"{12 - len(before)} run(s) run again for the series kept" in r.stderr
    recs = [json.loads(line) for line in rows_path.read_text().splitlines()]
    rows = [x["id"] for x in recs if "row" in x]
    added = [x["id"] for x in recs if x.get("kind") == "series"]
    assert sorted(rows) == list(range(12))  # no run lost or doubled
    assert sorted(added + [x["id"] for x in recs if "row" in x and x["series"]]) == list(range(12))  # each once
    assert json.loads(r.stdout)["kept_series"] == list(range(12))
    back = read_study(out)
    ref = tmp_path / "whole"
    unc = uncertainty.load_uncertainty()
    rb.robustness(model, rb.robustness_scenario(model, load_scenario(), "path", controller=PAPER, duration=2.0),
                  RunOptions(ref, workers=1, build_dir=build_dir, max_series=12, figures=False),
                  rb.RobustnessStudy(unc, runs=12, seed=3, criteria=_tight(unc, 0.5)))
    whole = read_study(ref)
    assert _no_wall([back.rows[i] for i in range(12)]) == _no_wall([whole.rows[i] for i in range(12)])
    for i in range(12):
        a, b = back.series(i), whole.series(i)
        assert all(a[k].tobytes() == b[k].tobytes() for k in b), i
        if i in before:  # kept as they were before the kill
            assert all(a[k].tobytes() == before[i][k].tobytes() for k in a), i


@needs_cc
def test_bytes_per_run_of_the_default_policy_meet_the_10000_run_target(model, tmp_path, build_dir):
    """A short robustness study (6 runs of 1 s of the path, a tight criterion failing some) with the
    default --keep-series first,failed --max-series 10, measured and scaled to 10,000 runs of the
    21 s Section 4.3 path (21,001 steps): rows and series per step as measured, the number of series
    the default plan keeps at the shipped file's failure fraction (125 of 200 runs of the 21 s path
    failed, seed 0) and at the worst case (every run fails). Target: <= 200 MB."""
    from supercav_casadi.studies import runfolder as rf
    from supercav_casadi.studies.series import SeriesPlan
    from supercav_casadi.studies.store import SERIES

    unc = uncertainty.load_uncertainty()
    sc = rb.robustness_scenario(model, load_scenario(), "path", controller=PAPER, duration=1.0)
    out = tmp_path / "s"
    runs = 6
    s = rb.robustness(model, sc, RunOptions(out, workers=1, build_dir=build_dir, figures=False),
                      rb.RobustnessStudy(unc, runs=runs, seed=5, criteria=_tight(unc)))
    st = read_study(out)
    failed = [i for i, r in st.rows.items() if not r["passed"]]
    assert 0 < len(failed) < runs
    assert s["kept_series"] == SeriesPlan().chosen(runs, failed) == sorted({0, *failed})  # the default plan, applied
    recs = (out / ROWS).read_bytes().splitlines(keepends=True)
    row_bytes = sum(len(x) for x in recs if b'"row"' in x) / runs
    series_rec = max(len(x) for x in recs if b'"kind":"series"' in x)
    steps = len(st.series(0)["t"])
    per_step = np.mean([p.stat().st_size for p in (out / SERIES).iterdir()]) / steps
    fixed = sum((out / f).stat().st_size for f in (rf.MANIFEST, "summary.json", "report.md", WALL_TIME))
    assert row_bytes < 1500, row_bytes  # about 0.7 kB
    assert 300 < per_step < 600, per_step  # 70 float64 a step of noisy numbers: hardly compressed
    for frac in (0.625, 1.0):
        n_failed = int(frac * 10_000)
        n_series = len(SeriesPlan().chosen(10_000, range(10_000 - n_failed, 10_000)))
        big = fixed + 10_000 * row_bytes + n_series * (per_step * 21_001 + series_rec)
        assert n_series == 10 and big <= 200e6, (frac, n_series, big)
    for f in out.iterdir():  # the folder holds the store, the summary and its report only (no figures asked)
        assert f.name in {rf.MANIFEST, ROWS, SERIES, "summary.json", "report.md", WALL_TIME}, f.name


@needs_cc
def test_bench_robustness_runs_the_default_series_policy_and_reports_the_folder_size(model, build_dir):
    """``supercav bench``'s robustness study is the user's default (first,failed within 10 series), not a
    lighter special case, and says how large its folder was (2 runs of the 21 s path: one or two series
    of about 10 MB and two rows)."""
    from supercav_casadi.studies.bench_batch import bench_robustness

    b = bench_robustness(model, RunOptions(workers=1, build_dir=build_dir), runs=2, profile_runs=1)
    assert (b["keep_series"], b["max_series"]) == ("first,failed", 10)
    assert 1 <= b["kept_series"] <= 2 and b["runs"] == 2
    assert b["kept_series"] * 1e6 < b["store_bytes"] < b["kept_series"] * 15e6 + 1e5
    assert b["store_bytes_per_run"] == b["store_bytes"] / 2


def test_the_table_of_a_study_where_every_run_failed(tmp_path):
    """Every run failed: no failure-rate spread to rank by (None in the report); the table says
    'undefined' instead of failing on it, and names the series kept."""
    from supercav_casadi.studies import texts

    unc = uncertainty.load_uncertainty()
    rows = [{"run": i, "seed": i, "params": dict(zip(unc.names, [float(i)] * len(unc.names))), "passed": False,
             "reasons": ["cross-track 9.000 m > 3 m"], "stopped": "", "error": "", "max_cross_track_m": 9.0 + i}
            for i in range(6)]
    summ = robustness_report.report(rows, unc, unc.criteria)
    assert all(d["failure_rate_range"] is None and d["failure_rate_by_quintile"] == [1.0] * 5 for d in summ["drivers"])
    summ |= {"maneuver": "path", "controller_knows_vehicle": False, "wall_time_s": 1.0, "workers": 1,
             "kept_series": [0, 1, 2], "keep_series": "first,failed", "max_series": 3}
    t = texts.robustness_text(summ, tmp_path)
    assert "0/6 runs pass" in t and "quintiles undefined (1.00 1.00 1.00 1.00 1.00)" in t
    assert "kept series: 3 (--keep-series first,failed --max-series 3): runs 0 1 2" in t


# =================================================================== degenerate studies, the report's table
def _rows(unc, n, passed=True, stopped=(), ct=None, spread=True):
    """n hand-made rows: run i has every parameter i (or 1 without ``spread``), max cross-track 1 + i
    (``ct``), final yaw rate 30 deg/s; the runs in ``stopped`` stopped at a low cross-track and a wild
    yaw rate, as a run that left the model's validity early does."""
    out = []
    for i in range(n):
        ok = passed(i) if callable(passed) else passed
        st = i in stopped
        out.append({"run": i, "seed": i, "params": dict(zip(unc.names, [float(i) if spread else 1.0] * len(unc.names))),
                    "passed": ok and not st, "reasons": (["validity: transom"] if st else [])
                    + ([] if ok else ["cross-track 9.000 m > 3 m"]), "stopped": "transom" if st else "", "error": "",
                    "max_cross_track_m": (0.5 if st else (1.0 + i if ct is None else ct)),
                    "final_yaw_rate_deg_s": -105.0 if st else 30.0, "wall_time_s": 0.1})
    return out


_EXTRA = {"maneuver": "path", "controller_knows_vehicle": False, "wall_time_s": 1.0, "workers": 1}


@pytest.mark.parametrize("case", ["all passed", "no run", "one run", "one failed run", "zero spread",
                                  "NaN metrics", "all stopped"])
def test_the_table_of_a_degenerate_study(tmp_path, case):
    """Every degenerate study gives a table (no TypeError on a null number): 'n/a' where a number
    is undefined. Before: a study with no row crashed on its null success probability."""
    from supercav_casadi.studies import texts

    unc = uncertainty.load_uncertainty()
    rows = {"all passed": lambda: _rows(unc, 6, ct=1.0), "no run": lambda: [], "one run": lambda: _rows(unc, 1),
            "one failed run": lambda: _rows(unc, 1, passed=False, ct=9.0),
            "zero spread": lambda: _rows(unc, 6, spread=False, ct=1.0),
            "NaN metrics": lambda: _rows(unc, 6, ct=math.nan),
            "all stopped": lambda: _rows(unc, 4, stopped=range(4))}[case]()
    summ = robustness_report.report(rows, unc, unc.criteria) | _EXTRA
    t = texts.robustness_text(summ, tmp_path)
    n, k = len(rows), sum(criteria.evaluate(r, unc.criteria)[0] for r in rows)  # recomputed from the rows
    assert f"{k}/{n} runs pass" in t and "Clopper-Pearson" in t
    if case == "no run":
        assert "success probability n/a" in t
    if case == "all passed":
        assert "success probability 1.000" in t and "with failure undefined" in t
    # a summary with nothing in it (a folder read without its summary.json) still prints
    assert "0/0 runs pass" in texts.robustness_text({}, tmp_path)


def _store(tmp_path, rows, unc, disturbance="paper"):
    from supercav_casadi.studies import runfolder as rf
    from supercav_casadi.studies.store import StudyStore

    man = rf.manifest("robustness", {"runs": len(rows), "criteria": rf.jsonable(unc.criteria),
                                     "scenario": {"disturbance": disturbance},
                                     "uncertainty": {"distributions": rf.jsonable(list(unc.parameters))}})
    with StudyStore.open(tmp_path / "s", man) as st:
        for r in rows:
            st.append(r["run"], robustness_report.store_row(r))
    return tmp_path / "s"


def test_report_text_of_a_robustness_study_is_the_robustness_table(tmp_path):
    """``supercav report DIR`` prints the key numbers, the table ``supercav robustness`` ends with:
    both intervals, the criteria, the failure reasons, the metrics, the drivers; not the parameters'
    source strings."""
    from supercav_casadi.cli import text
    from supercav_casadi.studies import texts
    from supercav_casadi.studies.summary import study_summary

    unc = uncertainty.load_uncertainty()
    rows = _rows(unc, 8, passed=lambda i: i % 3 != 1, stopped=(5,))
    d = study_summary(_store(tmp_path, rows, unc))
    t = text.report_text(d)
    s = d["summary"]
    lo, hi = s["ci95_clopper_pearson"]
    assert "95 % CI Wilson [" in t and f"Clopper-Pearson [{lo:.3f}, {hi:.3f}]" in t
    assert "criteria: max cross-track <= 3 m" in t and "failures by reason" in t and "cross_track 4, stopped 1" in t
    assert "under the strict criteria" in t
    assert "drivers (ranked by" in t and sum(": Spearman with max_cross_track_m" in x for x in t.splitlines()) == 6
    assert "metrics over the 7 finished runs (1 stopped" in t and "max cross-track [m]" in t
    assert "Table 1 gives" not in t and len(t.splitlines()) < 30
    assert t.splitlines()[1:] == texts.robustness_table(s)  # one table for both commands


def test_metrics_are_over_the_finished_runs_and_stopped_runs_rank_worst(tmp_path):
    """A stopped run's truncated values (low cross-track, -105 deg/s) stay out of the metrics'
    distributions and are counted; the drivers' Spearman still ranks it worst, and says so."""
    from supercav_casadi.plotting.robustness import _metrics, _scatter

    unc = uncertainty.load_uncertainty()
    rows = _rows(unc, 6, passed=lambda i: i < 3, stopped=(0,))  # run 0: stopped at 0.5 m
    s = robustness_report.report(rows, unc, unc.criteria)
    ct = s["metrics"]["max_cross_track_m"]
    assert (s["metrics_runs"], s["metrics_excluded"]) == (5, 1)
    assert ct["min"] == 2.0 and ct["median"] == 4.0  # runs 1..5: 2..6 m
    assert s["metrics"]["final_yaw_rate_deg_s"]["min"] == 30.0
    # run 0 (parameter 0, ranked worst) breaks the otherwise perfect rank order: rho < 1, as documented
    x = np.arange(6.0)
    assert s["drivers"][0]["spearman_worst"] == pytest.approx(stats.spearman(x, [np.inf, 2, 3, 4, 5, 6]))
    assert s["drivers"][0]["spearman_worst"] < 0.9
    assert "ranks worst (+inf)" in s["worst_metric_ranking"]
    fig = _metrics(rows, s)
    ax = fig.axes[0]
    assert sum(p.get_height() for p in ax.patches) == 5  # the stopped run is not in the histogram
    assert "1 stopped: not shown" in [t.get_text() for t in ax.get_legend().get_texts()]
    assert "5 finished runs; 1 stopped" in fig._suptitle.get_text()
    fig = _scatter(rows, s)
    assert all("stopped = worst" in a.get_title() for a in fig.axes if a.get_title())
    assert "ranked worst" in fig._suptitle.get_text()


def test_a_parameter_without_effect_in_the_maneuver_is_not_a_driver(model, tmp_path):
    """The circle has no disturbance: dist_amplitude is sampled (the samples are the file's) but
    marked and left out of the drivers, in the study and in ``report``; noise_q always acts."""
    from supercav_casadi.cli import text
    from supercav_casadi.studies.summary import study_summary

    unc = uncertainty.load_uncertainty()
    circle = rb.robustness_scenario(model, load_scenario(), "circle", duration=1.0)
    path = rb.robustness_scenario(model, load_scenario(), "path", controller=PAPER, duration=1.0)
    assert robustness_report.no_effect(unc.names, circle) == {"dist_amplitude": robustness_report.NO_EFFECT_DISTURBANCE}
    assert robustness_report.no_effect(unc.names, path) == {}
    rows = _rows(unc, 6, passed=lambda i: i % 2 == 0)
    s = robustness_report.report(rows, unc, unc.criteria, robustness_report.no_effect(unc.names, circle))
    assert [d["parameter"] for d in s["drivers"]] == [n for n in unc.names if n != "dist_amplitude"]
    assert s["no_effect"] == {"dist_amplitude": robustness_report.NO_EFFECT_DISTURBANCE}
    d = study_summary(_store(tmp_path, rows, unc, disturbance="none"))
    assert "dist_amplitude" not in [x["parameter"] for x in d["summary"]["drivers"]]
    assert "dist_amplitude: no effect in this maneuver" in text.report_text(d)
    d = study_summary(_store(tmp_path / "p", rows, unc, disturbance="paper"))
    assert "dist_amplitude" in [x["parameter"] for x in d["summary"]["drivers"]]


@needs_cc
def test_a_circle_study_says_at_start_which_parameter_has_no_effect(model, tmp_path, build_dir):
    unc = uncertainty.load_uncertainty()
    sc = rb.robustness_scenario(model, load_scenario(), "circle", yaw_rate_deg=20.0, duration=0.3)
    said = []
    s = rb.robustness(model, sc,
                      RunOptions(tmp_path / "c", workers=1, build_dir=build_dir, progress=said.append, figures=False),
                      rb.RobustnessStudy(unc, runs=2, seed=1, maneuver="circle"))
    assert said[0] == ("robustness: dist_amplitude has no effect in this maneuver (" + robustness_report.NO_EFFECT_DISTURBANCE
                       + "): sampled, not ranked as a driver")
    assert "dist_amplitude" not in [d["parameter"] for d in s["drivers"]] and len(s["drivers"]) == 5
    np.testing.assert_array_equal([r["params"]["dist_amplitude"] for r in robustness_report.read_robustness(tmp_path / "c")["rows"]],
                                  sampling.sample(unc, 2, seed=1)[:, unc.names.index("dist_amplitude")])


def test_a_duration_past_the_lightest_vehicles_fuel_is_refused_before_any_work(model, tmp_path, capsys):
    """m0 low = 22 kg: the nominal vehicle (23.15 kg) lasts past 228 s, the lightest does not."""
    from supercav_casadi.cli import main

    p = model.params
    t_light, t_nominal = 22.0 / -p.mdot, p.m0 / -p.mdot
    assert t_light < 228.0 < t_nominal
    out = tmp_path / "o"
    assert main(["robustness", "--maneuver", "circle", "--duration", "228", "--runs", "2", "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert f"m0 = 22 kg (the uncertainty's low bound) empties at t = m0/|mdot| = {t_light:.1f} s" in err
    assert len(err.strip().splitlines()) == 1 and "Traceback" not in err
    assert not (out / ROWS).exists()
    sc = rb.robustness_scenario(model, load_scenario(), "circle", duration=t_light - 0.5)
    rb.check_fuel(sc, p, uncertainty.load_uncertainty())  # shorter: accepted


def test_keep_series_help_says_what_failed_means_per_command():
    from supercav_casadi.cli.parser import build_parser

    _, subs = build_parser()
    helps = {c: " ".join(subs[c].format_help().split()) for c in ("robustness", "montecarlo", "sweep", "reproduce")}
    for c, h in helps.items():
        assert "--keep-series POLICY" in h and "{none,first,failed,first,failed,all}" not in h, c
        assert "one of: none; first (run 0); failed" in h and "first,failed (both); all" in h, c
    assert "did not pass the criteria, whatever the reason (cross-track above the limit alone counts)" \
        in helps["robustness"]
    assert "stopped (left the model's validity), planing or an allocation failure" in helps["montecarlo"]
    assert "an error, stopped, planing or an allocation failure" in helps["sweep"]
