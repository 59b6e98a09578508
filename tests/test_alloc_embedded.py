"""Embedded-grade checks of the allocator: reentrancy, bounded and
converged saturation, bad input in every allocator, C builds under sanitizers,
no writable data, and the ARM targets (Cortex-M7 build, qemu-arm run).

Toolchain-dependent tests skip with a message naming the missing tool; CI
installs them (.ci/run). No timing is asserted: the bad-input sweep runs under
an alarm so that a hang fails the test instead of stalling the suite.
"""

from __future__ import annotations

import json
import math
import re
import shutil
import signal
import subprocess
import sys
import threading
from contextlib import contextmanager
from pathlib import Path

import numpy as np
import pytest

CC = shutil.which("gcc") or shutil.which("cc")
pytestmark = pytest.mark.skipif(CC is None, reason="no C compiler (gcc or cc) on PATH: cannot build the generated C")

from supercav_casadi.allocation.ipopt_allocator import IpoptAllocator  # noqa: E402
from supercav_casadi.allocation.sqp_allocator import SqpAllocator  # noqa: E402
from supercav_casadi.allocation.c_solver import GeneratedAllocator  # noqa: E402
from supercav_casadi.codegen.allocator import build_allocator, generate_allocator  # noqa: E402
from supercav_casadi.layout import STATE  # noqa: E402

sys.path.insert(0, str(Path(__file__).parent))
from test_allocation import actuators, random_state, reachable_cases  # noqa: E402
from helpers import run_tsan  # noqa: E402

VALID = {"converged", "unreachable", "not_converged", "invalid_input"}


@contextmanager
def time_limit(seconds):
    """Fail (instead of hanging) when the block runs longer than ``seconds``."""
    def handler(signum, frame):
        raise TimeoutError(f"took longer than {seconds} s")
    old = signal.signal(signal.SIGALRM, handler)
    signal.alarm(seconds)
    try:
        yield
    finally:
        signal.alarm(0)
        signal.signal(signal.SIGALRM, old)


def make(folder, *targets, makefile="Makefile", timeout=600):
    return subprocess.run(["make", "-s", "-f", makefile, *targets], cwd=folder, capture_output=True, text=True,
                          timeout=timeout)


@pytest.fixture(scope="module")
def gen_dir(model, tmp_path_factory):
    out = tmp_path_factory.mktemp("alloc_embedded")
    generate_allocator(model, out, n_cases=60, max_iter=40)
    build_allocator(out)
    return out


@pytest.fixture(scope="module")
def allocators(model, gen_dir):
    return {"ipopt": IpoptAllocator(model), "sqp": SqpAllocator(model), "generated": GeneratedAllocator(gen_dir)}


# --- reentrancy ----------------------------------------------------------------
def test_library_has_no_writable_data(gen_dir):
    """nm: only text and read-only data in the library objects (no static state)."""
    r = make(gen_dir, "nm-check")
    assert r.returncode == 0, r.stdout + r.stderr
    out = subprocess.run(["nm", "supercav_alloc.o", "supercav_alloc_gen.o", "supercav_alloc_casadi.o"], cwd=gen_dir,
                         capture_output=True, text=True).stdout
    kinds = {ln.split()[-2] for ln in out.splitlines() if len(ln.split()) == 3}
    assert kinds <= {"T", "t", "R", "r"}, kinds
    assert "T" in kinds and ("R" in kinds or "r" in kinds)


def test_two_pthreads_equal_single_thread(gen_dir):
    r = make(gen_dir, "threads")
    assert r.returncode == 0, r.stdout + r.stderr
    rep = json.loads(r.stdout.strip().splitlines()[-1])
    assert rep == {"calls_per_thread": 10000, "differ_reachable": 0, "differ_unreachable": 0}


def test_two_pthreads_under_thread_sanitizer(gen_dir, tmp_path):
    r = run_tsan(CC, gen_dir, tmp_path)
    assert r.returncode == 0, r.stdout + r.stderr
    assert "ThreadSanitizer" not in r.stderr
    assert '"differ_reachable": 0, "differ_unreachable": 0' in r.stdout


def test_two_python_threads_two_instances(gen_dir, model):
    """Two GeneratedAllocator instances in two threads (ctypes releases the GIL)."""
    a, b = GeneratedAllocator(gen_dir), GeneratedAllocator(gen_dir)
    cases = reachable_cases(model, 40, seed=11)
    scales = a.scales
    inputs = [[(x, t, d0) for x, t, d0, _ in cases],
              [(x, np.where(np.arange(4) % 2, 3.0, -3.0) * scales, d0) for x, _, d0, _ in cases]]
    n = 2500

    def run(alloc, inp, out):
        for k in range(n):
            x, t, d0 = inp[k % len(inp)]
            s, d, info = alloc.solve_raw(x, t, d0)
            out.append((s, d.tobytes(), info.iterations))

    ref = [[], []]
    run(a, inputs[0], ref[0])
    run(b, inputs[1], ref[1])
    got = [[], []]
    th = [threading.Thread(target=run, args=(al, inp, o)) for al, inp, o in zip((a, b), inputs, got)]
    for t in th:
        t.start()
    for t in th:
        t.join()
    assert got[0] == ref[0] and got[1] == ref[1]
    assert {s for s, _, _ in ref[1]} <= {1, 2} and {s for s, _, _ in ref[0]} == {0}


