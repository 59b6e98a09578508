"""``supercav montecarlo`` (Section 4.3): LOS path following with D_q1 and noise on the
yaw-rate measurement over many seeds, as a study store with one row per run."""

from __future__ import annotations

import os

import numpy as np

from ..layout import STATE
from ..model import VehicleModel
from ..simulation.closed_loop import ClosedLoop
from ..simulation.estimator_health import health_totals
from ..simulation.events import events_over_runs
from ..simulation.runner import FastRunner, SimOptions, simulate
from ..simulation.scenario import Scenario, check_duration
from . import runfolder as rf
from .batch import LibraryBlob, scheduler_label
from .engine import STORE_LAYOUT, SeriesAgain, _manifest, _say, run_into_store
from .options import RunOptions
from .paper import PAPER
from .runfolder import figures_into
from .series import SERIES_YES, SeriesPlan
from .store import StudyStore
from .worker import StudyWorker

__all__ = ["montecarlo_failed", "MonteCarloRuns", "MonteCarloWorker", "MONTECARLO_CSV_KEYS", "montecarlo", "montecarlo_stats"]


def _run_index(run_id) -> bool:
    """A run id of a Monte Carlo (the runs are 0, 1, ...; a later call may ask for more)."""
    return isinstance(run_id, int) and run_id >= 0


def montecarlo_failed(row: dict) -> bool:
    """A Monte Carlo run that failed: it stopped (lost validity), planed, or had a step whose allocation
    target was not met (a failed allocation or a saturated best fit, simulation.events)."""
    return (bool(row.get("stopped")) or bool(row.get("allocation_failures")) or bool(row.get("saturated_steps"))
            or bool(row.get("planing_time_fraction")))


class MonteCarloRuns:
    """The Monte Carlo's part of the :class:`.worker.StudyWorker`: one closed loop and compiled
    runner a process (the noise is an input: one loop serves every seed); a task ``(run, seed)``."""

    arity = 2

    def __init__(self, scenario, chunk: int):
        self.scenario, self.chunk = scenario, chunk

    def build(self, model, build_dir):
        cl = ClosedLoop(model, self.scenario)
        return model, cl, FastRunner(cl, chunk=self.chunk, compiled=True, build_dir=build_dir)

    def run(self, built, task):
        model, cl, runner = built
        i, seed = task
        res = simulate(model, cl.scenario.with_(seed=seed), SimOptions(backend="fast"), closed_loop=cl,
                       runner=runner)
        row = {"run": i, "seed": seed} | res.summary
        return row, res, montecarlo_failed(row)


def MonteCarloWorker(model, scenario, chunk, build_dir=None, library=None, keep="first,failed",
                     prebuilt=None) -> StudyWorker:
    """``make_worker`` of the Monte Carlo (:func:`.batch.run_batch`): the :class:`.worker.StudyWorker`
    of :class:`MonteCarloRuns`. A task is ``(run, seed)`` or ``(run, seed, series)``; ``prebuilt``:
    the parent's ``(model, closed loop, runner)``, which a forked worker inherits."""
    return StudyWorker(model, MonteCarloRuns(scenario, chunk), keep, build_dir, library, prebuilt)


MONTECARLO_CSV_KEYS = ["run", "seed", "max_cross_track_m", "rmse_cross_track_m", "max_abs_roll_rate_deg_s",
                       "planing_time_fraction", "allocation_failures", "max_allocation_residual", "sim_time_s",
                       "wall_time_s", "stopped", "estimator_collapses", "max_yaw_rate_overshoot_deg_s"]


