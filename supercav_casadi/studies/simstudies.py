"""The paper's three studies (Section 4) and the run folders they write.

Every study writes a run folder (:mod:`.runfolder`):

* ``manifest.json``: the resolved configuration of the study and its hash
  (a folder holding another study's manifest is refused);
* ``config.json``: the resolved configuration of a run (vehicle parameters,
  scenario, gains, options, package and CasADi versions);
* ``timeseries.npz`` and ``timeseries.csv``: time, plant state, deflections
  and the per-step log (LOG layout), with column names;
* ``summary.json``;
* PNG figures (when ``figures`` is True).

The Monte Carlo and the sweep are batch studies: each folder is a compact
study store (:mod:`.store`: ``manifest.json``, one row per run or case in
``rows.jsonl``, the series of the runs asked in ``series/``) beside its
tables (``montecarlo.csv`` and ``summary.json``; ``sweep.json`` and
``sweep.csv``) and its figures; their runs go through :mod:`.batch` (local
processes or Dask).

Every file is written under a temporary name and renamed into place (the
store's row table is appended one fsync'd line per run). A long study never
loses finished work: every run is recorded as soon as it finishes and a
resumed study redoes only the missing runs. Studies never print: they report
progress through a ``progress(message)`` callback.
"""

from __future__ import annotations

import errno
import math
import os
import time
from pathlib import Path
from typing import Callable

import numpy as np

from ..layout import STATE
from ..model import VehicleModel
from ..simulation.closed_loop import ClosedLoop
from ..simulation.estimator_health import health_totals
from ..simulation.events import events_over_runs
from ..simulation.runner import FastRunner, SimResult, simulate
from ..simulation.scenario import Scenario, check_duration
from . import runfolder as rf
from .batch import LibraryBlob, TaskFailed, _call, run_batch, scheduler_label
from .paper import PAPER
from .presets import PATH_CONTROLLER, SWEEP_PID_RATES_DEG, SWEEP_YAW_RATES_DEG, disturbed_disturbance
from .runfolder import figures_into, run_arrays, write_run
from .store import (MAX_SERIES, SERIES_YES, SeriesMismatch, SeriesPlan, StudyStore, keep_series,
                    read_study, wants_series)

__all__ = [
    "write_run",
    "run_arrays",
    "circle",
    "disturbed_circle",
    "sweep",
    "montecarlo",
    "SweepWorker",
    "sweep_cases",
    "sweep_failed",
    "sweep_retried",
    "read_sweep",
    "montecarlo_failed",
    "montecarlo_stats",
    "MonteCarloWorker",
    "study_summary",
    "study_config",
    "model_config",
    "StudyInterrupted",
    "run_into_store",
    "WallClock",
    "study_wall_time",
    "WALL_TIME",
    "PAPER",
]

Progress = Callable[[str], None] | None
STORE_LAYOUT = "store-1"  # in a batch study's manifest: a folder of the per-run-file layout is refused
WALL_TIME = "wall_time.json"  # in a batch study's folder: its wall time over every call (WallClock)


class StudyInterrupted(KeyboardInterrupt):
    """Ctrl-C during a study; the message says what was kept."""


def _say(progress: Progress, msg: str) -> None:
    if progress:
        progress(msg)


def _step_reporter(progress: Progress, label: str, every_s: float = 2.0):
    """A ``(done, total)`` callback that reports at most every ``every_s`` seconds, and at the end."""
    if progress is None:
        return None
    last = [time.monotonic()]

    def show(done, total):
        now = time.monotonic()
        if now - last[0] >= every_s or done == total:
            last[0] = now
            progress(f"{label}: {done}/{total} steps ({100.0 * done / total:5.1f} %)")
    return show


def model_config(model: VehicleModel) -> dict:
    """The vehicle as a study depends on it: every parameter and effect switch (not the file name)."""
    params = rf.jsonable(model.params)
    params.pop("source", None)
    return {"params": params, "effects": rf.jsonable(model.effects)}


def study_config(model: VehicleModel, scenario: Scenario, **extra) -> dict:
    """What a study's result depends on, resolved (for its manifest).

    The vehicle and the path enter by content (a file moved or renamed is the
    same study; a file edited is not); seed, noise and controller are named
    fields so a refusal says which one differs.
    """
    sc = rf.jsonable(scenario)
    for k in ("source", "path_file", "seed", "noise_q", "controller"):
        sc.pop(k, None)
    cfg = {
        "model": model_config(model),
        "scenario": sc,
        "path": rf.file_digest(scenario.path_file) if scenario.path_file else None,
        "seed": scenario.seed,
        "noise_deg_s": math.degrees(scenario.noise_q),
        "controller": scenario.controller,
    }
    cfg.update(extra)
    return cfg


def _manifest(study: str, model: VehicleModel, scenario: Scenario, **extra) -> dict:
    man = rf.manifest(study, study_config(model, scenario, **extra))
    man["files"] = {"model": str(model.params.source), "scenario": str(scenario.source),
                    "path": str(scenario.path_file) if scenario.path_file else None}
    return man


def _start(out, study: str, model: VehicleModel, scenario: Scenario, fresh: bool, **extra) -> Path:
    return rf.prepare_study_folder(out, _manifest(study, model, scenario, **extra), fresh=fresh)


