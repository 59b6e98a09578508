"""The fast path's C step loop (simulation/step_driver.py) against the mapaccum chunk it replaced:
the same generated step, so the same floating-point operations: equal bit for bit.

About 15 s of CPU: the reference mapaccum chunk is compiled here (nothing else uses it)."""

from __future__ import annotations

import math

import casadi as ca
import numpy as np
import pytest

from supercav_casadi.build import compile_function
from supercav_casadi.simulation.closed_loop import LOG, ClosedLoop
from supercav_casadi.simulation.runner import FastRunner
from supercav_casadi.simulation.scenario import load_scenario
from supercav_casadi.simulation.step_driver import compile_driven

CHUNK = 40


@pytest.fixture(scope="module")
def loop(model, build_dir):
    # the 30 deg/s circle from straight flight: the first steps spin up, the allocator works
    cl = ClosedLoop(model, load_scenario(yaw_rate=math.radians(30.0), duration=3 * CHUNK * 1e-3, noise_q=1e-3))
    # chunk 1000, as most tests: that library is compiled once a session; a call runs CHUNK steps of it
    return cl, FastRunner(cl, chunk=1000, build_dir=build_dir)


def _mapaccum_chunk(cl, fr, build_dir):
    """The chunk as it was compiled before: ``cl_step.mapaccum`` and the kept rows of its history."""
    acc = fr.step.mapaccum("acc_ref", CHUNK)
    xc0, U = ca.MX.sym("xc0", cl.layout.size), ca.MX.sym("U", 2, CHUNK)
    Xf, L = acc(xc0, U)
    fn = ca.Function("ref_chunk", [xc0, U], [Xf[:, CHUNK - 1], Xf[[int(i) for i in cl.keep_rows], :], L])
    sources, checks = cl.alloc_sources(build_dir)
    lib = compile_function(fn, build_dir, extra_sources=sources, checks=checks)
    return ca.external("ref_chunk", str(lib))


def test_the_step_loop_is_the_mapaccum_chunk_bit_for_bit(loop, build_dir):
    cl, fr = loop
    ref = _mapaccum_chunk(cl, fr, build_dir)
    rng = np.random.default_rng(3)
    xa = xb = cl.initial_state(yaw_rate=cl.scenario.yaw_rate)
    for k in range(3):  # chunk after chunk: the end state carries over
        U = np.vstack([(k * CHUNK + np.arange(CHUNK)) * cl.scenario.dt, 1e-3 * rng.standard_normal(CHUNK)])
        ea, Xa, La = (np.array(v) for v in ref(xa, U))
        eb, Xb, Lb = fr._direct(xb, np.pad(U, ((0, 0), (0, 1000 - CHUNK))), CHUNK)
        assert Xb.shape == (len(cl.keep_rows), 1000) and Lb.shape == (LOG.size, 1000)
        Xb, Lb = Xb[:, :CHUNK], Lb[:, :CHUNK]
        assert np.array_equal(ea.ravel(), eb) and np.array_equal(Xa, Xb) and np.array_equal(La, Lb)
        xa, xb = ea.ravel(), eb
    # the deflections moved: the comparison covered a working allocator, not a resting one
    assert np.ptp(Xb[cl.kept.rows("applied")], axis=1).max() > 1e-4


def test_a_partial_chunk_is_the_first_m_steps_of_a_full_one(loop):
    cl, fr = loop
    xc = cl.initial_state(yaw_rate=cl.scenario.yaw_rate)
    U = np.vstack([np.arange(1000) * cl.scenario.dt, np.zeros(1000)])
    _, X, L = fr._direct(xc, U, CHUNK)
    e7, X7, L7 = fr._direct(xc, U, 7)
    assert np.array_equal(X7[:, :7], X[:, :7]) and np.array_equal(L7[:, :7], L[:, :7])
    assert np.array_equal(e7[cl.keep_rows], X[:, 6]) and not X7[:, 7:].any()


def test_a_state_of_the_wrong_length_is_refused(loop):
    cl, fr = loop
    with pytest.raises(ValueError, match="xc must have"):
        fr._direct(np.zeros(cl.layout.size - 1), np.zeros((2, 1000)))


def test_the_driver_needs_the_step_function(loop, build_dir):
    with pytest.raises(ValueError, match="cl_step"):
        x = ca.MX.sym("x")
        compile_driven(ca.Function("other", [x], [2 * x]), "x", build_dir)
