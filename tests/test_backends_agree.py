"""The back-ends of a closed-loop run agree (``supercav_casadi.simulation.runner``).

What is checked, against exact references built here:

* the Ipopt reference path and the compiled fast path (SQP allocator inside) integrate the same
  trajectory; the fast step in CasADi's VM and in generated C are equal to round-off;
* runs are pure functions of the seed;
* a NaN stops a run on every path and keeps what was computed, equal to the clean run's;
* bit-identity: 300 steps of the circle and of the Section 4.3 path (fast and ipopt paths) and 100 of
  PID and SMC equal those of the code before the restructuring (``tests/regression/closed_loop_300.npz``).
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from helpers import regression_script
from sim_helpers import DEG, I, assert_clean_prefix, needs_cc, stop_time

from supercav_casadi.layout import STATE
from supercav_casadi.simulation import runner as runner_mod
from supercav_casadi.simulation.closed_loop import ClosedLoop
from supercav_casadi.simulation.runner import SimOptions, simulate
from supercav_casadi.simulation.scenario import load_scenario


# =================================================================== paths agree
@needs_cc
def test_ipopt_reference_and_compiled_fast_path_agree(run):
    """Same scenario, two allocators (Ipopt from Python; the SQP inside the compiled step).
    Measured: ~1e-9 on the plant state, ~5e-7 rad on the deflections (allocator tolerances)."""
    kw = dict(controller="rbfnn", yaw_rate=20 * DEG, duration=1.0)
    ri, rf = run("ipopt", **kw), run("fast", **kw)
    assert ri.stopped == rf.stopped == ""
    assert ri.x.shape == rf.x.shape
    d = np.abs(ri.x - rf.x)
    assert d[:, STATE.slice("x_E", "z_E")].max() < 1e-6          # m
    assert d[:, STATE.slice("phi", "theta")].max() < 1e-7        # rad
    assert d[:, STATE.slice("u", "w")].max() < 1e-6              # m/s
    assert d[:, STATE.slice("p", "r")].max() < 1e-7              # rad/s
    assert np.abs(ri.delta - rf.delta).max() < 1e-5              # rad
    assert np.abs(ri.adaptive - rf.adaptive).max() < 1e-6
    assert ri.summary["allocation_failures"] == rf.summary["allocation_failures"] == 0
    assert ri.summary["max_cross_track_m"] == pytest.approx(rf.summary["max_cross_track_m"], abs=1e-6)
    # the trajectory is not trivial: it turned through ~20 degrees
    assert np.degrees(rf.x[-1, I("psi")]) == pytest.approx(20.0, abs=2.0)


@needs_cc
def test_fast_vm_and_compiled_fast_path_agree(run):
    """The same chunk function, CasADi's VM vs generated C: equal to round-off."""
    kw = dict(controller="rbfnn", yaw_rate=20 * DEG, duration=1.0)
    rv, rf = run("fast-vm", **kw), run("fast", **kw)
    assert rv.x.shape == rf.x.shape
    np.testing.assert_allclose(rv.x, rf.x, rtol=0, atol=1e-9)
    np.testing.assert_allclose(rv.delta, rf.delta, rtol=0, atol=1e-9)
    np.testing.assert_allclose(rv.log, rf.log, rtol=1e-9, atol=1e-9)


# =================================================================== determinism
@needs_cc
def test_same_seed_same_run_different_seed_different_run(model, build_dir, run):
    """Two separate simulate() calls with noise on and the same seed are bitwise equal;
    another seed, or no noise, gives another run."""
    kw = dict(controller="rbfnn", yaw_rate=20 * DEG, duration=1.0, noise_q=0.25 * DEG)
    a = simulate(model, load_scenario(seed=7, **kw), SimOptions(backend="fast", build_dir=build_dir))
    b = simulate(model, load_scenario(seed=7, **kw), SimOptions(backend="fast", build_dir=build_dir))
    c = run(seed=8, **kw)
    clean = run(controller="rbfnn", yaw_rate=20 * DEG, duration=1.0)
    for name in ("t", "x", "delta", "adaptive", "log"):
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name), err_msg=name)
    assert a.summary["max_cross_track_m"] == b.summary["max_cross_track_m"]
    assert not np.array_equal(a.x, c.x)
    assert np.abs(a.x[:, I("q")] - c.x[:, I("q")]).max() > 1e-9
    assert not np.array_equal(a.x, clean.x)  # the noise does reach the loop
    assert a.summary["seed"] == 7 and c.summary["seed"] == 8


