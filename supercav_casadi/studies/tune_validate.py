"""The held-out validation of ``supercav tune``: designs judged on samples they were not tuned on.

Each design is run on the same ``runs`` held-out samples (a Latin hypercube of the uncertainty
file with seed ``seed_v``, run i's noise seed ``seed_v + i``; common random numbers between the
designs), a robustness-style run set in a study store of its own (``validation/<label>/``): the
success probability with its Wilson interval, the metrics' distributions and the drivers
(:func:`.robustness_report.report`), and the risk (CVaR) of the metric as the training measured it.

Held out: the default ``seed_v = seed + HELD_OUT_OFFSET`` (10^6) draws another hypercube, and its
noise seeds ``seed_v .. seed_v + runs - 1`` are disjoint from the training's ``seed .. seed + train - 1``
(:func:`held_out_seed` refuses an overlap).
"""

from __future__ import annotations

import numpy as np

from . import runfolder as rf
from .engine import STORE_LAYOUT, study_config
from .robustness_report import no_effect, report
from .sampling import sample
from .store import StudyStore
from .tune_eval import DESIGN_SOURCE
from .tune_objective import Objective, cvar, surrogate

__all__ = ["HELD_OUT_OFFSET", "held_out_seed", "validate", "design_report"]

#: The held-out sample's seed is the training seed plus this (the noise seeds of the two never meet
#: while the training sample is smaller).
HELD_OUT_OFFSET = 1_000_000


def held_out_seed(seed: int, train: int, runs: int, seed_v: int | None = None) -> int:
    """The validation seed (default ``seed + HELD_OUT_OFFSET``); an overlap of its noise seeds with
    the training's is refused in one line."""
    v = seed + HELD_OUT_OFFSET if seed_v is None else int(seed_v)
    if v < seed + train and seed < v + runs:
        raise ValueError(f"--validate-seed {v}: its noise seeds {v}..{v + runs - 1} overlap the training's "
                         f"{seed}..{seed + train - 1}; a held-out sample must be disjoint")
    return v


def design_report(rows: list[dict], runner, obj: Objective) -> dict:
    """The robustness report of one design's runs, with the design's risk and the metric's values."""
    metric, alpha, penalty = obj.metric, obj.alpha, obj.penalty
    inert = {n: DESIGN_SOURCE for n in runner.space.names} | no_effect(runner.unc.names, runner.scenario)
    rep = report(rows, runner.unc, runner.unc.criteria, inert)
    s = [surrogate(r, metric, penalty) for r in rows]
    raw = [float(r[metric]) if r.get(metric) is not None else float("nan") for r in rows]
    rep.update(metric=metric, risk=f"CVaR{round(100 * alpha)}", cvar=cvar(s, alpha),
               cvar_passed_only=cvar([v for v, r in zip(s, rows) if r.get("passed")], alpha)
               if any(r.get("passed") for r in rows) else None,
               worst_runs=[int(i) for i in np.argsort(s)[::-1][:5]], metric_values=raw, failure_value=penalty)
    return rep


def validate(runner, designs: dict, runs: int, seed_v: int, out, opts, obj: Objective) -> dict:
    """Run each design (``{label: values}``, file units, the runner's design order) on the held-out
    sample into ``out/<label>/`` and return ``{label: report}`` (each also its folder's ``summary.json``;
    the returned report carries the rows too, as ``_rows``)."""
    samples = sample(runner.sampled, runs, seed_v, "lhs")
    seeds = [seed_v + i for i in range(runs)]
    reports = {}
    for label, design in designs.items():
        cfg = study_config(runner.model, runner.scenario.with_(seed=seed_v), runs=runs, label=label,
                           design=runner.space.as_dict(design), uncertainty_sha256=runner.unc.digest,
                           controller_knows_vehicle=bool(runner.known), layout=STORE_LAYOUT,
                           # what `supercav report` needs to recompute the report from the rows, as a robustness
                           # study's manifest holds it (the loop's distributions: the design variables' too)
                           criteria=rf.jsonable(runner.unc.criteria),
                           uncertainty={"file_sha256": runner.unc.digest, "parameters": list(runner.unc.names),
                                        "distributions": rf.jsonable(list(runner.unc.parameters))},
                           objective={"metric": obj.metric, "alpha": obj.alpha, "failure_value": obj.penalty})
        store = StudyStore.open(out / label, rf.manifest("tune-validation", cfg), fresh=opts.fresh,
                                valid_id=range(runs).__contains__, progress=opts.progress)
        try:
            rows = runner.run(store, f"validation ({label})", runner.tasks(0, samples, seeds, design), runs)
        finally:
            store.close()
        ordered = [rows[i] for i in range(runs)]
        rep = design_report(ordered, runner, obj)
        rep.update(label=label, design=runner.space.as_dict(design), seed=seed_v, runs_requested=runs)
        rf.write_json(out / label / "summary.json", rep)
        reports[label] = rep | {"_rows": ordered}  # the rows for the figures, not for the summary
    return reports
