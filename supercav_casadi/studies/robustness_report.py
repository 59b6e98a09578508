"""The report of a robustness study from its rows: success probability with 95 % intervals
under the study's and the strict criteria, the metrics' distributions over the finished runs,
and the drivers of failure (:func:`report`); the rows as the study store holds them
(:func:`store_row`, :func:`unstore_row`) and a study folder read back (:func:`read_robustness`,
:func:`stored_report`, what ``supercav report DIR`` shows).
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np

from . import runfolder as rf
from .criteria import STRICT, Criteria, verdict
from .stats import binned_failure_rates, spearman
from .store import flatten, read_study
from .uncertainty import Distribution, Uncertainty

__all__ = ["METRICS", "WORST_METRIC", "WORST_RANKING", "DRIVER_BINS", "NO_EFFECT_DISTURBANCE", "no_effect",
           "store_row", "unstore_row", "read_robustness", "stored_report", "report"]

#: The per-run metrics of a row (from the run's summary), and the one the drivers are ranked on.
METRICS = ("max_cross_track_m", "rmse_cross_track_m", "max_abs_roll_rate_deg_s", "max_abs_sway_m_s",
           "planing_time_fraction", "max_planing_force_N", "allocation_failures", "max_allocation_residual",
           "final_yaw_rate_deg_s", "saturated_steps", "saturation_episodes", "longest_saturation_s",
           "saturation_time_s", "longest_bridged_saturation_s")
WORST_METRIC = "max_cross_track_m"
#: How the drivers' ``spearman_worst`` ranks a run that did not finish.
WORST_RANKING = ("a run stopped early (left the model's validity) or refused ranks worst (+inf): "
                 "worse than any run that finished")
DRIVER_BINS = 5  # equal-count bins of the binned failure rates


def store_row(row: dict) -> dict:
    """A run's row as the study store holds it: flat (``params.m0``), the reasons one JSON string."""
    return flatten(row | {"reasons": json.dumps(row["reasons"])})


def unstore_row(flat: dict) -> dict:
    """The row of :meth:`.robustness.RobustnessWorker.one` back from :func:`store_row`."""
    row, params = {}, {}
    for k, v in flat.items():
        if k.startswith("params."):
            params[k[len("params."):]] = v
        else:
            row[k] = v
    row["params"] = params
    row["reasons"] = json.loads(row["reasons"])
    return row



def _stored(study, runs: int | None = None) -> list[dict]:
    """The rows of a :class:`.store.Study` (or store) in run order, as
    :meth:`.robustness.RobustnessWorker.one` made them."""
    rows = study.rows if isinstance(study.rows, dict) else study.rows()
    ids = sorted(i for i in rows if isinstance(i, int) and (runs is None or 0 <= i < runs))
    return [unstore_row(rows[i]) for i in ids]


def read_robustness(out) -> dict:
    """A study folder read back (:func:`.store.read_study`): ``{"manifest", "rows" (in run order), "summary",
    "series_ids"}`` exactly as written."""
    st = read_study(out)
    return {"manifest": st.manifest, "rows": _stored(st), "summary": rf.read_json(Path(out) / "summary.json"),
            "series_ids": list(st.series_ids)}


def _from_manifest(manifest: dict) -> tuple[Uncertainty, Criteria]:
    """The study's distributions and criteria as its manifest records them (for ``supercav report``)."""
    cfg = manifest["config"]
    num = ("low", "high", "mean", "std", "mode")  # NaN is stored as the string "nan" (runfolder.jsonable)
    dists = tuple(Distribution(**{k: float(v) if k in num else v for k, v in d.items()})
                  for d in cfg["uncertainty"]["distributions"])
    c = dict(cfg["criteria"])  # a manifest of before the sources and episodes has the four first keys only
    if isinstance(c.get("max_saturation_episode_s"), str):
        c["max_saturation_episode_s"] = float(c["max_saturation_episode_s"])  # "inf" as runfolder.jsonable wrote it
    criteria = Criteria(**c)
    return Uncertainty("", "", dists, criteria), criteria


def stored_report(study, inert: dict[str, str] | None = None) -> dict:
    """:func:`report` recomputed from a :class:`.store.Study`'s rows and manifest (``supercav report DIR``);
    ``inert``: ``{name: why}`` of more parameters not to rank (a tuning run's design variables)."""
    unc, criteria = _from_manifest(study.manifest)
    sc = study.manifest["config"].get("scenario") or {}
    inert = no_effect(unc.names, disturbance=sc.get("disturbance")) | (inert or {})
    return report(_stored(study, study.manifest["config"].get("runs")), unc, criteria, inert)


#: Why a free parameter has no effect in a maneuver (:func:`no_effect`).
NO_EFFECT_DISTURBANCE = "the maneuver has no disturbance for the factor to scale"