def test_casadi_external_is_the_same_solver(gen_dir, model):
    """casadi.external("supercav_alloc_ext", lib): the C solver inside CasADi graphs
    (for the closed loop), bit-identical to the C API."""
    import casadi as ca

    g = GeneratedAllocator(gen_dir)
    f = ca.external("supercav_alloc_ext", g._lib._name)
    assert f.name_in() == ["x", "tau_d", "delta_prev", "roll_d"]
    assert f.name_out() == ["delta", "status", "iterations"]
    X, T, P = ca.MX.sym("x", 12), ca.MX.sym("t", 4), ca.MX.sym("p", 6)
    graph = ca.Function("graph", [X, T, P], list(f(X, T, P, 0.0)))
    scales = g.scales
    for k, (x, t, d0, _) in enumerate(reachable_cases(model, 10, seed=21)):
        if k % 2:
            t = np.where(np.arange(4) % 2, 5.0, -5.0) * scales  # saturated too
        s, d, info = g.solve_raw(x, t, d0)
        d_ext, s_ext, it_ext = (np.array(v).ravel() for v in graph(x, t, d0))
        assert d_ext.tobytes() == d.tobytes() and int(s_ext[0]) == s and int(it_ext[0]) == info.iterations


# --- C builds and runtime checks ------------------------------------------------
def test_sanitizers_clean(gen_dir):
    r = make(gen_dir, "sanitize")
    assert r.returncode == 0, r.stdout + r.stderr
    assert "runtime error" not in r.stderr and "AddressSanitizer" not in r.stderr


@pytest.mark.skipif(shutil.which("valgrind") is None, reason="valgrind not installed")
def test_valgrind_clean(gen_dir):
    r = make(gen_dir, "valgrind")
    assert r.returncode == 0, r.stdout + r.stderr


