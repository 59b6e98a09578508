"""``supercav reproduce``: every study of Section 4 into one folder, and a
Markdown table of our numbers beside the paper's."""

from __future__ import annotations

import math
import time
from pathlib import Path

from ..allocation.trim import default_disturbed_yaw_rate, max_yaw_rate
from ..model import VehicleModel
from ..params import default_model_path
from ..simulation.events import events_over_runs_text, events_text
from ..simulation.scenario import check_duration, load_scenario
from . import runfolder as rf
from .calibrate import calibrated_model_path, format_limit_sets_table, limit_sets_table
from .circle import disturbed_circle
from .montecarlo import montecarlo
from .paper import PAPER
from .options import RunOptions
from .presets import (MONTECARLO_RUNS, PAPER_CONTROLLER, PATH_CONTROLLER, SWEEP_DURATION_S, disturbed_scenario,
                      montecarlo_scenario)
from .sweep import sweep

__all__ = ["reproduce", "events_table"]

_NAMES = {"rbfnn": "RBFNN-SMC", "smc": "SMC", "pid": "PID"}


def events_table(sweep_rows: list[dict], disturbed: dict, mc: dict) -> list[tuple[str, str, str]]:
    """The events (:mod:`..simulation.events`: planing, saturation episodes, failed allocations,
    loss of control, estimator collapses where counted) of every run of every study, as rows of the
    report's table: each sweep case, each disturbed-circle controller, the Monte Carlo's totals."""
    rows = []
    for r in sweep_rows:
        if "error" in r:
            continue
        rows.append((f"Events, sweep {_NAMES.get(r['controller'], r['controller'])} {r['yaw_rate_deg_s']:g} deg/s",
                     "", events_text(r)))
    for k, s in disturbed.items():
        if isinstance(s, dict) and "max_cross_track_m" in s:
            rows.append((f"Events, disturbed circle {_NAMES.get(k, k)}", "", events_text(s)))
    if mc.get("events"):
        rows.append((f"Events, Monte Carlo ({mc['runs']} runs)", "", events_over_runs_text(mc["events"])))
    return rows


def _figure_links(out: Path) -> list[str]:
    lines = []
    for sub in ("sweep", "disturbed_circle", "montecarlo", f"montecarlo_{PATH_CONTROLLER}"):
        pngs = sorted(p.relative_to(out).as_posix() for p in (out / sub).rglob("*.png"))
        if pngs:
            lines += ["", f"### Figures: `{sub}/`", ""] + [f"- [{p}]({p})" for p in pngs]
    return lines


def reproduce(model_file, scenario_file, opts: RunOptions, runs: int = MONTECARLO_RUNS) -> dict:
    """Run the studies into ``opts.out`` and write ``report.md`` and ``report.json``.

    Beside the studies, the trims and maximum steady yaw rate of two limit
    sets (:func:`.calibrate.limit_sets_table`): the assumed deflection limits
    of the vehicle file and the paper-calibrated set
    (``models/yang2023_calibrated.toml``, rudder limit such that the steady
    limit is the paper's 42 deg/s). ``opts`` goes to every study, in its
    sub-folder: ``workers`` and ``scheduler`` to the sweep and the Monte Carlo
    (:func:`.sweep.sweep`, :func:`.montecarlo.montecarlo`), ``keep`` and
    ``max_series`` to the Monte Carlo (the sweep keeps every case's series: its
    figures overlay them).
    """
    out = opts.folder("reproduce")
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    model = VehicleModel.from_file(model_file)
    base = load_scenario(scenario_file)
    r = _studies(model, base, opts, runs)
    opts.say("reproduce: trims of the assumed and the paper-calibrated limit sets")
    limits = limit_sets_table({"assumed": model.params.source or default_model_path(),
                               "paper-calibrated": calibrated_model_path()})
    table = _table(r)
    lines = _report_lines(model, base, table, limits, time.perf_counter() - t0) + _figure_links(out)
    rf.atomic_write_text(out / "report.md", "\n".join(lines) + "\n")
    mc, mcr = r["mc"], r["mcr"]
    report = {"table": [{"quantity": a, "paper": b, "ours": c} for a, b, c in table],
              "max_yaw_rate": r["mx"].as_dict(model.params.V), "planing_onset_sway_m_s": r["onset"],
              "disturbed_circle": r["dc"]["summary"], "montecarlo": mc,
              f"montecarlo_{PATH_CONTROLLER}": mcr, "sweep": r["sw"]["rows"], "limit_sets": limits}
    rf.write_json(out / "report.json", report)
    return rf.jsonable(report)


