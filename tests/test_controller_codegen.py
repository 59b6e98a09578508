"""The whole controller as generated C (issue 10 item 6): ``supercav codegen --controller``.

* the generated controller, called through ctypes, drives the simulated plant and
  reproduces the fast path's trajectory to round-off (measured: bit for bit);
* the C test program replays the recorded run (deflections within 1e-12 rad);
* two pthreads (10^4 calls each, different commands) give the single-thread results
  bit for bit, also under ThreadSanitizer where it runs;
* ASan/UBSan clean; no writable data symbols in any object; strict host flags
  (``-std=c99 -Wall -Wextra -Werror``, the hand-written files ``-Wpedantic``).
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
from supercav_casadi.codegen.controller import (GeneratedController, build_controller, controller_layout,
                                                initial_controller_state)
from supercav_casadi.simulation.closed_loop import ClosedLoop
from supercav_casadi.simulation.runner import simulate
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
    ref = simulate(model, sc, closed_loop=cl, build_dir=build_dir)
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
                    buffer=Bn["buffer"], alloc=adiag0)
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
