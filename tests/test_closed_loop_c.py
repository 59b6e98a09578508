"""The closed loop allocates with the bounded C solver.

* one solver: the deflections of a compiled/VM closed-loop step equal, bit for bit,
  what ``SqpAllocator`` (the same C through ctypes) returns for the step's inputs;
* the real-time-iteration mode in the loop stays close to the converged loop;
* the choice of allocator is checked (the C by default, also with free model parameters).
"""

from __future__ import annotations

import math
import shutil

import numpy as np
import pytest

from supercav_casadi.allocation.sqp_allocator import SqpAllocator
from supercav_casadi.model import VehicleModel
from supercav_casadi.simulation.closed_loop import ClosedLoop
from supercav_casadi.simulation.runner import SimOptions, simulate
from supercav_casadi.simulation.scenario import load_scenario

pytestmark = pytest.mark.skipif(shutil.which("gcc") is None and shutil.which("cc") is None,
                                reason="the C allocator needs gcc or cc on PATH")


def test_loop_step_is_the_python_c_allocator(model):
    sc = load_scenario(yaw_rate=math.radians(20.0), duration=0.05)
    cl = ClosedLoop(model, sc)
    assert cl.allocator == "c" and cl.rti_iter == 0
    step, sqp = cl.step_function(), SqpAllocator(model)
    xc = cl.initial_state(yaw_rate=sc.yaw_rate)
    for k in range(20):
        t = k * sc.dt
        P = np.array(cl.pre(xc, t, 0.0)[0]).ravel()
        x, tau, prev, roll_d = P[:12], P[12:16], P[16:22], P[22]
        want = sqp.solve(x, tau, prev, roll_d=roll_d)
        xn, _ = step(xc, [t, 0.0])
        xn = np.array(xn).ravel()
        got = cl.layout.split(xn)["applied"]
        np.testing.assert_array_equal(got, want.delta)
        xc = xn


@pytest.mark.parametrize("mismatch", [False, True])
def test_loop_with_free_model_parameters_is_the_python_c_allocator(model, mismatch):
    """Free m0, sigma, C_x0 (and a limit): the loop's C allocation (supercav_alloc_theta_ext,
    p_free from P) equals SqpAllocator at the same p_free bit for bit; with mismatch (the
    controller's p_free the nominal vehicle) the allocation's p_free is the controller's, not the plant's."""
    sc = load_scenario(yaw_rate=math.radians(20.0), duration=0.05)
    cl = ClosedLoop(model, sc, free=("m0", "sigma", "C_x0", "delta_r_max"))
    assert cl.allocator == "c"
    step, sqp = cl.step_function(), SqpAllocator(cl.model)
    th = cl.p_free_for({"m0": 24.0, "sigma": 0.031, "C_x0": 0.80, "delta_r_max": math.radians(22.0)})
    want_p_free = cl.controller_p_free(th) if mismatch else th
    xc = cl.initial_state(yaw_rate=sc.yaw_rate, p_free=th, p_free_ctrl=want_p_free)
    for k in range(15):
        t = k * sc.dt
        P = np.array(cl.pre(xc, t, 0.0)[0]).ravel()
        np.testing.assert_array_equal(P[23:], want_p_free)
        want = sqp.solve(P[:12], P[12:16], P[16:22], roll_d=P[22], p_free=P[23:])
        xn = np.array(step(xc, [t, 0.0])[0]).ravel()
        np.testing.assert_array_equal(cl.layout.split(xn)["applied"], want.delta)
        xc = xn


def test_rti_in_the_loop_stays_near_the_converged_allocation(model, build_dir):
    """Measured on 10 s (docs/allocation.md): 2 iterations per step stay within 4e-4 deg of the
    converged deflections on the 20 deg/s circle and the trajectories within 4e-8 m."""
    sc = load_scenario(yaw_rate=math.radians(20.0), duration=1.0)
    ref = simulate(model, sc, SimOptions(build_dir=build_dir), closed_loop=ClosedLoop(model, sc))
    rti = simulate(model, sc, SimOptions(build_dir=build_dir), closed_loop=ClosedLoop(model, sc, rti_iter=2))
    assert ref.stopped == rti.stopped == ""
    assert np.max(np.abs(rti.delta - ref.delta)) < 1e-4  # rad
    assert np.max(np.abs(rti.x[:, :3] - ref.x[:, :3])) < 1e-6  # m
    assert 0 < np.max(np.abs(rti.delta - ref.delta))  # it is another solver path, not the same


def test_allocator_choice(model):
    sc = load_scenario(duration=0.01)
    assert ClosedLoop(model, sc, free=("delta_r_max",)).allocator == "c"  # run-time limits: the C takes them
    assert ClosedLoop(model, sc, free=("m0",)).allocator == "c"  # model parameters: the C's run-time p_free
    assert ClosedLoop(model, sc, free=("m0",), allocator="sqpmethod").allocator == "sqpmethod"  # still selectable
    with pytest.raises(ValueError, match="allocator"):
        ClosedLoop(model, sc, allocator="ipopt")
    with pytest.raises(ValueError, match="rti_iter"):
        ClosedLoop(model, sc, rti_iter=-1)
    with pytest.raises(ValueError, match="rti_iter"):
        ClosedLoop(model, sc, allocator="sqpmethod", rti_iter=2)


def test_free_rudder_limit_in_the_loop_bounds_the_c_allocation(build_dir):
    """A loop with a free rudder limit allocates with the C at the run-time limit."""
    model = VehicleModel.from_file(None, free=("delta_r_max",))
    sc = load_scenario(yaw_rate=math.radians(30.0), duration=0.5)
    cl = ClosedLoop(model, sc)
    lim = math.radians(15.0)
    res = simulate(model, sc, SimOptions(build_dir=build_dir), closed_loop=cl, p_free=[lim])
    assert np.max(np.abs(res.delta[1:, 2:4])) <= lim + 1e-15
    assert np.max(np.abs(res.delta[1:, 2:4])) > 0.99 * lim  # the limit binds at 30 deg/s
