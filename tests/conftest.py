"""Shared fixtures for the test suite."""

import os

import numpy as np
import pytest
from sim_helpers import HAVE_CC

from supercav_casadi.model import VehicleModel
from supercav_casadi.simulation.runner import SimOptions, simulate
from supercav_casadi.simulation.scenario import load_scenario


@pytest.fixture(scope="session")
def model():
    """The default vehicle (models/yang2023.toml), all effects on, built once."""
    return VehicleModel.from_file()


def _session_root(tmp_path_factory):
    """The session's temporary root, shared by every pytest-xdist worker of one run.

    Each xdist worker has its own base temp folder (``.../popen-gwN``); its parent
    is the run's. Compiled code is content-hashed and built into a private folder
    before an atomic rename (:mod:`supercav_casadi.build`), so workers may share one
    cache: each library is compiled once per run, not once per worker.
    """
    base = tmp_path_factory.getbasetemp()
    return base.parent if os.environ.get("PYTEST_XDIST_WORKER") else base


@pytest.fixture(scope="session")
def build_dir(tmp_path_factory):
    """One build folder for every compiled closed loop of the session (compiled once, cached by hash):
    the closed-loop folder of the session's cache (``_private_cache``), so a test passing ``build_dir``
    and a CLI subprocess using the default cache find each other's libraries."""
    d = _session_root(tmp_path_factory) / "supercav_cache" / "closed_loop"
    d.mkdir(mode=0o700, parents=True, exist_ok=True)
    d.parent.chmod(0o700)
    return d


@pytest.fixture(scope="session", autouse=True)
def _private_cache(tmp_path_factory):
    """Compiled code of the session goes to a temporary cache, not the user's (unless SUPERCAV_CACHE is set)."""
    if "SUPERCAV_CACHE" not in os.environ:
        os.environ["SUPERCAV_CACHE"] = str(_session_root(tmp_path_factory) / "supercav_cache")
    yield


@pytest.fixture(scope="module")
def run(model, build_dir):
    """``run(backend="fast", **scenario_overrides)``: simulate once per distinct input, cached.

    Module-scoped: each test file keeps its own cache (test_run_physics.py and test_backends_agree.py,
    whose runs differ, so no run is simulated twice); the compiled code is the session's (``build_dir``)."""
    cache = {}

    def _run(backend="fast", x0=None, **kw):
        key = (backend, None if x0 is None else tuple(np.asarray(x0, float)), tuple(sorted(kw.items())))
        if key not in cache:
            if backend == "fast" and not HAVE_CC:
                pytest.skip("the compiled fast path needs a C compiler (gcc or cc) on PATH")
            cache[key] = simulate(model, load_scenario(**kw), SimOptions(backend=backend, x0=x0, build_dir=build_dir))
        return cache[key]

    return _run
