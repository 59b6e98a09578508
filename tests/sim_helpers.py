"""Shared by the closed-loop simulation tests (test_loop_blocks.py, test_run_physics.py,
test_backends_agree.py): the compiler mark, units and the checks of a stopped run. Their cached
``run`` fixture is in tests/conftest.py."""

from __future__ import annotations

import math
import re
import shutil

import numpy as np
import pytest

from supercav_casadi.layout import STATE

HAVE_CC = (shutil.which("gcc") or shutil.which("cc")) is not None
needs_cc = pytest.mark.skipif(not HAVE_CC, reason="the compiled fast path needs a C compiler (gcc or cc) on PATH")

DEG = math.pi / 180.0
I = STATE.index
VALIDITY_REASONS = ("NaN/inf", "body rate exceeded", "heave or sway velocity exceeded", "|pitch| exceeded",
                    "transom was immersed deeper")


def stop_time(res):
    m = re.match(r"stopped at t = ([0-9.]+) s: ", res.stopped)
    assert m, res.stopped
    return float(m.group(1))


def assert_clean_prefix(res):
    """Everything kept is finite and consistently sized."""
    n = len(res.log)
    assert res.x.shape == (n + 1, STATE.size)
    assert res.delta.shape == (n + 1, 6)
    assert len(res.t) == n + 1 and len(res.adaptive) == n + 1
    assert np.all(np.isfinite(res.x)) and np.all(np.isfinite(res.delta)) and np.all(np.isfinite(res.log))
