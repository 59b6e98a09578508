"""The engine of the studies: what a study's folder records about it (its manifest,
:func:`study_config`), one run with its progress (:func:`_run`), a batch study's missing runs
into its store with the two-phase series plan (:func:`run_into_store`) and its wall time over
every call (:class:`WallClock`).

Every study writes a run folder (:mod:`.runfolder`) or a compact study store (:mod:`.store`:
``manifest.json``, one row per run or case in ``rows.jsonl``, the series of the runs asked in
``series/``); batch runs go through :mod:`.batch` (local processes or Dask). Every file is
written under a temporary name and renamed into place (the store's row table is appended one
fsync'd line per run). A long study never loses finished work: every run is recorded as soon
as it finishes and a resumed study redoes only the missing runs. Studies never print: they
report progress through a ``progress(message)`` callback.
"""

from __future__ import annotations

import errno
import math
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

from ..model import VehicleModel
from ..simulation.events import SATURATION_BRIDGE_S
from ..simulation.runner import SimResult, SimOptions, simulate
from ..simulation.scenario import Scenario, check_duration
from . import runfolder as rf
from .batch import run_batch
from .options import RunOptions
from .series import SeriesPlan
from .store import SeriesMismatch, StudyStore, read_study

__all__ = ["STORE_LAYOUT", "WALL_TIME", "StudyInterrupted", "model_config", "study_config", "SeriesAgain",
           "Recorder", "run_into_store",
           "WallClock", "study_wall_time"]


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
        # the rows' saturation episodes depend on it (a store made before the bridge is not resumed)
        "saturation_bridge_s": SATURATION_BRIDGE_S,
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


def _run(model, sc, backend, build_dir, progress, label, **kw) -> SimResult:
    check_duration(sc, model.params)
    _say(progress, f"{label}: building the closed loop")
    return simulate(model, sc, SimOptions(backend=backend, build_dir=build_dir, progress=_step_reporter(progress, label),
                                          build_progress=progress), **kw)



@dataclass(frozen=True)
class SeriesAgain:
    """The second phase of a batch study (:func:`run_into_store`): once every row is in, the runs
    ``plan`` keeps that have no series yet are run again for it.

    Attributes
    ----------
    plan : SeriesPlan, which runs keep their series (:class:`.series.SeriesPlan`)
    failed : callable, ``failed(row)``: a failed run with a series to keep (the study's registry predicate)
    task : callable, ``task(run id)``: the task that re-runs the run asking for its series
    ignore : tuple of str, the row keys that may differ between the run and its re-run
    """

    plan: SeriesPlan
    failed: Callable[[dict], bool]
    task: Callable[[int], tuple]
    ignore: tuple[str, ...] = ("wall_time_s",)


class Recorder:
    """How :func:`run_into_store` writes a study's finished runs into its store and says so.

    The default appends each result's ``(row, series or None)``, says the study's progress line
    ``line(count, run id, row, elapsed s)`` (None: no line) and lets a failed task end the study
    (RuntimeError naming the task). A study whose runs may fail and be retried (the sweep)
    overrides :meth:`result` and :meth:`error`; ``unit`` is the word of its messages.
    """

    unit = "runs"

    def __init__(self, store: StudyStore, line: Callable | None = None, progress: Progress = None):
        self.store, self.line, self.progress = store, line, progress
        self.count = 0  # the runs with a row, this call's included
        self.ran = 0  # the runs recorded by this call
        self.t0 = time.perf_counter()

    def resuming(self, name: str, done: int, total: int) -> str:
        """The line that says a study resumes with ``done`` of its ``total`` runs already done."""
        return f"{name}: resuming, {done} of {total} {self.unit} already done"

    def result(self, i, result) -> None:
        row, series = result
        self.store.append(i, row, series)
        self.said(row, i)

    def said(self, row: dict, i) -> None:
        """Count a recorded run and say its progress line."""
        self.count += 1
        self.ran += 1
        msg = self.line(self.count, i, row, time.perf_counter() - self.t0) if self.line else None
        if msg:
            _say(self.progress, msg)

    def error(self, i, message: str) -> None:
        raise RuntimeError(f"task {i!r} failed: {message}")