def _run(model, sc, path, build_dir, progress, label, **kw) -> SimResult:
    check_duration(sc, model.params)
    _say(progress, f"{label}: building the closed loop")
    return simulate(model, sc, path=path, build_dir=build_dir, progress=_step_reporter(progress, label),
                    build_progress=progress, **kw)


def circle(model: VehicleModel, scenario: Scenario, out, path: str = "fast", figures: bool = True,
           build_dir=None, progress: Progress = None, fresh: bool = False) -> SimResult:
    """``supercav simulate circle``: one steady turn at the commanded yaw rate."""
    check_duration(scenario, model.params)
    out = _start(out, "circle", model, scenario, fresh, path_kind=path)
    res = _run(model, scenario, path, build_dir, progress, f"circle {math.degrees(scenario.yaw_rate):g} deg/s")
    _say(progress, f"writing {out}" + (" and its figures" if figures else ""))
    write_run(out, model, scenario, res, figures)
    return res


def disturbed_circle(model: VehicleModel, scenario: Scenario, out, path: str = "fast", figures: bool = True,
                     build_dir=None, progress: Progress = None, fresh: bool = False) -> dict:
    """``supercav simulate disturbed-circle`` (Section 4.2): RBFNN-SMC against
    plain SMC with D_q = D_w = 6 sin(0.3 t), and beside them the RBFNN-SMC with
    the estimator that does not collapse (:data:`.presets.PATH_CONTROLLER`)."""
    check_duration(scenario, model.params)
    out = _start(out, "disturbed-circle", model, scenario, fresh, controller=f"rbfnn, smc and {PATH_CONTROLLER}",
                 path_kind=path)
    results = {}
    for ctrl in ("rbfnn", "smc", PATH_CONTROLLER):
        sc = scenario.with_(controller=ctrl, disturbance=disturbed_disturbance(scenario.disturbance))
        res = _run(model, sc, path, build_dir, progress, f"disturbed circle, {ctrl}")
        _say(progress, f"disturbed circle, {ctrl}: writing {out / ctrl}" + (" and its figures" if figures else ""))
        write_run(out / ctrl, model, sc, res, figures)
        results[ctrl] = res
    summary = {k: r.summary for k, r in results.items()}
    summary["paper"] = {"rbfnn_max_deviation_m": PAPER["disturbed_max_deviation_rbfnn_m"],
                        "smc_max_deviation_m": PAPER["disturbed_max_deviation_smc_m"]}
    rf.write_json(out / "summary.json", summary)
    if figures:
        from ..plotting.sim import plot_comparison

        _say(progress, f"disturbed circle: figures into {out}")
        figures_into(out, lambda d: plot_comparison(results["rbfnn"], results["smc"], d))
    return {"results": results, "summary": summary}


SWEEP_CSV_KEYS = ["controller", "yaw_rate_deg_s", "final_yaw_rate_deg_s", "max_cross_track_m",
                  "max_abs_roll_rate_deg_s", "max_abs_sway_m_s", "planing_time_fraction", "max_planing_force_N",
                  "allocation_failures", "max_allocation_residual", "stopped", "error"]


def sweep_cases(controller: str, yaw_rates_deg, pid_rates_deg) -> list[tuple]:
    """The cases of a sweep in their order: ``(controller, yaw rate [deg/s], case id)``.

    The case id (``rbfnn_20``, ``pid_35``) is the run id of the case's row
    and series in the store. ValueError when two cases would share an id.
    """
    out, seen = [], set()
    for ctrl, y in [(controller, y) for y in yaw_rates_deg] + [("pid", y) for y in pid_rates_deg]:
        cid = f"{ctrl}_{y:g}"
        if cid in seen:
            raise ValueError(f"sweep: the case {ctrl} {y:g} deg/s is asked twice (a yaw rate repeated in "
                             "--yaw-rates or --pid-rates, or --controller pid with the same --pid-rates)")
        seen.add(cid)
        out.append((ctrl, y, cid))
    return out


def sweep_failed(row: dict) -> bool:
    """A sweep case the ``failed`` keep policy counts as failed: an error, a stop, planing or an allocation failure."""
    return "error" in row or montecarlo_failed(row)


def sweep_retried(row: dict) -> bool:
    """Whether a stored case is run again when the sweep is run again into its folder.

    A case that failed (its row holds ``error``) is retried, so a transient
    failure (a full disk, a missing compiler, a lost worker's process) is
    repaired by running the same command again; one that failed twice in a
    row with the same message (``error_repeated``) is deterministic and is
    not run again (``--fresh`` starts the whole sweep over). A finished case,
    even one that planed or lost validity, is never redone.
    """
    return "error" in row and not row.get("error_repeated")