def _studies(model: VehicleModel, base, opts: RunOptions, runs: int) -> dict:
    """The studies of Section 4, each into its sub-folder of ``opts.out``, and the trims they
    are compared with: ``mx`` (the maximum steady yaw rate), ``onset``, ``sw``, ``y_dist``,
    ``dc``, ``mc`` (the paper's network), ``mcr`` (:data:`.presets.PATH_CONTROLLER`)."""
    out = opts.out
    scd = disturbed_scenario(base, 0.0)  # its duration is checked before any work; yaw rate set below
    scm = montecarlo_scenario(base, model.params.V)  # run below with each controller
    for sc in (base.with_(duration=SWEEP_DURATION_S), scd, scm):
        check_duration(sc, model.params)
    opts.say("reproduce: maximum steady yaw rate (trim NLP and bisection)")
    mx = max_yaw_rate(model)
    onset = model.planing_onset_sway()
    opts.say("reproduce: Section 4.1 sweep")
    sw = sweep(model, base.with_(duration=SWEEP_DURATION_S), opts.with_(out=out / "sweep", keep=None))
    y_dist = default_disturbed_yaw_rate(model)
    opts.say("reproduce: Section 4.2 disturbed circle")
    dc = disturbed_circle(model, disturbed_scenario(base, y_dist), opts.with_(out=out / "disturbed_circle"))
    mcs = {}
    for ctrl, sub in ((PAPER_CONTROLLER, "montecarlo"), (PATH_CONTROLLER, f"montecarlo_{PATH_CONTROLLER}")):
        opts.say(f"reproduce: Section 4.3 Monte Carlo, {ctrl}")
        mcs[ctrl] = montecarlo(model, scm.with_(controller=ctrl), opts.with_(out=out / sub), runs=runs)
    return {"mx": mx, "onset": onset, "sw": sw, "y_dist": y_dist, "dc": dc, "mc": mcs[PAPER_CONTROLLER],
            "mcr": mcs[PATH_CONTROLLER]}


