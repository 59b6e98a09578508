"""Tests of the generated, self-contained C allocator (supercav_casadi.codegen).

One folder is generated (500 reference cases) and built once per module; the
library is loaded through ctypes (:class:`GeneratedAllocator`) and compared with
:class:`IpoptAllocator`. No timing is asserted anywhere.
"""

from __future__ import annotations

import json
import math
import re
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest

CC = shutil.which("gcc") or shutil.which("cc")
pytestmark = pytest.mark.skipif(CC is None, reason="no C compiler (gcc or cc) on PATH: cannot build the generated C")

from supercav_casadi.allocation.ipopt_allocator import IpoptAllocator  # noqa: E402
from supercav_casadi.cli import main  # noqa: E402
from supercav_casadi.allocation.c_solver import STATUS_NAMES, GeneratedAllocator  # noqa: E402
from supercav_casadi.codegen.allocator import build_allocator, generate_allocator, random_cases  # noqa: E402
from supercav_casadi.layout import DEFLECTIONS, STATE  # noqa: E402

N_CASES = 500
GENERATED = ("supercav_alloc.h", "supercav_alloc.c", "supercav_alloc_gen.c", "supercav_alloc_gen.h",
             "supercav_alloc_casadi.c", "test_alloc.c", "test_threads.c", "search_alloc.c", "m7_main.c", "alloc_cases.h",
             "Makefile",
             "Makefile.host")
STRICT = ["-std=c99", "-O2", "-Wall", "-Wextra", "-Wpedantic", "-Werror"]
# the generated file: strict too, except the one warning CasADi's generator is known to leave
GEN_STRICT = ["-std=c99", "-O2", "-Wall", "-Wextra", "-Werror", "-Wno-unused-parameter"]


@pytest.fixture(scope="module")
def gen_dir(model, tmp_path_factory):
    out = tmp_path_factory.mktemp("alloc_c")
    generate_allocator(model, out, n_cases=N_CASES)
    build_allocator(out)
    return out


@pytest.fixture(scope="module")
def c_alloc(gen_dir):
    return GeneratedAllocator(gen_dir)


@pytest.fixture(scope="module")
def ipopt(model):
    return IpoptAllocator(model)


@pytest.fixture(scope="module")
def cases(model):
    """Seeded reachable cases, a different seed from the generated reference cases (seed 0)."""
    return random_cases(model, N_CASES, seed=777)


def within_bounds(delta, ub):
    delta = np.asarray(delta)
    return delta.shape == (6,) and bool(np.all(np.isfinite(delta)) and np.all(delta <= ub) and np.all(delta >= -ub))


# --- the generated folder ------------------------------------------------------
def test_generated_files(gen_dir):
    for name in GENERATED:
        assert (gen_dir / name).is_file(), name
    assert (gen_dir / "libsupercav_alloc.so").is_file()
    assert (gen_dir / "test_alloc").is_file()
    for name in GENERATED:
        assert not re.search(r"@[A-Z_]+@", (gen_dir / name).read_text()), f"unsubstituted placeholder in {name}"
    cases_h = (gen_dir / "alloc_cases.h").read_text()
    assert f"#define ALLOC_NCASES {N_CASES}" in cases_h


def test_header_documents_status_codes(gen_dir):
    h = (gen_dir / "supercav_alloc.h").read_text()
    codes = {"SUPERCAV_ALLOC_CONVERGED": 0, "SUPERCAV_ALLOC_NOT_CONVERGED": 1,
             "SUPERCAV_ALLOC_CLIPPED": 2, "SUPERCAV_ALLOC_INVALID_INPUT": 3}
    comment = h.split("*/", 1)[0]
    for name, value in codes.items():
        assert re.search(rf"{name}\s*=\s*{value}\b", h), name
        # documented in the leading comment block, with an explanation
        m = re.search(rf"{name}\s+(\S.*)", comment)
        assert m and len(m.group(1)) > 10, name
    assert STATUS_NAMES == {0: "converged", 1: "not_converged", 2: "clipped", 3: "invalid_input"}
    assert "malloc" in comment.lower()  # "no malloc" is part of the contract


