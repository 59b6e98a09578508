"""The three things ``supercav tune`` does, each into its folder:

* :func:`tune_and_validate`: tune (:func:`.tune.tune`, ``train/``, ``tuned.toml``), then judge the
  starting and the tuned design on a held-out sample (:func:`.tune_validate.validate`,
  ``validation/start``, ``validation/tuned``), then the figures; ``summary.json`` holds it all;
* :func:`validate_file`: the held-out validation alone, of a scenario file (a ``tuned.toml``)
  against the starting scenario;
* :func:`minimise_actuator`: the smallest deflection limit for the mission
  (:func:`.tune_actuator.min_actuator`), beside the steady ``calibrate`` answer.
"""

from __future__ import annotations

import time
import tomllib
from pathlib import Path

from . import runfolder as rf
from .tune import TuneStudy, design_mids, tune
from .tune_actuator import Search, min_actuator, path_yaw_rate_deg, steady_limit
from .tune_eval import DesignRunner
from .tune_objective import Objective, default_penalty
from .tune_retune import Retune, Retuner
from .tune_space import make_space
from .tune_toml import scenario_key
from .tune_validate import held_out_seed, validate
from .uncertainty import load_uncertainty

__all__ = ["VALIDATE_RUNS", "ACTUATOR_SEED_OFFSET", "tune_and_validate", "validate_file", "minimise_actuator"]

#: The held-out sample's default size.
VALIDATE_RUNS = 1000
#: The actuator search's sample seed is the training seed plus this (disjoint from the training's
#: and the validation's noise seeds).
ACTUATOR_SEED_OFFSET = 2_000_000


def _figures(out: Path, summ: dict, opts) -> None:
    if not opts.figures:
        return
    # deferred: matplotlib only when figures are drawn
    from ..plotting.tune import plot_tune

    opts.say(f"tune: figures into {out}")
    rf.figures_into(out, lambda d: plot_tune(summ, d))


def _brief(rep: dict) -> dict:
    """The headline numbers of a validation report."""
    keys = ("runs", "passed", "success_probability", "ci95_wilson", "cvar", "cvar_passed_only", "failure_reasons",
            "worst_runs", "design")
    out = {k: rep.get(k) for k in keys}
    out["metric_summary"] = rep["metrics"].get(rep["metric"], {})
    out["drivers"] = rep["drivers"][:3]
    return out


def _compare(reps: dict) -> dict:
    s, t = reps.get("start"), reps.get("tuned")
    if not (s and t) or not s["cvar"]:
        return {}
    return {"cvar_change": t["cvar"] / s["cvar"] - 1.0,
            "success_change": t["success_probability"] - s["success_probability"]}


def tune_and_validate(model, scenario, opts, study: TuneStudy, validate_runs: int = VALIDATE_RUNS,
                      validate_seed: int | None = None) -> dict:
    """Tune, then validate both designs on ``validate_runs`` held-out runs (0: no validation)."""
    out = opts.folder("tune")
    t0, c0 = time.perf_counter(), time.process_time()
    summ = tune(model, scenario, opts, study)
    summ["tuning_wall_s"] = time.perf_counter() - t0
    if validate_runs:
        seed_v = held_out_seed(study.seed, study.train, validate_runs, validate_seed)
        unc = study.unc or load_uncertainty(params=model.params)
        space = make_space(study.design_vars, summ["start"], study.narrower, study.bounds_file)
        runner = DesignRunner(model, scenario, unc, space, study.known, opts)
        designs = {"start": [summ["start"][n] for n in space.names], "tuned": [summ["tuned"][n] for n in space.names]}
        reps = validate(runner, designs, validate_runs, seed_v, out / "validation", opts,
                        Objective(study.metric, study.alpha, summ["failure_value"]))
        summ["validation"] = {"runs": validate_runs, "seed": seed_v, **{k: _brief(r) for k, r in reps.items()},
                              **_compare(reps)}
        _note_validation(out / "tuned.toml", summ["validation"])
    else:
        reps = {}
    summ["wall_s"] = time.perf_counter() - t0
    summ["this_process_cpu_s"] = time.process_time() - c0
    rf.write_json(out / "summary.json", summ)
    _figures(out, summ | _drawn(reps), opts)
    return summ


def _note_validation(path: Path, v: dict) -> None:
    """Add the held-out numbers to the tuned file's provenance (the comment block at its head)."""
    lines = [f"# held-out validation: {v['runs']} runs, seed {v['seed']} (another hypercube, disjoint noise seeds):"]
    for k in ("start", "tuned"):
        d = v[k]
        lo, hi = d["ci95_wilson"]
        lines.append(f"#   {k}: {d['passed']}/{d['runs']} pass (95 % Wilson {lo:.3f}-{hi:.3f}), CVaR90 of the max "
                     f"cross-track {d['cvar']:.4g} m, median {d['metric_summary'].get('median', float('nan')):.4g} m")
    text = path.read_text()
    head, sep, rest = text.partition("\n#\n")
    rf.atomic_write_text(path, head + "\n" + "\n".join(lines) + sep + rest)


