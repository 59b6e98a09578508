"""The whole controller as generated C: ``supercav codegen --controller``.

* the generated controller, called through ctypes, drives the simulated plant and
  reproduces the fast path's trajectory to round-off (measured: bit for bit);
* the C test program replays the recorded run (deflections within 1e-12 rad);
* two pthreads (10^4 calls each, different commands) give the single-thread results
  bit for bit, also under ThreadSanitizer where it runs;
* ASan/UBSan clean; no writable data symbols in any object; strict host flags
  (``-std=c99 -Wall -Wextra -Werror``, the hand-written files ``-Wpedantic``);
* a non-finite sample is rejected with a status, the state passed through bit for bit and
  the last deflections held: inserted into a run it changes nothing, replacing 1 % of the
  samples it keeps the mission criteria; absurd finite samples leave a finite state;
* ``step`` refuses what is not real numbers of the right shape, naming the argument.
"""

from __future__ import annotations

import json
import math
import shutil
import subprocess

import numpy as np
import pytest
from helpers import run_tsan

from supercav_casadi.cli import main as cli_main
from supercav_casadi.codegen.controller import (CTRL_STATUS_NAMES, GeneratedController, build_controller,
                                                controller_layout, initial_controller_state)
from supercav_casadi.layout import STATE
from supercav_casadi.simulation.closed_loop import ClosedLoop
from supercav_casadi.simulation.runner import loss_of_control_index, SimOptions, simulate
from supercav_casadi.simulation.scenario import load_scenario
from supercav_casadi.studies.presets import PATH_CONTROLLER

CC = shutil.which("gcc") or shutil.which("cc")
pytestmark = pytest.mark.skipif(CC is None, reason="the generated controller needs gcc or cc on PATH")
STEPS = 300
YAW_DEG = 20.0


def make(folder, *targets, timeout=600):
    return subprocess.run(["make", "-s", *targets], cwd=folder, capture_output=True, text=True, timeout=timeout)


@pytest.fixture(scope="module")
def ctrl_dir(tmp_path_factory):
    out = tmp_path_factory.mktemp("controller")
    assert cli_main(["codegen", "--controller", "--out", str(out), "--steps", str(STEPS),
                     "--yaw-rate", str(YAW_DEG), "--build"]) == 0
    return out


def test_generated_controller_drives_the_plant_like_the_fast_path(model, ctrl_dir, build_dir):
    sc = load_scenario(yaw_rate=math.radians(YAW_DEG), duration=STEPS * 0.001, controller=PATH_CONTROLLER)
    cl = ClosedLoop(model, sc)
    ref = simulate(model, sc, SimOptions(build_dir=build_dir), closed_loop=cl)
    gc = GeneratedController(ctrl_dir)
    xc = cl.initial_state(yaw_rate=sc.yaw_rate)
    z = gc.z0
    np.testing.assert_array_equal(z, initial_controller_state(cl, xc))
    assert gc.nz == controller_layout(cl).size
    L = cl.layout
    aux0, adiag0 = np.zeros(cl.aux.size), np.zeros(3)
    xs, ds = [L.split(xc)["plant"]], []
    for k in range(STEPS):
        t = k * sc.dt
        B = L.split(xc)
        d, z, s = gc.step(B["plant"], t, sc.yaw_rate, z)
        assert s in (0, 2)
        # the plant and the delay buffer over the step (cl.post: they do not depend on aux)
        xn = np.array(cl.post(xc, t, d, aux0, adiag0)[0]).ravel()
        Bn = L.split(xn)
        xc = L.join(plant=Bn["plant"], applied=d, controller=B["controller"], guidance=B["guidance"],
                    buffer=Bn["buffer"], alloc=adiag0, p_free=Bn["p_free"], p_free_ctrl=Bn["p_free_ctrl"])
        xs.append(Bn["plant"])
        ds.append(d)
    xs, ds = np.array(xs), np.array(ds)
    scale = np.maximum(np.abs(ref.x).max(axis=0), 1.0)
    assert np.max(np.abs(xs - ref.x) / scale) <= 1e-12
    assert np.max(np.abs(ds - ref.delta[1:])) <= 1e-12
    # the controller's own state matches the loop's: adaptive state and last deflections
    Zb = controller_layout(cl).split(z)
    np.testing.assert_allclose(Zb["controller"], ref.adaptive[-1], rtol=0, atol=1e-12)
    np.testing.assert_allclose(Zb["applied"], ref.delta[-1], rtol=0, atol=1e-12)


def test_c_replay_program(ctrl_dir):
    r = make(ctrl_dir, "test")
    assert r.returncode == 0, r.stdout + r.stderr
    rep = json.loads(r.stdout.strip().splitlines()[-1])
    assert rep["steps"] == STEPS and rep["bad_status"] == 0
    assert rep["max_delta_diff_rad"] <= 1e-12


def test_two_pthreads_equal_single_thread(ctrl_dir):
    r = make(ctrl_dir, "threads")
    assert r.returncode == 0, r.stdout + r.stderr
    assert json.loads(r.stdout.strip().splitlines()[-1]) == {"threads": 2, "calls_per_thread": 10000,
                                                             "differences": 0}