def test_no_malloc_no_casadi_headers(gen_dir):
    for name in ("supercav_alloc.c", "supercav_alloc_gen.c"):
        text = (gen_dir / name).read_text()
        assert not re.search(r"\b(malloc|calloc|realloc)\s*\(", text), name
    for name in ("supercav_alloc.c", "supercav_alloc_gen.c", "supercav_alloc.h", "supercav_alloc_gen.h", "test_alloc.c",
                 "test_threads.c", "search_alloc.c"):
        for inc in re.findall(r"#\s*include\s*[<\"]([^>\"]+)[>\"]", (gen_dir / name).read_text()):
            assert "casadi" not in inc.lower(), (name, inc)
            assert inc in {"math.h", "stdio.h", "stdlib.h", "string.h", "stdarg.h", "time.h", "float.h", "pthread.h",
                           "supercav_alloc.h", "supercav_alloc_gen.h", "alloc_cases.h"}, (name, inc)
    # the library itself: libm only (no stdio, no stdlib)
    for inc in re.findall(r"#\s*include\s*[<\"]([^>\"]+)[>\"]", (gen_dir / "supercav_alloc.c").read_text()):
        assert inc in {"math.h", "supercav_alloc.h", "supercav_alloc_gen.h"}, inc


def test_strict_compile(gen_dir, tmp_path):
    """The solver and the test program compile with -std=c99 -Wall -Wextra -Wpedantic -Werror,
    the CasADi file with -Wall -Wextra -Werror -Wno-unused-parameter."""
    obj = tmp_path / "wrapper.o"
    r = subprocess.run([CC, *STRICT, "-fPIC", "-c", str(gen_dir / "supercav_alloc.c"), "-o", str(obj)],
                       capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    gen_obj = tmp_path / "gen.o"
    r = subprocess.run([CC, *GEN_STRICT, "-fPIC", "-c", str(gen_dir / "supercav_alloc_gen.c"), "-o", str(gen_obj)],
                       capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    exe = tmp_path / "test_alloc_strict"
    r = subprocess.run([CC, *STRICT, f"-I{gen_dir}", str(gen_dir / "test_alloc.c"), str(obj), str(gen_obj),
                        "-o", str(exe), "-lm"], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    assert exe.is_file()


# --- agreement with Ipopt ------------------------------------------------------
def test_c_agrees_with_ipopt(model, c_alloc, ipopt, cases):
    pr = ipopt.problem
    np.testing.assert_array_equal(c_alloc.ubx, pr.ubx)
    np.testing.assert_allclose(c_alloc.scales, pr.scales, rtol=1e-15)
    xs, taus, prevs = cases
    assert len(xs) >= 500
    statuses, bad = [], []
    for k, (x, t, d0) in enumerate(zip(xs, taus, prevs)):
        s, delta, info = c_alloc.solve_raw(x, t, d0)
        statuses.append(s)
        assert within_bounds(delta, pr.ubx), k
        ref = ipopt.solve(x, t, d0)
        assert ref.success, (k, ref.reason)
        err = float(np.max(np.abs(delta - ref.delta)))
        if err > 1e-5:
            gap = abs(info.objective - ref.objective) / max(abs(ref.objective), 1e-300)
            if gap > 1e-6:
                bad.append((k, err, gap))
        # the reported residual is the model's, recomputed at the returned delta
        tau, roll = model.actuators(x, delta, np.zeros(0))
        np.testing.assert_allclose(np.array(info.residual[:]), np.array(tau).ravel() - t, rtol=0,
                                   atol=1e-9 * pr.force_scale)
        assert abs(float(roll)) <= 1e-8 * pr.moment_scale, k
    counts = {c: statuses.count(c) for c in set(statuses)}
    assert counts == {0: len(xs)}, f"status counts {counts}"
    assert not bad, f"{len(bad)} disagreements, e.g. {bad[:3]}"


def test_solve_wrapper_result(c_alloc, cases):
    xs, taus, prevs = cases
    r = c_alloc.solve(xs[0], taus[0], prevs[0])
    assert r.success and r.status == "converged" and r.reason == "" and r.solver == "generated-c"


# --- unreachable and invalid inputs --------------------------------------------
def _unreachable(cases, scales, n=60):
    xs, _, prevs = cases
    rng = np.random.default_rng(5)
    return [(xs[k], rng.choice([-2.0, 2.0], 4) * scales, prevs[k]) for k in range(n)]


def test_unreachable_within_bounds_and_not_converged_status(c_alloc, cases):
    """Never status 0 for an unreachable target, and the deflections stay within the bounds."""
    for k, (x, t, d0) in enumerate(_unreachable(cases, c_alloc.scales)):
        s, delta, info = c_alloc.solve_raw(x, t, d0)
        assert s in (1, 2), (k, s)
        assert within_bounds(delta, c_alloc.ubx), (k, delta)
        assert np.max(np.abs(np.array(info.residual[:])) / c_alloc.scales) > 0.5


def test_unreachable_is_clipped(c_alloc, cases):
    """Unreachable: CLIPPED (2, converged to the best feasible fit) on every case
    (the old Gauss-Newton sqpmethod C reached it on about half at 20 iterations)."""
    statuses = [c_alloc.solve_raw(x, t, d0)[0] for x, t, d0 in _unreachable(cases, c_alloc.scales)]
    counts = {c: statuses.count(c) for c in set(statuses)}
    assert counts == {2: len(statuses)}, f"status counts {counts}"


@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf], ids=["nan", "+inf", "-inf"])
def test_non_finite_input_every_position(c_alloc, cases, bad):
    xs, taus, prevs = cases
    ub = c_alloc.ubx
    n = 0
    for k in range(3):
        for where, size in (("x", STATE.size), ("tau_d", 4), ("delta_prev", DEFLECTIONS.size)):
            for i in range(size):
                args = {"x": xs[k].copy(), "tau_d": taus[k].copy(), "delta_prev": prevs[k].copy()}
                args[where][i] = bad
                s, delta, info = c_alloc.solve_raw(args["x"], args["tau_d"], args["delta_prev"])
                assert s == 3, (where, i, s)
                assert within_bounds(delta, ub), (where, i, delta)
                if where != "delta_prev":  # the fallback is delta_prev clipped
                    np.testing.assert_array_equal(delta, np.clip(args["delta_prev"], -ub, ub))
                assert all(math.isnan(v) for v in info.residual[:])
                r = c_alloc.solve(args["x"], args["tau_d"], args["delta_prev"])
                assert r.status == "invalid_input" and not r.success
                n += 1
    assert n == 3 * 22


@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf], ids=["nan", "+inf", "-inf"])
def test_invalid_previous_fallback_is_zero(c_alloc, cases, bad):
    """Header: INVALID_INPUT -> delta is delta_prev clipped to the bounds, 0 where non-finite."""
    xs, taus, prevs = cases
    ub = c_alloc.ubx
    for i in range(DEFLECTIONS.size):
        p = prevs[0].copy()
        p[i] = bad
        s, delta, _ = c_alloc.solve_raw(xs[0], taus[0], p)
        assert s == 3
        np.testing.assert_array_equal(delta, np.clip(np.where(np.isfinite(p), p, 0.0), -ub, ub))


