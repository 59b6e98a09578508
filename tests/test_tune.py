"""``supercav tune``: the objective, the design space, common random numbers, determinism,
resume, the tuned file, the held-out validation, the actuator bisection and bad input.

The studies here fly a 2 s piece of the Section 4.3 path with the paper's network (``rbfnn``,
whose compiled loop test_robustness.py shares), 3 training samples and 7 candidates (the start
and two generations of 3): one closed loop (free: the uncertainty file's six and two design
variables, k_psi and the LOS lookahead) compiled once for the module.
"""

from __future__ import annotations

import dataclasses
import math
import shutil
import sys

import numpy as np
import pytest

from supercav_casadi.simulation.scenario import load_scenario
from supercav_casadi.studies import robustness as rb
from supercav_casadi.studies import tune as tn
from supercav_casadi.studies import tune_run
from supercav_casadi.studies.options import RunOptions
from supercav_casadi.studies.store import read_study
from supercav_casadi.studies.tune_actuator import Search, min_actuator
from supercav_casadi.studies.tune_eval import DesignRunner
from supercav_casadi.studies.tune_objective import Objective, cvar, fitness, surrogate
from supercav_casadi.studies.tune_space import DesignSpace, make_space, parse_var
from supercav_casadi.studies.tune_toml import scenario_key, tuned_toml
from supercav_casadi.studies.uncertainty import load_uncertainty

pytest.importorskip("cma")

PAPER = "rbfnn"
VARS = ("smc_k_psi", "guidance_lookahead_m")
SMALL = dict(design_vars=VARS, train=3, max_evals=7, popsize=3)


# ------------------------------------------------------------------ no simulation
def test_cvar_is_the_mean_of_the_worst_tail_by_hand():
    """CVaR90 of 1..20 is the mean of the worst 2 (19.5); of 10 values the worst one; alpha 0 the mean."""
    v = list(range(1, 21))
    assert cvar(v, 0.9) == 19.5
    assert cvar(v[:10], 0.9) == 10.0
    assert cvar(v, 0.0) == pytest.approx(10.5)
    assert cvar(v, 0.5) == pytest.approx(np.mean(range(11, 21)))
    with pytest.raises(ValueError, match="alpha"):
        cvar(v, 1.0)


def test_a_failed_run_counts_at_least_the_penalty_and_a_pass_its_metric():
    ok = {"passed": True, "max_cross_track_m": 0.4}
    far = {"passed": False, "max_cross_track_m": 9.0}
    sat = {"passed": False, "max_cross_track_m": 0.3}  # failed on saturation: counted as the penalty
    refused = {"passed": False, "max_cross_track_m": None}
    assert [surrogate(r, "max_cross_track_m", 6.0) for r in (ok, far, sat, refused)] == [0.4, 9.0, 6.0, 6.0]
    f = fitness([ok] * 9 + [sat], "max_cross_track_m", 0.9, 6.0)
    assert f["fitness"] == 6.0 and f["passed"] == 9 and f["runs"] == 10


def test_the_unit_cube_is_linear_or_logarithmic_by_the_bounds_and_clips():
    """k_psi in [0.5, 100] (ratio 200) is searched on a log scale, the lookahead [15, 500] too,
    a rudder limit [14, 30] linearly; the cube's corners are the bounds, a point off it is clipped."""
    sp = DesignSpace(("smc_k_psi", "delta_r_max"), (0.5, 14.0), (100.0, 30.0), (10.0, 25.0))
    assert list(sp.log) == [True, False]
    u = sp.to_unit([10.0, 25.0])
    assert u[0] == pytest.approx(math.log(20) / math.log(200)) and u[1] == pytest.approx(11 / 16)
    assert np.allclose(sp.from_unit(u), [10.0, 25.0], rtol=1e-14)
    assert list(sp.from_unit([-0.5, 1.5])) == [0.5, 30.0]
    with pytest.raises(ValueError, match="starting value 200"):
        DesignSpace(("smc_k_psi",), (0.5,), (100.0,), (200.0,))