def test_two_pthreads_under_thread_sanitizer(ctrl_dir, tmp_path):
    r = run_tsan(CC, ctrl_dir, tmp_path)
    assert r.returncode == 0, r.stdout + r.stderr
    assert "ThreadSanitizer" not in r.stderr
    assert '"differences": 0' in r.stdout


def test_sanitizers_clean(ctrl_dir):
    r = make(ctrl_dir, "sanitize")
    assert r.returncode == 0, r.stdout + r.stderr
    assert "runtime error" not in r.stderr and "AddressSanitizer" not in r.stderr


def test_no_writable_data(ctrl_dir):
    r = make(ctrl_dir, "nm-check")
    assert r.returncode == 0, r.stdout + r.stderr


def test_wrong_shapes_name_the_argument(ctrl_dir):
    gc = GeneratedController(ctrl_dir)
    with pytest.raises(ValueError, match="x_meas"):
        gc.step(np.zeros(11), 0.0, 0.0, gc.z0)
    with pytest.raises(ValueError, match="z"):
        gc.step(np.zeros(12), 0.0, 0.0, gc.z0[:-1])


def test_controller_refuses_free_parameters(model, tmp_path):
    from supercav_casadi.codegen.controller import controller_function

    with pytest.raises(ValueError, match="free parameters"):
        controller_function(ClosedLoop(model, load_scenario(duration=0.01), free=("delta_r_max",)))
    with pytest.raises(ValueError, match="C allocator"):
        controller_function(ClosedLoop(model, load_scenario(duration=0.01), allocator="sqpmethod"))
    assert build_controller  # the builder is public API (used by the CLI)


# --- bad samples: rejected with a status, the state kept bit for bit ------------------------
BAD_STEPS = 2000  # 2 s of the 20 deg/s circle spin-up


def _bits(a):
    return np.asarray(a, float).view(np.uint64)


def _loop(model, gc, n, corrupt=None, replay=None):
    """The plant simulated in Python with the generated controller in the loop.

    ``corrupt(k, x, t, command)``: the sample the controller gets at step k instead of
    the measured one (None: the measured one). ``replay(k, x, t, command, z)``: called
    before each valid call (the inserted-bad-sample check). Returns plant states
    (n+1, 12), deflections (n, 6), controller states before each call (n, nz), statuses.
    """
    sc = load_scenario(yaw_rate=math.radians(YAW_DEG), duration=n * 0.001)
    cl = ClosedLoop(model, sc)
    L = cl.layout
    xc = cl.initial_state(yaw_rate=sc.yaw_rate)
    z = gc.z0
    aux0, adiag0 = np.zeros(cl.aux.size), np.zeros(3)
    xs, ds, zs, st = [L.split(xc)["plant"]], [], [], []
    for k in range(n):
        t = k * sc.dt
        B = L.split(xc)
        sample = (B["plant"], t, sc.yaw_rate)
        if corrupt is not None:
            sample = corrupt(k, *sample)
        if replay is not None:
            replay(k, B["plant"], t, sc.yaw_rate, z)
        zs.append(z)
        d, z, s = gc.step(*sample, z)
        st.append(s)
        xn = np.array(cl.post(xc, t, d, aux0, adiag0)[0]).ravel()
        Bn = L.split(xn)
        xc = L.join(plant=Bn["plant"], applied=d, controller=B["controller"], guidance=B["guidance"],
                    buffer=Bn["buffer"], alloc=adiag0, p_free=Bn["p_free"], p_free_ctrl=Bn["p_free_ctrl"])
        xs.append(Bn["plant"])
        ds.append(d)
    X = np.array(xs)
    ct = cl.path_for(sc).distance_to(X[:, STATE.index("x_E")], X[:, STATE.index("z_E")])
    return X, np.array(ds), np.array(zs), np.array(st), ct


def _spoil(rng):
    """A seeded non-finite sample maker: NaN, +inf or -inf in one of x_meas (12), t, command."""
    def spoil(x, t, command):
        x, where, v = np.array(x, float), int(rng.integers(0, 14)), rng.choice([np.nan, np.inf, -np.inf])
        if where < 12:
            x[where] = v
        elif where == 12:
            t = v
        else:
            command = v
        return x, t, command
    return spoil


@pytest.fixture(scope="module")
def clean_run(model, ctrl_dir):
    return _loop(model, GeneratedController(ctrl_dir), BAD_STEPS)


