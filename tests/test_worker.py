"""The one worker of the batch studies (``studies.worker.StudyWorker``), with a study part that
runs nothing: the series policy of a task with and without its series mode, the parent's build
inherited but never pickled, a Dask library installed before the build. No simulation runs."""

from __future__ import annotations

import pickle
from types import SimpleNamespace

import numpy as np
import pytest

from supercav_casadi.model import VehicleModel
from supercav_casadi.studies import worker as worker_mod
from supercav_casadi.studies.series import SERIES_IF_FAILED, SERIES_NO, SERIES_YES
from supercav_casadi.studies.worker import StudyWorker


class _Runs:
    """Run i fails when i is odd; its 'result' is a marker the test's run_arrays turns into a series."""

    arity = 2

    def __init__(self):
        self.builds = []

    def build(self, model, build_dir):
        self.builds.append(build_dir)
        return ("built", build_dir)

    def run(self, built, task):
        i, x = task
        return {"run": i, "x": x, "built": built[1]}, ("result", i), i % 2 == 1


@pytest.fixture(scope="module")
def model():
    return VehicleModel.from_file()


@pytest.fixture(autouse=True)
def _arrays(monkeypatch):
    monkeypatch.setattr(worker_mod, "run_arrays", lambda res: {"i": np.array([res[1]])})


@pytest.mark.parametrize("mode, odd_kept, even_kept", [(SERIES_YES, True, True), (SERIES_NO, False, False),
                                                       (SERIES_IF_FAILED, True, False)])
def test_a_task_with_its_series_mode_keeps_what_it_asks(model, mode, odd_kept, even_kept):
    one = StudyWorker(model, _Runs(), keep="none")()
    for i, kept in ((3, odd_kept), (4, even_kept)):
        row, series = one((i, 0.5, mode))
        assert row == {"run": i, "x": 0.5, "built": None} and (series is not None) == kept


@pytest.mark.parametrize("keep, kept", [("none", []), ("first", [0]), ("failed", [1, 3]),
                                        ("first,failed", [0, 1, 3]), ("all", [0, 1, 2, 3])])
def test_a_task_without_its_mode_follows_the_unbounded_policy(model, keep, kept):
    one = StudyWorker(model, _Runs(), keep=keep)()
    got = [i for i in range(4) if one((i, 0.0))[1] is not None]
    assert got == kept


def test_a_refused_run_has_no_series(model):
    class Refused(_Runs):
        def run(self, built, task):
            return {"run": task[0], "error": "refused sample"}, None, False

    assert StudyWorker(model, Refused(), keep="all")()((0, 0.0, SERIES_YES))[1] is None


def test_the_parents_build_is_inherited_never_pickled_and_a_library_is_installed_first(model, tmp_path):
    runs = _Runs()
    parent = ("built", "parent's")
    w = StudyWorker(model, runs, build_dir="cache", prebuilt=parent)
    assert w()((0, 1.0))[0]["built"] == "parent's" and runs.builds == []  # a forked worker: no rebuild
    back = pickle.loads(pickle.dumps(w))
    assert back.prebuilt is None and back.params == model.params
    assert back()((0, 1.0))[0]["built"] == "cache"  # a Dask worker builds its own
    lib = SimpleNamespace(install=lambda: tmp_path / "own" / "lib.so")
    assert StudyWorker(model, _Runs(), build_dir="cache", library=lib)()((0, 1.0))[0]["built"] == tmp_path / "own"
