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