class SweepWorker:
    """``make_worker`` of the sweep (:func:`.batch.run_batch`): one turn per task ``(controller, yaw rate deg/s, first)``.

    A task's result is ``(row, series or None)`` (the series under the
    ``keep`` policy of :func:`.store.keep_series`, ``first``: the sweep's
    first case; failed: :func:`sweep_failed`); a task that raises comes back
    as its one-line message (:class:`.batch.TaskFailed`). Each case is its own
    closed loop (the controller and the commanded yaw rate are part of the
    compiled step). On Dask the libraries travel as :class:`.batch.LibraryBlob`
    (compiled by the client), elsewhere a worker finds them in the build folder.
    """

    def __init__(self, model, scenario, path, build_dir=None, libraries=None, keep="all"):
        self.params, self.effects = model.params, model.effects
        self.scenario, self.path, self.build_dir, self.libraries = scenario, path, build_dir, libraries
        self.keep = keep

    def case(self, ctrl, y):
        return self.scenario.with_(controller=ctrl, yaw_rate=math.radians(y), disturbance="none")

    def result(self, ctrl, y, res: SimResult, first: bool) -> tuple:
        """The ``(row, series or None)`` of a finished case."""
        row = {"controller": ctrl, "yaw_rate_deg_s": y} | res.summary
        keep = keep_series(self.keep, first=first, failed=sweep_failed(row))
        return row, (run_arrays(res) if keep else None)

    def __call__(self):
        model = VehicleModel.build(self.params, self.effects)

        def one(task):
            ctrl, y, first = task
            build_dir = self.build_dir
            if self.libraries and (ctrl, y) in self.libraries:
                build_dir = self.libraries[(ctrl, y)].install().parent
            return self.result(ctrl, y, simulate(model, self.case(ctrl, y), path=self.path, build_dir=build_dir),
                               first)
        return one


def _sweep_line(n: int, total: int, row: dict, elapsed: float) -> str:
    head = f"[{n}/{total}] sweep {row['controller']} {row['yaw_rate_deg_s']:g} deg/s"
    if "error" in row:
        return f"{head}: FAILED ({row['error']})" + (" again, the same error: not retried" if row.get("error_repeated")
                                                   else "; retried when the sweep is run again")
    return (f"{head}: final {row['final_yaw_rate_deg_s']:.3f} deg/s, planing {100 * row['planing_time_fraction']:.1f} %"
            f"{', stopped' if row['stopped'] else ''} ({elapsed:.1f} s)")


def _sweep_tables(out: Path, cases: list, rows: dict) -> list[dict]:
    """``sweep.json`` and ``sweep.csv`` from the store's rows, in case order; the rows."""
    ordered = [rows[cid] for _, _, cid in cases if cid in rows]
    rf.write_json(out / "sweep.json", ordered)
    rf.write_csv(out / "sweep.csv", SWEEP_CSV_KEYS, ordered)
    return ordered


