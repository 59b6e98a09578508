"""``supercav robustness``: a Monte Carlo over parameter uncertainty and seeds.

What a study is:

* an uncertainty file (``models/uncertainty/*.toml``, :func:`load_uncertainty`):
  one distribution per free parameter (:data:`~supercav_casadi.free_params.FREE_PARAMETERS`)
  with its bounds and where the range comes from, and the pass/fail criteria;
* ``runs`` samples of it (:func:`sample`: a seeded Latin hypercube or plain
  random), run ``i`` with the noise seed ``seed + i``;
* one maneuver (the Section 4.3 path, a circle at a yaw rate, the disturbed circle);
* model mismatch by default: the plant flies the sampled vehicle, the controller
  and the allocation use the nominal (design) vehicle except for the deflection
  limits (known hardware) (:meth:`ClosedLoop.controller_p_free`); with
  ``known=True`` the controller knows the vehicle.

One compiled closed loop (free parameters = the file's; the plant's and the
controller's values are separate run-time inputs) serves every run; a worker builds it once and runs many samples
(:class:`RobustnessWorker`, :meth:`RobustnessWorker.one`).

The study folder is a compact study store (:mod:`.store`, as the Monte Carlo's):
``manifest.json`` (configuration and hash: the uncertainty file by content and
its distributions, runs, seed, sampler, maneuver, criteria, mismatch),
``rows.jsonl`` (one flat row per finished run, :func:`store_row`, appended and
fsynced as each run finishes: a killed study loses only the runs in flight; a
resume drops a torn last line and never doubles a run), ``series/`` (the full
time series of the runs ``keep`` asks for within ``max_series``, default the first
and the 9 failed runs with the smallest ids: :class:`.series.SeriesPlan`),
``summary.json`` (:func:`report`; ``supercav report DIR`` recomputes it from the
rows, :func:`stored_report`), ``report.md`` (the verdict under the file's and the strict
criteria, :func:`.criteria.report_markdown`) and the figures (:mod:`supercav_casadi.plotting.robustness`).
The runs go through :func:`.batch.run_batch` (:class:`RobustnessMaker`): local
processes, a Dask LocalCluster (``local:N``) or a Dask cluster.

The criteria, their reasons and the verdict under the study's and the strict
criteria are in :mod:`.criteria`; the statistics (without scipy) in :mod:`.stats`.
"""

from __future__ import annotations

import dataclasses
import math
import os
import time
from dataclasses import dataclass
from typing import Callable

from ..simulation.closed_loop import ClosedLoop
from ..simulation.maneuvers import load_maneuvers, maneuver_names
from ..simulation.runner import FastRunner, simulate
from ..simulation.scenario import check_duration
from . import presets
from . import runfolder as rf
from .batch import LibraryBlob, scheduler_label
from .criteria import Criteria, evaluate, report_markdown
from .engine import STORE_LAYOUT, SeriesAgain, _say, run_into_store, study_config
from .robustness_report import METRICS, _stored, no_effect, report, store_row
from .sampling import sample
from .options import RunOptions
from .series import SERIES_YES, SeriesPlan
from .store import StudyStore
from .uncertainty import Uncertainty, load_uncertainty
from .worker import StudyWorker

__all__ = ["MANEUVERS", "robustness_failed", "RobustnessWorker", "RobustnessRuns", "RobustnessMaker", "RobustnessStudy",
           "robustness", "robustness_scenario", "check_fuel"]

Progress = Callable[[str], None] | None

#: The package catalogue's maneuver names (``models/maneuvers.toml``, read at import: TOML only).
MANEUVERS = maneuver_names()
#: Counts among the metrics, stored as integers; a summary key copied into the row when present.
_COUNTS = ("allocation_failures", "saturated_steps", "saturation_episodes")
_OPTIONAL_METRICS = ("estimator_collapses",)


def robustness_failed(row: dict) -> bool:
    """A run the ``failed`` series policy keeps: it did not pass, and it ran (a refused sample,
    ``error``, has no series)."""
    return not row["passed"] and not row["error"]


