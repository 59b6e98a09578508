"""The allocators under absurd finite inputs and wrong Python arguments.

* a seeded random search over absurd finite inputs (every input position, magnitudes
  up to 1e300, both solve modes): no result whose status is good (converged, or
  clipped: the best feasible fit) breaks the roll equality beyond ROLL_TOL of the
  moment scale, and every deflection is within its bound; the search reaches inputs
  whose roll moment the fins cannot cancel (the ones that end ROLL_INFEASIBLE);
* the case found by hand (sway 1e6 m/s: a roll moment of ~4e10 N m) in every allocator;
* the C search program (``search_alloc``, the one ``supercav bench`` runs with 10^5 inputs), a
  short run: no input costs more work than the coded bounds (SQP iterations, QP active-set
  changes, model evaluations), and the search reaches the work limit (so the bound binds);
* every Python entry point refuses what is not real numbers of the right shape with a
  ValueError naming the argument; ``roll_d=None`` is refused by every allocator alike.
"""

from __future__ import annotations

import json
import math
import shutil
import subprocess

import numpy as np
import pytest

from supercav_casadi.allocation.ipopt_allocator import IpoptAllocator
from supercav_casadi.allocation.problem import ROLL_TOL
from supercav_casadi.allocation.sqp_allocator import SqpAllocator
from supercav_casadi.allocation.c_sources import EVAL_BUDGET, QP_BUDGET
from supercav_casadi.codegen.allocator import AllocatorTuning, generate_allocator, random_cases
from supercav_casadi.layout import STATE

SEARCH = 2000
GOOD = (0, 2)  # converged, clipped


@pytest.fixture(scope="module")
def allocs(model, build_dir):
    sqp = SqpAllocator(model, build_dir=build_dir)
    return {"ipopt": IpoptAllocator(model), "sqp": sqp, "generated": sqp._c}


@pytest.fixture(scope="module")
def base_cases(model):
    return random_cases(model, 40, seed=9)


def absurd_inputs(base_cases, n, seed):
    """Seeded absurd finite inputs: 1 to 3 of the 23 input positions (x, tau_d, delta_prev,
    roll_d) of a reachable case set to +-10^e, e uniform in [-3, 12] (70 %) or [-3, 300]."""
    xs, taus, prevs = base_cases
    rng = np.random.default_rng(seed)
    for _ in range(n):
        k = rng.integers(len(xs))
        x, t, p, rd = xs[k].copy(), taus[k].copy(), prevs[k].copy(), 0.0
        for _ in range(rng.integers(1, 4)):
            v = rng.choice([-1.0, 1.0]) * 10.0 ** rng.uniform(-3, 300 if rng.random() < 0.3 else 12)
            w = int(rng.integers(0, 23))
            if w < 12:
                x[w] = v
            elif w < 16:
                t[w - 12] = v
            elif w < 22:
                p[w - 16] = v
            else:
                rd = v
        yield x, t, p, rd, bool(rng.random() < 0.3)


def test_random_absurd_inputs_never_break_the_roll_equality_under_a_good_status(allocs, base_cases):
    c = allocs["generated"]
    M = c.scales[1]
    counts, infeasible = {}, 0
    for x, t, p, rd, rti in absurd_inputs(base_cases, SEARCH, seed=2026):
        s, d, info = c.solve_raw(x, t, p, rd, rti=rti)
        counts[s] = counts.get(s, 0) + 1
        assert np.all(np.abs(d) <= c.ubx) and np.all(np.isfinite(d))
        if s in GOOD:
            err = abs(info.roll - rd) / M
            assert err <= ROLL_TOL, (s, rti, err, x.tolist(), t.tolist(), p.tolist(), rd)
        infeasible += bool(s == 1 and info.flags & 64)
    # the search covers every status, and inputs the fins cannot balance in roll
    assert set(counts) == {0, 1, 2, 3} and infeasible >= 20, (counts, infeasible)


@pytest.mark.parametrize("name", ["ipopt", "sqp", "generated"])
def test_a_huge_sway_is_not_a_good_result_with_a_broken_roll_equality(allocs, base_cases, name):
    alloc = allocs[name]
    xs, taus, prevs = base_cases
    M = alloc.scales[1] if name == "generated" else alloc.problem.moment_scale
    for v in (1e4, 1e6, -1e6, 1e8):
        x = xs[0].copy()
        x[STATE.index("v")] = v
        r = alloc.solve(x, taus[0], prevs[0])
        assert r.status in ("converged", "unreachable", "not_converged", "invalid_input"), r.status
        if r.status in ("converged", "unreachable"):
            assert abs(r.roll) / M <= ROLL_TOL, (name, v, r.status, r.roll)