def sweep(model: VehicleModel, scenario: Scenario, out, yaw_rates_deg=SWEEP_YAW_RATES_DEG,
          pid_rates_deg=SWEEP_PID_RATES_DEG, path: str = "fast", figures: bool = True, build_dir=None,
          progress: Progress = None, fresh: bool = False, workers: int | None = 1, scheduler: str | None = None,
          keep: str = "all") -> dict:
    """``supercav sweep`` (Section 4.1): steady turns without disturbance at
    several yaw rates (up to and beyond the limit), and the PID baseline.

    The folder is a :class:`.store.StudyStore`: one row per case in
    ``rows.jsonl`` (``controller``, ``yaw_rate_deg_s`` and the run's summary,
    or ``error`` for a case that failed, with ``attempts`` and
    ``error_repeated``), run ids naming the cases (:func:`sweep_cases`), the
    series of the cases ``keep`` asks for (default all: the figures need
    them) in ``series/``, and ``sweep.json`` and ``sweep.csv`` (the rows in
    case order) and the figures (from the kept series).

    The cases run through :func:`.batch.run_batch` (``workers=1``: one after
    the other in this process, with each case's progress; ``workers`` local
    processes, None the number of CPUs, or Dask with ``scheduler``); this
    process alone writes the store, each case as it arrives. Resumable: run
    again into the same folder, only the missing cases run, and the failed
    ones (:func:`sweep_retried`); a folder of another configuration is
    refused. A failed case is recorded and never stops the others. Ctrl-C
    raises :class:`StudyInterrupted` after the workers are stopped; finished
    cases stay.
    """
    check_duration(scenario, model.params)
    keep_series(keep, False, False)  # a bad policy is refused before any work
    cases = sweep_cases(scenario.controller, yaw_rates_deg, pid_rates_deg)
    man = _manifest("sweep", model, scenario.with_(disturbance="none"), yaw_rates_deg=list(yaw_rates_deg),
                    pid_rates_deg=list(pid_rates_deg), path_kind=path, layout=STORE_LAYOUT)
    store = StudyStore.open(out, man, fresh=fresh, valid_id={c[2] for c in cases}.__contains__, progress=progress)
    out = store.folder  # (a folder of another study, or locked by another process, is refused before any work)
    try:
        stored = store.rows()
        todo = [k for k, (_, _, cid) in enumerate(cases) if cid not in stored or sweep_retried(stored[cid])]
        total = len(cases)
        if len(todo) < total or stored:
            again = [cases[k][2] for k in todo if cases[k][2] in stored]
            _say(progress, f"sweep: resuming, {total - len(todo)} of {total} cases already done"
                 + (f"; retrying the failed {', '.join(again)}" if again else ""))
        sw = SweepWorker(model, scenario, path, build_dir, keep=keep)
        count = [total - len(todo)]
        t0 = time.perf_counter()
        clock = WallClock(out)
        ran = [0]  # the cases recorded by this call

        def record(k, row, series):
            cid = cases[k][2]
            old = stored.get(cid)
            if "error" in row:
                before = old is not None and "error" in old
                row = row | {"attempts": int(old.get("attempts", 1)) + 1 if before else 1,
                             "error_repeated": before and old["error"] == row["error"]}
            (store.supersede if old is not None else store.append)(cid, row, series)
            count[0] += 1
            ran[0] += 1
            _say(progress, _sweep_line(count[0], total, row, time.perf_counter() - t0))

        def on_error(k, message):
            record(k, {"controller": cases[k][0], "yaw_rate_deg_s": cases[k][1], "error": message}, None)

        try:
            if todo and workers == 1 and scheduler is None:
                # in this process, one case after another, with the progress of each
                for k in todo:
                    ctrl, y, _ = cases[k]
                    res = _call(lambda sc: _run(model, sc, path, build_dir, progress, f"sweep {ctrl} {y:g} deg/s"),
                                sw.case(ctrl, y))
                    if isinstance(res, TaskFailed):
                        on_error(k, res.message)
                    else:
                        record(k, *sw.result(ctrl, y, res, first=(k == 0)))
            elif todo:
                if scheduler and path == "fast":  # compile here, ship the libraries to the workers
                    libs = {}
                    for k in todo:
                        ctrl, y, _ = cases[k]
                        _say(progress, f"sweep {ctrl} {y:g} deg/s: building the closed loop")
                        fr = FastRunner(ClosedLoop(model, sw.case(ctrl, y)), chunk=min(1000, scenario.n_steps),
                                        compiled=True, build_dir=build_dir, progress=progress)
                        libs[(ctrl, y)] = LibraryBlob(fr.library)
                    sw.libraries = libs
                where = f"Dask scheduler {scheduler}" if scheduler else f"{workers or 'all CPU'} worker(s)"
                _say(progress, f"sweep: {len(todo)} cases on {where}")
                run_batch([(k, (cases[k][0], cases[k][1], k == 0)) for k in todo], sw,
                          lambda k, result: record(k, *result), workers=workers, scheduler=scheduler,
                          progress=progress, on_error=on_error)
        except KeyboardInterrupt:
            _sweep_tables(out, cases, store.rows())
            raise StudyInterrupted(f"sweep interrupted; {count[0]} finished cases kept in {out}; "
                                   "run the same command again to resume") from None
        finally:  # also on Ctrl-C: the time of the cases kept counts
            walls = clock.record(ran[0])
        rows = _sweep_tables(out, cases, store.rows())
    finally:
        store.close()
    got = read_sweep(out, series=figures)
    if figures and got["results"]:
        from ..plotting.sim import plot_sweep

        _say(progress, f"sweep: figures into {out}")
        figures_into(out, lambda d: plot_sweep(got["results"], d, pid_results=got["pid"] or None))
    elif figures:
        _say(progress, f"sweep: no figures (no kept series of the {scenario.controller} cases)")
    return {"results": got["results"], "pid": got["pid"], "rows": rows, **walls}


def read_sweep(folder, series: bool = True) -> dict:
    """A sweep folder read back through :func:`.store.read_study` (nothing is written).

    Returns ``rows`` (in case order, exactly as stored), ``cases`` (the case
    ids in order), ``complete`` (every case has a row and none failed),
    ``failed_cases``, ``kept_series`` (case ids) and, with ``series``,
    ``results`` and ``pid``: the kept runs as :class:`SimResult` (label
    ``"20 deg/s"``; the row as summary, its ``stopped``).
    """
    import dataclasses

    st = read_study(folder)
    cfg = st.manifest.get("config", {})
    if cfg.get("study") != "sweep" or cfg.get("layout") != STORE_LAYOUT:
        raise ValueError(f"{folder}: not a sweep study store (a {cfg.get('study')} study, layout "
                         f"{cfg.get('layout')})")
    cases = sweep_cases(cfg["controller"], cfg["yaw_rates_deg"], cfg["pid_rates_deg"])
    rows = [st.rows[cid] for _, _, cid in cases if cid in st.rows]
    got = {"rows": rows, "cases": [cid for _, _, cid in cases],
           "complete": len(rows) == len(cases) and not any("error" in r for r in rows),
           "failed_cases": [cid for _, _, cid in cases if cid in st.rows and "error" in st.rows[cid]],
           "kept_series": [cid for _, _, cid in cases if cid in st.series_ids], "results": {}, "pid": {}}
    if series:
        for ctrl, y, cid in cases:
            if cid in st.series_ids:
                row = st.rows[cid]
                res = dataclasses.replace(rf.result_from_arrays(st.series(cid)), summary=dict(row),
                                          stopped=row.get("stopped", ""), diagnostics=None)
                got["pid" if ctrl == "pid" else "results"][f"{y:g} deg/s"] = res
    return got