def _drawn(reps: dict) -> dict:
    """What the validation figures need beside the summary: each design's metric values and rows."""
    return {"_series": {k: r["metric_values"] for k, r in reps.items()},
            "_rows": {k: r["_rows"] for k, r in reps.items()}} if reps else {}


def _file_values(path, names, start: dict) -> dict:
    """The design's values in a scenario file: each key's (a key the file leaves out keeps the start's)."""
    data = tomllib.loads(Path(path).read_text())
    out = {}
    for n in names:
        where = scenario_key(n)
        if where is None:
            raise ValueError(f"--validate: {n} is a vehicle parameter, not in a scenario file; validate limits "
                             "with --minimise")
        out[n] = float(data.get(where[0], {}).get(where[1], start[n]))
    return out


def validate_file(model, scenario, opts, study: TuneStudy, file, runs: int = VALIDATE_RUNS,
                  validate_seed: int | None = None) -> dict:
    """The held-out validation of the scenario file ``file`` (its values of ``study.design_vars``)
    against ``scenario`` (the start) on ``runs`` runs."""
    out = opts.folder("tune")
    unc = study.unc or load_uncertainty(params=model.params)
    seed_v = held_out_seed(study.seed, study.train, runs, validate_seed)
    probe = DesignRunner(model, scenario, unc, make_space(study.design_vars, design_mids(study), study.narrower,
                                                           study.bounds_file), study.known, opts)
    start = probe.nominal()
    probe.space = make_space(study.design_vars, start, study.narrower, study.bounds_file)
    tuned = _file_values(file, probe.space.names, start)
    penalty = study.failure_value if study.failure_value is not None else default_penalty(study.metric, unc.criteria)
    reps = validate(probe, {"start": [start[n] for n in probe.space.names],
                            "tuned": [tuned[n] for n in probe.space.names]}, runs, seed_v, out / "validation", opts,
                    Objective(study.metric, study.alpha, penalty))
    summ = {"study": "tune-validation", "file": str(file), "design_vars": list(probe.space.names), "start": start,
            "tuned": tuned, "validation": {"runs": runs, "seed": seed_v, **{k: _brief(r) for k, r in reps.items()},
                                           **_compare(reps)}}
    rf.write_json(out / "summary.json", summ)
    _figures(out, summ | _drawn(reps), opts)
    return summ


def minimise_actuator(model, scenario, opts, study: TuneStudy, name: str = "delta_r_max",
                      search: Search = Search(), retune: Retune | None = None) -> dict:
    """The smallest ``name`` limit holding the mission (:func:`.tune_actuator.min_actuator`) with the
    scenario's gains (or, with ``retune``, the gains re-tuned at each step: :mod:`.tune_retune`),
    beside the steady-state calibration for the path's largest yaw rate."""
    out = opts.folder("tune")
    unc = study.unc or load_uncertainty(params=model.params)
    names = (name,) if retune is None else tuple(n for n in retune.design_vars if n != name) + (name,)
    mids = design_mids(TuneStudy(design_vars=names, narrower=study.narrower, bounds_file=study.bounds_file))
    space = make_space(names, mids, study.narrower, study.bounds_file)
    runner = DesignRunner(model, scenario, unc, space, study.known, opts)
    retuner = None
    if retune is not None:
        start = runner.nominal() | {name: mids[name]}  # the scenario's gains; the limit is the step's
        runner.space = space = make_space(names, start, study.narrower, study.bounds_file)
        gains = make_space(names[:-1], start, tuple(v for v in study.narrower if v[0] != name), study.bounds_file)
        penalty = study.failure_value if study.failure_value is not None else default_penalty(study.metric,
                                                                                            unc.criteria)
        retuner = Retuner(runner, gains, retune, study, penalty, out, opts)
    t0 = time.perf_counter()
    res = min_actuator(runner, search, study.seed + ACTUATOR_SEED_OFFSET, out / "actuator", opts, retuner)
    res["wall_s"] = time.perf_counter() - t0
    target = path_yaw_rate_deg(scenario, model.params.V)
    if target is not None:
        opts.say(f"tune: the steady-state limit for {target:.2f} deg/s (supercav calibrate)")
        try:
            res["calibrate"] = steady_limit(model.params, name, target)
        except ValueError as exc:  # a limit calibrate does not offer, or no root in its range: said, not fatal
            res["calibrate"] = {"target_yaw_rate_deg_s": target, "error": str(exc)}
    res.update(study="tune-actuator", scenario=str(scenario.source), controller=scenario.controller)
    rf.write_json(out / "summary.json", res)
    if opts.figures:
        # deferred: matplotlib only when figures are drawn
        from ..plotting.tune import plot_actuator

        rf.figures_into(out, lambda d: plot_actuator(res, d))
    return res