def test_c_program_reports_saturation_and_bad_inputs(gen_dir):
    r = subprocess.run(["./test_alloc", "1"], cwd=gen_dir, capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stdout + r.stderr
    rep = json.loads(r.stdout.strip().splitlines()[-1])
    assert rep["not_converged"] == 0 and rep["disagree"] == 0 and rep["bad_status"] == 0
    assert rep["out_of_bounds"] == 0
    assert rep["saturated_clipped"] == rep["saturated_cases"] == 4 * rep["cases"]
    assert rep["max_roll_over_scale"] <= 1e-14
    assert 1 <= rep["max_iterations"] <= 40 and rep["saturated_max_iterations"] <= 80
    assert rep["absurd"]["n"] == 10 * 22 * 10


# --- ARM ---------------------------------------------------------------------------
@pytest.mark.skipif(shutil.which("arm-linux-gnueabihf-gcc") is None or shutil.which("qemu-arm") is None,
                    reason="arm-linux-gnueabihf-gcc or qemu-arm missing (apt-get install gcc-arm-linux-gnueabihf "
                           "qemu-user): ARM Linux comparison not run")
def test_qemu_arm_equals_host(gen_dir):
    """Every shipped case (reachable, four saturated variants, the closed-loop cases in the
    converged and the real-time mode) on 32-bit ARM Linux under qemu-arm gives the host's
    statuses, iterations and deflections bit for bit, both sides -ffp-contract=off and the
    host on glibc's portable sin/cos (``make qemu``; the default FMA build of them differs
    from armhf's in the last bit for some arguments: tests/test_qemu_bits.py)."""
    r = make(gen_dir, "qemu")
    assert r.returncode == 0, r.stdout + r.stderr
    rep = json.loads(r.stdout.strip().splitlines()[-1])
    n_cl = json.loads((gen_dir / "manifest.json").read_text())["closed_loop_cases"]
    assert n_cl > 0 and rep["compared"] == 5 * 60 + 2 * n_cl
    assert rep["bit_differences"] == 0 and rep["status_differences"] == 0 and rep["iteration_differences"] == 0
    assert rep["max_delta_diff_rad"] == 0.0


@pytest.mark.skipif(shutil.which("arm-none-eabi-gcc") is None,
                    reason="arm-none-eabi-gcc missing (apt-get install gcc-arm-none-eabi libnewlib-arm-none-eabi): "
                           "Cortex-M7 build not run")
def test_cortex_m7_build(model, tmp_path):
    out = generate_allocator(model, tmp_path / "m7", n_cases=2, target="cortex-m7")
    r = make(out, "all")
    assert r.returncode == 0, r.stdout + r.stderr
    assert "no malloc, free or stdio in m7_alloc.elf" in r.stdout
    sizes = {}
    for ln in r.stdout.splitlines():
        f = ln.split()
        if len(f) == 6 and f[5].endswith((".o", ".elf")) and f[0].isdigit():
            sizes[f[5]] = tuple(int(v) for v in f[:3])
    # the allocator's objects: code and constants only, no .data, no .bss
    assert sizes["m7_alloc.o"][1:] == (0, 0) and sizes["m7_gen.o"][1:] == (0, 0), sizes
    assert sizes["m7_alloc.o"][0] > 1000
    nm = subprocess.run(["arm-none-eabi-nm", "m7_alloc.elf"], cwd=out, capture_output=True, text=True).stdout
    names = {ln.split()[-1] for ln in nm.splitlines()}
    assert "supercav_alloc_solve_opt" in names  # the entry point every API call ends in
    assert not names & {"malloc", "free", "_malloc_r", "_free_r", "printf", "puts", "fwrite"}
    su = (out / "m7_alloc.su").read_text()
    assert re.search(r"supercav_alloc_solve_opt\s+\d+\s+static", su), su
    assert "dynamic" not in su + (out / "m7_gen.su").read_text()  # every frame of a fixed size


# --- bad input -------------------------------------------------------------------------
BAD_VALUES = [math.nan, math.inf, -math.inf, 1e30, -1e30, 1e300, sys.float_info.max, 0.0, 5e-324]


def test_bad_input_sweep_every_allocator(allocators, model):
    """Every position of every input (and roll_d) set to NaN, +-inf, +-1e30, 1e300,
    DBL_MAX, 0 (u = 0 among them) and a subnormal: a status, deflections within
    the bounds, never an exception; non-finite -> invalid_input."""
    (x0, t0, p0, _), = reachable_cases(model, 1, seed=3)
    ub = allocators["ipopt"].problem.ubx
    with time_limit(240):
        for name, alloc in allocators.items():
            for bad in BAD_VALUES:
                for where, n in (("x", 12), ("tau_d", 4), ("delta_prev", 6), ("roll_d", 1)):
                    for i in range(n):
                        args = {"x": x0.copy(), "tau_d": t0.copy(), "delta_prev": p0.copy()}
                        roll = 0.0
                        if where == "roll_d":
                            roll = bad
                        else:
                            args[where][i] = bad
                        r = alloc.solve(args["x"], args["tau_d"], args["delta_prev"], roll_d=roll)
                        assert r.status in VALID, (name, where, i, bad, r.status)
                        d = np.asarray(r.delta)
                        assert d.shape == (6,) and np.all(np.isfinite(d)) and np.all(np.abs(d) <= ub), (name, where, i)
                        if not math.isfinite(bad):
                            assert r.status == "invalid_input", (name, where, i, bad, r.status)
                        if r.status == "converged":  # never a converged wrong answer
                            tau, rl = actuators(model, args["x"], d)
                            assert np.max(np.abs(tau - args["tau_d"]) / alloc_scales(alloc)) <= 1e-4
                            assert abs(rl - roll) <= 1e-8 * alloc_scales(alloc)[1]


def alloc_scales(alloc):
    return alloc.scales if isinstance(alloc, GeneratedAllocator) else alloc.problem.scales


def test_u_zero_is_invalid_input(allocators, model):
    (x0, t0, p0, _), = reachable_cases(model, 1, seed=4)
    for name, alloc in allocators.items():
        x = x0.copy()
        x[STATE.index("u")] = 0.0
        r = alloc.solve(x, t0, p0)
        assert r.status == "invalid_input" and "model" in r.reason, (name, r.status, r.reason)


@pytest.mark.parametrize("name", ["ipopt", "sqp", "generated"])
def test_wrong_shapes_name_the_argument(allocators, model, name):
    (x0, t0, p0, _), = reachable_cases(model, 1, seed=5)
    alloc = allocators[name]
    bad = [("x", dict(x=x0[:11])), ("x", dict(x=np.r_[x0, 0.0])), ("x", dict(x=np.array([]))),
           ("tau_d", dict(tau_d=t0[:3])), ("tau_d", dict(tau_d=np.r_[t0, 1.0])),
           ("delta_prev", dict(delta_prev=p0[:5])), ("delta_prev", dict(delta_prev=np.array([]))),
           ("delta_prev", dict(delta_prev=np.zeros((2, 6)))), ("x", dict(x="abc"))]
    for arg, kw in bad:
        args = {"x": x0, "tau_d": t0, "delta_prev": p0} | kw
        with pytest.raises(ValueError, match=arg):
            alloc.solve(args["x"], args["tau_d"], args["delta_prev"])
    # a column vector of the right length is fine
    assert alloc.solve(x0.reshape(-1, 1), t0, p0).status == "converged"


def test_a_wrong_delta_init_is_named_as_itself(allocators, model):
    """Ipopt's warm start is checked on its own: a bad delta_init is not blamed on delta_prev."""
    (x0, t0, p0, _), = reachable_cases(model, 1, seed=5)
    with pytest.raises(ValueError, match=r"^delta_init must have shape \(6,\)"):
        allocators["ipopt"].solve(x0, t0, p0, delta_init=p0[:5])
    assert allocators["ipopt"].solve(x0, t0, p0, delta_init=p0).status == "converged"


# --- saturation: converged, best fit, bounded ---------------------------------------------
def unreachable_sweep(model, scales, n=360, seed=1):
    """Half random-sign targets on all four axes, half one axis beyond reach (the
    rest of the target what delta_prev produces); factors 2, 5, 10, 30, 100, 1000."""
    rng = np.random.default_rng(seed)
    ub = np.array(model.params.deflection_limits)
    out = []
    for k in range(n):
        x = random_state(rng, model.params)
        prev = np.clip(rng.normal(0, 0.3, 6) * ub, -ub, ub)
        fac = [2, 5, 10, 30, 100, 1000][k % 6]
        if (k // 6) % 2 == 0:
            tau = rng.choice([-1.0, 1.0], 4) * fac * scales
        else:
            tau = actuators(model, x, prev)[0]
            i = int(rng.integers(4))
            tau[i] = rng.choice([-1.0, 1.0]) * fac * scales[i]
        out.append((x, tau, prev))
    return out


def test_unreachable_sweep_matches_ipopt(allocators, model):
    """>= 99 % of 360 unreachable targets within 1e-6 (relative) of Ipopt's objective
    (measured: 360/360, and 720/720 with seed 2); statuses 'unreachable' or
    'not_converged' only, >= 99 % 'unreachable' (measured 100 %); roll equality at
    round-off in every 'unreachable' result; the real iteration count within the bound."""
    ip, c = allocators["ipopt"], allocators["generated"]
    pr = ip.problem
    cases = unreachable_sweep(model, pr.scales)
    gaps, statuses, iters, worst_roll = [], [], [], 0.0
    for x, tau, prev in cases:
        ri, rc = ip.solve(x, tau, prev), c.solve(x, tau, prev)
        assert ri.status == "unreachable"
        gaps.append((rc.objective - ri.objective) / abs(ri.objective))
        statuses.append(rc.status)
        iters.append(rc.iterations)
        if rc.status == "unreachable":
            worst_roll = max(worst_roll, abs(actuators(model, x, rc.delta)[1]) / pr.moment_scale)
    gaps = np.array(gaps)
    frac = float(np.mean(gaps <= 1e-6))
    assert frac >= 0.99, f"only {frac:.3f} within 1e-6 of Ipopt (worst gap {gaps.max():.2e})"
    assert set(statuses) <= {"unreachable", "not_converged"}
    assert statuses.count("unreachable") >= 0.99 * len(cases), {s: statuses.count(s) for s in set(statuses)}
    assert worst_roll <= 1e-14
    # a real count, not a constant: at most 40 per start, two starts when saturated
    assert 1 <= min(iters) and max(iters) <= 80 and len(set(iters)) > 3


def test_sqp_allocator_is_the_c_solver(allocators, model):
    """SqpAllocator and the generated C give the same deflections bit for bit."""
    for x, t, d0, _ in reachable_cases(model, 10, seed=8):
        a, b = allocators["sqp"].solve(x, t, d0), allocators["generated"].solve(x, t, d0)
        assert a.delta.tobytes() == b.delta.tobytes() and a.status == b.status and a.iterations == b.iterations


def test_reachable_from_opposite_bounds(allocators, model):
    """Reachable targets, previous deflections at the opposite bounds (a far start
    along the curved valley of near-exact fits; the old sqpmethod ended 13 of 50
    'not_converged'): all converge, within 1e-8 of Ipopt's objective."""
    ip, c = allocators["ipopt"], allocators["generated"]
    ub = ip.problem.ubx
    bad = []
    for k, (x, t, _, d) in enumerate(reachable_cases(model, 50, seed=99)):
        prev = -np.sign(d) * ub
        ri, rc = ip.solve(x, t, prev), c.solve(x, t, prev)
        gap = (rc.objective - ri.objective) / abs(ri.objective)
        if rc.status != "converged" or gap > 1e-8:
            bad.append((k, rc.status, gap))
    assert not bad, bad