# ---------------------------------------------------------------- batch studies into a store
def run_into_store(store: StudyStore, name: str, runs: int, todo: list, make_worker: Callable, line: Callable,
                   workers: int, scheduler: str | None = None, progress: Progress = None,
                   plan: SeriesPlan | None = None, failed: Callable | None = None,
                   series_task: Callable | None = None, ignore=("wall_time_s",)) -> dict:
    """Run a batch study's missing runs through :func:`.batch.run_batch` into its store; its wall times.

    Returns the keys of :class:`WallClock` (``wall_time_s``: the study's
    total over every call, ``wall_time_this_call_s``, ``runs_this_call``),
    recorded in the folder also when the call is interrupted.

    ``todo``: ``(run id, task)`` pairs of the runs not in ``store`` (ids in
    ``range(runs)``); ``make_worker()``: the study's picklable ``make_worker``,
    called (once) only when there is work (it may compile); a task's result is
    ``(row, series or None)``, appended by this process as it arrives;
    ``line(count, run id, row, elapsed s)``: the progress line of a finished
    run (None: no line). Ctrl-C raises :class:`StudyInterrupted` after the
    workers are stopped, naming what was kept.

    With a ``plan`` (:class:`.store.SeriesPlan`), once every row is in, the runs
    the plan keeps (``failed(row)``: a failed run with a series to keep) that
    have no series yet are run again through the same executor, their task
    ``series_task(run id)`` asking for the series, and their series added
    (:meth:`.store.StudyStore.add_series`; the re-run's row must equal the stored
    one but for the keys in ``ignore``, else :class:`.store.SeriesMismatch`).
    A resume (also after a kill during these re-runs) redoes only the series
    not recorded.
    """
    done = len(store.done_ids() & set(range(runs)))
    if done:
        _say(progress, f"{name}: resuming, {done} of {runs} runs already done")
    t0 = time.perf_counter()
    clock = WallClock(store.folder)
    count = [done]  # todo is the rest of range(runs)
    made = []

    def worker():
        if not made:
            made.append(make_worker())
        return made[0]

    def on_result(i, result):
        row, series = result
        store.append(i, row, series)
        count[0] += 1
        msg = line(count[0], i, row, time.perf_counter() - t0)
        if msg:
            _say(progress, msg)

    def batch(tasks, on):
        try:
            run_batch(tasks, worker(), on, workers=workers, scheduler=scheduler, progress=progress)
        except KeyboardInterrupt:
            raise StudyInterrupted(f"{name} interrupted; {count[0]} finished runs kept in {store.folder}; "
                                   "run the same command again to resume") from None

    again = []
    try:
        if todo:
            worker()  # it may compile: before the line that says the runs start
            where = f"Dask scheduler {scheduler}" if scheduler else f"{min(workers, len(todo))} worker(s)"
            _say(progress, f"{name}: {len(todo)} runs on {where}")
            batch(todo, on_result)
        _series_again(store, runs, plan, failed, series_task, ignore, name, progress, worker, batch, again)
    finally:  # also on Ctrl-C: the time of the runs kept counts
        wall = clock.record(count[0] - done, worked=count[0] > done or bool(again))
    return wall


def _series_again(store, runs, plan, failed, series_task, ignore, name, progress, worker, batch, again) -> None:
    """The second phase of :func:`run_into_store`: re-run the runs ``plan`` keeps for their series
    (their ids appended to ``again``)."""
    rows = store.rows()
    if plan is not None and all(i in rows for i in range(runs)):
        fails = [i for i in range(runs) if failed(rows[i])]
        have = set(store.series_ids())
        again += [i for i in plan.chosen(runs, fails) if i not in have]
        if again:
            worker()
            _say(progress, f"{name}: {len(again)} run(s) run again for the series kept ({plan.keep}, at most "
                           f"{plan.max_series or 'any number of'} series, the smallest run ids)")

            def on_series(key, result):
                i = ids[key]
                row, series = result
                if series is None:
                    raise SeriesMismatch(f"run {i!r} re-run for its series returned none (its row: "
                                         f"{_one_line(row)}); this is a bug")
                store.add_series(i, series, row=row, ignore=ignore)
            # task ids of their own (not the run ids): a Dask key is never the key of a run's first task
            ids = {f"series-{i}": i for i in again}
            batch([(k, series_task(i)) for k, i in ids.items()], on_series)


def _one_line(row: dict) -> str:
    return ", ".join(f"{k}={v!r}" for k, v in list(row.items())[:6])


# ---------------------------------------------------------------- wall time over calls
def _wall_record(folder) -> dict:
    """The raw :data:`WALL_TIME` record: ``wall_time_s``, ``calls`` (the calls that ran something),
    ``last_call`` (``{"wall_time_s", "runs"}`` of the latest call); {} when none."""
    d = rf.read_json(Path(folder) / WALL_TIME)
    return d if isinstance(d, dict) and isinstance(d.get("wall_time_s"), (int, float)) else {}


def study_wall_time(folder) -> dict:
    """The wall-time keys of a batch study as its folder records them (:class:`WallClock`,
    the last call's as ``..._this_call``); {} for a folder without the record."""
    d = _wall_record(folder)
    if not d:
        return {}
    last = d.get("last_call") or {}
    return {"wall_time_s": float(d["wall_time_s"]), "wall_time_this_call_s": float(last.get("wall_time_s", 0.0)),
            "runs_this_call": int(last.get("runs", 0)), "wall_time_calls": int(d.get("calls", 0))}