def test_bad_design_input_is_refused_in_one_line():
    """An unknown name, a vehicle parameter, a bound outside the bounds file's, a malformed --var
    and a missing cma each get one line naming what is wrong."""
    start = {"smc_k_psi": 10.0, "delta_r_max": 25.0}
    cases = [(("smc_k_pso",), (), "not a free parameter"), (("m0",), (), "sampled by the uncertainty"),
             (("smc_k_psi",), (("smc_k_psi", 0.1, 20.0),), r"outside the bounds \[0.5, 100\]"),
             (("smc_k_psi",), (("delta_r_max", 15.0, 20.0),), "not one of the design variables")]
    for names, narrower, msg in cases:
        with pytest.raises(ValueError, match=msg) as e:
            make_space(names, start | {"m0": 23.0, "smc_k_pso": 1.0}, narrower)
        assert "\n" not in str(e.value)
    assert make_space(("delta_r_max",), start, (("delta_r_max", 15.0, 28.0),)).low == (15.0,)
    with pytest.raises(ValueError, match="NAME=LOW:HIGH"):
        parse_var("smc_k_psi:1:2")


def test_missing_cma_is_refused_saying_how_to_install(monkeypatch):
    monkeypatch.setitem(sys.modules, "cma", None)
    with pytest.raises(ValueError, match=r"pip install 'supercav_casadi\[tune\]'"):
        tn.require_cma()


def test_the_tuned_file_rewrites_only_the_tuned_keys():
    """A key of a table rewritten in place with its comment; a key the file lacks added under its
    table; a table with an underscore split right; a limit only in the provenance."""
    assert scenario_key("rbf_robust_gamma_q") == ("rbf_robust", "gamma_q")
    assert scenario_key("guidance_lookahead_m") == ("guidance", "lookahead_m")
    assert scenario_key("delta_r_max") is None
    text = "[smc]\nC_psi = 10.0\nk_psi = 10.0   # eq. 28\n\n[guidance]\nlookahead_m = 60.0\n"
    got = tuned_toml(text, {"smc_k_psi": 12.5, "guidance_filter_omega": 2.0, "delta_r_max": 20.0}, ["seed 0"])
    assert "k_psi = 12.5   # eq. 28" in got and "C_psi = 10.0" in got
    assert "[guidance]\nfilter_omega = 2.0\nlookahead_m = 60.0" in got
    assert "# seed 0" in got and "tuned limit: delta_r_max = 20 deg" in got


class _Fake:
    """A runner whose runs pass exactly when the limit is at least 17.3 deg (no simulation)."""

    def __init__(self):
        self.space = DesignSpace(("delta_r_max",), (14.0,), (30.0,), (25.0,))
        self.sampled = load_uncertainty()
        self.unc = self.sampled
        self.model, self.known = None, False
        self.scenario = load_scenario(duration=1.0)
        self.calls = []

    def tasks(self, first, samples, seeds, design):
        return [(first + i, int(s), [float(design[0])]) for i, s in enumerate(seeds)]

    def run(self, store, name, tasks, total):
        self.calls.append(tasks[0][2][0])
        rows = {t[0]: {"passed": t[2][0] >= 17.3, "reasons": [] if t[2][0] >= 17.3 else ["saturation"]} for t in tasks}
        done = store.done_ids()
        for i, r in rows.items():
            if i not in done:
                store.append(i, {"passed": r["passed"]})
        return rows


def test_the_actuator_bisection_brackets_the_limit_and_replays_on_resume(tmp_path, model, monkeypatch):
    """High end first, then the low end, then halving: the bracket holds 17.3 within tol; a
    second call on the same folder replays every step from the store."""
    fake = _Fake()
    fake.model = model
    opts = RunOptions(tmp_path, workers=1)
    res = min_actuator(fake, Search(4, success=0.3, tol=0.5), 7, tmp_path / "a", opts)
    assert fake.calls[:2] == [30.0, 14.0] and res["verdict"] == "bracketed"
    lo, hi = res["bracket"]
    assert lo < 17.3 <= hi and hi - lo <= 0.5 and res["minimum"] == hi
    assert res["holding_end"]["passed"] == 4 and res["failing_end"]["passed"] == 0
    again = min_actuator(fake, Search(4, success=0.3, tol=0.5), 7, tmp_path / "a", opts)
    assert again["bracket"] == res["bracket"]


# ------------------------------------------------------------------ tuning runs (one compiled loop)
@pytest.fixture(scope="module")
def start_sc(model):
    return rb.robustness_scenario(model, load_scenario(), "path", controller=PAPER, duration=2.0)