NOT_REAL = [None, True, "1", 1 + 0j, 10**400]


@pytest.mark.parametrize("name", ["ipopt", "sqp", "generated"])
def test_every_argument_is_checked_and_named(allocs, base_cases, name):
    alloc = allocs[name]
    xs, taus, prevs = base_cases
    good = {"x": xs[0], "tau_d": taus[0], "delta_prev": prevs[0], "roll_d": 0.0, "delta_init": None}
    sizes = {"x": 12, "tau_d": 4, "delta_prev": 6, "delta_init": 6}
    for arg in good:
        bads = list(NOT_REAL) if arg == "roll_d" else [
            None, "abc", np.zeros(sizes[arg]) + 1j, [True] * sizes[arg], [0.0] * (sizes[arg] - 1) + [10**400],
            [0.0] * (sizes[arg] + 1), np.zeros((2, sizes[arg]))]
        if arg == "delta_init":
            bads = bads[1:]  # None is its default
        for bad in bads:
            kw = good | {arg: bad}
            with pytest.raises(ValueError, match=f"^{arg}"):
                alloc.solve(kw["x"], kw["tau_d"], kw["delta_prev"], delta_init=kw["delta_init"], roll_d=kw["roll_d"])
    # NaN stays a status, not an error: the C reports it
    r = alloc.solve(xs[0], taus[0], prevs[0], roll_d=math.nan)
    assert r.status == "invalid_input"


@pytest.mark.parametrize("name", ["sqp", "generated"])
def test_mode_options_are_type_checked(allocs, base_cases, name):
    alloc = allocs[name]
    xs, taus, prevs = base_cases
    for bad in ("yes", math.nan, 1, None):
        with pytest.raises(ValueError, match="^rti must be True or False"):
            alloc.solve(xs[0], taus[0], prevs[0], rti=bad)
    assert alloc.solve(xs[0], taus[0], prevs[0], rti=True).status != "invalid_input"  # a bool is fine
    if name == "generated":
        for bad in (True, 2.5, -1, "3"):
            with pytest.raises(ValueError, match="^max_iter must be an integer >= 0"):
                alloc.solve(xs[0], taus[0], prevs[0], max_iter=bad)
        for bad in ([1j] * 6, "abc", [True] * 6, np.ones(5)):
            with pytest.raises(ValueError, match="^delta_max"):
                alloc.solve(xs[0], taus[0], prevs[0], delta_max=bad)


@pytest.mark.skipif(shutil.which("gcc") is None and shutil.which("cc") is None, reason="needs a C compiler")
def test_c_search_stays_within_the_coded_work_bounds(model, tmp_path):
    out = generate_allocator(model, tmp_path / "alloc", n_cases=10, tuning=AllocatorTuning(cl_stride=None))
    r = subprocess.run(["make", "-s", "search_alloc"], cwd=out, capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stdout + r.stderr
    r = subprocess.run(["./search_alloc", "2000", "5", "1"], cwd=out, capture_output=True, text=True, timeout=600)
    rep = json.loads(r.stdout.strip().splitlines()[-1])
    assert r.returncode == 0, rep
    assert rep["inputs"] == 2000 and rep["bad_status"] == 0 and rep["out_of_bounds"] == 0
    assert rep["good_roll_beyond_tol"] == 0 and rep["worst_good_roll_over_scale"] <= ROLL_TOL
    assert rep["over_work_bound"] == 0
    assert rep["bound_qp_iterations"] == 2 * QP_BUDGET and rep["bound_evaluations"] == 2 * (EVAL_BUDGET + 8)
    assert rep["max_iterations"] <= rep["bound_iterations"] and rep["max_qp_iterations"] <= rep["bound_qp_iterations"]
    # the search finds inputs far beyond any reachable or saturated one (<= 105 evaluations
    # per call, measured): the evaluation budget is what stops them
    assert rep["max_evaluations"] >= 2 * EVAL_BUDGET
