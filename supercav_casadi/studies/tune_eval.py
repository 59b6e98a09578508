"""The runs of ``supercav tune``: a design evaluated on samples of the uncertainty, each run a
robustness run (:class:`.robustness.RobustnessWorker`) with the design's values in its
``p_free``, recorded in a study store.

One compiled closed loop serves a whole tuning run: its free parameters are the uncertainty
file's and the design variables (those the file does not sample appended after its own). A
run's plant ``p_free`` is the sample with the design's values put in: a design variable that the
file also samples (a deflection limit) takes the design's value, not the sampled one, in the
plant and in the controller alike (the controller knows its own limits and gains:
:meth:`~supercav_casadi.simulation.closed_loop.ClosedLoop.controller_p_free`). Under model mismatch
(the default) the controller otherwise flies the nominal vehicle.

Common random numbers: a run is ``(run id, noise seed, values)``; every design of a set is run
on the same samples with the same noise seeds (:meth:`DesignRunner.tasks`), so two designs differ
only by the design.
"""

from __future__ import annotations

import dataclasses
import os

from ..free_params import FREE_PARAMETERS
from .batch import LibraryBlob
from .engine import run_into_store
from .robustness import RobustnessMaker, RobustnessWorker
from .robustness_report import unstore_row
from .uncertainty import Distribution, Uncertainty

__all__ = ["DESIGN_SOURCE", "augmented", "DesignRunner"]

#: The ``source`` of a design variable's entry in the loop's uncertainty: never sampled.
DESIGN_SOURCE = "design variable: the candidate's value in every run, never sampled"


def augmented(unc: Uncertainty, space) -> Uncertainty:
    """``unc`` with a (never sampled) entry for every design variable it does not sample, after its own:
    the free parameters of the tuning run's closed loop, in order."""
    extra = tuple(Distribution(n, "uniform", lo, hi, _unit(n), DESIGN_SOURCE)
                  for n, lo, hi in zip(space.names, space.low, space.high) if n not in unc.names)
    return dataclasses.replace(unc, parameters=unc.parameters + extra)


def _unit(name: str) -> str:
    return FREE_PARAMETERS[name].file_unit


class DesignRunner:
    """Runs designs on samples into study stores, with one closed loop built once.

    Parameters
    ----------
    model, scenario : the nominal vehicle and the maneuver's scenario (the starting design's gains)
    unc : Uncertainty, the distributions and criteria (the runs are judged by its criteria)
    space : DesignSpace (:mod:`.tune_space`), the design variables
    known : bool, the controller knows the sampled vehicle (default model mismatch)
    opts : RunOptions, workers, scheduler, build_dir, progress
    """

    def __init__(self, model, scenario, unc: Uncertainty, space, known: bool, opts):
        self.model, self.scenario, self.space, self.known, self.opts = model, scenario, space, known, opts
        self.sampled = unc  # what the samples are drawn from
        self.unc = augmented(unc, space)  # the loop's free parameters
        self._parent = None

    @property
    def parent(self) -> RobustnessWorker:
        """This process's worker (built, and compiled, on first use)."""
        if self._parent is None:
            self.opts.say("tune: building the closed loop (free: " + ", ".join(self.unc.names) + ")")
            self._parent = RobustnessWorker(self.model, self.scenario, self.unc, self.known, self.opts.build_dir,
                                            progress=self.opts.progress)
        return self._parent

    def nominal(self) -> dict[str, float]:
        """The loop's nominal value of every design variable (file units): the scenario's gains and the
        vehicle file's limits."""
        th = self.parent.cl.p_free_for(None, self.scenario)
        names = self.unc.names
        return {n: float(th[names.index(n)]) / self.unc.parameters[names.index(n)].to_si(1.0) for n in self.space.names}

    def values(self, sample_row, design) -> list[float]:
        """A run's values (file units, the loop's order): the sample, the design's values put in."""
        base = dict(zip(self.sampled.names, (float(v) for v in sample_row)))
        base.update({n: float(v) for n, v in zip(self.space.names, design)})
        return [base[n] for n in self.unc.names]

    def tasks(self, first_id: int, samples, seeds, design) -> list[tuple]:
        """The runs of one design: ids ``first_id + i``, sample i with noise seed ``seeds[i]``."""
        return [(first_id + i, int(seeds[i]), self.values(samples[i], design)) for i in range(len(seeds))]

    def run(self, store, name: str, tasks: list[tuple], total: int) -> dict:
        """Run the tasks not yet in ``store`` (all in one batch through the executor) and return
        ``{id: row}`` of every task (:func:`.robustness_report.unstore_row`)."""
        done = store.done_ids()
        todo = [(t[0], t) for t in tasks if t[0] not in done]
        if todo:
            opts = self.opts
            workers = max(1, opts.workers or (os.cpu_count() or 1))
            parent = self.parent

            def make_worker():
                return RobustnessMaker(self.model, self.scenario, self.unc, self.known, build_dir=opts.build_dir,
                                       keep="none", library=LibraryBlob(parent.runner.library) if opts.scheduler
                                       else None, prebuilt=None if opts.scheduler else parent)

            run_into_store(store, name, total, todo, make_worker, _batch_line(name, len(todo)),
                           opts.with_(workers=workers))
        rows = store.rows()
        return {t[0]: unstore_row(rows[t[0]]) for t in tasks}


def _batch_line(name: str, n_todo: int):
    """The progress line of a batch (a generation's runs): every 5 % of its runs and at its end."""
    said = [0]

    def line(n, i, row, elapsed):
        said[0] += 1
        k = said[0]
        if k == n_todo or k % max(1, n_todo // 20) == 0:
            return f"{name}: {k}/{n_todo} runs of this batch ({elapsed:.0f} s)"
        return None

    return line
