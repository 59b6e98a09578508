"""The C allocator's real-time-iteration mode and run-time deflection limits.

* closed-loop cases (recorded from the 20 deg/s circle spin-up and the
  disturbed circle, shipped in the generated ``alloc_cases.h``): the converged
  mode reproduces the closed loop's allocations, the real-time mode (one SQP
  iteration, no second start) stays within the bounds, and whenever it reports
  converged it is the converged mode's answer;
* run-time limits: the default limits passed explicitly are bit-identical to
  the compiled-in ones; tighter limits are obeyed and agree with Ipopt on the
  same NLP with the same bounds (a model with a free rudder limit);
* bad limits give a status, a wrong shape a ValueError naming ``delta_max``;
* the CasADi external ``supercav_alloc_opt_ext`` is the same solver.

No wall-clock time is asserted (the benchmark reports it: ``supercav bench``).
"""

from __future__ import annotations

import json
import math
import subprocess

import casadi as ca
import numpy as np
import pytest

from supercav_casadi.allocation.problem import AllocationProblem
from supercav_casadi.allocation.sqp_allocator import SqpAllocator
from supercav_casadi.allocation.c_solver import GeneratedAllocator
from supercav_casadi.allocation.c_sources import RTI_ITER
from supercav_casadi.build import find_c_compiler
from supercav_casadi.codegen.allocator import (AllocatorTuning, build_allocator, closed_loop_cases, generate_allocator,
                                              random_cases)
from supercav_casadi.model import VehicleModel

pytestmark = pytest.mark.skipif(find_c_compiler() is None, reason="needs gcc or cc")

CL_STRIDE = 20  # 150 + 150 closed-loop cases: enough to see saturation, quick to simulate


@pytest.fixture(scope="module")
def cl_gen(model, tmp_path_factory, build_dir):
    # the recorded runs' closed loops: the session's (test_verified_load.py records the same two)
    out = tmp_path_factory.mktemp("alloc_rti")
    generate_allocator(model, out, n_cases=10, tuning=AllocatorTuning(cl_stride=CL_STRIDE), build_dir=build_dir)
    build_allocator(out)
    return out


@pytest.fixture(scope="module")
def cases(model, cl_gen, build_dir):
    return closed_loop_cases(model, CL_STRIDE, build_dir=build_dir)