def test_out_of_range_previous_is_clipped(c_alloc, cases):
    xs, taus, _ = cases
    ub = c_alloc.ubx
    prev = np.array([1e300, -1e300, 10.0, -10.0, math.nan, math.nan])
    s, delta, _ = c_alloc.solve_raw(xs[0], taus[0], prev)
    assert s == 3
    np.testing.assert_array_equal(delta, [ub[0], -ub[1], ub[2], -ub[3], 0.0, 0.0])
    s, delta, _ = c_alloc.solve_raw(xs[0], taus[0], 3.0 * ub)  # finite: a real solve
    assert s in (0, 1, 2) and within_bounds(delta, ub)


# --- the compiled test program -------------------------------------------------
def test_c_test_program(gen_dir):
    r = subprocess.run(["./test_alloc", "2"], cwd=gen_dir, capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stdout + r.stderr
    line = [ln for ln in r.stdout.splitlines() if ln.strip().startswith("{")][-1]
    rep = json.loads(line)
    assert rep["cases"] == N_CASES
    assert rep["disagree"] == 0
    assert rep["not_converged"] == 0
    assert rep["out_of_bounds"] == 0
    assert rep["bad_status"] == 0
    assert rep["solves_timed"] == 2 * N_CASES
    assert rep["max_delta_err_rad"] <= 1e-5


# --- regeneration and re-loading -----------------------------------------------
def test_regenerated_library_is_really_loaded(model, c_alloc, cases, tmp_path_factory):
    """max_iter=1 in a new folder, loaded in the same process: its own code runs."""
    out = tmp_path_factory.mktemp("alloc_c_iter1")
    generate_allocator(model, out, max_iter=1, n_cases=5)
    build_allocator(out)
    assert "#define SUPERCAV_ALLOC_MAX_ITER 1\n" in (out / "supercav_alloc.h").read_text()
    one = GeneratedAllocator(out)
    xs, taus, prevs = cases
    s1 = [one.solve_raw(x, t, d0)[0] for x, t, d0 in zip(xs[:100], taus[:100], prevs[:100])]
    s10 = [c_alloc.solve_raw(x, t, d0)[0] for x, t, d0 in zip(xs[:100], taus[:100], prevs[:100])]
    assert s1.count(1) > 0, "max_iter=1 never reports NOT_CONVERGED: old library reused or no convergence check"
    assert set(s1) <= {0, 1}
    assert set(s10) == {0}  # the first library is still the 40-iteration one
    assert one._lib._name != c_alloc._lib._name


def test_regenerated_same_folder_is_really_loaded(model, cases, tmp_path_factory):
    """Re-generate into the SAME folder: the content-hashed copy makes the new code load."""
    out = tmp_path_factory.mktemp("alloc_c_same")
    generate_allocator(model, out, max_iter=1, n_cases=5)
    build_allocator(out)
    first = GeneratedAllocator(out)
    xs, taus, prevs = (a[:60] for a in cases)
    s_first = [first.solve_raw(x, t, d0)[0] for x, t, d0 in zip(xs, taus, prevs)]
    assert 1 in s_first
    generate_allocator(model, out, max_iter=40, n_cases=5)
    build_allocator(out)
    assert "#define SUPERCAV_ALLOC_MAX_ITER 40\n" in (out / "supercav_alloc.h").read_text()
    second = GeneratedAllocator(out)
    s_second = [second.solve_raw(x, t, d0)[0] for x, t, d0 in zip(xs, taus, prevs)]
    assert set(s_second) == {0}, "the re-generated library did not replace the old one"
    # the old handle still runs the old code
    assert [first.solve_raw(x, t, d0)[0] for x, t, d0 in zip(xs, taus, prevs)] == s_first


# --- CLI -------------------------------------------------------------------------
def test_cli_codegen(tmp_path, capsys):
    out = tmp_path / "cg"
    rc = main(["codegen", "--out", str(out), "--cases", "5", "--json"])
    msg = json.loads(capsys.readouterr().out)
    assert rc == 0
    assert Path(msg["out"]) == out
    for name in GENERATED:
        assert (out / name).is_file(), name
        assert name in msg["files"]
    assert "#define ALLOC_NCASES 5" in (out / "alloc_cases.h").read_text()
    assert "built" not in msg


def test_cli_codegen_target(model, tmp_path, capsys):
    """--target picks the Makefile; the host rules are always there; a bad target is refused."""
    out = tmp_path / "m7"
    assert main(["codegen", "--out", str(out), "--cases", "2", "--target", "cortex-m7", "--json"]) == 0
    capsys.readouterr()
    mk = (out / "Makefile").read_text()
    assert "-mcpu=cortex-m7 -mfpu=fpv5-d16 -mfloat-abi=hard" in mk and "nano.specs" in mk
    assert "-fsanitize" in (out / "Makefile.host").read_text()
    assert json.loads((out / "manifest.json").read_text())["target"] == "cortex-m7"
    # the host library still builds from the cortex-m7 folder (through Makefile.host)
    g = GeneratedAllocator(out)
    xs, taus, prevs = random_cases(model, 1, seed=1)
    assert g.solve_raw(xs[0], taus[0], prevs[0])[0] == 0
    host = tmp_path / "host"
    assert main(["codegen", "--out", str(host), "--cases", "2", "--json"]) == 0
    capsys.readouterr()
    assert "-mcpu" not in (host / "Makefile").read_text()
    assert main(["codegen", "--out", str(tmp_path / "x"), "--target", "avr"]) == 2  # usage error, not a traceback
    err = capsys.readouterr().err
    assert "--target" in err and "avr" in err
    assert not (tmp_path / "x").exists()


def test_cached_c_solver_loads_without_a_compiler(model, tmp_path, monkeypatch):
    """A batch worker may have no compiler: a C solver already in the cache loads without
    one; a missing one is refused with a message naming the compiler, and leaves no
    half-built folder behind."""
    from supercav_casadi.allocation.problem import AllocationProblem
    from supercav_casadi import build
    from supercav_casadi.allocation import c_solver as al

    problem = AllocationProblem(model)
    first = al.compiled_allocator(problem, build_dir=tmp_path)
    monkeypatch.setattr(build, "find_c_compiler", lambda: None)
    again = al.compiled_allocator(problem, build_dir=tmp_path)
    xs, taus, prevs = random_cases(model, 1, seed=3)
    assert np.array_equal(first.solve_raw(xs[0], taus[0], prevs[0])[1], again.solve_raw(xs[0], taus[0], prevs[0])[1])
    with pytest.raises(RuntimeError, match="C compiler"):
        al.compiled_allocator(problem, max_iter=7, build_dir=tmp_path)  # another hash: not cached
    assert not list(tmp_path.glob(".build-*"))
