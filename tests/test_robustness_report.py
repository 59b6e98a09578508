"""Robustness studies, continued: degenerate studies and the report's table.

Split from tests/test_robustness.py (model mismatch, the uncertainty file, the sampler, the
statistics, a small study, the command line) and beside tests/test_robustness_store.py (the store, the batch executor, the kept series),
so that pytest-xdist's ``--dist loadfile`` can spread the three files over the workers.
"""

from __future__ import annotations

import math
import shutil

import numpy as np
import pytest

from supercav_casadi.simulation.scenario import load_scenario
from supercav_casadi.studies import criteria, robustness as rb, robustness_report, sampling, stats, uncertainty
from supercav_casadi.studies.options import RunOptions
from supercav_casadi.studies.store import ROWS

# the store and criteria tests were measured on the paper's network (its runs of 1 s of the path
# fail a 1.5 m limit; rbfnn_robust, the path default, passes them all)
PAPER = "rbfnn"

needs_cc = pytest.mark.skipif(not (shutil.which("gcc") or shutil.which("cc")),
                              reason="the compiled fast path needs a C compiler (gcc or cc) on PATH")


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