# ====================================================================== one run
class RobustnessWorker:
    """The closed loop and compiled runner of a study made once (free parameters = ``unc.names``),
    many runs (:meth:`one`) judged by ``unc.criteria``; ``known``: the
    controller knows the sampled vehicle; ``rti_iter``: the allocation's mode (0 converged, the
    study's; n >= 1 real-time iteration, n SQP iterations a step: the trajectory metrics within
    :data:`.rti_rows.RTI_ROW_TOLERANCE` of converged, the allocation counts and the verdict not
    comparable, :mod:`.rti_rows`)."""

    def __init__(self, model, scenario, unc: Uncertainty, known: bool, build_dir=None, chunk: int = 1000,
                 progress=None, rti_iter: int = 0):
        self.model, self.scenario, self.unc, self.known = model, scenario, unc, known
        self.cl = ClosedLoop(model, scenario, free=unc.names, rti_iter=rti_iter)
        self.runner = FastRunner(self.cl, chunk=min(chunk, scenario.n_steps), compiled=True, build_dir=build_dir,
                                 progress=progress)

    def one(self, i, seed, values) -> dict:
        """One run of the study: the row it writes.

        ``values``: the sample (file units, ``unc.names`` order); ``seed``: the noise
        seed. Pure: the row depends on its inputs only (but ``wall_time_s``).
        """
        return self.one_with_result(i, seed, values)[0]

    def one_with_result(self, i, seed, values):
        """:meth:`one` and the run's :class:`SimResult` (None when the run raised)."""
        cl, unc = self.cl, self.unc
        values = [float(v) for v in values]
        sc = self.scenario.with_(seed=int(seed))
        row = {"run": int(i), "seed": int(seed), "params": dict(zip(unc.names, values))}
        t0 = time.perf_counter()
        try:
            th = cl.p_free_for(unc.p_free(values), sc)
            res = simulate(self.model, sc, p_free=th, p_free_ctrl=cl.controller_p_free(th, known=self.known),
                           closed_loop=cl, runner=self.runner)
        except (ValueError, RuntimeError) as exc:  # one bad sample never ends the study
            row.update({m: None for m in METRICS})  # JSON null: no number
            row.update(stopped="", error=str(exc).splitlines()[0][:300], passed=False,
                       reasons=["error"], wall_time_s=time.perf_counter() - t0)
            return row, None
        s = res.summary
        row.update({m: (float(s[m]) if s.get(m) is not None else math.nan) for m in METRICS})
        row.update({m: int(s[m]) for m in _COUNTS})
        row.update({m: s[m] for m in _OPTIONAL_METRICS if s.get(m) is not None})
        row["sim_time_s"] = float(s["sim_time_s"])
        row["stopped"] = s["stopped"]
        row["error"] = ""
        ok, why = evaluate(row, unc.criteria)  # the row carries what any criteria need (criteria.ROW_KEYS)
        row.update(passed=ok, reasons=why, wall_time_s=time.perf_counter() - t0)
        return row, res


class RobustnessRuns:
    """The robustness study's part of the :class:`.worker.StudyWorker`: a
    :class:`RobustnessWorker` a process; a task ``(run, seed, sample)``, failed = did not pass;
    the stored row is :func:`.robustness_report.store_row`'s."""

    arity = 3

    def __init__(self, scenario, unc, known):
        self.scenario, self.unc, self.known = scenario, unc, known

    def build(self, model, build_dir):
        return RobustnessWorker(model, self.scenario, self.unc, self.known, build_dir)

    def run(self, w, task):
        row, res = w.one_with_result(*task)
        return store_row(row), res, not row["passed"]


def RobustnessMaker(model, scenario, unc, known, build_dir=None, library=None, keep="first,failed",
                    prebuilt=None) -> StudyWorker:
    """``make_worker`` of a robustness study (:func:`.batch.run_batch`): the :class:`.worker.StudyWorker`
    of :class:`RobustnessRuns`. A task is ``(run, seed, sample)`` or ``(run, seed, sample, series)``;
    ``prebuilt``: the parent's :class:`RobustnessWorker`, which a forked worker inherits; a refused
    sample (``error``) has no series."""
    return StudyWorker(model, RobustnessRuns(scenario, unc, known), keep, build_dir, library, prebuilt)


