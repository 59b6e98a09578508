"""Shared fixtures for the test suite."""

import os

import pytest

from supercav_casadi.model import VehicleModel


@pytest.fixture(scope="session")
def model():
    """The default vehicle (models/yang2023.toml), all effects on, built once."""
    return VehicleModel.from_file()


@pytest.fixture(scope="session")
def build_dir(tmp_path_factory):
    """One build folder for every compiled closed loop of the session (compiled once, cached by hash)."""
    d = tmp_path_factory.getbasetemp() / "closed_loop_build"
    d.mkdir(exist_ok=True)
    return d


@pytest.fixture(scope="session", autouse=True)
def _private_cache(tmp_path_factory):
    """Compiled code of the session goes to a temporary cache, not the user's (unless SUPERCAV_CACHE is set)."""
    if "SUPERCAV_CACHE" not in os.environ:
        os.environ["SUPERCAV_CACHE"] = str(tmp_path_factory.getbasetemp() / "supercav_cache")
    yield