def no_effect(names, scenario=None, disturbance: str | None = None) -> dict[str, str]:
    """``{name: why}`` of the sampled parameters that cannot change a run of this maneuver.

    ``dist_amplitude`` scales the scenario's disturbance: with none (the
    ``circle`` maneuver) it multiplies zero. Such a parameter is still sampled
    (the samples stay those of the file, reproducible) but is left out of the
    drivers: its correlation with anything is noise. ``noise_q`` always acts,
    since the sample sets the noise level whatever the scenario's.
    """
    if disturbance is None and scenario is not None:
        disturbance = scenario.disturbance
    out = {}
    if "dist_amplitude" in names and disturbance == "none":
        out["dist_amplitude"] = NO_EFFECT_DISTURBANCE
    return out



def report(rows: list[dict], unc: Uncertainty, criteria: Criteria, inert: dict[str, str] | None = None) -> dict:
    """Success probability with 95 % intervals, the metrics' distributions and the drivers of failure.

    The verdict is recomputed from the rows (:func:`.criteria.verdict`) under ``criteria`` (the
    top-level ``passed``, ``success_probability``, ``ci95_*``, ``failure_reasons`` as codes) and
    under :data:`.criteria.STRICT` (``strict``: the same keys), so a study reads the same whichever
    criteria its rows were judged by when they ran.

    Metrics: the distribution of each per-run metric over the runs that
    finished (``metrics_runs``); a run stopped early (or refused) has values
    truncated at its stop, so it is left out and counted (``metrics_excluded``).

    Drivers: for each parameter the Spearman rank correlation with the worst
    metric (:data:`WORST_METRIC`; a run stopped early or in error ranks worst,
    +inf, :data:`WORST_RANKING`) and with the failure indicator (1 = failed),
    and the failure rate in each fifth of the runs sorted by the parameter
    (:func:`binned_failure_rates`) with its range, the sensitivity index the
    drivers are ordered by when some but not all runs failed (else by the worst
    metric's correlation). ``inert``: the parameters with no effect in the
    maneuver (:func:`no_effect`), left out of the drivers (``no_effect``).
    """
    n = len(rows)
    study, strict = verdict(rows, criteria), verdict(rows, STRICT)  # recomputed from the rows, both sets
    k = study["passed"]
    inert = dict(inert or {})
    finished = [r for r in rows if not (r.get("stopped") or r.get("error"))]
    metrics = {}
    for m in METRICS:
        v = np.array([math.nan if r.get(m) is None else r[m] for r in finished], float)
        v = v[np.isfinite(v)]
        metrics[m] = ({"mean": float(v.mean()), "std": float(v.std()), "min": float(v.min()),
                       "p05": float(np.percentile(v, 5)), "median": float(np.median(v)),
                       "p95": float(np.percentile(v, 95)), "max": float(v.max())} if len(v) else {})
    worst = np.array([math.inf if (r.get("stopped") or r.get("error")) else r.get(WORST_METRIC, math.nan)
                      for r in rows], float)
    failed = np.array([0.0 if ok else 1.0 for ok in study.pop("passed_by_run")])
    strict.pop("passed_by_run")
    drivers = []
    for name in unc.names:
        if name in inert:
            continue
        x = np.array([r["params"][name] for r in rows], float)
        rw = spearman(x, worst) if n > 1 else math.nan
        rf_ = spearman(x, failed) if n > 1 and 0 < k < n else math.nan
        rates = binned_failure_rates(x, failed, DRIVER_BINS)
        spread = float(np.max(rates) - np.min(rates)) if np.all(np.isfinite(rates)) and 0 < k < n else math.nan
        # None (JSON null) where a number is undefined: no spread, too few runs, no failure at all
        drivers.append({"parameter": name, "spearman_worst": rw if math.isfinite(rw) else None,
                        "spearman_failure": rf_ if math.isfinite(rf_) else None,
                        "failure_rate_by_quintile": [float(r) for r in rates] if np.all(np.isfinite(rates)) else None,
                        "failure_rate_range": spread if math.isfinite(spread) else None})
    key = "failure_rate_range" if 0 < k < n and n >= DRIVER_BINS else "spearman_worst"
    drivers.sort(key=lambda d: -abs(d[key]) if d[key] is not None else 0.0)
    return {
        **study,  # runs, passed, failed, success_probability, ci95_*, failure_reasons (codes), criteria
        "strict": strict,  # the same under criteria.STRICT: any unmet step fails
        "worst_metric": WORST_METRIC,
        "worst_metric_ranking": WORST_RANKING,
        "metrics": metrics,
        "metrics_runs": len(finished),
        "metrics_excluded": n - len(finished),
        "drivers": drivers,
        "drivers_ranked_by": key,
        "no_effect": inert,
        "parameters": {d.name: {"distribution": d.kind, "low": d.low, "high": d.high, "unit": d.unit,
                                "source": d.source} for d in unc.parameters},
    }
