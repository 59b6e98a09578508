"""``supercav sweep`` (Section 4.1): steady turns without disturbance at several yaw rates
(up to and beyond the limit), and the PID baseline, as a study store with one row per case."""

from __future__ import annotations

import dataclasses
import math
import os
from pathlib import Path

from ..model import VehicleModel
from ..simulation.closed_loop import ClosedLoop
from ..simulation.runner import FastRunner, SimOptions, simulate
from ..simulation.scenario import Scenario, check_duration
from . import runfolder as rf
from .batch import LibraryBlob
from .engine import STORE_LAYOUT, Recorder, StudyInterrupted, _manifest, _run, run_into_store
from .options import RunOptions
from .montecarlo import montecarlo_failed
from .presets import SWEEP_PID_RATES_DEG, SWEEP_YAW_RATES_DEG
from .runfolder import figures_into
from .series import keep_series
from .store import StudyStore, read_study
from .worker import StudyWorker

__all__ = ["SWEEP_CSV_KEYS", "sweep_cases", "sweep_failed", "sweep_retried", "SweepRuns", "sweep", "read_sweep"]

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


class SweepRuns:
    """The sweep's part of the :class:`.worker.StudyWorker`: one turn a task ``(case index,
    controller, yaw rate deg/s)``, the row ``controller``, ``yaw_rate_deg_s`` and the run's
    summary, failed: :func:`sweep_failed`.

    Each case is its own closed loop (the controller and the commanded yaw rate are part of the
    compiled step): a process builds the model alone. On Dask the libraries travel as
    :class:`.batch.LibraryBlob` (``libraries``, compiled by the client), elsewhere a worker finds
    them in the build folder. ``here``: the cases run one after another in this process, each
    saying its build and its steps through ``progress`` (:func:`.engine._run`).
    """

    arity = 3

    def __init__(self, scenario, backend, libraries=None, here: bool = False, progress=None):
        self.scenario, self.backend, self.libraries, self.here, self.progress = scenario, backend, libraries, here, progress

    def __getstate__(self):
        return self.__dict__ | {"here": False, "progress": None}  # a worker process says nothing of its own

    def case(self, ctrl, y):
        return self.scenario.with_(controller=ctrl, yaw_rate=math.radians(y), disturbance="none")

    def build(self, model, build_dir):
        return model, build_dir

    def run(self, built, task):
        model, build_dir = built
        _, ctrl, y = task
        if self.here:  # in this process: the case's build and steps are said
            res = _run(model, self.case(ctrl, y), self.backend, build_dir, self.progress, f"sweep {ctrl} {y:g} deg/s")
        else:
            if self.libraries and (ctrl, y) in self.libraries:
                build_dir = self.libraries[(ctrl, y)].install().parent
            res = simulate(model, self.case(ctrl, y), SimOptions(backend=self.backend, build_dir=build_dir))
        row = {"controller": ctrl, "yaw_rate_deg_s": y} | res.summary
        return row, res, sweep_failed(row)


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

    The cases run through :func:`.engine.run_into_store` (``opts.workers=1``: one after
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
        rec.again = [cases[k][2] for k in todo if cases[k][2] in rec.stored]
        if rec.stored and len(todo) == len(cases):  # every stored case is retried: still a resume
            opts.say(rec.resuming("sweep", 0, len(cases)))
        local = opts.workers == 1 and opts.scheduler is None
        runs = SweepRuns(scenario, backend, here=local, progress=opts.progress)
        sw = StudyWorker(model, runs, keep, opts.build_dir)
        rec.count = len(cases) - len(todo)
        try:
            if todo and opts.scheduler and backend == "fast":
                runs.libraries = _libraries(model, scenario, opts, [cases[k] for k in todo], runs)
            tasks = [(k, (k, cases[k][0], cases[k][1])) for k in todo]
            walls = run_into_store(store, "sweep", len(cases), tasks, lambda: sw, rec,
                                   opts.with_(workers=max(1, opts.workers or (os.cpu_count() or 1))))
        except KeyboardInterrupt as exc:  # the tables of what was kept, whenever Ctrl-C came
            _sweep_tables(out, cases, store.rows())
            if isinstance(exc, StudyInterrupted):
                raise
            raise StudyInterrupted(f"sweep interrupted; {rec.count} finished cases kept in {out}; "
                                   "run the same command again to resume") from None
        rows = _sweep_tables(out, cases, store.rows())
    finally:
        store.close()
    got = read_sweep(out, series=opts.figures)
    if opts.figures and got["results"]:
        # deferred: matplotlib only when figures are drawn
        from ..plotting.sim import plot_sweep

        opts.say(f"sweep: figures into {out}")
        figures_into(out, lambda d: plot_sweep(got["results"], d, pid_results=got["pid"] or None))
    elif opts.figures:
        opts.say(f"sweep: no figures (no kept series of the {scenario.controller} cases)")
    return {"results": got["results"], "pid": got["pid"], "rows": rows, **walls}


class _SweepRecorder(Recorder):
    """The store's writer of a sweep call (:class:`.engine.Recorder`): each case as it arrives under
    its case id, a failed case with its ``attempts`` and ``error_repeated`` (superseding the row of
    an earlier attempt), and its progress line."""

    unit = "cases"

    def __init__(self, store: StudyStore, cases: list, progress):
        super().__init__(store, lambda n, k, row, elapsed: _sweep_line(n, len(cases), row, elapsed), progress)
        self.cases = cases
        self.stored = store.rows()
        self.again = []  # the ids of the failed cases this call retries

    def resuming(self, name: str, done: int, total: int) -> str:
        return (super().resuming(name, done, total)
                + (f"; retrying the failed {', '.join(self.again)}" if self.again else ""))

    def result(self, k, result) -> None:
        row, series = result
        cid = self.cases[k][2]
        old = self.stored.get(cid)
        if "error" in row:
            before = old is not None and "error" in old
            row = row | {"attempts": int(old.get("attempts", 1)) + 1 if before else 1,
                         "error_repeated": before and old["error"] == row["error"]}
        (self.store.supersede if old is not None else self.store.append)(cid, row, series)
        self.said(row, cid)

    def error(self, k, message) -> None:
        self.result(k, ({"controller": self.cases[k][0], "yaw_rate_deg_s": self.cases[k][1], "error": message},
                        None))


def _libraries(model, scenario, opts: RunOptions, cases: list, sw: SweepRuns) -> dict:
    """For Dask: the fast path's libraries of ``cases``, compiled here and shipped
    (:class:`.batch.LibraryBlob`)."""
    libs = {}
    for ctrl, y, _ in cases:
        opts.say(f"sweep {ctrl} {y:g} deg/s: building the closed loop")
        fr = FastRunner(ClosedLoop(model, sw.case(ctrl, y)), chunk=min(1000, scenario.n_steps),
                        compiled=True, build_dir=opts.build_dir, progress=opts.progress)
        libs[(ctrl, y)] = LibraryBlob(fr.library)
    return libs


def read_sweep(folder, series: bool = True) -> dict:
    """A sweep folder read back through :func:`.store.read_study` (nothing is written).

    Returns ``rows`` (in case order, exactly as stored), ``cases`` (the case
    ids in order), ``complete`` (every case has a row and none failed),
    ``failed_cases``, ``kept_series`` (case ids) and, with ``series``,
    ``results`` and ``pid``: the kept runs as :class:`~supercav_casadi.simulation.runner.SimResult` (label
    ``"20 deg/s"``; the row as summary, its ``stopped``).
    """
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