class WallClock:
    """The wall time of one call of a batch study into ``folder``: start it before the first run,
    :meth:`record` once the call's runs are done (or interrupted).

    Definition (every batch study: Monte Carlo, robustness, sweep, envelope):

    * ``wall_time_s``: the elapsed (wall-clock) time spent running the study's
      runs, summed over every call that ran something into the folder (a call
      stopped by Ctrl-C included), so re-running a finished study leaves it as
      it was and extending a study adds the time of the new runs. A call killed
      outright (SIGKILL) cannot record its time: its finished runs are kept but
      not its time. A folder written before this record existed starts from its
      ``summary.json``'s ``wall_time_s``, else from the sum of its rows' own
      ``wall_time_s``;
    * ``wall_time_this_call_s``: the same for this call alone (0 when it had
      nothing to do);
    * ``runs_this_call``: the runs (cases, points) this call ran and recorded.

    The total is kept in the folder's :data:`WALL_TIME` (written atomically).
    """

    def __init__(self, folder):
        self.folder = Path(folder)
        self.prior = _wall_record(self.folder) or self._legacy()
        self.t0 = time.perf_counter()

    def _legacy(self) -> dict:
        prev = rf.read_json(self.folder / "summary.json")
        if isinstance(prev, dict) and isinstance(prev.get("wall_time_s"), (int, float)):
            return {"wall_time_s": float(prev["wall_time_s"]), "calls": 1}
        rows = read_study(self.folder).rows if (self.folder / rf.MANIFEST).is_file() else {}
        own = [r.get("wall_time_s") for r in rows.values() if isinstance(r, dict)]
        return {"wall_time_s": float(sum(v for v in own if isinstance(v, (int, float)))), "calls": 1 if rows else 0}

    def record(self, runs: int, worked: bool | None = None) -> dict:
        """Record the call (``runs`` recorded; ``worked``: whether it ran anything, default
        ``runs > 0``: a call that only re-ran runs for their series passes True); the summary keys."""
        worked = runs > 0 if worked is None else worked
        seconds = time.perf_counter() - self.t0 if worked else 0.0
        total = float(self.prior["wall_time_s"]) + seconds
        calls = int(self.prior.get("calls", 0)) + (1 if worked else 0)
        try:
            rf.write_json(self.folder / WALL_TIME, {"wall_time_s": total, "calls": calls,
                                                    "last_call": {"wall_time_s": seconds, "runs": int(runs)}})
        except OSError as exc:  # a full disk: the time is lost, not the error that stopped the call
            if exc.errno not in (errno.ENOSPC, errno.EDQUOT):
                raise
        return {"wall_time_s": total, "wall_time_this_call_s": seconds, "runs_this_call": int(runs)}


# ---------------------------------------------------------------- Monte Carlo
def _run_index(run_id) -> bool:
    """A run id of a Monte Carlo (the runs are 0, 1, ...; a later call may ask for more)."""
    return isinstance(run_id, int) and run_id >= 0


def montecarlo_failed(row: dict) -> bool:
    """A Monte Carlo run that failed: it stopped (lost validity), planed, or had a step whose allocation
    target was not met (a failed allocation or a saturated best fit, simulation.events)."""
    return (bool(row.get("stopped")) or bool(row.get("allocation_failures")) or bool(row.get("saturated_steps"))
            or bool(row.get("planing_time_fraction")))


class MonteCarloWorker:
    """``make_worker`` of the Monte Carlo (:func:`.batch.run_batch`): picklable, builds one loop per process.

    The vehicle travels as its parameters and effect switches (rebuilt on the
    worker, 10 ms), the compiled loop as a :class:`.batch.LibraryBlob` when
    the worker is not this machine's fork (Dask). A task is ``(run, seed)`` or
    ``(run, seed, series)``, ``series`` what the study asks of the run's series
    (:data:`.store.SERIES_YES`, ``SERIES_NO``, ``SERIES_IF_FAILED``; without it
    the unbounded policy ``keep``, :func:`.store.keep_series`); the result is
    ``(row, series or None)``: a series the client will not keep is never sent.
    """

    def __init__(self, model, scenario, chunk, build_dir=None, library=None, keep="first,failed", prebuilt=None):
        self.params, self.effects = model.params, model.effects
        self.scenario, self.chunk, self.build_dir = scenario, chunk, build_dir
        self.library, self.keep = library, keep
        # (model, closed loop, runner) of the parent: a forked worker inherits them (no
        # rebuild); they are never pickled (a Dask worker builds its own)
        self.prebuilt = prebuilt

    def __getstate__(self):
        return self.__dict__ | {"prebuilt": None}

    def __call__(self):
        if self.prebuilt is not None:
            model, cl, runner = self.prebuilt
        else:
            build_dir = self.build_dir
            if self.library is not None:
                build_dir = self.library.install().parent  # into this worker's own cache: no compiler needed
            model = VehicleModel.build(self.params, self.effects)
            cl = ClosedLoop(model, self.scenario)
            runner = FastRunner(cl, chunk=self.chunk, compiled=True, build_dir=build_dir)

        def one(task):
            i, seed, *mode = task
            # the closed loop does not depend on the seed (noise is an input): reuse it
            res = simulate(model, cl.scenario.with_(seed=seed), path="fast", closed_loop=cl, runner=runner)
            row = {"run": i, "seed": seed} | res.summary
            if mode:
                keep = wants_series(mode[0], montecarlo_failed(row))
            else:
                keep = keep_series(self.keep, first=(i == 0), failed=montecarlo_failed(row))
            return row, (run_arrays(res) if keep else None)
        return one


