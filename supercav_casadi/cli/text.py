"""Plain-text tables of the command results (the ``--json`` output is the same data)."""

from __future__ import annotations

from ..simulation.events import events_text
from ..studies.criteria import criteria_text, verdict_lines
from ..studies.paper import PAPER

__all__ = ["params_text", "trim_text", "calibrate_text", "max_yaw_rate_text", "bench_text", "summary_text", "disturbed_text",
           "sweep_text", "montecarlo_text", "report_text", "robustness_text", "robustness_table", "wall_text"]


def params_text(d: dict) -> str:
    lines = [f"model: {d['model_file']}"]
    for k, v in d.items():
        if k == "model_file":
            continue
        if isinstance(v, dict):
            lines.append(f"{k}:")
            lines += [f"    {kk:<12s} {vv:.6g}" for kk, vv in v.items()]
        else:
            lines.append(f"{k:<32s} {v:.6g}")
    return "\n".join(lines)


def trim_text(d: dict) -> str:
    lines = [f"steady level turn at {d['yaw_rate_deg_s']:.3f} deg/s: {'feasible' if d['feasible'] else 'NOT feasible'}"
             f" ({d['status']})"]
    lines += [f"    {k:<12s} {v:9.4f} deg" for k, v in d["deflections_deg"].items()]
    lines.append("    fin efficiency " + "  ".join(f"{k}={v:.4f}" for k, v in d["fin_efficiency"].items()))
    lines.append(f"    thrust {d['thrust_N']:.2f} N, roll moment {d['roll_moment_Nm']:.2e} N m, "
                 f"max residual {d['max_equation_residual']:.2e}, transom clearance "
                 f"{d['transom_clearance_m'] * 1e3:.3f} mm{' (PLANING)' if d['planing'] else ''}")
    return "\n".join(lines)


def max_yaw_rate_text(d: dict) -> str:
    return (f"max steady yaw rate {d['max_yaw_rate_deg_s']:.3f} deg/s (bisection {d['bisection_deg_s']:.3f}), "
            f"turn radius {d['turn_radius_m']:.2f} m; binding: {', '.join(d['binding']) or 'none'}")


def calibrate_text(d: dict) -> str:
    return (f"{d['parameter']} = {d['value_shown']:.6f} {d['unit_shown']} gives a maximum steady yaw rate of "
            f"{d['achieved_deg_s']:.6f} deg/s (target {d['target_deg_s']:g}; {d['iterations']} Newton/bisection "
            f"iterations; +-{d['numerical_uncertainty_shown']:.1e} {d['unit_shown']}); binding: "
            f"{', '.join(d['binding'])}" + (f"; wrote {d['written']}" if "written" in d else ""))


def bench_text(res: dict, repeats: int) -> str:
    a = res["allocation"]
    lines = [f"allocation, {a['cases']} cases x {a['repeats']} repeats (us per solve):",
             f"  {'path':<28s} {'median':>10s} {'p99':>10s}"]
    for k in ("ipopt", "generated_c_python", "generated_c_loop"):
        lines.append(f"  {k:<28s} {a[k]['median_us']:10.2f} {a[k]['p99_us']:10.2f}")
    lines.append(f"  ratio ipopt / C via Python: {a['ratio_ipopt_over_c_python']:.1f}x, "
                 f"ipopt / C loop: {a['ratio_ipopt_over_c_loop']:.1f}x")
    cla = a.get("generated_c_loop_closed_loop")
    if cla:
        lines.append(f"  C loop on {cla['cases']} closed-loop cases (us; all calls / fastest per case):")
        for k, lab in (("cl_converged", "converged mode"), ("cl_rti", f"real time ({cla['rti_iter']} it)")):
            f = cla[k + "_fastest"]
            lines.append(f"    {lab:<24s} median {cla[k]['median_us']:7.2f}  p99.9 {cla[k]['p999_us']:8.2f}"
                         f"   / median {f['median_us']:6.2f}  p99.9 {f['p999_us']:6.2f}  max {f['max_us']:6.2f}")
    c = res.get("closed_loop")
    if c:
        lines.append(f"closed loop ({c['maneuver']}), us per control step (median of {repeats}):")
        lines.append(f"  ipopt path (Python-stepped)   {c['ipopt_us_per_step']['median']:10.1f}")
        lines.append(f"  fast path (compiled mapaccum) {c['fast_us_per_step']['median']:10.1f}"
                     f"   ratio {c['ratio_ipopt_over_fast']:.0f}x")
        for k, v in c.get("fast_allocators_us_per_step", {}).items():
            lines.append(f"    allocation {k:<10s} wall {v['median']:7.2f} (min {v['min']:6.2f}), cpu "
                         f"{v['cpu_median']:7.2f} us/step; max deflection diff to converged "
                         f"{v['max_delta_diff_vs_converged_rad']:.2e} rad")
        if "montecarlo" in c:
            mc = c["montecarlo"]
            lines.append(f"  Monte Carlo: {mc['runs']} runs on {mc['workers']} workers in {mc['wall_time_s']:.1f} s")
    b = res.get("batch")
    if b:
        lines.append(f"batch studies (machine: {b['machine']['cpus']} CPUs, load {b['machine']['load_average_1_5_15']}):")
        p = b["profile"]
        lines.append(f"  one run {p['simulate_s']:.3f} s (initial trim {p['initial_state_ms']:.1f} ms), worker build "
                     f"{p['worker_build_s']:.2f} s, store row {p['row_append_ms']:.2f} ms, kept series "
                     f"{p['series_append_s']:.2f} s")
        if "montecarlo_wall_s" in b:
            lines.append(f"  Monte Carlo of {b['montecarlo_runs']} runs: {b['montecarlo_wall_s']:.1f} s (median), "
                         f"{b['montecarlo_cpu_s']:.1f} s of CPU")
        if "dask_speedup_2_over_1" in b:
            lines.append(f"  {b['dask_runs']} runs, Dask LocalCluster: 1 worker {b['dask_local_1_s']:.1f} s, "
                         f"2 workers {b['dask_local_2_s']:.1f} s, speed-up {b['dask_speedup_2_over_1']:.2f}x "
                         f"(medians of {b.get('dask_repeats', 1)}; pairs "
                         + ", ".join(f"{v:.2f}" for v in b.get("dask_speedups_2_over_1", [])) + ")")
    rb = res.get("robustness")
    if rb:
        p = rb["per_run_ms"]
        lines.append(f"robustness ({rb['maneuver']}): {rb['runs']} runs on {rb['workers']} workers in "
                     f"{rb['wall_time_s']:.1f} s ({rb['runs_per_s']:.2f} runs/s)")
        lines.append(f"  one run: {p['total']:.0f} ms = initial state {p['initial_state']:.1f} + steps {p['steps']:.0f} "
                     f"({rb['us_per_step']:.1f} us/step) + rest {p['rest']:.1f}")
        if "store_bytes" in rb:
            lines.append(f"  study folder {rb['store_bytes'] / 1e6:.1f} MB ({rb['store_bytes_per_run'] / 1e3:.1f} kB a run; "
                         f"--keep-series {rb['keep_series']} --max-series {rb['max_series']}: "
                         f"{rb['kept_series']} series kept)")
    return "\n".join(lines)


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