def montecarlo(model: VehicleModel, scenario: Scenario, opts: RunOptions, runs: int = 50, seed: int = 0) -> dict:
    """``supercav montecarlo`` (Section 4.3): LOS path following with D_q1 and
    noise on the yaw-rate measurement, ``runs`` seeds (run i: seed + i).

    The study is a :class:`.store.StudyStore`: one row per run in
    ``rows.jsonl`` (the run's summary with ``run`` and ``seed``), the series of
    the runs ``keep`` asks for, at most ``max_series`` (0: no bound) chosen by
    run id (:class:`.series.SeriesPlan`: run 0 is the first; failed:
    :func:`montecarlo_failed`, the failed runs with the smallest ids, re-run
    for their series once every row is in) in ``series/``, and
    ``montecarlo.csv``, ``summary.json`` (``kept_series``: the ids) and the
    figures (from the kept series). Size: about 0.74 kB a row and 10 MB a
    kept series of the 21 s path, so 10,000 runs with the default 10 series
    are about 110 MB. Runs go through :func:`.batch.run_batch` (``workers`` local
    processes, or Dask with ``scheduler``). Resumable: finished runs are not
    redone; a folder made with other settings is refused. Ctrl-C raises
    :class:`.engine.StudyInterrupted` after the workers are stopped; finished runs stay.

    ``opts`` (:class:`.options.RunOptions`): the folder ``out``, ``fresh``, ``workers``,
    ``scheduler``, ``build_dir``, ``progress``, the series policy ``keep`` (default
    first,failed) and ``max_series``, ``figures``.
    """
    check_duration(scenario, model.params)
    progress, scheduler, keep = opts.progress, opts.scheduler, opts.keep_or("first,failed")
    plan = SeriesPlan(keep, opts.max_series)  # a bad policy or bound is refused before any work
    scenario = scenario.with_(seed=seed)  # the base seed is part of the study; run i uses seed + i
    man = _manifest("montecarlo", model, scenario, layout=STORE_LAYOUT)
    chunk = min(1000, scenario.n_steps)
    store = StudyStore.open(opts.folder("montecarlo"), man, fresh=opts.fresh, valid_id=_run_index, progress=progress)
    out = store.folder  # (a folder of another study, or locked by another process, is refused before any work)
    try:
        # compile once here so that the workers only load the library
        _say(progress, "montecarlo: building the closed loop")
        cl = ClosedLoop(model, scenario)
        fr = FastRunner(cl, chunk=chunk, compiled=True, build_dir=opts.build_dir, progress=progress)
        done = store.done_ids()
        todo = [(i, (i, seed + i, plan.phase1(i))) for i in range(runs) if i not in done]
        n_workers = max(1, opts.workers or (os.cpu_count() or 1))

        def line(n, i, row, elapsed):
            return (f"[{n}/{runs}] run {i:3d}: max cross-track {row['max_cross_track_m']:.3f} m, "
                    f"RMSE {row['rmse_cross_track_m']:.3f} m ({elapsed:.1f} s)")

        def make_worker():
            return MonteCarloWorker(model, scenario, chunk, build_dir=opts.build_dir, keep=keep,
                                    library=LibraryBlob(fr.library) if scheduler else None,
                                    prebuilt=None if scheduler else (model, cl, fr))

        walls = run_into_store(store, "montecarlo", runs, todo, make_worker, line, opts.with_(workers=n_workers),
                               SeriesAgain(plan, montecarlo_failed, lambda i: (i, seed + i, SERIES_YES)))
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
        if opts.figures and 0 in kept:
            _figures(store, cl, ordered, kept, progress)
    finally:
        store.close()
    return summary


def _figures(store: StudyStore, cl: ClosedLoop, ordered: list[dict], kept: list[int], progress) -> None:
    """The Monte Carlo's figures from its kept series (run 0 in full, the others' tracks)."""
    # deferred: matplotlib only when figures are drawn
    from ..plotting.sim import plot_montecarlo

    out = store.folder
    _say(progress, f"montecarlo: figures into {out}")
    path_xz = cl.path.sample(1.0)
    first = rf.result_from_arrays(store.series(0), path_xz=path_xz)
    others = []
    for i in kept[1:]:
        d = store.series(i)
        others.append((d["x"][:, STATE.index("x_E")], d["x"][:, STATE.index("z_E")]))
    figures_into(out, lambda d: plot_montecarlo(first, ordered, d, others=others))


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