def robustness_scenario(model, base, maneuver: str = "path", yaw_rate_deg: float | None = None,
                        duration: float | None = None, controller: str | None = None, catalogue=None):
    """The scenario of a catalogue maneuver (:mod:`supercav_casadi.simulation.maneuvers`; ``catalogue``:
    a :class:`~supercav_casadi.simulation.maneuvers.Catalogue`, default the package's
    ``models/maneuvers.toml``): ``path`` (Section 4.3: LOS, D_q1, 0.25 deg/s noise), ``circle``
    (a steady turn, 30 deg/s, 20 s) or ``disturbed-circle`` (Section 4.2's disturbance, 30 s at
    :func:`~supercav_casadi.allocation.trim.default_disturbed_yaw_rate`) or any other entry;
    ``yaw_rate_deg``, ``duration``, ``controller``: overrides of the entry's (the controller
    default :data:`~.presets.PATH_CONTROLLER` when the entry names none)."""
    entry = (catalogue or load_maneuvers())[maneuver]
    if entry.kind == "path" and yaw_rate_deg is not None:
        raise ValueError(f"--yaw-rate applies to the circle maneuvers, not to {maneuver!r}")
    base = base.with_(controller=controller or entry.controller or presets.PATH_CONTROLLER)
    return entry.scenario(model, base, None if yaw_rate_deg is None else math.radians(yaw_rate_deg), duration,
                          base.controller)



def check_fuel(scenario, params, unc: Uncertainty, what: str = "duration") -> None:
    """Refuse a duration that outlasts the fuel of the lightest vehicle the study samples.

    :func:`~supercav_casadi.simulation.scenario.check_duration` checks the
    nominal mass; a sampled m0 below it empties earlier (m0 + mdot t = 0 at
    t = m0/|mdot|), and such a run would stop and be counted a validity
    failure. Every distribution's support is [low, high], so the lightest
    vehicle is m0 = low.
    """
    if "m0" not in unc.names or not params.mdot < 0.0:
        return
    low = next(d for d in unc.parameters if d.name == "m0").low
    t_empty = low / -params.mdot
    if scenario.duration >= t_empty:
        raise ValueError(f"{what} {scenario.duration:g} s outlasts the fuel of the lightest sampled vehicle: "
                         f"m0 = {low:g} kg (the uncertainty's low bound) empties at t = m0/|mdot| = "
                         f"{t_empty:.1f} s (the nominal {params.m0:g} kg at {params.m0 / -params.mdot:.1f} s)")



@dataclass(frozen=True)
class RobustnessStudy:
    """What a robustness study computes (how it runs is a :class:`.options.RunOptions`).

    Attributes
    ----------
    unc : Uncertainty or None, the distributions and criteria (:func:`.uncertainty.load_uncertainty`);
        None: the package's ``models/uncertainty/yang2023.toml``
    runs : int, the number of samples (run ``i``: sample ``i``, noise seed ``seed + i``)
    seed : int, the seed of the samples and the base noise seed
    sampler : str, ``lhs`` (a Latin hypercube) or ``random`` (:func:`.sampling.sample`)
    known : bool, the controller knows the sampled vehicle (else model mismatch: it flies the nominal one)
    criteria : Criteria or None, the pass/fail criteria; None: the uncertainty file's
    maneuver : str, the maneuver's name for the manifest and summary (a catalogue entry, :data:`MANEUVERS`;
        its scenario is :func:`robustness_scenario`'s)
    """

    unc: Uncertainty | None = None
    runs: int = 100
    seed: int = 0
    sampler: str = "lhs"
    known: bool = False
    criteria: Criteria | None = None
    maneuver: str = "path"


