"""``supercav tune``: its options (:func:`opts_tune`), its run (:func:`cmd_tune`) and its text.

Three modes, one command: tune and validate (default); ``--validate FILE``: the held-out
validation of a scenario file against ``--scenario``; ``--minimise NAME``: the smallest
deflection limit for the mission with ``--scenario``'s gains (:mod:`..studies.tune_run`).
"""

from __future__ import annotations

import argparse

from ..simulation.maneuvers import maneuver_names
from .commands import _check_duration, _model, _run_options, _scenario, _study_out
from .options_common import (DURATION, _build_arg, _fresh_arg, _model_arg, _no_figures_arg, _out_arg,
                             _path_controller_arg, _scheduler_arg, _workers_arg, number)
from .output import emit

__all__ = ["opts_tune", "cmd_tune", "tune_text", "tune_report_text"]

_DEFAULT_VARS = ("smc_C_psi", "smc_k_psi", "smc_eps_psi", "guidance_lookahead_m", "guidance_filter_omega",
                 "rbf_robust_gamma_q", "rbf_robust_leak")  # = studies.tune.DEFAULT_DESIGN_VARS (no CasADi here)
_LIMITS = ("delta_r_max", "delta_e_max", "delta_f_max", "delta_psi_max", "delta_theta_max")
# robustness row columns a design may be judged by (= part of studies.robustness_report.METRICS)
_METRICS = ("max_cross_track_m", "rmse_cross_track_m", "max_abs_roll_rate_deg_s", "max_abs_sway_m_s",
            "planing_time_fraction", "longest_saturation_s", "saturation_time_s")