def test_c_program_closed_loop_modes(cl_gen, cases):
    proc = subprocess.run([str(cl_gen / "test_alloc"), "1"], capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    cl = json.loads(proc.stdout.strip().splitlines()[-1])["closed_loop"]
    n = len(cases["x"])
    assert cl["cases"] == n
    assert cl["bad"] == 0
    # the converged mode converges on every closed-loop case and reproduces what the
    # closed loop applied (the loop runs this C solver: equal up to the round-off of the
    # roll-damping target, recomputed here in numpy)
    assert cl["converged_mode_converged"] == n
    assert cl["converged_vs_loop_max_rad"] < 1e-9
    # the real-time mode: two iterations from the previous solution suffice on most steps;
    # the rest (saturated, disturbed circle) end by the iteration bound, flagged
    assert cl["rti_converged"] + cl["rti_iteration_limit"] == n
    assert cl["rti_converged"] >= 0.9 * n


def test_rti_converged_means_the_converged_answer(cl_gen, cases):
    g = GeneratedAllocator(cl_gen)
    n_conv = 0
    for x, t, p, rd in zip(cases["x"], cases["tau"], cases["prev"], cases["roll"]):
        s_c, d_c, _ = g.solve_raw(x, t, p, rd)
        s_r, d_r, info = g.solve_raw(x, t, p, rd, rti=True)
        assert np.all(np.abs(d_r) <= g.ubx)
        assert info.iterations <= RTI_ITER and info.starts == 1
        assert abs(info.roll - rd) / g.scales[1] < 1e-12 or s_r == 1  # roll equality projected
        if s_r in (0, 2):
            n_conv += 1
            assert s_c == s_r
            assert np.max(np.abs(d_r - d_c)) < 1e-6
        else:
            assert s_r == 1 and info.flags & 8  # iteration limit, said so
    assert n_conv > 0


def test_rti_iteration_bound_is_respected(cl_gen, cases):
    g = GeneratedAllocator(cl_gen)
    k = int(np.argmax(cases["source"]))  # a disturbed-circle case
    for n in (1, 2, 3):
        _, _, info = g.solve_raw(cases["x"][k], cases["tau"][k], cases["prev"][k], cases["roll"][k], rti=True,
                                 max_iter=n)
        assert info.iterations <= n


def test_default_limits_explicit_are_bit_identical(cl_gen, cases):
    g = GeneratedAllocator(cl_gen)
    for k in range(0, len(cases["x"]), 10):
        a = g.solve_raw(cases["x"][k], cases["tau"][k], cases["prev"][k], cases["roll"][k])
        b = g.solve_raw(cases["x"][k], cases["tau"][k], cases["prev"][k], cases["roll"][k], delta_max=g.ubx)
        assert a[0] == b[0]
        assert np.array_equal(a[1], b[1])


def test_bad_limits_give_a_status(cl_gen, cases):
    g = GeneratedAllocator(cl_gen)
    x, t, p, rd = cases["x"][0], cases["tau"][0], cases["prev"][0], cases["roll"][0]
    for bad in (np.full(6, np.nan), -g.ubx, np.zeros(6), np.r_[g.ubx[:5], np.inf]):
        s, d, info = g.solve_raw(x, t, p, rd, delta_max=bad)
        assert s == 3 and info.flags & 128
        assert np.all(d == 0.0)
    for bad in (np.ones(5), np.ones(7), []):
        with pytest.raises(ValueError, match="delta_max"):
            g.solve_raw(x, t, p, rd, delta_max=bad)
    with pytest.raises(ValueError, match="max_iter"):
        g.solve_raw(x, t, p, rd, max_iter=-1)


@pytest.fixture(scope="module")
def free_rudder():
    return VehicleModel.from_file(None, free=("delta_r_max",))


def test_runtime_limits_match_ipopt(free_rudder, model):
    """A free rudder limit (p_free) is a run-time bound of the C: with 15 deg instead of
    25 deg the C's answers lie within it and match Ipopt's on the same NLP and bounds."""
    model, model_nominal = free_rudder, model
    sqp = SqpAllocator(model)
    pr = AllocationProblem(model)
    ipopt = ca.nlpsol("ip", "ipopt", pr.nlp, {"ipopt.print_level": 0, "print_time": False, "ipopt.tol": 1e-12,
                                                "ipopt.max_iter": 500})
    th = np.array([math.radians(15.0)])
    xs, taus, prevs = random_cases(model_nominal, 8, seed=3, max_deflection=0.9)
    # the reachable targets and the same at 3x (beyond 15 deg of rudder)
    xs, taus, prevs = np.r_[xs, xs], np.r_[taus, 3.0 * taus], np.r_[prevs, prevs]
    n_clipped = 0
    for x, t, d0 in zip(xs, taus, prevs):
        P = pr.pack(x, t, d0, 0.0, th)
        lb, ub = pr.bounds_at(P)
        assert ub[2] == ub[3] == th[0]
        d0 = np.clip(d0, lb, ub)
        P = pr.pack(x, t, d0, 0.0, th)
        r = sqp.solve(x, t, d0, p_free=th)
        assert r.status in ("converged", "unreachable"), r.reason
        assert np.all(np.abs(r.delta) <= ub)
        n_clipped += r.status == "unreachable"
        sol = ipopt(x0=d0, p=P, lbx=lb, ubx=ub, lbg=0, ubg=0)
        f_ip = float(sol["f"])
        assert r.objective <= f_ip * (1 + 1e-6) + 1e-14
    assert n_clipped > 0  # some of the targets need more than 15 deg of rudder


def test_nominal_theta_is_the_nominal_allocator(free_rudder, model):
    a, b = SqpAllocator(free_rudder), SqpAllocator(model)
    xs, taus, prevs = random_cases(model, 5, seed=4)
    for x, t, d0 in zip(xs, taus, prevs):
        ra, rb = a.solve(x, t, d0), b.solve(x, t, d0)
        assert np.array_equal(ra.delta, rb.delta)


def test_free_model_parameter_is_a_run_time_input_of_the_c():
    """Since the C takes free model parameters (tests/test_alloc_theta.py), a free sigma
    builds the theta variant; an impossible value is refused naming the entry."""
    a = SqpAllocator(VehicleModel.from_file(None, free=("sigma",)))
    assert a._c.n_theta == 1 and a._c.p_free_nominal.tolist() == [a.problem.model.params.sigma]
    with pytest.raises(ValueError, match="sigma"):
        a.solve(np.zeros(12), np.zeros(4), np.zeros(6), p_free=[1.5])


def test_opt_external_is_the_same_solver(cl_gen, cases):
    g = GeneratedAllocator(cl_gen)
    ext = ca.external("supercav_alloc_opt_ext", str(cl_gen / "libsupercav_alloc.so"))
    lim = g.ubx * np.array([1, 1, 0.7, 0.7, 1, 1])
    for k in range(0, len(cases["x"]), 15):
        x, t, p, rd = cases["x"][k], cases["tau"][k], cases["prev"][k], cases["roll"][k]
        for n in (0, 1, 2):
            s, d, info = g.solve_raw(x, t, p, rd, delta_max=lim, rti=n > 0, max_iter=n)
            de, se, ie, st = ext(x, t, p, rd, lim, n)
            assert np.array_equal(np.array(de).ravel(), d)
            assert float(se) == s and float(ie) == info.iterations
            assert float(st) == info.stationarity or (math.isnan(float(st)) and math.isnan(info.stationarity))