def run_into_store(store: StudyStore, name: str, runs: int, todo: list, make_worker: Callable, line,
                   opts: RunOptions, again: SeriesAgain | None = None) -> dict:
    """Run a batch study's missing runs through :func:`.batch.run_batch` into its store; its wall times.

    Returns the keys of :class:`WallClock` (``wall_time_s``: the study's
    total over every call, ``wall_time_this_call_s``, ``runs_this_call``),
    recorded in the folder also when the call is interrupted.

    ``runs``: the number of the study's runs; ``todo``: ``(run id, task)`` pairs of
    the runs to run (the rest are in ``store``); ``make_worker()``: the study's
    picklable ``make_worker``, called (once) only when there is work (it may compile);
    a task's result is ``(row, series or None)``, written by this process as it
    arrives. ``line``: the progress line of a finished run, ``line(count, run id,
    row, elapsed s)`` (None: no line), or a :class:`Recorder` (how a result and a
    failed task are written, and the words of the messages). ``opts``: ``workers``
    (a number, resolved by the study), ``scheduler`` and ``progress``
    (:class:`.options.RunOptions`). Ctrl-C raises :class:`StudyInterrupted` after the
    workers are stopped, naming what was kept.

    With ``again`` (:class:`SeriesAgain`), once every row is in, the runs its
    plan keeps (``again.failed(row)``: a failed run with a series to keep) that
    have no series yet are run again through the same executor, their task
    ``again.task(run id)`` asking for the series, and their series added
    (:meth:`.store.StudyStore.add_series`; the re-run's row must equal the stored
    one but for the keys in ``again.ignore``, else :class:`.store.SeriesMismatch`).
    A resume (also after a kill during these re-runs) redoes only the series
    not recorded. (Run ids are ``range(runs)`` when ``again`` is given.)
    """
    workers, scheduler, progress = opts.workers, opts.scheduler, opts.progress
    rec = line if isinstance(line, Recorder) else Recorder(store, line, progress)
    done = runs - len(todo)
    if done:
        _say(progress, rec.resuming(name, done, runs))
    clock = WallClock(store.folder)
    rec.count = done
    made = []

    def worker():
        if not made:
            made.append(make_worker())
        return made[0]

    def batch(tasks, on):
        try:
            run_batch(tasks, worker(), on, workers=workers, scheduler=scheduler, progress=progress,
                      on_error=rec.error)
        except KeyboardInterrupt:
            raise StudyInterrupted(f"{name} interrupted; {rec.count} finished {rec.unit} kept in {store.folder}; "
                                   "run the same command again to resume") from None

    rerun = []
    try:
        if todo:
            worker()  # it may compile: before the line that says the runs start
            where = f"Dask scheduler {scheduler}" if scheduler else f"{min(workers, len(todo))} worker(s)"
            _say(progress, f"{name}: {len(todo)} {rec.unit} on {where}")
            batch(todo, rec.result)
        if again is not None:
            _series_again(store, runs, again, name, progress, worker, batch, rerun)
    finally:  # also on Ctrl-C: the time of the runs kept counts
        wall = clock.record(rec.ran, worked=rec.ran > 0 or bool(rerun))
    return wall


def _series_again(store, runs, spec: SeriesAgain, name, progress, worker, batch, again) -> None:
    """The second phase of :func:`run_into_store`: re-run the runs ``spec.plan`` keeps for their series
    (their ids appended to ``again``)."""
    rows = store.rows()
    plan = spec.plan
    if all(i in rows for i in range(runs)):
        fails = [i for i in range(runs) if spec.failed(rows[i])]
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
                store.add_series(i, series, row=row, ignore=spec.ignore)
            # task ids of their own (not the run ids): a Dask key is never the key of a run's first task
            ids = {f"series-{i}": i for i in again}
            batch([(k, spec.task(i)) for k, i in ids.items()], on_series)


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