def opts_tune(p: argparse.ArgumentParser) -> None:
    """Options of ``supercav tune``."""
    p.add_argument("--design-vars", nargs="+", default=list(_DEFAULT_VARS), metavar="NAME",
                   help="the design variables (free parameters of the controller, the guidance or the deflection "
                        "bounds; models/design/bounds.toml) (default: %(default)s)")
    p.add_argument("--var", action="append", default=[], metavar="NAME=LOW:HIGH",
                   help="narrow a design variable's bounds (file units, inside the bounds file's); repeatable "
                        "(default: the bounds file's)")
    p.add_argument("--bounds", metavar="FILE", default=None,
                   help="design-bounds file (default: the package's models/design/bounds.toml)")
    p.add_argument("--uncertainty", metavar="FILE", default=None,
                   help="uncertainty ranges and criteria (default: the package's uncertainty/yang2023.toml)")
    p.add_argument("--metric", default="max_cross_track_m", choices=_METRICS, metavar="NAME",
                   help=f"the per-run metric, one of {', '.join(_METRICS)} (default: %(default)s)")
    p.add_argument("--cvar", type=number(0.0, 0.999), default=0.9, metavar="ALPHA",
                   help="the risk: CVaR at ALPHA, the mean of the worst (1 - ALPHA) of the runs (default: 0.9)")
    p.add_argument("--failure-value", type=number(0.0, None, lo_open=True), default=None, metavar="V",
                   help="what a failed run's metric counts as, at least (default: twice the cross-track limit)")
    p.add_argument("--train", type=number(2, 100000, integer=True), default=200, metavar="N",
                   help="training sample size (the same samples and noise seeds for every candidate)")
    p.add_argument("--seed", type=number(0, 2**31, integer=True), default=0, metavar="S",
                   help="seed of the training sample (noise seeds S..S+N-1); the optimiser's is S+1")
    p.add_argument("--max-evals", type=number(2, 100000, integer=True), default=60, metavar="N",
                   help="candidates evaluated at most, the start included (whole generations)")
    p.add_argument("--popsize", type=number(2, 1000, integer=True), default=None, metavar="N",
                   help="CMA-ES population (default: 4 + floor(3 ln n) for n design variables)")
    p.add_argument("--sigma0", type=number(0.0, 1.0, lo_open=True), default=0.15, metavar="S",
                   help="CMA-ES initial step, in units of the bounds' width (default: 0.15)")
    p.add_argument("--validate-runs", type=number(0, 1000000, integer=True), default=1000, metavar="N",
                   help="held-out runs of each design after tuning (0: none) (default: 1000)")
    p.add_argument("--validate-seed", type=number(0, 2**32 - 1000001, integer=True), default=None, metavar="S",
                   help="seed of the held-out sample (default: the training seed + 1,000,000)")
    p.add_argument("--validate", metavar="FILE", default=None,
                   help="only validate this scenario file (e.g. a tuned.toml) against --scenario (default: tune, "
                        "then validate)")
    p.add_argument("--minimise", choices=_LIMITS, default=None, metavar="LIMIT",
                   help=f"only find the smallest deflection limit ({', '.join(_LIMITS)}) holding the mission "
                        "with --scenario's gains, by bisection within its bounds (default: tune)")
    p.add_argument("--success", type=number(0.0, 0.9999, lo_open=True), default=0.95, metavar="P",
                   help="--minimise: the required lower end of the 95 %% Wilson interval (default: 0.95)")
    p.add_argument("--actuator-runs", type=number(73, 1000000, integer=True), default=120, metavar="N",
                   help="--minimise: runs at each limit (73 is the least whose all-pass Wilson bound reaches 0.95; "
                        "the default 120 holds with one failure)")
    p.add_argument("--tol", type=number(0.0, None, lo_open=True), default=0.5, metavar="X",
                   help="--minimise: stop when the bracket is narrower (file units: deg) (default: 0.5)")
    p.add_argument("--retune", action="store_true",
                   help="--minimise: re-tune the gains (--design-vars) at each limit tried, a small tuning of its "
                        "own from --scenario's gains (default: the gains fixed)")
    p.add_argument("--retune-train", type=number(2, 100000, integer=True), default=20, metavar="N",
                   help="--retune: training samples of each step's tuning (default: 20)")
    p.add_argument("--retune-evals", type=number(2, 100000, integer=True), default=12, metavar="N",
                   help="--retune: candidates of each step's tuning, the start included (default: 12)")
    p.add_argument("--maneuver", choices=maneuver_names(), default="path",
                   help="an entry of the maneuver catalogue (default: path, Section 4.3)")
    p.add_argument("--duration", type=DURATION, default=None, metavar="S",
                   help="simulated time of each run [s] (default: the maneuver's)")
    _path_controller_arg(p)
    p.add_argument("--controller-knows-vehicle", action="store_true",
                   help="the controller uses the sampled vehicle (default: model mismatch, the nominal one)")
    _workers_arg(p)
    _model_arg(p)
    p.add_argument("--scenario", metavar="FILE", default=None,
                   help="the starting gains and settings (default: the package's scenarios/paper.toml)")
    _out_arg(p, "runs/tune", "the tuning run (resumable)")
    _build_arg(p)
    _no_figures_arg(p)
    _fresh_arg(p)
    _scheduler_arg(p)


def _study(args, model):
    # deferred: `supercav --help` and a refused flag import no CasADi, NumPy or study (start-up)
    from ..studies.tune import TuneStudy, require_cma
    from ..studies.tune_space import parse_var
    from ..studies.uncertainty import load_uncertainty

    if args.minimise is None and args.validate is None:
        require_cma()  # refused in one line before any work
    study = TuneStudy(design_vars=tuple(args.design_vars), narrower=tuple(parse_var(v) for v in args.var),
                     bounds_file=args.bounds, unc=load_uncertainty(args.uncertainty, params=model.params),
                     metric=args.metric, alpha=args.cvar, failure_value=args.failure_value, train=args.train,
                     seed=args.seed, max_evals=args.max_evals, popsize=args.popsize, sigma0=args.sigma0,
                     known=args.controller_knows_vehicle, maneuver=args.maneuver)
    if args.minimise is None and args.validate is None:
        # deferred: `supercav --help` and a refused flag import no CasADi, NumPy or study (start-up)
        from ..studies.tune import check_budget

        check_budget(study)
    return study


