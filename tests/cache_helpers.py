"""Helpers of the tests of the compiled-code cache (test_verified_load.py: nothing loaded
unchecked; test_cache_folders.py: private folders, compiler arguments, a full disk).

``built_cache`` is one compiled-code cache holding the closed loop and the allocator of ``SIM``,
built once per test session by ``supercav simulate`` in a subprocess (the first pytest-xdist
worker to need it builds it under a lock, the others wait and use it); each test gets its own
copy (``cache``), which it may damage, chmod or fill.
"""

from __future__ import annotations

import fcntl
import os
import shutil
import subprocess
import sys

import casadi as ca
import numpy as np
import pytest

SIM = ["simulate", "circle", "--yaw-rate", "20", "--duration", "0.5", "--no-figures"]


def sample_fn(k: float) -> ca.Function:
    """A small function to compile: y = k sin(x) + x^2 of a 3-vector."""
    x = ca.SX.sym("x", 3)
    return ca.Function("sc_test_fn", [x], [k * ca.sin(x) + x**2], ["x"], ["y"])


def check_sample(f, k):
    """The loaded ``f`` computes ``sample_fn(k)``'s values (its own numbers, not another library's)."""
    x = np.array([0.1, -0.4, 2.0])
    np.testing.assert_allclose(np.array(f(x)).ravel(), k * np.sin(x) + x**2, rtol=1e-14)


def run_cli(args, cache, compiler=True, extra_env=None):
    """``python -m supercav_casadi ARGS`` with ``SUPERCAV_CACHE=cache`` (no C compiler on PATH
    unless ``compiler``: a refused library cannot be rebuilt)."""
    env = dict(os.environ, SUPERCAV_CACHE=str(cache), **(extra_env or {}))
    if not compiler:
        env["PATH"] = "/nonexistent"
    return subprocess.run([sys.executable, "-m", "supercav_casadi", *args], env=env, capture_output=True,
                          text=True, timeout=900)


def one_line(r, code, *words):
    """Exit ``code`` with exactly one ``supercav:`` line on stderr, holding every word, no traceback."""
    assert r.returncode == code, (r.returncode, r.stderr)
    lines = [ln for ln in r.stderr.splitlines() if ln.startswith("supercav:")]
    assert len(lines) == 1 and "Traceback" not in r.stderr, r.stderr
    for w in words:
        assert w in lines[0], (w, lines[0])


@pytest.fixture(scope="session")
def built_cache(tmp_path_factory):
    """One compiled-code cache with the closed loop of ``SIM`` (compiled once for the session)."""
    base = tmp_path_factory.getbasetemp()
    root = base.parent if os.environ.get("PYTEST_XDIST_WORKER") else base  # the run's, shared by its workers
    done = root / "verified_load_cache"
    with open(root / "verified_load_cache.lock", "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)  # one worker builds; the others wait for its folder
        if not done.is_dir():
            d = tmp_path_factory.mktemp("built")
            r = run_cli(SIM + ["--out", str(d / "run")], d / "cache")
            assert r.returncode == 0, r.stderr
            os.replace(d / "cache", done)
    return done


@pytest.fixture
def cache(built_cache, tmp_path):
    """This test's copy of ``built_cache``."""
    c = tmp_path / "cache"
    shutil.copytree(built_cache, c, symlinks=True)
    return c