def _table(studies: dict) -> list[tuple[str, str, str]]:
    """The report's rows ``(quantity, paper, ours)`` from the studies' results (:func:`_studies`)."""
    mx, onset, sw, y_dist, dc, mc, mcr = (studies[k] for k in ("mx", "onset", "sw", "y_dist", "dc", "mc", "mcr"))
    rows_smc = {r["yaw_rate_deg_s"]: r for r in sw["rows"] if r.get("controller") != "pid" and "error" not in r}
    rows_pid = {r["yaw_rate_deg_s"]: r for r in sw["rows"] if r.get("controller") == "pid" and "error" not in r}
    held = [y for y, r in rows_smc.items() if r["planing_time_fraction"] == 0 and not r["stopped"]
            and abs(r["final_yaw_rate_deg_s"] - y) < 0.5]
    clean = [y for y in held if rows_smc[y]["allocation_failures"] == 0 and not rows_smc[y].get("saturated_steps")]

    def pid_text(y, r):
        # the loss time is events.loss_of_control_index's (the figures' too); the stop is when the
        # validity check ended the run, later
        t = f"{y:g} deg/s: planing {100 * r['planing_time_fraction']:.1f} % of the time"
        if r.get("loss_of_control_s") is not None:
            t += f", lost at {r['loss_of_control_s']:.3f} s"
        if r["stopped"]:
            t += f" (stopped at {r['sim_time_s']:.3f} s: {r['stopped'].split(': ', 1)[-1]})"
        return t
    return [
        ("Planing onset, sway velocity in straight flight", "1.64 m/s (cited, ref. [43])", f"{onset:.4f} m/s"),
        ("Max steady yaw rate (trim within bounds, no planing)", PAPER["max_yaw_rate_deg_s"] + " deg/s",
         f"{math.degrees(mx.yaw_rate):.2f} deg/s (bisection {math.degrees(mx.bisection):.2f}); binding: "
         + ", ".join(mx.binding)),
        ("Sweep: commanded yaw rates reached and held without planing", "< 40 deg/s",
         ", ".join(f"{y:g}" for y in sorted(held)) + " deg/s (of " + ", ".join(f"{y:g}" for y in sorted(rows_smc))
         + "); without a single saturated allocation step: " + ", ".join(f"{y:g}" for y in sorted(clean))),
        ("Sweep: PID baseline planes", "cannot avoid planing",
         "; ".join(pid_text(y, r) for y, r in sorted(rows_pid.items()))),
        (f"Disturbed circle ({math.degrees(y_dist):g} deg/s), largest deviation, RBFNN-SMC",
         f"{PAPER['disturbed_max_deviation_rbfnn_m']} m", f"{dc['summary']['rbfnn']['max_cross_track_m']:.4f} m"),
        (f"Disturbed circle ({math.degrees(y_dist):g} deg/s), largest deviation, SMC",
         f"{PAPER['disturbed_max_deviation_smc_m']} m", f"{dc['summary']['smc']['max_cross_track_m']:.4f} m"),
        (f"Monte Carlo ({mc['runs']} runs, {mc['path_length_m']:.0f} m path), mean max cross-track",
         f"{PAPER['montecarlo_mean_max_cross_track_m']} m", f"{mc['mean_max_cross_track_m']:.4f} m"),
        ("Monte Carlo, mean RMSE cross-track", f"{PAPER['montecarlo_mean_rmse_cross_track_m']} m",
         f"{mc['mean_rmse_cross_track_m']:.4f} m"),
        ("Monte Carlo, estimator collapses (sum over the runs; largest in one run)", "—",
         f"{mc['estimator_collapses']} ({mc['max_estimator_collapses']})"),
        (f"Monte Carlo with {PATH_CONTROLLER} (our estimator, {mcr['runs']} runs): mean max / mean RMSE "
         "cross-track, estimator collapses", "—",
         f"{mcr['mean_max_cross_track_m']:.4f} m / {mcr['mean_rmse_cross_track_m']:.4f} m, "
         f"{mcr['estimator_collapses']}"),
        (f"Disturbed circle ({math.degrees(y_dist):g} deg/s), largest deviation, {PATH_CONTROLLER}", "—",
         f"{dc['summary'][PATH_CONTROLLER]['max_cross_track_m']:.4f} m"),
        ("Roll rate, largest over the disturbed circle (RBFNN)", "zero",
         f"{dc['summary']['rbfnn']['max_abs_roll_rate_deg_s']:.4f} deg/s"),
    ] + events_table(sw["rows"], dc["summary"], mc)


def _report_lines(model: VehicleModel, base, table: list, limits: list, seconds: float) -> list[str]:
    """``report.md`` but its figure links: the table of ours beside the paper's, what the
    sub-folders hold, the limit sets."""
    return [
        "# supercav_casadi: our numbers beside the paper's",
        "",
        f"Vehicle `{model.params.source}`, scenario `{base.source}`. Generated by `supercav reproduce` "
        f"in {seconds:.0f} s.",
        "",
        "| quantity | paper (Yang, Lu & Xu 2023) | this implementation |",
        "| --- | --- | --- |",
    ] + [f"| {a} | {b} | {c} |" for a, b, c in table] + [
        "",
        "Sub-folders: `sweep/` (Section 4.1, Figs. 5-17), `disturbed_circle/` (Section 4.2, Figs. 18-30), "
        "`montecarlo/` (Section 4.3, Figs. 31-36, the paper's network), "
        f"`montecarlo_{PATH_CONTROLLER}/` (the same study with our estimator, docs/control.md). "
        "The sweep and the Monte Carlo are study stores "
        "(manifest.json, rows.jsonl with one row per case or run, series/ with the kept time series as "
        "compressed NPZ: every sweep case, the first Monte Carlo run and any failed one; sweep.json and "
        "sweep.csv, montecarlo.csv and summary.json, and the figures; `supercav report DIR` reads one back). "
        "Each disturbed-circle run folder holds manifest.json, config.json, timeseries.npz/.csv, summary.json "
        "and figures. See docs/model.md, docs/allocation.md and docs/control.md for how the differences arise.",
        "",
        "## Limit sets: assumed and paper-calibrated",
        "",
        "The paper gives no deflection limits; it reports that the allocation has no solution above "
        "42 deg/s. `assumed`: the limits of the vehicle file; `paper-calibrated`: the rudder limit at which "
        "the maximum steady yaw rate is 42 deg/s (`supercav calibrate`, models/yang2023_calibrated.toml). "
        "Trims of a steady level turn (deflections in deg, fin efficiencies n, thrust, transom clearance).",
        "",
        format_limit_sets_table(limits),
    ]