@needs_cc
def test_summary_reports_the_scenario_that_was_run(model, build_dir):
    sc = load_scenario(controller="rbfnn", yaw_rate=20 * DEG, duration=1.0, noise_q=0.25 * DEG, seed=0)
    cl = ClosedLoop(model, sc)
    res = simulate(model, sc.with_(seed=5), SimOptions(backend="fast", build_dir=build_dir), closed_loop=cl)
    assert res.summary["seed"] == 5


# =================================================================== stops on every path
def _nan_noise_at(k):
    orig = runner_mod._noise

    def noise(scenario, n):
        z = np.array(orig(scenario, n), float)
        z[k] = np.nan
        return z

    return noise


NAN_PATHS = [
    pytest.param("fast", marks=needs_cc),
    "ipopt",
    "fast-vm",
]


@pytest.mark.parametrize("backend", NAN_PATHS)
def test_nan_stops_the_run_and_keeps_what_was_computed(run, model, build_dir, monkeypatch, backend):
    kw = dict(controller="rbfnn", yaw_rate=20 * DEG, duration=1.0)
    clean = run(backend, **kw)
    monkeypatch.setattr(runner_mod, "_noise", _nan_noise_at(100))  # NaN measurement at step 100 (t = 0.1 s)
    res = simulate(model, load_scenario(**kw), SimOptions(backend=backend, build_dir=build_dir))
    assert "NaN" in res.stopped
    assert stop_time(res) == pytest.approx(0.101, abs=1e-9)
    assert len(res.log) == 100 and res.t[-1] == pytest.approx(0.1)
    assert_clean_prefix(res)
    # everything before the NaN is the clean run's
    np.testing.assert_array_equal(res.x, clean.x[:101])
    np.testing.assert_array_equal(res.delta, clean.delta[:101])
    np.testing.assert_array_equal(res.log, clean.log[:100])
    assert res.summary["stopped"] == res.stopped
    assert res.summary["sim_time_s"] == pytest.approx(0.1)
    assert math.isfinite(res.summary["max_cross_track_m"])


def test_unknown_backend_is_refused(model):
    with pytest.raises(ValueError, match="backend must be"):
        simulate(model, load_scenario(duration=0.01), SimOptions(backend="turbo"))


# =================================================================== bit-identity with the code before
REF = regression_script()
REF_RUNS = [pytest.param(name, path, marks=[needs_cc] if path == "fast" else [])
            for name, (_, paths) in REF.scenarios().items() for path in paths]


@pytest.mark.parametrize("name, backend", REF_RUNS)
def test_trajectories_equal_those_before_the_restructuring(model, build_dir, name, backend):
    """The runs of tests/regression/make_closed_loop_npz.py, made from main's code before the
    closed loop was rebuilt from named blocks (see the file's note). Measured: equal bit for bit
    on the machine that made them; the tolerance only allows for another CPU's libm."""
    ref = np.load(REF.OUT)
    sc, _ = REF.scenarios()[name]
    res = REF.run(model, sc, backend, build_dir)
    assert res.stopped == ""
    for k in ("x", "delta", "adaptive", "log"):
        want, got = ref[f"{name}_{backend}_{k}"], getattr(res, k)
        assert got.shape == want.shape, k
        np.testing.assert_allclose(got, want, rtol=1e-12, atol=1e-12, err_msg=f"{name} {backend} {k}")
