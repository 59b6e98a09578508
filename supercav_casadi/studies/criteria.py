"""Pass/fail criteria of a robustness run, each with its operational reason, and the
study's verdict under two sets of criteria.

A run passes when every criterion holds. The criteria are read from an
uncertainty file's ``[criteria]`` (:func:`load_criteria`), one table per
criterion with its ``value`` and its ``source``: what would go wrong for the
vehicle past the limit. Unknown keys, a missing criterion and a criterion
without a source are refused, the key named.

The events the criteria look at are defined once, in
:mod:`supercav_casadi.simulation.events` (a failed allocation, a saturated best
fit, a saturation episode, planing), and carried by every row of a study
(:data:`ROW_KEYS`), so that :func:`verdict` recomputes the pass/fail of every
run under any criteria from the stored rows.

:data:`STRICT` are the criteria the study used before a saturated best fit
and a failed allocation were told apart: any step whose target is not met
(saturated or failed) fails the run. Reports show the study under both.

Failure reasons are codes (:data:`REASONS`), not sentences.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from ..inputs import show
from ..schema import Key, SchemaError, Table, check_table, file_label
from .runfolder import jsonable
from .stats import clopper_pearson_interval, wilson_interval

__all__ = ["Criteria", "STRICT", "STRICT_SOURCE", "REASONS", "ROW_KEYS", "EPISODE_KEY", "OLD_EPISODE_KEY", "old_rule", "CRITERIA_KEYS", "CRITERIA_TABLES",
           "load_criteria",
           "evaluate", "verdict", "criteria_text", "verdict_lines", "old_rule_text", "report_markdown"]

#: The failure reasons of a run, code: meaning.
REASONS = {
    "error": "the run raised (a refused sample)",
    "stopped": "the run left the model's validity and was stopped",
    "cross_track": "cross-track error above max_cross_track_m",
    "planing": "planing fraction above max_planing_fraction",
    "allocation_failed": "failed allocations (not converged, non-finite) above max_allocation_failures",
    "saturation_episode": "a saturation episode (gaps under 10 ms bridged) longer than max_saturation_episode_s",
    "target_unmet": "steps whose target was not met (saturated or failed) above max_unmet_steps",
}

#: What a row must carry for :func:`evaluate` under any criteria (:mod:`..simulation.events`).
ROW_KEYS = ("max_cross_track_m", "planing_time_fraction", "allocation_failures", "saturated_steps",
            "longest_saturation_s", "longest_bridged_saturation_s", "stopped", "error")
#: The row key a saturation episode is judged by, and the one of a row made before the bridge
#: (:data:`~..simulation.events.SATURATION_BRIDGE_S`), judged by the raw maximal run (the old rule).
EPISODE_KEY, OLD_EPISODE_KEY = "longest_bridged_saturation_s", "longest_saturation_s"


def old_rule(row: dict) -> bool:
    """Whether a row's saturation episode is judged by the old, unbridged rule: a finished row made
    after saturation and failure were told apart (it has ``saturated_steps``) but before short gaps
    were bridged (no :data:`EPISODE_KEY`)."""
    return not row.get("error") and "saturated_steps" in row and EPISODE_KEY not in row


@dataclass(frozen=True)
class Criteria:
    """Pass/fail of a run: every criterion must hold.

    Attributes
    ----------
    max_cross_track_m : float, largest allowed distance to the reference path [m]
    max_planing_fraction : float, largest allowed fraction of steps with the transom planing
    max_allocation_failures : int, largest allowed number of failed allocation steps (no answer:
        not converged, or non-finite; :func:`~..simulation.events.allocation_failed`)
    require_valid : bool, the run must never leave the model's validity (never stopped)
    max_saturation_episode_s : float, longest allowed saturation episode [s]: the unmet steps with
        gaps shorter than :data:`~..simulation.events.SATURATION_BRIDGE_S` bridged
        (:func:`~..simulation.events.bridged`; a row without it: the raw maximal run); inf: no limit
    max_unmet_steps : int or None, largest allowed number of steps whose target was not met
        (saturated best fits and failures); None: no limit
    sources : dict, ``{criterion: operational reason}`` as the file states it
    """

    max_cross_track_m: float = 3.0
    max_planing_fraction: float = 0.0
    max_allocation_failures: int = 0
    require_valid: bool = True
    max_saturation_episode_s: float = math.inf
    max_unmet_steps: int | None = None
    sources: dict = field(default_factory=dict)


STRICT_SOURCE = ("the criteria before a saturated best fit and a failed allocation were told apart: "
                 "one step (1 ms) whose target is not met, saturated or failed, fails the run")
#: The strict criteria (before saturation and failure were told apart), for comparison.
STRICT = Criteria(max_cross_track_m=3.0, max_planing_fraction=0.0, max_allocation_failures=0, require_valid=True,
                  max_saturation_episode_s=math.inf, max_unmet_steps=0,
                  sources={k: STRICT_SOURCE for k in ("max_cross_track_m", "max_planing_fraction",
                                                      "max_allocation_failures", "require_valid",
                                                      "max_unmet_steps")})

_REQUIRED = ("max_cross_track_m", "max_planing_fraction", "max_allocation_failures", "max_saturation_episode_s",
             "require_valid")
_OPTIONAL = ("max_unmet_steps",)
CRITERIA_KEYS = _REQUIRED + _OPTIONAL


_SOURCE = Key("source", "string", "the criterion's operational reason: what goes wrong for the vehicle past "
              "the limit", nonempty=True)
#: The table of each criterion in an uncertainty file, ``[criteria.<name>]``: its value and its reason.
CRITERIA_TABLES = {t.name.split(".", 1)[1]: t for t in (
    Table("criteria.max_cross_track_m", (Key("value", "number", "largest distance to the path", unit="m",
                                             gt=0.0), _SOURCE)),
    Table("criteria.max_planing_fraction", (Key("value", "number", "largest fraction of steps planing", unit="1",
                                                ge=0.0, le=1.0), _SOURCE)),
    Table("criteria.max_allocation_failures", (Key("value", "integer", "most failed allocation steps", ge=0),
                                               _SOURCE)),
    Table("criteria.require_valid", (Key("value", "bool", "the run must never leave the model's validity"),
                                     _SOURCE)),
    Table("criteria.max_saturation_episode_s", (Key("value", "number", "longest saturation episode", unit="s",
                                                    ge=0.0), _SOURCE)),
    Table("criteria.max_unmet_steps", (Key("value", "integer", "most steps whose target was not met", ge=0),
                                       _SOURCE)),
)}


def load_criteria(path, c) -> Criteria:
    """The ``[criteria]`` table of an uncertainty file ``path``: one sub-table per criterion,
    ``{value, source}`` (:data:`CRITERIA_TABLES`). Refused in one line naming the file, the table and
    the key (:class:`~supercav_casadi.schema.SchemaError`): an unknown criterion or entry key, a missing
    criterion (all of :data:`CRITERIA_KEYS` but ``max_unmet_steps``), a missing or empty source, a value
    of the wrong type or range."""
    file = file_label(path)
    if not isinstance(c, dict):
        raise SchemaError(file, "criteria", "", f"must be a table, got {show(c, 60)}")
    for key in c:
        if key not in CRITERIA_TABLES:
            raise SchemaError(file, f"criteria.{key}", "", f"unknown criterion; [criteria] takes "
                                                           f"{', '.join(CRITERIA_KEYS)}")
    vals, sources = {}, {}
    for key in CRITERIA_KEYS:
        if key not in c:
            if key in _REQUIRED:
                raise SchemaError(file, f"criteria.{key}", "", "missing criterion (every criterion but "
                                                               f"{', '.join(_OPTIONAL)} must be given)")
            continue
        entry = check_table(CRITERIA_TABLES[key], c[key], file)
        vals[key], sources[key] = entry["value"], entry["source"]
    return Criteria(**vals, sources=sources)


def _over(row, key, limit) -> bool:
    """The row's ``key`` is above ``limit`` (NaN is: a number that is not one fails). A row without
    the key (made by hand, or by an older study) cannot fail on it."""
    v = row.get(key)
    return v is not None and not float(v) <= limit


def evaluate(row: dict, criteria: Criteria) -> tuple[bool, list[str]]:
    """Pass/fail of a run (its summary or its study row, :data:`ROW_KEYS`) and the codes of the
    reasons it failed (:data:`REASONS`; empty when it passed).

    A row without ``saturated_steps`` is from a study made before saturation and failure were
    told apart: its ``allocation_failures`` counted every unmet step, and it is read so. A row
    without ``longest_bridged_saturation_s`` is from a study made before short gaps were bridged:
    its episode is judged by ``longest_saturation_s``, the raw maximal run (:func:`verdict` counts
    them). A row without a metric cannot fail on it (``_over``).
    """
    if row.get("error"):
        return False, ["error"]
    why = []
    if criteria.require_valid and row.get("stopped"):
        why.append("stopped")
    if _over(row, "max_cross_track_m", criteria.max_cross_track_m):
        why.append("cross_track")
    if _over(row, "planing_time_fraction", criteria.max_planing_fraction):
        why.append("planing")
    legacy = "saturated_steps" not in row
    failed = int(row.get("allocation_failures") or 0)
    unmet = failed if legacy else failed + int(row.get("saturated_steps") or 0)
    if not legacy and failed > criteria.max_allocation_failures:
        why.append("allocation_failed")
    if not legacy and _over(row, OLD_EPISODE_KEY if old_rule(row) else EPISODE_KEY,
                            criteria.max_saturation_episode_s):
        why.append("saturation_episode")
    if legacy and criteria.max_unmet_steps is None and failed > criteria.max_allocation_failures:
        why.append("target_unmet")  # the old count: every unmet step was a "failure"
    if criteria.max_unmet_steps is not None and unmet > criteria.max_unmet_steps:
        why.append("target_unmet")
    return (not why, why)


def verdict(rows: list[dict], criteria: Criteria) -> dict:
    """The study under ``criteria``, recomputed from its rows: runs, passed, success probability with
    its 95 % Wilson and Clopper-Pearson intervals, failures by reason (a run may have several), the
    rows whose saturation episode was judged by the old rule, unbridged (``old_rule_rows``: made before
    the bridge), and the pass flag of each row in order (``passed_by_run``)."""
    flags, reasons = [], {}
    for r in rows:
        ok, why = evaluate(r, criteria)
        flags.append(ok)
        for code in why:
            reasons[code] = reasons.get(code, 0) + 1
    n, k = len(rows), sum(flags)
    judged = math.isfinite(criteria.max_saturation_episode_s)  # STRICT judges no episode
    old = sum(1 for r in rows if judged and old_rule(r))
    return {"runs": n, "passed": k, "failed": n - k, "success_probability": k / n if n else None,
            "ci95_wilson": list(wilson_interval(k, n)), "ci95_clopper_pearson": list(clopper_pearson_interval(k, n)),
            "failure_reasons": dict(sorted(reasons.items())), "old_rule_rows": old, "criteria": jsonable(criteria),
            "passed_by_run": flags}


def criteria_text(c: dict) -> str:
    """One line of the criteria of a summary (a :class:`Criteria` as JSON)."""
    parts = [f"max cross-track <= {c['max_cross_track_m']:g} m", f"planing fraction <= {c['max_planing_fraction']:g}",
             f"failed allocations <= {c['max_allocation_failures']}"]
    ep = c.get("max_saturation_episode_s")
    if ep is not None and not (isinstance(ep, str) or math.isinf(ep)):
        parts.append(f"saturation episodes <= {ep:g} s")
    if c.get("max_unmet_steps") is not None:
        parts.append(f"steps with the target not met <= {c['max_unmet_steps']}")
    parts.append("never stopped" if c.get("require_valid") else "stops allowed")
    return ", ".join(parts)


def _f(v, fmt):
    return "n/a" if v is None else format(v, fmt)


def verdict_lines(name: str, v: dict) -> list[str]:
    """The lines of a study under one set of criteria (:func:`verdict`), for every report."""
    lo, hi = v.get("ci95_wilson") or (None, None)
    lines = [f"  {name}: {v.get('passed', 0)}/{v.get('runs', 0)} pass, success probability "
             f"{_f(v.get('success_probability'), '.3f')}, 95 % Wilson [{_f(lo, '.3f')}, {_f(hi, '.3f')}]"]
    if v.get("criteria"):
        lines.append(f"    criteria: {criteria_text(v['criteria'])}")
    if v.get("failure_reasons"):
        lines.append("    failures by reason (a run may have several): "
                     + ", ".join(f"{k} {n}" for k, n in v["failure_reasons"].items()))
    if old := old_rule_text(v):
        lines.append("    " + old)
    return lines


def old_rule_text(v: dict) -> str:
    """The sentence on the rows of a verdict (:func:`verdict`) judged by the old, unbridged rule, or ""."""
    n = v.get("old_rule_rows")
    return (f"{n} row(s) made before saturation gaps were bridged: their saturation episode judged by the "
            "old rule, the raw longest run of unmet steps" if n else "")


def report_markdown(summ: dict) -> str:
    """``report.md`` of a robustness study: the verdict under the study's criteria (with each
    criterion's reason) and under :data:`STRICT`, failures by reason code (:data:`REASONS`)."""
    lines = [f"# Robustness study ({summ.get('maneuver', 'n/a')}, {summ.get('runs', 0)} runs)", "",
             "| criteria | pass | success probability | 95 % Wilson | failures by reason |",
             "| --- | --- | --- | --- | --- |"]
    for name, v in (("study (the uncertainty file's)", summ), ("strict (any unmet step fails)", summ.get("strict"))):
        if not v:
            continue
        lo, hi = v.get("ci95_wilson") or (None, None)
        why = ", ".join(f"`{k}` {n}" for k, n in (v.get("failure_reasons") or {}).items()) or "none"
        lines.append(f"| {name} | {v.get('passed', 0)}/{v.get('runs', 0)} | {_f(v.get('success_probability'), '.3f')} "
                     f"| [{_f(lo, '.3f')}, {_f(hi, '.3f')}] | {why} |")
    if old := old_rule_text(summ):
        lines += ["", old + "."]
    c = summ.get("criteria") or {}
    if c:
        lines += ["", "## The study's criteria", "", "| criterion | value | reason |", "| --- | --- | --- |"]
        src = c.get("sources") or {}
        lines += [f"| `{k}` | {c[k]} | {src.get(k, '')} |" for k in CRITERIA_KEYS if k in c and c[k] is not None]
    lines += ["", "## Reason codes", ""] + [f"- `{k}`: {v}" for k, v in REASONS.items()]
    return "\n".join(lines) + "\n"
