"""``supercav report`` of the stores under a ``supercav tune`` folder, each recomputed from its rows
and manifest (the registry's ``summary`` and ``text`` of the studies ``tune``, ``tune-validation``
and ``tune-actuator``):

* ``train/`` (study ``tune``; also each ``retune/step_k`` of a ``--retune`` search): the training
  runs, row ``candidate x train + sample``; each candidate's design (its stored parameters) and
  its fitness (:func:`.tune_objective.fitness`, the manifest's metric, CVaR level and penalty);
* ``validation/<label>/`` (study ``tune-validation``): one design on the held-out sample, a
  robustness run set: success probability with its Wilson interval, the metrics' distributions
  and the drivers (:func:`.robustness_report.report`; the design variables, the same in every run,
  are not ranked), and the design's CVaR;
* ``actuator/`` (study ``tune-actuator``): the bisection's runs, row ``step x runs + sample``;
  each step's limit, success count, Wilson interval and verdict, and the bracket they give.
"""

from __future__ import annotations

from ..free_params import FREE_PARAMETERS
from .criteria import EPISODE_KEY
from .robustness_report import stored_report, unstore_row
from .texts import robustness_report_text
from .tune_eval import DESIGN_SOURCE
from .tune_objective import cvar, fitness, surrogate
from .tune_verdict import bracket_of, step_verdict

__all__ = ["train_summary", "validation_summary", "actuator_summary", "validation_report_text"]


def _groups(st, size: int) -> dict[int, list[dict]]:
    """The stored rows (unstored: robustness rows) grouped by ``id // size``, each group in id order."""
    out: dict[int, list[dict]] = {}
    for i in sorted(i for i in st.rows if isinstance(i, int)):
        out.setdefault(i // size, []).append(unstore_row(st.rows[i]))
    return out


def _old_rule_rows(st) -> int:
    """The rows of a store made before saturation gaps were bridged (no ``longest_bridged_saturation_s``):
    their stored pass flags, which the tuning's fitness and a bisection's counts read, are the old rule's."""
    return sum(1 for r in st.rows.values() if not r.get("error") and EPISODE_KEY not in r)


def train_summary(folder, st, summ: dict) -> dict:
    """The candidates of a training store: design, fitness and passes of each (complete or not)."""
    cfg = st.manifest["config"]
    t, n = cfg["tune"], int(cfg["train"])
    cands = []
    for k, rows in _groups(st, n).items():
        design = {v: rows[0]["params"].get(v) for v in t["design_vars"]}
        cands.append({"candidate": k, "design": design, "complete": len(rows) == n,
                      **fitness(rows, t["metric"], t["alpha"], t["failure_value"])})
    done = [c for c in cands if c["complete"]]
    best = min(done, key=lambda c: (c["fitness"], c["candidate"])) if done else None
    return summ | {"study": "tune-train", "train": n, "seed": cfg.get("seed"), "design_vars": t["design_vars"],
                   "metric": t["metric"], "risk": f"CVaR{round(100 * t['alpha'])}", "failure_value": t["failure_value"],
                   "max_evals": t["max_evals"], "popsize": t["popsize"], "fixed_limit": cfg.get("fixed_limit"),
                   "candidates": cands, "best": best, "old_rule_rows": _old_rule_rows(st)}


def validation_summary(folder, st, summ: dict) -> dict | None:
    """One design's held-out runs as a robustness report, with its risk; a store whose manifest
    predates its distributions: its summary.json as written."""
    cfg = st.manifest["config"]
    if "uncertainty" not in cfg or "criteria" not in cfg:
        return summ or None
    inert = {d["name"]: d["source"] for d in cfg["uncertainty"]["distributions"] if d.get("source") == DESIGN_SOURCE}
    rep = stored_report(st, inert)
    obj = cfg.get("objective") or {}
    rows = [unstore_row(st.rows[i]) for i in sorted(i for i in st.rows if isinstance(i, int))]
    if obj and rows:
        rep["cvar"] = cvar([surrogate(r, obj["metric"], obj["failure_value"]) for r in rows], obj["alpha"])
        rep.update(metric=obj["metric"], risk=f"CVaR{round(100 * obj['alpha'])}")
    return summ | rep | {"label": cfg.get("label"), "design": cfg.get("design"), "maneuver": cfg.get("maneuver"),
                         "controller_knows_vehicle": cfg.get("controller_knows_vehicle")}


def validation_report_text(d: dict) -> str:
    """``supercav report`` of a validation store: the robustness table, then the design and its risk."""
    s = d["summary"]
    lines = [robustness_report_text(d)]
    if s.get("design"):
        lines.append(f"  design ({s.get('label')}): " + ", ".join(f"{k} = {v:.4g}" for k, v in s["design"].items()))
    if s.get("cvar") is not None:
        lines.append(f"  {s.get('risk')} of {s.get('metric')} (a failed run counted as at least "
                     f"{s.get('failure_value', 'the penalty')}): {s['cvar']:.4g}")
    return "\n".join(lines)


def actuator_summary(folder, st, summ: dict) -> dict:
    """The bisection's steps from its store: limit, passes, Wilson interval, verdict; the bracket."""
    cfg = st.manifest["config"]
    name, runs, success = cfg["variable"], int(cfg["runs"]), float(cfg["success"])
    steps = []
    for k, rows in _groups(st, runs).items():
        s = step_verdict(k, float(rows[0]["params"][name]), rows, runs, success)
        reasons = s.pop("reasons")  # after "complete", as this summary always listed them
        steps.append(s | {"complete": len(rows) == runs, "reasons": reasons})
    lo, hi = bracket_of(steps)
    verdict = ("bracketed" if lo is not None and hi is not None else "no holding limit yet" if hi is None
               else "no failing limit below the lowest holding one")
    return summ | {"study": "tune-actuator", "variable": name, "unit": FREE_PARAMETERS[name].file_unit,
                   "success_required": success, "runs_per_step": runs, "seed": cfg.get("seed"), "verdict": verdict,
                   "bracket": [lo, hi], "minimum": hi, "steps": steps, "retuned": "retune" in cfg,
                   "old_rule_rows": _old_rule_rows(st)}