def robustness(model, scenario, opts: RunOptions, study: RobustnessStudy | None = None) -> dict:
    """Run a robustness study into ``opts.out`` and return its :func:`.robustness_report.report`
    (also ``summary.json``).

    ``scenario``: the maneuver's (:func:`robustness_scenario`); ``study``: what it computes
    (default :class:`RobustnessStudy`: 100 runs of the package's uncertainty file on the path).
    The folder is a :class:`.store.StudyStore` (a row per run, :func:`.robustness_report.store_row`;
    the series ``opts.keep`` asks for (default first,failed), at most ``opts.max_series``
    (default :data:`.series.MAX_SERIES` = 10; 0: no bound) chosen by run id:
    :class:`.series.SeriesPlan`, failed = did not pass, the failed runs with the
    smallest ids, re-run for their series once every row is in). Size: about
    0.8 kB a row and 10 MB a kept series of the 21 s path: 10,000 runs with the
    default 10 series are about 110 MB (60 % of them fail: unbounded, 60 GB).
    The runs go through :func:`.batch.run_batch` (``opts.workers`` local processes,
    or Dask with ``opts.scheduler``). Resumable: finished runs are not redone; a
    folder made with other settings is refused (the manifest names what
    differs) unless ``opts.fresh``. Ctrl-C raises :class:`.engine.StudyInterrupted`.
    """
    st = study or RobustnessStudy()
    unc = st.unc or load_uncertainty()
    criteria = st.criteria or unc.criteria
    unc = dataclasses.replace(unc, criteria=criteria)  # the criteria the runs are judged by
    runs, seed, keep, progress = st.runs, st.seed, opts.keep_or("first,failed"), opts.progress
    check_duration(scenario, model.params)
    check_fuel(scenario, model.params, unc)  # the lightest sampled vehicle empties first
    plan = SeriesPlan(keep, opts.max_series)  # a bad policy or bound is refused before any work
    samples = sample(unc, runs, seed, st.sampler)
    inert = no_effect(unc.names, scenario)
    for name, why in inert.items():
        _say(progress, f"robustness: {name} has no effect in this maneuver ({why}): sampled, not ranked as a driver")
    store = StudyStore.open(opts.folder("robustness"), _manifest(model, scenario, st, unc, criteria),
                            fresh=opts.fresh, valid_id=range(runs).__contains__, progress=progress)
    out = store.folder
    try:
        def task(i, mode):
            return (i, seed + i, [float(v) for v in samples[i]], mode)

        todo = [(i, task(i, plan.phase1(i))) for i in range(runs) if i not in store.done_ids()]
        workers = max(1, opts.workers or (os.cpu_count() or 1))

        def line(n, i, row, elapsed):
            if n == runs or n % max(1, runs // 50) == 0 or runs <= 50:
                return f"[{n}/{runs}] run {i}: {'pass' if row['passed'] else 'FAIL'} ({elapsed:.1f} s)"
            return None

        def make_worker():
            _say(progress, "robustness: building the closed loop")
            parent = RobustnessWorker(model, scenario, unc, st.known, opts.build_dir, progress=progress)
            return RobustnessMaker(model, scenario, unc, st.known, build_dir=opts.build_dir, keep=keep,
                                   library=LibraryBlob(parent.runner.library) if opts.scheduler else None,
                                   prebuilt=None if opts.scheduler else parent)

        walls = run_into_store(store, "robustness", runs, todo, make_worker, line, opts.with_(workers=workers),
                               SeriesAgain(plan, robustness_failed, lambda i: task(i, SERIES_YES)))
        ordered = _stored(store, runs)
        kept = sorted(i for i in store.series_ids() if isinstance(i, int) and i < runs)
    finally:
        store.close()
    summ = report(ordered, unc, criteria, inert)
    summ.update(runs_requested=runs, complete=len(ordered) == runs, seed=seed, sampler=st.sampler,
                maneuver=st.maneuver, controller_knows_vehicle=bool(st.known), uncertainty=unc.source,
                workers=workers, scheduler=scheduler_label(opts.scheduler), kept_series=kept, keep_series=keep,
                max_series=opts.max_series, **walls)  # wall_time_s (every call), ..._this_call: engine.WallClock
    rf.write_json(out / "summary.json", summ)
    rf.atomic_write_text(out / "report.md", report_markdown(summ))
    if opts.figures and ordered:
        # deferred: matplotlib only when figures are drawn
        from ..plotting.robustness import plot_robustness

        _say(progress, f"robustness: figures into {out}")
        rf.figures_into(out, lambda d: plot_robustness(ordered, summ, d))
    return summ


def _manifest(model, scenario, st: RobustnessStudy, unc: Uncertainty, criteria: Criteria) -> dict:
    """The study's manifest: its configuration (the uncertainty file by content and its
    distributions, runs, seed, sampler, maneuver, criteria, mismatch) and the files it read."""
    cfg = study_config(model, scenario.with_(seed=st.seed), maneuver=st.maneuver, runs=st.runs, sampler=st.sampler,
                       controller_knows_vehicle=bool(st.known), criteria=rf.jsonable(criteria),
                       uncertainty={"file_sha256": unc.digest, "parameters": list(unc.names),
                                    "distributions": rf.jsonable(list(unc.parameters))},
                       layout=STORE_LAYOUT)
    man = rf.manifest("robustness", cfg)
    man["files"] = {"model": str(model.params.source), "uncertainty": unc.source,
                    "path": str(scenario.path_file) if scenario.path_file else None}
    return man