@pytest.fixture(scope="module")
def detuned(model, start_sc, build_dir, tmp_path_factory):
    """A tuning run from the paper's gains with k_psi halved (5 1/s)."""
    sc = start_sc.with_(smc=dataclasses.replace(start_sc.smc, k_psi=5.0))
    out = tmp_path_factory.mktemp("tune") / "a"
    summ = tn.tune(model, sc, RunOptions(out, workers=1, build_dir=build_dir), tn.TuneStudy(**SMALL))
    return {"sc": sc, "out": out, "summ": summ}


def test_detuned_design_is_recovered_on_a_held_out_sample(model, start_sc, detuned, build_dir, tmp_path):
    """From k_psi halved, the tuned design is at least as good as the paper's on 3 held-out runs
    (another hypercube, disjoint noise seeds), and strictly better than the detuned start."""
    s = detuned["summ"]
    assert s["start"]["smc_k_psi"] == 5.0 and s["tuned_fitness"] <= s["start_fitness"]
    unc = load_uncertainty()
    space = make_space(VARS, s["start"])
    runner = DesignRunner(model, start_sc, unc, space, False, RunOptions(tmp_path, workers=1, build_dir=build_dir))
    from supercav_casadi.studies.tune_validate import held_out_seed, validate

    seed_v = held_out_seed(0, 3, 3)
    designs = {"paper": [10.0, 60.0], "tuned": [s["tuned"][n] for n in VARS], "start": [5.0, 60.0]}
    reps = validate(runner, designs, 3, seed_v, tmp_path / "v", runner.opts, Objective())
    assert reps["tuned"]["cvar"] <= reps["paper"]["cvar"] < reps["start"]["cvar"]
    assert reps["tuned"]["passed"] == 3


def test_every_candidate_sees_the_same_samples_and_noise_and_stays_in_bounds(detuned):
    """Common random numbers: the stored runs of each candidate have the same noise seeds and the
    same sampled values (the design's own columns aside); every candidate inside the bounds."""
    st = read_study(detuned["out"] / "train")
    n = 3
    unc = load_uncertainty()
    for k in range(7):
        rows = [st.rows[k * n + i] for i in range(n)]
        assert [r["seed"] for r in rows] == [0, 1, 2]
        sampled = [[r[f"params.{p}"] for p in unc.names] for r in rows]
        if k == 0:
            first = sampled
        assert sampled == first
    s = detuned["summ"]
    for h in s["history"]:
        for name, v in h["design"].items():
            assert s["bounds"][name]["low"] <= v <= s["bounds"][name]["high"]
    assert len({tuple(h["design"].values()) for h in s["history"]}) == 7