MONTECARLO_CSV_KEYS = ["run", "seed", "max_cross_track_m", "rmse_cross_track_m", "max_abs_roll_rate_deg_s",
                       "planing_time_fraction", "allocation_failures", "max_allocation_residual", "sim_time_s",
                       "wall_time_s", "stopped", "estimator_collapses", "max_yaw_rate_overshoot_deg_s"]


def montecarlo(model: VehicleModel, scenario: Scenario, out, runs: int = 50, workers: int | None = None,
               seed: int = 0, figures: bool = True, build_dir=None, progress: Progress = None,
               fresh: bool = False, scheduler: str | None = None, keep: str = "first,failed",
               max_series: int = MAX_SERIES) -> dict:
    """``supercav montecarlo`` (Section 4.3): LOS path following with D_q1 and
    noise on the yaw-rate measurement, ``runs`` seeds (run i: seed + i).

    The study is a :class:`.store.StudyStore`: one row per run in
    ``rows.jsonl`` (the run's summary with ``run`` and ``seed``), the series of
    the runs ``keep`` asks for, at most ``max_series`` (0: no bound) chosen by
    run id (:class:`.store.SeriesPlan`: run 0 is the first; failed:
    :func:`montecarlo_failed`, the failed runs with the smallest ids, re-run
    for their series once every row is in) in ``series/``, and
    ``montecarlo.csv``, ``summary.json`` (``kept_series``: the ids) and the
    figures (from the kept series). Size: about 0.74 kB a row and 10 MB a
    kept series of the 21 s path, so 10,000 runs with the default 10 series
    are about 110 MB. Runs go through :func:`.batch.run_batch` (``workers`` local
    processes, or Dask with ``scheduler``). Resumable: finished runs are not
    redone; a folder made with other settings is refused. Ctrl-C raises
    :class:`StudyInterrupted` after the workers are stopped; finished runs stay.
    """
    check_duration(scenario, model.params)
    plan = SeriesPlan(keep, max_series)  # a bad policy or bound is refused before any work
    scenario = scenario.with_(seed=seed)  # the base seed is part of the study; run i uses seed + i
    man = _manifest("montecarlo", model, scenario, layout=STORE_LAYOUT)
    chunk = min(1000, scenario.n_steps)
    store = StudyStore.open(out, man, fresh=fresh, valid_id=_run_index, progress=progress)
    out = store.folder  # (a folder of another study, or locked by another process, is refused before any work)
    try:
        # compile once here so that the workers only load the library
        _say(progress, "montecarlo: building the closed loop")
        cl = ClosedLoop(model, scenario)
        fr = FastRunner(cl, chunk=chunk, compiled=True, build_dir=build_dir, progress=progress)
        done = store.done_ids()
        todo = [(i, (i, seed + i, plan.phase1(i))) for i in range(runs) if i not in done]
        n_workers = max(1, workers or (os.cpu_count() or 1))

        def line(n, i, row, elapsed):
            return (f"[{n}/{runs}] run {i:3d}: max cross-track {row['max_cross_track_m']:.3f} m, "
                    f"RMSE {row['rmse_cross_track_m']:.3f} m ({elapsed:.1f} s)")

        def make_worker():
            return MonteCarloWorker(model, scenario, chunk, build_dir=build_dir, keep=keep,
                                    library=LibraryBlob(fr.library) if scheduler else None,
                                    prebuilt=None if scheduler else (model, cl, fr))

        walls = run_into_store(store, "montecarlo", runs, todo, make_worker, line, n_workers, scheduler, progress,
                              plan=plan, failed=montecarlo_failed, series_task=lambda i: (i, seed + i, SERIES_YES))
        rows = store.rows()
        ordered = [rows[i] for i in range(runs) if i in rows]
        kept = sorted(i for i in store.series_ids() if isinstance(i, int) and 0 <= i < runs)
        rf.write_csv(out / "montecarlo.csv", MONTECARLO_CSV_KEYS, ordered)
        summary = {"runs_requested": runs, "interrupted": False, "workers": n_workers,
               "scheduler": scheduler_label(scheduler)}
        summary |= montecarlo_stats(ordered, runs)
        summary |= {
            "path_length_m": cl.path.length,
            **walls,  # wall_time_s (over every call), wall_time_this_call_s, runs_this_call
            "kept_series": kept,
            "paper": {"mean_max_cross_track_m": PAPER["montecarlo_mean_max_cross_track_m"],
                      "mean_rmse_cross_track_m": PAPER["montecarlo_mean_rmse_cross_track_m"]},
        }
        rf.write_json(out / "summary.json", summary)
        if figures and 0 in kept:
            from ..plotting.sim import plot_montecarlo

            _say(progress, f"montecarlo: figures into {out}")
            path_xz = cl.path.sample(1.0)
            first = rf.result_from_arrays(store.series(0), path_xz=path_xz)
            others = []
            for i in kept[1:]:
                d = store.series(i)
                others.append((d["x"][:, STATE.index("x_E")], d["x"][:, STATE.index("z_E")]))
            figures_into(out, lambda d: plot_montecarlo(first, ordered, d, others=others))
    finally:
        store.close()
    return summary


