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

Every file is written under a temporary name and renamed into place. A long
study never loses finished work: every run is written as soon as it
finishes; the Monte Carlo keeps one JSON per run and resumes from them (a run
whose files are damaged is redone). Studies never print: they report
progress through a ``progress(message)`` callback.
"""

from __future__ import annotations

import ctypes
import math
import os
import signal
import time
from pathlib import Path
from typing import Callable

import numpy as np

from ..allocation.trim import max_yaw_rate
from ..layout import STATE
from ..model import VehicleModel
from ..simulation.closed_loop import ClosedLoop
from ..simulation.runner import FastRunner, SimResult, simulate
from ..simulation.scenario import Scenario, check_duration
from . import runfolder as rf
from .paper import PAPER
from .presets import SWEEP_PID_RATES_DEG, SWEEP_YAW_RATES_DEG, disturbed_disturbance
from .runfolder import figures_into, run_arrays, write_run

__all__ = [
    "write_run",
    "run_arrays",
    "circle",
    "disturbed_circle",
    "sweep",
    "montecarlo",
    "default_disturbed_yaw_rate",
    "study_config",
    "model_config",
    "StudyInterrupted",
    "PAPER",
]

Progress = Callable[[str], None] | None
RUN_ARRAYS = ("t", "x", "delta", "adaptive", "log")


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


def _start(out, study: str, model: VehicleModel, scenario: Scenario, fresh: bool, **extra) -> Path:
    man = rf.manifest(study, study_config(model, scenario, **extra))
    man["files"] = {"model": str(model.params.source), "scenario": str(scenario.source),
                    "path": str(scenario.path_file) if scenario.path_file else None}
    return rf.prepare_study_folder(out, man, fresh=fresh)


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


def default_disturbed_yaw_rate(model: VehicleModel) -> float:
    """The 'maximum yaw rate' of Section 4.2 for this vehicle [rad/s]: the largest
    whole number of deg/s at least 1 deg/s below the steady-turn maximum (the
    paper flies at its stable maximum of 40 deg/s, its limit being 42)."""
    res = max_yaw_rate(model, check=False)
    return math.radians(math.floor(math.degrees(res.yaw_rate)) - 1.0)


def disturbed_circle(model: VehicleModel, scenario: Scenario, out, path: str = "fast", figures: bool = True,
                     build_dir=None, progress: Progress = None, fresh: bool = False) -> dict:
    """``supercav simulate disturbed-circle`` (Section 4.2): RBFNN-SMC against
    plain SMC with D_q = D_w = 6 sin(0.3 t)."""
    check_duration(scenario, model.params)
    out = _start(out, "disturbed-circle", model, scenario, fresh, controller="rbfnn and smc", path_kind=path)
    results = {}
    for ctrl in ("rbfnn", "smc"):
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


def sweep(model: VehicleModel, scenario: Scenario, out, yaw_rates_deg=SWEEP_YAW_RATES_DEG,
          pid_rates_deg=SWEEP_PID_RATES_DEG, path: str = "fast", figures: bool = True, build_dir=None,
          progress: Progress = None, fresh: bool = False) -> dict:
    """``supercav sweep`` (Section 4.1): steady turns without disturbance at
    several yaw rates (up to and beyond the limit), and the PID baseline."""
    check_duration(scenario, model.params)
    out = _start(out, "sweep", model, scenario.with_(disturbance="none"), fresh, yaw_rates_deg=list(yaw_rates_deg),
                 pid_rates_deg=list(pid_rates_deg), path_kind=path)
    results, pid = {}, {}
    rows = []
    for ctrl, rates, store in ((scenario.controller, yaw_rates_deg, results), ("pid", pid_rates_deg, pid)):
        for y in rates:
            sc = scenario.with_(controller=ctrl, yaw_rate=math.radians(y), disturbance="none")
            label = f"{y:g} deg/s"
            try:
                res = _run(model, sc, path, build_dir, progress, f"sweep {ctrl} {label}")
            except (RuntimeError, ValueError) as exc:  # one failed case never ends the sweep
                rows.append({"controller": ctrl, "yaw_rate_deg_s": y, "error": str(exc)})
                continue
            _say(progress, f"sweep {ctrl} {label}: writing {out / f'{ctrl}_{y:g}'}")
            write_run(out / f"{ctrl}_{y:g}", model, sc, res, figures=False)
            store[label] = res
            rows.append({"controller": ctrl, "yaw_rate_deg_s": y} | res.summary)
            rf.write_json(out / "sweep.json", rows)
    rf.write_csv(out / "sweep.csv", SWEEP_CSV_KEYS, rows)
    if figures and results:
        from ..plotting.sim import plot_sweep

        _say(progress, f"sweep: figures into {out}")
        figures_into(out, lambda d: plot_sweep(results, d, pid_results=pid or None))
    return {"results": results, "pid": pid, "rows": rows}


# ---------------------------------------------------------------- Monte Carlo
def _die_with_parent(parent: int) -> None:
    """Linux: the kernel kills this worker when its parent dies (no orphan, no BrokenPipe traceback)."""
    try:
        libc = ctypes.CDLL(None, use_errno=True)
        libc.prctl(1, signal.SIGKILL)  # PR_SET_PDEATHSIG
    except (OSError, AttributeError):
        pass
    if os.getppid() != parent:  # the parent died before prctl
        os._exit(0)


class _MonteCarloWorker:
    """The state of one pool worker: its closed loop and compiled runner (made once per worker)."""

    current: "_MonteCarloWorker | None" = None

    def __init__(self, model, scenario, build_dir, chunk):
        self.model = model
        self.cl = ClosedLoop(model, scenario)
        self.runner = FastRunner(self.cl, chunk=chunk, compiled=True, build_dir=build_dir)

    @classmethod
    def init(cls, parent, model, scenario, build_dir, chunk):
        signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C is the parent's to handle
        _die_with_parent(parent)
        cls.current = cls(model, scenario, build_dir, chunk)

    @classmethod
    def run(cls, args):
        return cls.current.one(*args)

    def one(self, i, seed, run_dir):
        sc = self.cl.scenario.with_(seed=seed)
        # the closed loop does not depend on the seed (noise is an input): reuse it
        res = simulate(self.model, sc, path="fast", closed_loop=self.cl, runner=self.runner)
        row = {"run": i, "seed": seed} | res.summary
        rf.write_npz(Path(run_dir) / f"run_{i:03d}.npz", **run_arrays(res))
        rf.write_json(Path(run_dir) / f"run_{i:03d}.json", row)  # last: marks the run done
        return row


def _remove_partial(run_dir: Path) -> None:
    for f in run_dir.glob(".run_*.tmp"):
        f.unlink(missing_ok=True)


def _done_run(run_dir: Path, i: int, seed: int):
    """The row of a finished run, or None when it must be (re)done: missing, damaged or another seed."""
    row = rf.read_json(run_dir / f"run_{i:03d}.json")
    if not isinstance(row, dict) or row.get("run") != i or row.get("seed") != seed:
        return None
    if not rf.npz_ok(run_dir / f"run_{i:03d}.npz", RUN_ARRAYS):
        return None
    return row


MONTECARLO_CSV_KEYS = ["run", "seed", "max_cross_track_m", "rmse_cross_track_m", "max_abs_roll_rate_deg_s",
                       "planing_time_fraction", "allocation_failures", "max_allocation_residual", "sim_time_s",
                       "wall_time_s", "stopped"]


def montecarlo(model: VehicleModel, scenario: Scenario, out, runs: int = 50, workers: int | None = None,
               seed: int = 0, figures: bool = True, build_dir=None, progress: Progress = None,
               fresh: bool = False) -> dict:
    """``supercav montecarlo`` (Section 4.3): LOS path following with D_q1 and
    noise on the yaw-rate measurement, ``runs`` seeds, in parallel workers.

    Resumable: runs whose ``runs/run_NNN.json`` and ``.npz`` are whole are not
    redone; a folder made with other settings is refused (see
    :func:`.runfolder.prepare_study_folder`). Ctrl-C raises
    :class:`StudyInterrupted` after the pool is stopped; finished runs stay.
    """
    import multiprocessing as mp

    check_duration(scenario, model.params)
    scenario = scenario.with_(seed=seed)  # the base seed is part of the study; run i uses seed + i
    out = _start(out, "montecarlo", model, scenario, fresh)
    run_dir = out / "runs"
    run_dir.mkdir(parents=True, exist_ok=True)
    workers = max(1, workers or (os.cpu_count() or 1))
    chunk = 1000
    # compile once in the parent so the workers only load the library
    _say(progress, "montecarlo: building the closed loop")
    cl = ClosedLoop(model, scenario)
    FastRunner(cl, chunk=min(chunk, scenario.n_steps), compiled=True, build_dir=build_dir, progress=progress)
    _remove_partial(run_dir)  # left by a study killed with -9
    todo, rows = [], {}
    for i in range(runs):
        row = _done_run(run_dir, i, seed + i)
        if row is not None:
            rows[i] = row
        else:
            todo.append((i, seed + i, str(run_dir)))
    if rows:
        _say(progress, f"montecarlo: resuming, {len(rows)} of {runs} runs already done")
    t0 = time.perf_counter()
    if todo:
        ctx = mp.get_context("fork") if hasattr(os, "fork") else mp.get_context()
        init = (os.getpid(), model, scenario, build_dir, min(chunk, scenario.n_steps))
        n_workers = min(workers, len(todo))
        _say(progress, f"montecarlo: {len(todo)} runs on {n_workers} worker(s)")
        pool = None
        try:
            pool = ctx.Pool(n_workers, initializer=_MonteCarloWorker.init, initargs=init)
            for row in pool.imap_unordered(_MonteCarloWorker.run, todo):
                rows[row["run"]] = row
                _say(progress, f"[{len(rows)}/{runs}] run {row['run']:3d}: max cross-track "
                     f"{row['max_cross_track_m']:.3f} m, RMSE {row['rmse_cross_track_m']:.3f} m "
                     f"({time.perf_counter() - t0:.1f} s)")
            pool.close()
        except KeyboardInterrupt:
            if pool is not None:
                pool.terminate()
                pool.join()
            _remove_partial(run_dir)  # a worker stopped while writing leaves its temporary file
            raise StudyInterrupted(f"montecarlo interrupted; {len(rows)} finished runs kept in {run_dir}; "
                                   "run the same command again to resume") from None
        finally:
            if pool is not None:
                pool.join()
    wall = time.perf_counter() - t0
    ordered = [rows[i] for i in sorted(rows)]
    rf.write_csv(out / "montecarlo.csv", MONTECARLO_CSV_KEYS, ordered)
    mx = np.array([r["max_cross_track_m"] for r in ordered]) if ordered else np.zeros(0)
    rm = np.array([r["rmse_cross_track_m"] for r in ordered]) if ordered else np.zeros(0)
    summary = {
        "runs": len(ordered),
        "runs_requested": runs,
        "complete": len(ordered) == runs,
        "stopped_runs": [r["run"] for r in ordered if r.get("stopped")],
        "interrupted": False,
        "workers": workers,
        "mean_max_cross_track_m": float(np.mean(mx)) if len(mx) else float("nan"),
        "std_max_cross_track_m": float(np.std(mx)) if len(mx) else float("nan"),
        "mean_rmse_cross_track_m": float(np.mean(rm)) if len(rm) else float("nan"),
        "std_rmse_cross_track_m": float(np.std(rm)) if len(rm) else float("nan"),
        "path_length_m": cl.path.length,
        "wall_time_s": wall,
        "paper": {"mean_max_cross_track_m": PAPER["montecarlo_mean_max_cross_track_m"],
                  "mean_rmse_cross_track_m": PAPER["montecarlo_mean_rmse_cross_track_m"]},
    }
    rf.write_json(out / "summary.json", summary)
    if figures and 0 in rows:
        from ..plotting.sim import plot_montecarlo

        _say(progress, f"montecarlo: figures into {out}")
        first = _load_run(run_dir / "run_000.npz", cl)
        others = []
        for i in sorted(rows)[1:]:
            d = rf.read_npz(run_dir / f"run_{i:03d}.npz")
            others.append((d["x"][:, STATE.index("x_E")], d["x"][:, STATE.index("z_E")]))
        figures_into(out, lambda d: plot_montecarlo(first, ordered, d, others=others))
    return summary


def _load_run(path: Path, cl: ClosedLoop) -> SimResult:
    return rf.read_run_arrays(path, path_xz=cl.path.sample(1.0))