def test_a_killed_tuning_run_resumes_to_the_same_history_bit_for_bit(model, detuned, build_dir, tmp_path, monkeypatch):
    """A run into a new folder with the same seed, killed half-way through generation 2 (an
    exception after half its runs are stored), then run again: the same candidates and the same
    fitness values, bit for bit, as the uninterrupted run (the same seed, the same history)."""
    real = DesignRunner.run
    calls = []

    def killed(self, store, name, tasks, total):
        calls.append(name)
        if name.endswith("generation 2"):
            real(self, store, name, tasks[: len(tasks) // 2], total)
            raise KeyboardInterrupt("killed")
        return real(self, store, name, tasks, total)

    monkeypatch.setattr(DesignRunner, "run", killed)
    opts = RunOptions(tmp_path / "b", workers=1, build_dir=build_dir)
    with pytest.raises(KeyboardInterrupt):
        tn.tune(model, detuned["sc"], opts, tn.TuneStudy(**SMALL))
    assert len(read_study(tmp_path / "b" / "train").rows) == 3 * 4 + 4  # gens 0-1 and half of gen 2
    monkeypatch.setattr(DesignRunner, "run", real)
    again = tn.tune(model, detuned["sc"], opts, tn.TuneStudy(**SMALL))
    ref = detuned["summ"]["history"]
    assert [h["design"] for h in again["history"]] == [h["design"] for h in ref]
    assert [h["fitness"] for h in again["history"]] == [h["fitness"] for h in ref]


def test_the_tuned_file_loads_as_a_scenario_and_validates(model, start_sc, detuned, build_dir, tmp_path):
    """tuned.toml is a scenario file (the loader accepts it: provenance as comments) with the tuned
    gains; ``validate_file`` runs it through the loop against the start, and ``supercav report`` of
    each validation store is a robustness report with the design."""
    s = detuned["summ"]
    sc = load_scenario(detuned["out"] / "tuned.toml")
    assert sc.smc.k_psi == s["tuned"]["smc_k_psi"] and sc.lookahead == s["tuned"]["guidance_lookahead_m"]
    assert "# objective: CVaR90 of max_cross_track_m" in (detuned["out"] / "tuned.toml").read_text()
    res = tune_run.validate_file(model, detuned["sc"], RunOptions(tmp_path, workers=1, build_dir=build_dir,
                                                                  figures=False),
                                 tn.TuneStudy(**SMALL), detuned["out"] / "tuned.toml", runs=2)
    assert res["tuned"] == s["tuned"] and res["validation"]["tuned"]["runs"] == 2
    # supercav report of each validation store: success with its Wilson interval, the metrics and the
    # drivers recomputed from the rows (the design variables not ranked), the design and its CVaR
    for label in ("start", "tuned"):
        v = res["validation"][label]
        text = _report(tmp_path / "validation" / label)
        lo, hi = v["ci95_wilson"]
        assert f"robustness (model mismatch: controller at the nominal vehicle): {v['passed']}/2 runs pass" in text
        assert f"95 % CI Wilson [{lo:.3f}, {hi:.3f}]" in text and "max cross-track [m]" in text
        assert "dist_amplitude: Spearman" in text and "smc_k_psi: Spearman" not in text
        assert f"design ({label}): smc_k_psi = {res[label]['smc_k_psi']:.4g}" in text
        assert f"CVaR90 of max_cross_track_m (a failed run counted as at least 6.0): {v['cvar']:.4g}" in text


def test_the_start_design_in_the_tuning_loop_is_the_robustness_run_bit_for_bit(model, start_sc, build_dir, tmp_path):
    """A run of the design variables at their scenario values in the tuning loop (free: the file's
    six and two design variables) equals the robustness study's run of the same sample and seed
    (free: the file's six) in every metric, bit for bit."""
    unc = load_uncertainty()
    space = make_space(VARS, {"smc_k_psi": 10.0, "guidance_lookahead_m": 60.0})
    runner = DesignRunner(model, start_sc, unc, space, False, RunOptions(tmp_path, workers=1, build_dir=build_dir))
    assert runner.nominal() == {"smc_k_psi": 10.0, "guidance_lookahead_m": 60.0}
    x = [23.0, 0.0301, 0.84, 24.0, 1.2, 0.3]
    tuned = runner.parent.one(0, 11, runner.values(x, [10.0, 60.0]))
    plain = rb.RobustnessWorker(model, start_sc, unc, False, build_dir).one(0, 11, x)
    for m in ("max_cross_track_m", "rmse_cross_track_m", "max_abs_roll_rate_deg_s", "final_yaw_rate_deg_s"):
        assert tuned[m] == plain[m], m


def test_the_same_history_on_a_dask_cluster_of_2(model, detuned, build_dir, tmp_path):
    """The tuning run on a Dask LocalCluster of 2 workers: the same history bit for bit (its first
    generation: a run allowed 4 evaluations asks the optimiser the same first candidates). Its
    12 runs take seconds; the cluster's start (two worker processes importing CasADi and loading the
    compiled loop) is most of this test's time."""
    pytest.importorskip("distributed")
    opts = RunOptions(tmp_path / "d", workers=1, build_dir=build_dir, scheduler="local:2")
    s = tn.tune(model, detuned["sc"], opts, tn.TuneStudy(**(SMALL | {"max_evals": 4})))
    ref = detuned["summ"]["history"][:4]
    assert [h["design"] for h in s["history"]] == [h["design"] for h in ref]
    assert [h["fitness"] for h in s["history"]] == [h["fitness"] for h in ref]


def test_the_shipped_tuned_scenario_loads_with_the_design_its_provenance_names():
    """models/scenarios/paper_tuned.toml is a scenario file (every command's --scenario) whose
    gains are the tuned design its provenance comment names, inside the bounds file, and whose
    untuned gains are paper.toml's."""
    import re

    from supercav_casadi.free_params import FREE_PARAMETERS
    from supercav_casadi.params import data_file

    path = data_file("scenarios", "paper_tuned.toml")
    sc, paper = load_scenario(path), load_scenario()
    line = next(ln for ln in path.read_text().splitlines() if ln.startswith("# tuned design:"))
    named = {k: float(v) for k, v in re.findall(r"(\w+) = ([-+.\deE]+)", line)}
    assert len(named) >= 5 and set(named) <= set(FREE_PARAMETERS)

    def value(s, target):  # a design variable's Scenario field, dotted into a gains table
        for part in target.split("."):
            s = getattr(s, part)
        return s

    for k, v in named.items():
        assert value(sc, FREE_PARAMETERS[k].target) == pytest.approx(v, rel=1e-5), k  # the comment shows 6 digits
    make_space(tuple(named), named)  # inside the bounds file's bounds
    assert sc.smc.k_w == paper.smc.k_w and sc.rbf.lambda_q == paper.rbf.lambda_q
    assert sc.controller == paper.controller and sc.filter_zeta == paper.filter_zeta


def test_report_reads_a_tune_folder(tmp_path):
    """``supercav report DIR`` on a tune output folder (no manifest of its own: its stores are
    under it) prints the tune's text from its summary.json, by hand here."""
    import json
    import subprocess
    import sys

    summ = {"study": "tune-actuator", "variable": "delta_r_max", "success_required": 0.95, "runs_per_step": 73,
            "verdict": "bracketed", "bracket": [16.0, 18.0], "unit": "deg",
            "steps": [{"value": 18.0, "passed": 73, "runs": 73, "ci95_wilson": [0.95, 1.0], "holds": True},
                      {"value": 16.0, "passed": 68, "runs": 73, "ci95_wilson": [0.849, 0.970], "holds": False}],
            "calibrate": {"value": 14.145, "target_yaw_rate_deg_s": 21.49}}
    (tmp_path / "summary.json").write_text(json.dumps(summ))
    code = f"from supercav_casadi.cli import main; raise SystemExit(main(['report', {str(tmp_path)!r}]))"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert out.returncode == 0, out.stderr
    lines = out.stdout.splitlines()
    assert "bracketed, (16, 18] deg" in lines[0]
    assert lines[1].split()[:4] == ["16.000", "deg:", "68/73", "pass,"] and lines[1].endswith("fails")
    assert "14.145 deg" in lines[-2] and lines[-1].strip() == f"folder {tmp_path}"


def _retuned_search(model, start_sc, build_dir, folder):
    """The bisection of delta_r_max over the bounds file's [14, 30] deg with k_psi and the
    lookahead re-tuned at each step (2 training samples, the start and one generation of 3),
    2 runs a step (Wilson's lower end of 2/2 is 0.34: both ends hold at 0.3)."""
    from supercav_casadi.studies.tune_retune import Retune

    study = tn.TuneStudy(design_vars=VARS)
    return tune_run.minimise_actuator(model, start_sc, RunOptions(folder, workers=1, build_dir=build_dir,
                                                                  figures=False),
                                      study, "delta_r_max", Search(2, success=0.3, tol=8.0),
                                      Retune(train=2, max_evals=4, design_vars=VARS, popsize=3))


def test_a_retuned_search_never_flies_worse_gains_than_the_fixed_and_resumes_to_the_same_bracket(
        model, start_sc, build_dir, tmp_path):
    """Each step's tuning starts at the scenario's gains with the step's limit (candidate 0 of its
    store) and flies the best candidate: its training fitness is at most the fixed gains'. A search
    killed in step 1's tuning, then run again, gives the same bracket, gains and counts as an
    uninterrupted one; ``supercav report`` of its actuator store gives the bracket, of a step's
    tuning store its fixed limit."""
    ref = _retuned_search(model, start_sc, build_dir, tmp_path / "ref")
    assert ref["retuned"] and [s["value"] for s in ref["steps"]] == [30.0, 14.0]
    for s in ref["steps"]:
        t = s["retune"]
        assert t["tuned_fitness"] <= t["start_fitness"] and t["candidates"] == 4
        rows = read_study(t["store"]).rows
        start_rows = [rows[i] for i in range(2)]
        assert [r["params.delta_r_max"] for r in start_rows] == [s["value"]] * 2
        assert [(r["params.smc_k_psi"], r["params.guidance_lookahead_m"]) for r in start_rows] == [(10.0, 60.0)] * 2
        flown = read_study(tmp_path / "ref" / "actuator").rows[s["step"] * 2]
        assert [flown[f"params.{n}"] for n in VARS] == [t["gains"][n] for n in VARS]
    # killed in step 1's tuning: the stores hold a prefix of their lines (the first 4 runs of step 1's
    # tuning, none of its actuator runs); the same search on that folder runs the rest
    shutil.copytree(tmp_path / "ref", tmp_path / "b")
    for store, keep in (("retune/step_1", 4), ("actuator", 2)):
        rows = tmp_path / "b" / store / "rows.jsonl"
        rows.write_text("".join(rows.read_text().splitlines(keepends=True)[:keep]))
    again = _retuned_search(model, start_sc, build_dir, tmp_path / "b")
    assert again["bracket"] == ref["bracket"] and again["verdict"] == ref["verdict"]
    assert [(s["passed"], s["retune"]["gains"]) for s in again["steps"]] == \
        [(s["passed"], s["retune"]["gains"]) for s in ref["steps"]]
    text = _report(tmp_path / "b" / "actuator").splitlines()
    lo, hi = ref["bracket"]
    interval = f"({'-inf' if lo is None else f'{lo:g}'}, {hi:g}] deg"
    assert interval in text[0] and text[1].split()[:3] == ["14.000", "deg:", "2/2"]
    assert "; delta_r_max fixed at 14" in _report(tmp_path / "b" / "retune" / "step_1").splitlines()[0]


def _report(folder) -> str:
    """``supercav report FOLDER``'s text, in this process."""
    from supercav_casadi.cli.text import report_text
    from supercav_casadi.studies.summary import study_summary

    return report_text(study_summary(folder))


def test_report_of_the_train_store_names_its_rows_and_candidates(detuned):
    """``supercav report DIR/train``: what the rows are (candidate x train + sample), the start's and
    the best candidate's fitness, as the tuning's summary has them."""
    s = detuned["summ"]
    lines = _report(detuned["out"] / "train").splitlines()
    assert lines[0].startswith("tune training store: 7 candidates x 3 runs (row candidate x 3 + sample")
    assert lines[2].startswith(f"  start (candidate 0): fitness {s['start_fitness']:.4g}, {s['start_passed_train']}/3")
    assert lines[3].startswith(f"  best (candidate {s['tuned_candidate']}): fitness {s['tuned_fitness']:.4g}")


def test_the_train_store_reads_as_data_with_a_unit_for_every_column(detuned):
    """The data API (``read_study``, pandas, ``supercav export``) reads a tune store: the design
    variables' columns in their study-file units, the sampled ones in the uncertainty file's, none
    undeclared; candidate 0's rows carry the detuned start."""
    from supercav_casadi.studies import reader
    from supercav_casadi.studies.row_units import undeclared

    data = reader.read_study(detuned["out"] / "train")
    assert data.study == "tune" and sorted(data.rows) == list(range(7 * 3))
    assert undeclared("tune", data.rows.values(), data.manifest) == []
    u = data.units()
    assert (u["params.smc_k_psi"], u["params.guidance_lookahead_m"]) == ("1/s", "m")
    assert (u["params.m0"], u["params.delta_r_max"], u["longest_bridged_saturation_s"]) == ("kg", "deg", "s")
    df = data.to_pandas()
    assert list(df.loc[[0, 1, 2], "params.smc_k_psi"]) == [5.0, 5.0, 5.0]


def test_an_actuator_store_declares_its_columns_without_the_distributions():
    """A bisection's manifest keeps only the uncertainty file's hash: its sampled columns and the
    limit it flies are still declared, in the study files' units."""
    from supercav_casadi.studies.row_units import columns

    cols = columns("tune-actuator", {"config": {"study": "tune-actuator", "uncertainty_sha256": "0" * 64}})
    assert (cols["params.delta_r_max"].unit, cols["params.noise_q"].unit, cols["params.sigma"].unit) == \
        ("deg", "deg/s", "1")
    assert cols["passed"].unit == "1" and cols["longest_bridged_saturation_s"].unit == "s"
    with pytest.raises(ValueError, match="no row columns are declared"):
        columns("tune-something")


def test_a_generation_says_its_progress_every_5_percent_and_at_its_end():
    from supercav_casadi.studies.tune_eval import _batch_line

    line = _batch_line("tune generation 1", 45)
    said = [line(100 + k, k, {}, 0.5 * k) for k in range(1, 46)]
    kept = [s for s in said if s]
    assert kept[0] == "tune generation 1: 2/45 runs of this batch (1 s)"
    assert kept[-1] == "tune generation 1: 45/45 runs of this batch (22 s)"
    assert len(kept) == 23  # every second run (45 // 20 = 2) and the last
    one = _batch_line("x", 1)
    assert one(7, 0, {}, 3.0) == "x: 1/1 runs of this batch (3 s)"