def montecarlo_stats(ordered: list[dict], runs: int) -> dict:
    """The statistics of a Monte Carlo summary from its rows (in run order)."""
    mx = np.array([r["max_cross_track_m"] for r in ordered]) if ordered else np.zeros(0)
    rm = np.array([r["rmse_cross_track_m"] for r in ordered]) if ordered else np.zeros(0)
    return {
        "runs": len(ordered),
        "complete": len(ordered) == runs,
        "stopped_runs": [r["run"] for r in ordered if r.get("stopped")],
        "failed_runs": [r["run"] for r in ordered if montecarlo_failed(r)],
        "mean_max_cross_track_m": float(np.mean(mx)) if len(mx) else float("nan"),
        "std_max_cross_track_m": float(np.std(mx)) if len(mx) else float("nan"),
        "mean_rmse_cross_track_m": float(np.mean(rm)) if len(rm) else float("nan"),
        "std_rmse_cross_track_m": float(np.std(rm)) if len(rm) else float("nan"),
        # the roll restriction over the hold holds on the path only if it holds in every run
        "max_roll_rate_deg_s": max((r["max_abs_roll_rate_deg_s"] for r in ordered), default=float("nan")),
        "events": events_over_runs(ordered),  # simulation.events: planing, saturation, failures, losses
    } | health_totals(ordered)


def study_summary(folder) -> dict:
    """``supercav report DIR``: a study's summary from its folder.

    For a batch study the numbers are recomputed from the store's rows
    (:func:`.store.read_study`), so they are what the table holds; the
    other entries (workers, paths) come from its ``summary.json``, its wall
    times from its :data:`WALL_TIME` record (:func:`study_wall_time`). An
    envelope's points are listed in axis order (:func:`.envelope.envelope_order`).
    A ``supercav reproduce`` folder (no manifest, a ``report.json``) gives
    ``study = "reproduce"`` and its report. A folder that does not exist or
    holds neither is refused in one line (ValueError).
    """
    folder = Path(folder)
    if not folder.exists():
        raise ValueError(f"{folder}: does not exist")
    if not folder.is_dir():
        raise ValueError(f"{folder}: is a file, not a study folder")
    if not (folder / rf.MANIFEST).is_file():
        rep = rf.read_json(folder / "report.json")
        if isinstance(rep, dict) and isinstance(rep.get("table"), list):  # a `supercav reproduce` folder
            return {"study": "reproduce", "folder": str(folder), "manifest_hash": None, "rows": 0, "series": 0,
                    "report_md": str(folder / "report.md"), "summary": rep}
        if (folder.parent / rf.MANIFEST).is_file() and (folder / "summary.json").is_file():
            raise ValueError(f"{folder}: one run of the study in {folder.parent}; run supercav report {folder.parent}")
        raise ValueError(f"{folder}: not a study folder (no {rf.MANIFEST}, no report.json of supercav reproduce)")
    st = read_study(folder)
    summ = rf.read_json(folder / "summary.json")
    if not isinstance(summ, dict):
        summ = {}
    cfg = st.manifest.get("config", {})
    study = cfg.get("study")
    if study == "montecarlo":
        runs = int(summ.get("runs_requested", len(st.rows)))
        ordered = [st.rows[i] for i in range(runs) if i in st.rows]
        summ = summ | montecarlo_stats(ordered, runs) | {"kept_series": sorted(i for i in st.series_ids if i in range(runs))}
    elif study == "robustness":
        from .robustness import stored_report

        runs = int(cfg.get("runs", len(st.rows)))
        summ = summ | stored_report(st) | {"complete": all(i in st.rows for i in range(runs)),
                                           "kept_series": sorted(i for i in st.series_ids if i in range(runs))}
    elif study == "sweep" and cfg.get("layout") == STORE_LAYOUT:
        summ = summ | {k: v for k, v in read_sweep(folder, series=False).items() if k not in ("results", "pid")}
    elif not summ and study == "sweep" and isinstance(rf.read_json(folder / "sweep.json"), list):
        summ = {"rows": rf.read_json(folder / "sweep.json")}  # a sweep folder of the older per-case layout
    elif study == "envelope" and st.rows:
        from .envelope import envelope_order

        # the store holds the points in the order they arrived; listed in the axes' order
        summ = summ | {"rows": [st.rows[i] for i in envelope_order(st.rows)]}
    elif not summ and st.rows:
        summ = {"rows": list(st.rows.values())}
    elif not summ:
        raise ValueError(f"{folder}: the {study} study holds no result yet (no summary.json, no rows)")
    # the wall times of the study's record are current (a summary.json may predate an interrupted call)
    summ = summ | study_wall_time(folder)
    return {"study": study, "folder": str(folder), "manifest_hash": st.manifest.get("hash"),
            "rows": len(st.rows), "series": len(st.series_ids), "summary": summ, "verified": st.verified,
            "problems": st.problems}
