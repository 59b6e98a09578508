"""Shared fixtures for the test suite."""

import os

import pytest

from supercav_casadi.model import VehicleModel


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
    """One build folder for every compiled closed loop of the session (compiled once, cached by hash)."""
    d = _session_root(tmp_path_factory) / "closed_loop_build"
    d.mkdir(mode=0o700, exist_ok=True)
    return d


@pytest.fixture(scope="session", autouse=True)
def _private_cache(tmp_path_factory):
    """Compiled code of the session goes to a temporary cache, not the user's (unless SUPERCAV_CACHE is set)."""
    if "SUPERCAV_CACHE" not in os.environ:
        os.environ["SUPERCAV_CACHE"] = str(_session_root(tmp_path_factory) / "supercav_cache")
    yield
