"""Plain-text reports of the studies: the lines a study's command prints and ``supercav report
DIR`` shows (the ``--json`` output is the same data). Each study's report text is its
registry entry's (:mod:`.registry`)."""

from __future__ import annotations

from ..simulation.events import events_text
from .criteria import criteria_text, old_rule_text, verdict_lines
from .paper import PAPER
from .store import flatten

__all__ = ["summary_text", "sweep_text", "montecarlo_text", "wall_text", "robustness_table", "robustness_text",
           "report_head", "reproduce_report_text", "montecarlo_report_text", "sweep_report_text",
           "envelope_report_text", "robustness_report_text", "generic_report_text"]


def summary_text(summary: dict, title: str, stopped: str = "") -> str:
    lines = [title]
    for k, v in summary.items():
        if isinstance(v, float):
            lines.append(f"    {k:<28s} {v:.6g}")
        elif not isinstance(v, (dict, list)):
            lines.append(f"    {k:<28s} {v}")
    if stopped:
        lines.append(f"    STOPPED: {stopped}")
    return "\n".join(lines)



def sweep_text(rows: list[dict], out) -> str:
    lines = [f"wrote {out}"]
    for row in rows:
        if "error" in row:
            lines.append(f"    {row['controller']:<6s} {row['yaw_rate_deg_s']:>5g} deg/s: ERROR {row['error']}")
            continue
        lines.append(f"    {row['controller']:<6s} {row['yaw_rate_deg_s']:>5g} deg/s: final "
                     f"{row['final_yaw_rate_deg_s']:8.3f} deg/s, planing {100 * row['planing_time_fraction']:5.1f} % "
                     f"of the time; {events_text(row)}")
    return "\n".join(lines)


def montecarlo_text(summ: dict, out, call: str = "this call") -> str:
    return (f"wrote {out}: {summ['runs']} runs, mean max cross-track {summ['mean_max_cross_track_m']:.4f} m "
            f"(paper {PAPER['montecarlo_mean_max_cross_track_m']}), mean RMSE "
            f"{summ['mean_rmse_cross_track_m']:.4f} m (paper {PAPER['montecarlo_mean_rmse_cross_track_m']}), "
            f"largest peak roll rate {summ.get('max_roll_rate_deg_s', float('nan')):.3f} deg/s, "
            + wall_text(summ, call=call))


def wall_text(d: dict, what: str = "runs", call: str = "this call") -> str:
    """A batch study's wall time: the total over every call and, when the study took more than one call,
    what this (or, in a report, the last) call did (``wall_time_s``, ``wall_time_this_call_s``,
    ``runs_this_call``)."""
    if not isinstance(d.get("wall_time_s"), (int, float)):
        return "wall time not recorded"
    w, n, now = d["wall_time_s"], d.get("runs_this_call"), d.get("wall_time_this_call_s")
    if n is None or now is None or (n > 0 and abs(now - w) <= 1e-9 * max(1.0, w)):
        return f"wall time {w:.1f} s"
    if n == 0:
        return f"wall time {w:.1f} s in all ({call}: nothing left to run)"
    return f"wall time {w:.1f} s in all ({call}: {n} {what[:-1] if n == 1 else what} in {now:.1f} s)"



def report_head(d: dict) -> str:
    """The first line of ``supercav report``: the folder, the study, its manifest and store."""
    return (f"{d['folder']}: {d['study']} study (manifest {str(d['manifest_hash'])[:12]}), {d['rows']} rows, "
            f"{d['series']} kept series")


def reproduce_report_text(d: dict) -> str:
    """``supercav report`` of a ``supercav reproduce`` folder: its table, ours beside the paper's."""
    summ = d["summary"]
    lines = [f"{d['folder']}: supercav reproduce (full report: {d['report_md']})"]
    for r in summ["table"]:
        lines.append(f"    {r['quantity']}: {r['ours']} (paper: {r['paper']})")
    lines.append("    its studies: supercav report on its sweep/, disturbed_circle/ and montecarlo/ sub-folders")
    return "\n".join(lines)


def montecarlo_report_text(d: dict) -> str:
    """``supercav report`` of a Monte Carlo."""
    return (report_head(d) + "\n"
            + montecarlo_text(d["summary"], d["folder"], "the last call").replace("wrote ", "    ", 1))


def sweep_report_text(d: dict) -> str | None:
    """``supercav report`` of a sweep (None when its summary holds no rows)."""
    summ = d["summary"]
    if "rows" not in summ:
        return None
    lines = [report_head(d)] + sweep_text(summ["rows"], d["folder"]).split("\n")[1:]
    if "cases" in summ and not summ["complete"]:
        lines.append(f"    incomplete: {len(summ['rows'])} of {len(summ['cases'])} cases have a row, "
                     f"{len(summ['failed_cases'])} failed; run the sweep again to resume")
    if "wall_time_s" in summ:
        lines.append("    " + wall_text(summ, "cases", "the last call"))
    return "\n".join(lines)


def envelope_report_text(d: dict) -> str | None:
    """``supercav report`` of an envelope (None when its summary holds no rows)."""
    summ = d["summary"]
    if "rows" not in summ:
        return None
    return "\n".join([report_head(d)] + [f"    {r['axis']:<14s} {r['value']:8.4g}: {r['max_yaw_rate_deg_s']:7.2f} deg/s"
                                          f"  {r['status']}" for r in summ["rows"]]
                      + (["    " + wall_text(summ, "points", "the last call")] if "wall_time_s" in summ else []))


