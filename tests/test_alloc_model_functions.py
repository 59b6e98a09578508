"""The C allocator's generated model functions (``AllocationProblem.model_functions``).

The hand-written SQP reads the forces and the roll moment (eqs. 58-59) from whichever
function it has just called: the warm start and the line search's full step from the
Jacobian function, the projection's later Newton steps from the roll-only function. Its
answer is the one of the code that called the value function for them only if every
function gives the same bits for the outputs they share, and the merged common
subexpressions (``cse``) must not change a bit either. What is checked, at seeded states
and deflections over the whole box (nominal vehicle, and free m0, sigma, C_x0 at
non-nominal values):

* the value, Jacobian and roll-only functions agree bit for bit on tau and roll, the
  Jacobian and roll-only functions on grad_roll;
* every function equals, bit for bit, the same expressions built without ``cse``;
* the roll-only function is the roll moment's own slope (central differences, 1e-6 of
  its scale), so it is not a stale copy of another output;
* ``cse`` made the Jacobian and Hessian functions smaller (CasADi's instruction count).
"""

from __future__ import annotations

import numpy as np
import pytest

from supercav_casadi.allocation.problem import AllocationProblem
from supercav_casadi.layout import STATE
from supercav_casadi.model import VehicleModel

N_POINTS = 40


@pytest.fixture(scope="module", params=["nominal", "p_free"])
def functions(request, model):
    m = model if request.param == "nominal" else VehicleModel.from_file(None, free=("m0", "sigma", "C_x0"))
    pr = AllocationProblem(m)
    return pr, {f.name(): f for f in pr.model_functions()}, {f.name(): f for f in pr.model_functions(cse=False)}


def _points(pr, seed=0):
    """Seeded (delta, x[, theta]) inputs: deflections over the whole box, states around the trim."""
    rng = np.random.default_rng(seed)
    p = pr.model.params
    ub = np.array(p.deflection_limits)
    for _ in range(N_POINTS):
        x = STATE.pack(u=p.V * rng.uniform(0.9, 1.1), v=rng.normal(0, 0.3), w=rng.normal(0, 0.3),
                       p=rng.normal(0, 0.1), q=rng.normal(0, 0.5), r=rng.normal(0, 0.5),
                       phi=rng.normal(0, 0.05), theta=rng.normal(0, 0.05), psi=rng.uniform(-np.pi, np.pi))
        ins = [rng.uniform(-1, 1, 6) * ub, x]
        if pr.p_free_model:
            ins.append(np.array(pr.model_p_free()) * rng.uniform(0.9, 1.1, len(pr.p_free_model)))
        yield ins


def _out(f, ins):
    return {f.name_out(i): np.array(v, dtype=float).ravel() for i, v in enumerate(f.call(ins))}


def test_shared_outputs_are_the_same_bits(functions):
    pr, fs, _ = functions
    for ins in _points(pr):
        v, j, r = (_out(fs[n], ins) for n in ("alloc_model_value", "alloc_model_jac", "alloc_model_roll"))
        assert v["tau"].tobytes() == j["tau"].tobytes()
        assert v["roll"].tobytes() == j["roll"].tobytes() == r["roll"].tobytes()
        assert j["grad_roll"].tobytes() == r["grad_roll"].tobytes()


def test_cse_keeps_every_bit(functions):
    pr, fs, plain_fs = functions
    for name, f in fs.items():
        plain = plain_fs[name]  # the same expressions, no merging
        for ins in _points(pr, seed=1):
            a, b = _out(f, ins), _out(plain, ins)
            assert all(a[k].tobytes() == b[k].tobytes() for k in a), name


def test_roll_function_is_the_roll_moments_slope(functions):
    pr, fs, _ = functions
    f, h = fs["alloc_model_roll"], 1e-6
    scale = pr.scales[1]  # the moment scale [N m]
    for ins in list(_points(pr, seed=2))[:10]:
        g = _out(f, ins)["grad_roll"]
        for k in range(6):
            e = np.zeros(6)
            e[k] = h
            hi, lo = (float(_out(f, [ins[0] + s * e, *ins[1:]])["roll"][0]) for s in (1, -1))
            assert abs((hi - lo) / (2 * h) - g[k]) <= 1e-6 * scale


def test_cse_made_the_derivative_functions_smaller(functions):
    _, fs, plain = functions
    for name in ("alloc_model_jac", "alloc_model_hess"):
        assert fs[name].n_instructions() < plain[name].n_instructions(), name
