"""``supercav sweep`` (Section 4.1): steady turns without disturbance at several yaw rates
(up to and beyond the limit), and the PID baseline, as a study store with one row per case."""

from __future__ import annotations

import math
import time
from pathlib import Path

from ..model import VehicleModel
from ..simulation.closed_loop import ClosedLoop
from ..simulation.runner import FastRunner, SimResult, SimOptions, simulate
from ..simulation.scenario import Scenario, check_duration
from . import runfolder as rf
from .batch import LibraryBlob, TaskFailed, _call, run_batch
from .engine import STORE_LAYOUT, StudyInterrupted, WallClock, _manifest, _run, _say
from .options import RunOptions
from .montecarlo import montecarlo_failed
from .presets import SWEEP_PID_RATES_DEG, SWEEP_YAW_RATES_DEG
from .runfolder import figures_into, run_arrays
from .series import keep_series
from .store import StudyStore, read_study

__all__ = ["SWEEP_CSV_KEYS", "sweep_cases", "sweep_failed", "sweep_retried", "SweepWorker", "sweep", "read_sweep"]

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
    """``make_worker`` of the sweep (:func:`.batch.run_batch`): one turn per task
    ``(controller, yaw rate deg/s, first)``.

    A task's result is ``(row, series or None)`` (the series under the
    ``keep`` policy of :func:`.series.keep_series`, ``first``: the sweep's
    first case; failed: :func:`sweep_failed`); a task that raises comes back
    as its one-line message (:class:`.batch.TaskFailed`). Each case is its own
    closed loop (the controller and the commanded yaw rate are part of the
    compiled step). On Dask the libraries travel as :class:`.batch.LibraryBlob`
    (compiled by the client), elsewhere a worker finds them in the build folder.
    """

    def __init__(self, model, scenario, backend, build_dir=None, libraries=None, keep="all"):
        self.params, self.effects = model.params, model.effects
        self.scenario, self.backend, self.build_dir, self.libraries = scenario, backend, build_dir, libraries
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
            return self.result(ctrl, y, simulate(model, self.case(ctrl, y),
                                                 SimOptions(backend=self.backend, build_dir=build_dir)),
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


def sweep(model: VehicleModel, scenario: Scenario, opts: RunOptions, yaw_rates_deg=SWEEP_YAW_RATES_DEG,
          pid_rates_deg=SWEEP_PID_RATES_DEG, backend: str = "fast") -> dict:
    """``supercav sweep`` (Section 4.1): steady turns without disturbance at
    several yaw rates (up to and beyond the limit), and the PID baseline.

    The folder ``opts.out`` is a :class:`.store.StudyStore`: one row per case in
    ``rows.jsonl`` (``controller``, ``yaw_rate_deg_s`` and the run's summary,
    or ``error`` for a case that failed, with ``attempts`` and
    ``error_repeated``), run ids naming the cases (:func:`sweep_cases`), the
    series of the cases ``opts.keep`` asks for (default all: the figures need
    them) in ``series/``, and ``sweep.json`` and ``sweep.csv`` (the rows in
    case order) and the figures (from the kept series). ``path``: the back-end
    (``fast`` or ``ipopt``).

    The cases run through :func:`.batch.run_batch` (``opts.workers=1``: one after
    the other in this process, with each case's progress; ``workers`` local
    processes, None the number of CPUs, or Dask with ``scheduler``); this
    process alone writes the store, each case as it arrives. Resumable: run
    again into the same folder, only the missing cases run, and the failed
    ones (:func:`sweep_retried`); a folder of another configuration is
    refused (unless ``opts.fresh``). A failed case is recorded and never stops the others. Ctrl-C
    raises :class:`.engine.StudyInterrupted` after the workers are stopped; finished
    cases stay.
    """
    check_duration(scenario, model.params)
    keep = opts.keep_or("all")
    keep_series(keep, False, False)  # a bad policy is refused before any work
    cases = sweep_cases(scenario.controller, yaw_rates_deg, pid_rates_deg)
    man = _manifest("sweep", model, scenario.with_(disturbance="none"), yaw_rates_deg=list(yaw_rates_deg),
                    pid_rates_deg=list(pid_rates_deg), path_kind=backend, layout=STORE_LAYOUT)
    store = StudyStore.open(opts.folder("sweep"), man, fresh=opts.fresh, valid_id={c[2] for c in cases}.__contains__,
                            progress=opts.progress)
    out = store.folder  # (a folder of another study, or locked by another process, is refused before any work)
    try:
        rec = _SweepRecorder(store, cases, opts.progress)
        todo = [k for k, (_, _, cid) in enumerate(cases) if cid not in rec.stored or sweep_retried(rec.stored[cid])]
        if len(todo) < len(cases) or rec.stored:
            again = [cases[k][2] for k in todo if cases[k][2] in rec.stored]
            opts.say(f"sweep: resuming, {len(cases) - len(todo)} of {len(cases)} cases already done"
                     + (f"; retrying the failed {', '.join(again)}" if again else ""))
        rec.count = len(cases) - len(todo)
        sw = SweepWorker(model, scenario, backend, opts.build_dir, keep=keep)
        clock = WallClock(out)
        try:
            if todo and opts.workers == 1 and opts.scheduler is None:
                _in_this_process(model, backend, opts, cases, todo, sw, rec)
            elif todo:
                _on_workers(model, scenario, backend, opts, cases, todo, sw, rec)
        except KeyboardInterrupt:
            _sweep_tables(out, cases, store.rows())
            raise StudyInterrupted(f"sweep interrupted; {rec.count} finished cases kept in {out}; "
                                   "run the same command again to resume") from None
        finally:  # also on Ctrl-C: the time of the cases kept counts
            walls = clock.record(rec.ran)
        rows = _sweep_tables(out, cases, store.rows())
    finally:
        store.close()
    got = read_sweep(out, series=opts.figures)
    if opts.figures and got["results"]:
        from ..plotting.sim import plot_sweep  # matplotlib only when figures are drawn

        opts.say(f"sweep: figures into {out}")
        figures_into(out, lambda d: plot_sweep(got["results"], d, pid_results=got["pid"] or None))
    elif opts.figures:
        opts.say(f"sweep: no figures (no kept series of the {scenario.controller} cases)")
    return {"results": got["results"], "pid": got["pid"], "rows": rows, **walls}


class _SweepRecorder:
    """The store's writer of a sweep call: each case as it arrives, a failed case with its
    ``attempts`` and ``error_repeated``, and its progress line."""

    def __init__(self, store: StudyStore, cases: list, progress):
        self.store, self.cases, self.progress = store, cases, progress
        self.stored = store.rows()
        self.count = 0  # the cases with a row, this call's included
        self.ran = 0  # the cases recorded by this call
        self.t0 = time.perf_counter()

    def record(self, k, row, series):
        cid = self.cases[k][2]
        old = self.stored.get(cid)
        if "error" in row:
            before = old is not None and "error" in old
            row = row | {"attempts": int(old.get("attempts", 1)) + 1 if before else 1,
                         "error_repeated": before and old["error"] == row["error"]}
        (self.store.supersede if old is not None else self.store.append)(cid, row, series)
        self.count += 1
        self.ran += 1
        _say(self.progress, _sweep_line(self.count, len(self.cases), row, time.perf_counter() - self.t0))

    def on_error(self, k, message):
        self.record(k, {"controller": self.cases[k][0], "yaw_rate_deg_s": self.cases[k][1], "error": message}, None)


def _in_this_process(model, backend, opts: RunOptions, cases, todo, sw: SweepWorker, rec: _SweepRecorder) -> None:
    """The cases one after another in this process, with the progress of each."""
    for k in todo:
        ctrl, y, _ = cases[k]
        res = _call(lambda sc: _run(model, sc, backend, opts.build_dir, opts.progress, f"sweep {ctrl} {y:g} deg/s"),
                    sw.case(ctrl, y))
        if isinstance(res, TaskFailed):
            rec.on_error(k, res.message)
        else:
            rec.record(k, *sw.result(ctrl, y, res, first=(k == 0)))


def _on_workers(model, scenario, backend, opts: RunOptions, cases, todo, sw: SweepWorker, rec: _SweepRecorder) -> None:
    """The cases on local worker processes or Dask; for Dask the fast path's libraries are
    compiled here and shipped (:class:`.batch.LibraryBlob`)."""
    if opts.scheduler and backend == "fast":
        libs = {}
        for k in todo:
            ctrl, y, _ = cases[k]
            opts.say(f"sweep {ctrl} {y:g} deg/s: building the closed loop")
            fr = FastRunner(ClosedLoop(model, sw.case(ctrl, y)), chunk=min(1000, scenario.n_steps),
                            compiled=True, build_dir=opts.build_dir, progress=opts.progress)
            libs[(ctrl, y)] = LibraryBlob(fr.library)
        sw.libraries = libs
    where = f"Dask scheduler {opts.scheduler}" if opts.scheduler else f"{opts.workers or 'all CPU'} worker(s)"
    opts.say(f"sweep: {len(todo)} cases on {where}")
    run_batch([(k, (cases[k][0], cases[k][1], k == 0)) for k in todo], sw,
              lambda k, result: rec.record(k, *result), workers=opts.workers, scheduler=opts.scheduler,
              progress=opts.progress, on_error=rec.on_error)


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