def robustness_report_text(d: dict) -> str:
    """``supercav report`` of a robustness study (:func:`robustness_table`)."""
    summ = d["summary"]
    return "\n".join([report_head(d)] + robustness_table(summ)
                      + (["  " + wall_text(summ, "runs", "the last call")] if "wall_time_s" in summ else []))


def generic_report_text(d: dict) -> str:
    """``supercav report`` of a study without a text of its own: its summary's numbers, flattened."""
    return summary_text(flatten(d["summary"]), report_head(d))


def _num(v, fmt: str) -> str:
    """A number of a summary, or 'n/a' where the summary holds none (JSON null, absent)."""
    return "n/a" if v is None else format(v, fmt)


_METRIC_ROWS = (("max_cross_track_m", "max cross-track [m]"), ("rmse_cross_track_m", "RMS cross-track [m]"),
                ("max_abs_roll_rate_deg_s", "max |roll rate| [deg/s]"), ("max_abs_sway_m_s", "max |sway| [m/s]"),
                ("planing_time_fraction", "planing fraction"), ("max_planing_force_N", "max planing force [N]"),
                ("allocation_failures", "failed allocations"), ("saturated_steps", "saturated steps"),
                ("saturation_episodes", "saturation episodes"), ("longest_saturation_s", "longest saturation [s]"),
                ("saturation_time_s", "saturated time [s]"), ("max_allocation_residual", "max alloc. residual"),
                ("final_yaw_rate_deg_s", "final yaw rate [deg/s]"))


def robustness_table(summ: dict) -> list[str]:
    """The key numbers of a robustness study (its :func:`~supercav_casadi.studies.robustness_report.report`),
    one table for ``supercav robustness`` and ``supercav report DIR``: success probability with both
    95 % intervals, criteria, failures by reason, the metrics' distributions over the finished runs,
    the drivers, the kept series. Every entry may be missing or null (a study with no run, a folder
    without its summary.json)."""
    c = summ.get("criteria") or {}
    lo, hi = summ.get("ci95_wilson") or (None, None)
    cl, ch = summ.get("ci95_clopper_pearson") or (None, None)
    known = summ.get("controller_knows_vehicle")
    who = ("controller knows the vehicle" if known else
           "model mismatch: controller at the nominal vehicle" if known is not None else "")
    what = ", ".join(x for x in (summ.get("maneuver"), who) if x)
    lines = [f"robustness{f' ({what})' if what else ''}: {summ.get('passed', 0)}/{summ.get('runs', 0)} runs pass",
             f"  success probability {_num(summ.get('success_probability'), '.3f')}, 95 % CI Wilson "
             f"[{_num(lo, '.3f')}, {_num(hi, '.3f')}], Clopper-Pearson [{_num(cl, '.3f')}, {_num(ch, '.3f')}]"]
    if c:
        lines.append(f"  criteria: {criteria_text(c)}")
    if summ.get("failure_reasons"):
        lines.append("  failures by reason (a run may have several): "
                     + ", ".join(f"{k} {v}" for k, v in summ["failure_reasons"].items()))
    if old := old_rule_text(summ):
        lines.append("  " + old)
    if summ.get("strict"):
        lines += verdict_lines("under the strict criteria (any unmet step fails)", summ["strict"])
    metrics = summ.get("metrics") or {}
    if any(metrics.values()):
        n_ok, n_out = summ.get("metrics_runs"), summ.get("metrics_excluded")
        over = (f" over the {n_ok} finished runs ({n_out} stopped or refused runs excluded: their values "
                f"stop at the stop)" if n_ok is not None else "")
        lines.append(f"  metrics{over}:")
        lines.append(f"    {'':<24s} {'median':>10s} {'5 %':>10s} {'95 %':>10s} {'min':>10s} {'max':>10s}")
        for k, label in _METRIC_ROWS:
            m = metrics.get(k)
            if m:
                lines.append(f"    {label:<24s} " + " ".join(f"{m[q]:10.4g}" for q in ("median", "p05", "p95", "min", "max")))
    drivers = summ.get("drivers") or []
    if drivers:
        lines.append(f"  drivers (ranked by {summ.get('drivers_ranked_by')}; Spearman with "
                     f"{summ.get('worst_metric')}: stopped runs ranked worst):")
    for d in drivers:
        rho = {k: "undefined" if d[k] is None else f"{d[k]:+.3f}" for k in ("spearman_worst", "spearman_failure")}
        rates = d.get("failure_rate_by_quintile")
        spread = d.get("failure_rate_range")  # None when every run or no run failed: no spread to rank by
        binned = "" if rates is None else (f"; failure-rate range over its quintiles "
                                           f"{'undefined' if spread is None else f'{spread:.2f}'} "
                                           f"({' '.join(f'{r:.2f}' for r in rates)})")
        lines.append(f"    {d['parameter']:>15s}: Spearman with {summ.get('worst_metric')} "
                     f"{rho['spearman_worst']}, with failure {rho['spearman_failure']}{binned}")
    for name, why in (summ.get("no_effect") or {}).items():
        lines.append(f"    {name:>15s}: no effect in this maneuver ({why}): sampled, not ranked")
    if "kept_series" in summ:
        k = summ["kept_series"]
        lines.append(f"  kept series: {len(k)} (--keep-series {summ.get('keep_series')} --max-series "
                     f"{summ.get('max_series')}){': runs ' + ' '.join(map(str, k)) if k else ''}")
    return lines


def robustness_text(summ: dict, out) -> str:
    """The report of a robustness study (:func:`robustness_table`), its wall time and folder."""
    wall = summ.get("wall_time_s")
    return "\n".join(robustness_table(summ) + [
        f"  wall time {_num(wall, '.1f')} s on {summ.get('workers', 'n/a')} worker(s); wrote {out}"])
