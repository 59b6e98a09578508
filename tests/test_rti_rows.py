"""Real-time-iteration allocation for study evaluations (studies/rti_rows.py, RobustnessWorker's
rti_iter) and the runs-per-second bench (studies/bench_runs.py).

The integration tests fly the full 21 s Section 4.3 path (the tolerance was measured on it) and
compile the real-time loop once (about 20 s of CPU, shared by both tests through the build folder)."""

from __future__ import annotations

import math
import shutil

import pytest

from supercav_casadi.simulation.scenario import load_scenario
from supercav_casadi.studies import robustness as rb
from supercav_casadi.studies.options import RunOptions
from supercav_casadi.studies.rti_rows import RTI_NOT_COMPARABLE, RTI_ROW_TOLERANCE, row_differences, within_tolerance
from supercav_casadi.studies.sampling import sample
from supercav_casadi.studies.uncertainty import load_uncertainty

needs_cc = pytest.mark.skipif(not (shutil.which("gcc") or shutil.which("cc")), reason="needs a C compiler")


def _row(run, ct, passed=True, **kw):
    base = {"run": run, "max_cross_track_m": ct, "rmse_cross_track_m": ct / 2, "planing_time_fraction": 0.0,
            "passed": passed}
    return base | kw


def test_row_differences_hand_values():
    a = [_row(0, 1.0), _row(1, 2.0, planing_time_fraction=0.01)]
    b = [_row(1, 2.5, passed=False), _row(0, 0.9)]  # paired by run, not by position
    d = row_differences(a, b)
    assert d["max_cross_track_m"] == pytest.approx(0.5) and d["rmse_cross_track_m"] == pytest.approx(0.25)
    assert d["planing_time_fraction"] == 0.01 and d["passed"] == 0.5
    assert within_tolerance(d) == ["max_cross_track_m", "rmse_cross_track_m", "planing_time_fraction"]
    assert within_tolerance(row_differences(a, a)) == []
    # NaN in both is no difference; in one only, an infinite one
    assert row_differences([_row(0, math.nan)], [_row(0, math.nan)])["max_cross_track_m"] == 0.0
    assert row_differences([_row(0, math.nan)], [_row(0, 1.0)])["max_cross_track_m"] == math.inf


def test_rows_of_other_runs_are_refused():
    with pytest.raises(ValueError, match="same runs"):
        row_differences([_row(0, 1.0)], [_row(1, 1.0)])
    with pytest.raises(ValueError, match="same runs"):
        row_differences([], [])


def test_a_bad_rti_iter_is_refused_by_name(model):
    unc = load_uncertainty(params=model.params)
    sc = rb.robustness_scenario(model, load_scenario(), "path", duration=0.1)
    for bad in (-1, 1.5):
        with pytest.raises(ValueError, match="rti_iter"):
            rb.RobustnessWorker(model, sc, unc, False, rti_iter=bad)


@needs_cc
def test_real_time_rows_are_within_the_stated_tolerance_of_converged(model, build_dir):
    """Three samples of the study's Latin hypercube on the full path, both modes, the same seeds:
    the trajectory metrics within the tolerance; the allocation counts are not comparable (a
    real-time step is judged at physical tolerances, allocation/rti_verdict.py: measured on 100
    runs, 13 to 3975 of the 21,000 steps miss a target the converged allocation meets)."""
    unc = load_uncertainty(params=model.params)
    sc = rb.robustness_scenario(model, load_scenario(), "path")
    S = sample(unc, 3, seed=0)
    rows = {r: [rb.RobustnessWorker(model, sc, unc, False, build_dir, rti_iter=r).one(i, i, S[i]) for i in range(3)]
            for r in (0, 1)}
    d = row_differences(rows[0], rows[1])
    assert within_tolerance(d) == [], d
    # the modes are different computations: a real-time row is not the converged one
    assert d["max_cross_track_m"] > 0.0 or d["rmse_cross_track_m"] > 0.0
    # most real-time steps are answers (the strict KKT tolerance would fail nearly all 21,000),
    # some are not: one iteration does not follow the noisy target everywhere
    assert all(0 < r["allocation_failures"] < sc.n_steps // 4 for r in rows[1])
    assert all(r["allocation_failures"] == 0 for r in rows[0])


@needs_cc
def test_the_runs_per_second_bench_reports_every_loop(model, build_dir):
    from supercav_casadi.studies.bench_runs import bench_runs

    b = bench_runs(model, RunOptions(build_dir=build_dir), runs=1, repeats=1)
    assert set(b["loops"]) == {"nominal", "parametric", "parametric_rti1"}
    for v in b["loops"].values():
        assert set(v) == {"runs_per_s", "cpu_runs_per_s", "run_ms", "cpu_us_per_step"}
        assert all(x > 0.0 and math.isfinite(x) for x in v.values())
    assert b["ratio_parametric_over_nominal"] > 0.0 and b["steps_per_run"] == 21000
    with pytest.raises(ValueError, match="runs and repeats"):
        bench_runs(model, RunOptions(build_dir=build_dir), runs=0)


def test_the_tolerance_names_real_row_metrics():
    from supercav_casadi.studies.robustness_report import METRICS

    assert set(RTI_ROW_TOLERANCE) <= set(METRICS) and set(RTI_NOT_COMPARABLE) - {"passed"} <= set(METRICS)
    assert not set(RTI_ROW_TOLERANCE) & set(RTI_NOT_COMPARABLE)
