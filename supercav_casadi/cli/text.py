"""Plain-text tables of the command results (the ``--json`` output is the same data)."""

from __future__ import annotations

from ..studies.paper import PAPER
from ..studies.registry import report_text as study_report_text

__all__ = ["params_text", "trim_text", "calibrate_text", "max_yaw_rate_text", "bench_text", "disturbed_text",
           "report_text"]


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
        lines.append(f"  fast path (compiled C loop)   {c['fast_us_per_step']['median']:10.1f}"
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
    rr = res.get("runs")
    if rr:
        lines.append(f"runs per second of one process ({rr['maneuver']}; medians of {rr['runs']} x {rr['repeats']}):")
        for k, v in rr["loops"].items():
            lines.append(f"  {k:<18s} {v['runs_per_s']:6.2f} runs/s wall, {v['cpu_runs_per_s']:6.2f} runs/s of CPU "
                         f"({v['cpu_us_per_step']:.1f} us/step)")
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


def disturbed_text(summ: dict, out, yaw_rate_deg: float, disturbance: str) -> str:
    # deferred: events imports the closed loop (CasADi, 1.3 s), which `supercav --help` must not pay
    from ..simulation.events import events_text

    lines = [f"wrote {out}: yaw rate {yaw_rate_deg:g} deg/s, disturbance {disturbance}"]
    for k in ("rbfnn", "smc"):
        lines.append(f"    {k:<6s} largest deviation {summ[k]['max_cross_track_m']:.4f} m "
                     f"(paper {PAPER[f'disturbed_max_deviation_{k}_m']} m); {events_text(summ[k])}")
    for k in (k for k in summ if k not in ("rbfnn", "smc", "paper")):
        lines.append(f"    {k} largest deviation {summ[k]['max_cross_track_m']:.4f} m; {events_text(summ[k])}")
    return "\n".join(lines)


def report_text(d: dict) -> str:
    """``supercav report``: the study, its store and its summary, in the words of its registry entry."""
    return study_report_text(d)