def test_a_bad_sample_is_rejected_and_changes_nothing(model, ctrl_dir, clean_run):
    """1 % of the samples of the run replayed once more, made non-finite, before the valid
    one: each is rejected (status nonfinite_input) with z passed through bit for bit and
    the last applied deflections held; the run then goes on bit for bit as the clean one."""
    gc = GeneratedController(ctrl_dir)
    rng = np.random.default_rng(7)
    bad = np.flatnonzero(rng.random(BAD_STEPS) < 0.01)
    assert 10 <= len(bad) <= 40
    spoil, applied = _spoil(rng), controller_layout(ClosedLoop(model, load_scenario(duration=0.01))).span("applied")
    seen = []

    def replay(k, x, t, command, z):
        if k in bad:
            d, zn, s = gc.step(*spoil(x, t, command), z)
            assert CTRL_STATUS_NAMES[s] == "nonfinite_input"
            assert np.array_equal(_bits(zn), _bits(z)) and np.array_equal(_bits(d), _bits(z[applied]))
            seen.append(k)

    X, D, Z, S, _ = _loop(model, gc, BAD_STEPS, replay=replay)
    assert seen == list(bad)
    X0, D0, Z0, S0, _ = clean_run
    assert np.array_equal(_bits(X), _bits(X0)) and np.array_equal(_bits(D), _bits(D0))
    assert np.array_equal(_bits(Z), _bits(Z0)) and np.array_equal(S, S0)


def test_closed_loop_with_lost_samples_meets_the_mission_criteria(model, ctrl_dir, clean_run):
    """1 % of the measured samples replaced by non-finite ones (the sample is lost): the
    controller holds its state and last deflections through each, the vehicle is not lost
    and the largest cross-track stays within 10 % of the clean run's."""
    gc = GeneratedController(ctrl_dir)
    rng = np.random.default_rng(11)
    bad = set(np.flatnonzero(rng.random(BAD_STEPS) < 0.01).tolist())
    spoil, applied = _spoil(rng), controller_layout(ClosedLoop(model, load_scenario(duration=0.01))).span("applied")
    X, D, Z, S, ct = _loop(model, gc, BAD_STEPS, corrupt=lambda k, *s: spoil(*s) if k in bad else s)
    assert sorted(np.flatnonzero(S == 4).tolist()) == sorted(bad)
    assert set(S[[k for k in range(BAD_STEPS) if k not in bad]].tolist()) <= {0, 2}
    for k in bad:  # rejected: the state passed on, the deflections held
        if k + 1 < BAD_STEPS:
            assert np.array_equal(_bits(Z[k + 1]), _bits(Z[k]))
        assert np.array_equal(_bits(D[k]), _bits(D[k - 1] if k else gc.z0[applied]))
    assert loss_of_control_index(X, np.isin(S, (0, 2)) == 0) is None
    ct0 = clean_run[4]
    assert np.max(ct0) > 0.05  # the spin-up leaves the circle by a measurable distance
    assert np.max(ct) <= 1.10 * np.max(ct0)


def test_absurd_finite_samples_leave_the_state_valid(model, ctrl_dir, clean_run):
    """Finite but absurd samples (1e6 m/s sway, u = 0, 1e300 s, a subnormal rate): a status,
    finite deflections within the limits, and a finite state; a rejected one (invalid input)
    passes z through bit for bit."""
    gc = GeneratedController(ctrl_dir)
    rng = np.random.default_rng(3)
    z, x = clean_run[2][-1], clean_run[0][-2]
    ub = np.abs(ClosedLoop(model, load_scenario(duration=0.01)).problem.ubx)
    counts = {}
    for _ in range(500):
        xx, t, cmd = np.array(x), 1.0, math.radians(YAW_DEG)
        where, v = int(rng.integers(0, 14)), rng.choice([1e6, -1e6, 1e10, 1e30, -1e300, 1e300, 0.0, 5e-324])
        if where < 12:
            xx[where] = v
        elif where == 12:
            t = v
        else:
            cmd = v
        d, zn, s = gc.step(xx, t, cmd, z)
        counts[s] = counts.get(s, 0) + 1
        assert s in (0, 1, 2, 3)
        assert np.all(np.isfinite(d)) and np.all(np.abs(d) <= ub) and np.all(np.isfinite(zn))
        if s == 3:
            assert np.array_equal(_bits(zn), _bits(z))
    assert counts.get(3, 0) > 0  # u = 0 is outside the model's range


@pytest.mark.parametrize("arg, value", [("x_meas", None), ("x_meas", np.zeros(12) + 0j), ("x_meas", [0.0] * 11),
                                        ("x_meas", [0.0] * 11 + [True]), ("x_meas", [0.0] * 11 + [10**400]),
                                        ("t", None), ("t", 1j), ("t", np.zeros(2)), ("t", "0"), ("t", True),
                                        ("t", 10**400), ("command", None), ("command", 0.1 + 0j),
                                        ("command", np.zeros(3)), ("z", "z0"), ("z", None)])
def test_step_refuses_what_is_not_real_numbers(ctrl_dir, arg, value):
    gc = GeneratedController(ctrl_dir)
    args = {"x_meas": np.r_[np.zeros(6), 75.0, np.zeros(5)], "t": 0.0, "command": 0.1, "z": gc.z0} | {arg: value}
    with pytest.raises(ValueError, match=f"^{arg}"):
        gc.step(args["x_meas"], args["t"], args["command"], args["z"])


def test_constructor_refuses_a_bad_folder():
    for bad in (None, 3, b"/tmp", ""):
        with pytest.raises(ValueError, match="out_dir"):
            GeneratedController(bad)