def disturbed_text(summ: dict, out, yaw_rate_deg: float, disturbance: str) -> str:
    lines = [f"wrote {out}: yaw rate {yaw_rate_deg:g} deg/s, disturbance {disturbance}"]
    for k in ("rbfnn", "smc"):
        lines.append(f"    {k:<6s} largest deviation {summ[k]['max_cross_track_m']:.4f} m "
                     f"(paper {PAPER[f'disturbed_max_deviation_{k}_m']} m); {events_text(summ[k])}")
    for k in (k for k in summ if k not in ("rbfnn", "smc", "paper")):
        lines.append(f"    {k} largest deviation {summ[k]['max_cross_track_m']:.4f} m; {events_text(summ[k])}")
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


def report_text(d: dict) -> str:
    """``supercav report``: the study, its store and its summary."""
    summ = d["summary"]
    head = (f"{d['folder']}: {d['study']} study (manifest {str(d['manifest_hash'])[:12]}), {d['rows']} rows, "
            f"{d['series']} kept series")
    if d["study"] == "reproduce":
        lines = [f"{d['folder']}: supercav reproduce (full report: {d['report_md']})"]
        for r in summ["table"]:
            lines.append(f"    {r['quantity']}: {r['ours']} (paper: {r['paper']})")
        lines.append("    its studies: supercav report on its sweep/, disturbed_circle/ and montecarlo/ sub-folders")
        return "\n".join(lines)
    if d["study"] == "montecarlo":
        return head + "\n" + montecarlo_text(summ, d["folder"], "the last call").replace("wrote ", "    ", 1)
    if d["study"] == "sweep" and "rows" in summ:
        lines = [head] + sweep_text(summ["rows"], d["folder"]).split("\n")[1:]
        if "cases" in summ and not summ["complete"]:
            lines.append(f"    incomplete: {len(summ['rows'])} of {len(summ['cases'])} cases have a row, "
                         f"{len(summ['failed_cases'])} failed; run the sweep again to resume")
        if "wall_time_s" in summ:
            lines.append("    " + wall_text(summ, "cases", "the last call"))
        return "\n".join(lines)
    if d["study"] == "envelope" and "rows" in summ:
        return "\n".join([head] + [f"    {r['axis']:<14s} {r['value']:8.4g}: {r['max_yaw_rate_deg_s']:7.2f} deg/s"
                                    f"  {r['status']}" for r in summ["rows"]]
                          + (["    " + wall_text(summ, "points", "the last call")] if "wall_time_s" in summ else []))
    if d["study"] == "robustness":
        return "\n".join([head] + robustness_table(summ)
                          + (["  " + wall_text(summ, "runs", "the last call")] if "wall_time_s" in summ else []))
    from ..studies.store import flatten

    return summary_text(flatten(summ), head)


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
    """The key numbers of a robustness study (its :func:`~supercav_casadi.studies.robustness.report`),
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
