"""The one worker of the batch studies: :class:`StudyWorker`, the ``make_worker`` that
:func:`.batch.run_batch` (through :func:`.engine.run_into_store`) hands to every process.

What differs between the studies is their part of it, a small picklable object (``runs``):

* ``runs.build(model, build_dir)``: what one process builds once (a closed loop and its
  compiled runner; for the sweep, whose every case is its own loop, the model alone);
* ``runs.run(built, task)`` -> ``(row, SimResult or None, failed)``: one run, the row the
  study stores, the run's result (None: it has no series, a refused sample) and whether it
  failed for the ``failed`` series policy (the study's registry predicate).

The rest is the same for every study and lives here: the vehicle travels as its parameters
and effect switches (rebuilt on the worker, 10 ms), the compiled loop as a
:class:`.batch.LibraryBlob` when the worker is not this machine's fork (Dask), a forked
worker inherits the parent's build (``prebuilt``, never pickled), and the series policy: a
task ``(run id, *inputs, series)`` carries what the study asks of the run's series
(:data:`.series.SERIES_YES`, ``SERIES_NO``, ``SERIES_IF_FAILED``); without it (a task of
``runs.arity`` items) the unbounded policy ``keep`` (:func:`.series.keep_series`, run 0
the first). A series the client will not keep is never sent.
"""

from __future__ import annotations

from ..model import VehicleModel
from .runfolder import run_arrays
from .series import keep_series, wants_series

__all__ = ["StudyWorker"]


class StudyWorker:
    """``make_worker`` of a batch study: picklable, builds the study's ``runs`` once a process.

    Parameters
    ----------
    model : VehicleModel, the nominal vehicle (sent as its parameters and effect switches)
    runs : the study's part (module docstring): ``build``, ``run``, ``arity``
    keep : str, the unbounded series policy of a task without its series mode
    build_dir : str or Path or None, where a worker finds (or compiles) its library
    library : LibraryBlob or None, the compiled loop, installed into a Dask worker's own cache
    prebuilt : the parent's ``runs.build(...)``, inherited by a forked worker (never pickled)
    """

    def __init__(self, model, runs, keep: str = "first,failed", build_dir=None, library=None, prebuilt=None):
        self.params, self.effects = model.params, model.effects
        self.runs, self.keep, self.build_dir, self.library, self.prebuilt = runs, keep, build_dir, library, prebuilt

    def __getstate__(self):
        return self.__dict__ | {"prebuilt": None}

    def __call__(self):
        built = self.prebuilt
        if built is None:
            build_dir = self.build_dir
            if self.library is not None:
                build_dir = self.library.install().parent  # into this worker's own cache: no compiler needed
            built = self.runs.build(VehicleModel.build(self.params, self.effects), build_dir)
        arity = self.runs.arity

        def one(task):
            row, res, failed = self.runs.run(built, task[:arity])
            if len(task) > arity:
                keep = wants_series(task[arity], failed)
            else:
                keep = keep_series(self.keep, first=(task[0] == 0), failed=failed)
            return row, (run_arrays(res) if keep and res is not None else None)
        return one