def _retune(args, study):
    """``--retune``'s budget (a whole CMA-ES generation checked before any work), or None."""
    if not args.retune:
        if args.retune_train != 20 or args.retune_evals != 12:
            raise ValueError("--retune-train and --retune-evals need --retune")
        return None
    if args.minimise is None:
        raise ValueError("--retune re-tunes the gains of a --minimise search; give --minimise LIMIT")
    # deferred: `supercav --help` and a refused flag import no CasADi, NumPy or study (start-up)
    from ..studies.tune import TuneStudy, check_budget, require_cma
    from ..studies.tune_retune import Retune

    require_cma()
    gains = tuple(n for n in study.design_vars if n != args.minimise)
    try:
        check_budget(TuneStudy(design_vars=gains, max_evals=args.retune_evals, popsize=args.popsize))
    except ValueError as exc:
        raise ValueError(str(exc).replace("--max-evals", "--retune-evals")) from None
    return Retune(train=args.retune_train, max_evals=args.retune_evals, design_vars=gains, popsize=args.popsize,
                  sigma0=args.sigma0)


def cmd_tune(args) -> int:
    # deferred: `supercav --help` and a refused flag import no CasADi, NumPy or study (start-up)
    from ..studies import robustness as rb
    from ..studies import tune_run

    model = _model(args)
    study = _study(args, model)  # bad names and bounds refused before the folder is made
    retune = _retune(args, study)
    # deferred: `supercav --help` and a refused flag import no CasADi, NumPy or study (start-up)
    from ..studies.tune_space import design_bounds

    names = study.design_vars if args.minimise is None else (args.minimise,) + (retune.design_vars if retune else ())
    design_bounds(names, args.bounds)
    # deferred: `supercav --help` and a refused flag import no CasADi, NumPy or study (start-up)
    from ..free_params import free_layout_of

    free_layout_of(study.unc.names + tuple(n for n in names if n not in study.unc.names))  # e.g. delta_f_max
    # with a sampled delta_r_max: two entries setting one limit, refused before the folder is made
    if args.validate:
        # deferred: `supercav --help` and a refused flag import no CasADi, NumPy or study (start-up)
        from ..simulation.scenario import load_scenario

        load_scenario(args.validate)  # a missing or bad file refused in one line, naming it
    out = _study_out(args)
    sc = rb.robustness_scenario(model, _scenario(args), args.maneuver, None, args.duration, controller=args.controller)
    _check_duration(model, sc)
    opts = _run_options(args, out)
    if args.minimise:
        # deferred: `supercav --help` and a refused flag import no CasADi, NumPy or study (start-up)
        from ..studies.tune_actuator import Search

        res = tune_run.minimise_actuator(model, sc, opts, study, args.minimise,
                                         Search(args.actuator_runs, args.success, args.tol), retune)
    elif args.validate:
        res = tune_run.validate_file(model, sc, opts, study, args.validate, args.validate_runs or 1000,
                                     args.validate_seed)
    else:
        res = tune_run.tune_and_validate(model, sc, opts, study, args.validate_runs, args.validate_seed)
    emit(args, res, lambda r: tune_text(r, out))
    return 0


def _design_line(d: dict) -> str:
    return ", ".join(f"{k} = {v:.4g}" for k, v in d.items())


def tune_report_text(d: dict) -> str:
    """``supercav report`` of a tune folder (:func:`~supercav_casadi.studies.summary.study_summary`)."""
    lines = tune_text(d["summary"], d["folder"]).splitlines()
    return "\n".join(lines[:-1] + [f"  folder {d['folder']}"])  # read, not written


def _train_lines(r: dict) -> list[str]:
    """A training store's candidates (:func:`~supercav_casadi.studies.tune_report.train_summary`)."""
    n, cands = r["train"], r["candidates"]
    seed = r.get("seed")
    fixed = r.get("fixed_limit") or {}
    lines = [f"tune training store: {len(cands)} candidates x {n} runs (row candidate x {n} + sample; the same "
             f"{n} samples, seed {seed}, noise seeds {seed}..{seed + n - 1}, for every candidate)"
             + "".join(f"; {k} fixed at {v:g}" for k, v in fixed.items()),
             f"  objective: {r['risk']} of {r['metric']}, a failed run counted as max(metric, {r['failure_value']:g})"]
    for c, what in ((cands[0] if cands else None, "start"), (r.get("best"), "best")):
        if c:
            lines.append(f"  {what} (candidate {c['candidate']}): fitness {c['fitness']:.4g}, "
                         f"{c['passed']}/{c['runs']} pass: {_design_line(c['design'])}")
    part = [c["candidate"] for c in cands if not c["complete"]]
    if part:
        lines.append(f"  incomplete (a stopped run; the same command resumes it): candidates {part}")
    return lines + _old_rule_lines(r)


