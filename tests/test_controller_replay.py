"""The generated controller replays a noisy Section 4.3 path run bit for bit.

A replay used to differ from the fast path by up to 1.2e-2 rad over the 4400 steps of the
Section 4.3 LOS path (with any controller, preview or not): the replay cases held the
*true* plant states, while the loop's controller had seen the *measured* ones, whose yaw
rate carries the run's noise (0.25 deg/s). The cases now hold the measured states
(``_record_run``). What is checked, on 600 steps of that run (noise, D_q1, LOS, the
default controller):

* the C replay program: every step's deflections equal the loop's bit for bit;
* from Python: the measured states replay bit for bit; the true states (the old cases)
  differ from the first step on, by the controller's response to the noise sample;
* qemu-arm: the replay built for 32-bit ARM Linux gives the host's deflections and final
  state bit for bit (host on glibc's portable sin/cos: tests/test_qemu_bits.py).
"""

from __future__ import annotations

import json
import shutil
import subprocess

import numpy as np
import pytest

from supercav_casadi.codegen.controller import GeneratedController, _record_run, build_controller, generate_controller
from supercav_casadi.layout import STATE
from supercav_casadi.simulation.closed_loop import ClosedLoop
from supercav_casadi.simulation.runner import _noise
from supercav_casadi.simulation.scenario import load_scenario
from supercav_casadi.studies.presets import MONTECARLO_NOISE_DEG_S, montecarlo_scenario

pytestmark = pytest.mark.skipif(shutil.which("gcc") is None and shutil.which("cc") is None,
                                reason="the generated controller needs gcc or cc on PATH")
STEPS = 600


@pytest.fixture(scope="module")
def los(model):
    sc = montecarlo_scenario(load_scenario(), model.params.V).with_(duration=STEPS * 0.001)
    assert sc.guidance == "los" and sc.noise_q > 0 and MONTECARLO_NOISE_DEG_S == 0.25
    return sc


@pytest.fixture(scope="module")
def los_dir(model, los, tmp_path_factory, build_dir):
    out = generate_controller(model, los, tmp_path_factory.mktemp("ctrl_los"), steps=STEPS, build_dir=build_dir)
    build_controller(out)
    return out


def test_c_replay_of_the_noisy_path_run_is_bit_for_bit(los_dir):
    r = subprocess.run(["make", "-s", "test"], cwd=los_dir, capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stdout + r.stderr
    rep = json.loads(r.stdout.strip().splitlines()[-1])
    assert rep["steps"] == STEPS and rep["bad_status"] == 0
    assert rep["differing_steps"] == 0 and rep["max_delta_diff_rad"] == 0.0


def test_the_replay_needs_the_measured_states(model, los, los_dir, build_dir):
    """The recorded cases are the measured states; fed the true ones instead, the same
    controller differs at step 0 (by its response to the first noise sample)."""
    cl = ClosedLoop(model, los)
    X, T, D, z0 = _record_run(model, cl, los, build_dir)
    noise = _noise(los, los.n_steps)[:len(T)]
    iq = STATE.index("q")
    assert np.std(noise) > 0.5 * los.noise_q
    true = X.copy()
    true[:, iq] -= noise
    gc = GeneratedController(los_dir)
    np.testing.assert_array_equal(gc.z0, z0)
    diffs = {}
    for name, xs in (("measured", X), ("true", true)):
        z, worst, first = gc.z0, 0.0, None
        for k in range(len(T)):
            d, z, s = gc.step(xs[k], T[k], los.yaw_rate, z)
            e = float(np.max(np.abs(d - D[k])))
            if e > 0 and first is None:
                first = k
            worst = max(worst, e)
        diffs[name] = (worst, first)
    assert diffs["measured"] == (0.0, None)
    assert diffs["true"][1] == 0 and diffs["true"][0] > 1e-5, diffs


@pytest.mark.skipif(shutil.which("arm-linux-gnueabihf-gcc") is None or shutil.which("qemu-arm") is None,
                    reason="arm-linux-gnueabihf-gcc or qemu-arm missing (apt-get install gcc-arm-linux-gnueabihf "
                           "libc6-dev-armhf-cross qemu-user): ARM Linux comparison not run")
def test_controller_on_qemu_is_the_host_bit_for_bit(los_dir):
    r = subprocess.run(["make", "-s", "qemu"], cwd=los_dir, capture_output=True, text=True, timeout=900)
    assert r.returncode == 0, r.stdout + r.stderr
    rep = json.loads(r.stdout.strip().splitlines()[-1])
    assert rep == {"compared": STEPS, "bit_differences": 0, "first_difference_step": -1, "max_delta_diff_rad": 0.0,
                   "final_state_equal": True}