def _old_rule_lines(r: dict) -> list[str]:
    """A store's rows made before saturation gaps were bridged: their pass flags are the old rule's."""
    n = r.get("old_rule_rows")
    return [f"  {n} row(s) made before saturation gaps were bridged: their pass flags are the old rule's "
            "(the raw longest run of unmet steps)"] if n else []


def _bracket(b) -> str:
    """The minimum's interval: above the highest failing limit, at or below the lowest holding one."""
    lo, hi = b
    return f"({'-inf' if lo is None else f'{lo:g}'}, {'?' if hi is None else f'{hi:g}'}]"


def tune_text(r: dict, out) -> str:
    """The lines ``supercav tune`` prints."""
    lines = []
    if r.get("study") == "tune-train":
        return "\n".join(_train_lines(r) + [f"  wrote {out}"])
    if r.get("study") == "tune-actuator":
        lines.append(f"smallest {r['variable']} holding the mission (Wilson lower >= {r['success_required']:g}, "
                     f"{r['runs_per_step']} runs a step): {r['verdict']}, "
                     f"{_bracket(r['bracket'])} {r['unit']}")
        for s in sorted(r["steps"], key=lambda s: s["value"]):
            lo, hi = s["ci95_wilson"]
            lines.append(f"  {s['value']:8.3f} {r['unit']}: {s['passed']}/{s['runs']} pass, Wilson [{lo:.3f}, "
                         f"{hi:.3f}] {'holds' if s['holds'] else 'fails' if s.get('complete', True) else 'incomplete'}")
            if s.get("retune"):
                t = s["retune"]
                lines.append(f"           re-tuned ({t['candidates']} candidates x {t['train']}): training fitness "
                             f"{t['start_fitness']:.4g} -> {t['tuned_fitness']:.4g} (candidate {t['tuned_candidate']})")
        lines += _old_rule_lines(r)
        cal = r.get("calibrate") or {}
        if "value" in cal:
            lines.append(f"  steady calibrate for the path's {cal['target_yaw_rate_deg_s']:.2f} deg/s: "
                         f"{cal['value']:.3f} {r['unit']}")
        lines.append(f"  wrote {out}")
        return "\n".join(lines)
    if "history" in r:
        lines += [f"tuned {len(r['design_vars'])} design variables, {r['evaluations']} candidates x {r['train']} "
                  f"training runs: training {r['risk']} of {r['metric']} {r['start_fitness']:.4g} -> "
                  f"{r['tuned_fitness']:.4g}",
                  f"  start: {_design_line(r['start'])}", f"  tuned: {_design_line(r['tuned'])}"]
        if r.get("at_bounds"):
            lines.append(f"  at a bound: {', '.join(r['at_bounds'])}")
    v = r.get("validation")
    if v:
        lines.append(f"held-out validation: {v['runs']} runs, seed {v['seed']}")
        for k in ("start", "tuned"):
            d = v[k]
            lo, hi = d["ci95_wilson"]
            ms = d["metric_summary"]
            lines.append(f"  {k:>5}: {d['passed']}/{d['runs']} pass, Wilson [{lo:.3f}, {hi:.3f}], CVaR90 "
                         f"{d['cvar']:.4g}, median {ms.get('median', float('nan')):.4g}, max {ms.get('max', float('nan')):.4g}")
        if "cvar_change" in v:
            lines.append(f"  CVaR change {100 * v['cvar_change']:+.1f} %")
    lines.append(f"  wrote {out}")
    return "\n".join(lines)
