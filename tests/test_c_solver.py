"""The run-time C solver (supercav_casadi.allocation.c_solver): one entry point, one compile step.

* every C entry point (``supercav_alloc_solve``, ``_solve_roll``, ``_solve_opt``,
  ``_solve_theta``) is a thin wrapper of ``supercav_alloc_solve_full``, the one that
  Python binds: called through ctypes on the same inputs, each gives the same status,
  deflections and diagnostics, bit for bit, as ``GeneratedAllocator.solve_raw``;
* the CasADi externals: ``supercav_alloc_solve_ext`` (the one the closed loop calls) and its
  thin wrappers ``supercav_alloc_ext``, ``_opt_ext``, ``_theta_ext`` give what ``solve_raw`` gives
  on the same inputs, bit for bit, in both build variants;
* a build without free model parameters does not read ``p_free`` (NaN there changes nothing);
* the closed loop and its C solver are compiled by the one compile step with the same
  code flags, and both go to ``--build-dir`` when one is given (the cache stays empty).
"""

from __future__ import annotations

import ctypes
import math

import numpy as np
import pytest

from supercav_casadi import build, verify
from supercav_casadi.allocation.c_solver import LIBRARY, _Info, _Options, compiled_allocator
from supercav_casadi.allocation.problem import AllocationProblem
from supercav_casadi.codegen.allocator import random_cases
from supercav_casadi.model import VehicleModel
from supercav_casadi.simulation.closed_loop import ClosedLoop
from supercav_casadi.simulation.runner import FastRunner
from supercav_casadi.simulation.scenario import load_scenario

pytestmark = pytest.mark.skipif(build.find_c_compiler() is None, reason="the C solver needs gcc or cc on PATH")

DBL = ctypes.POINTER(ctypes.c_double)
INFO_FIELDS = [name for name, _ in _Info._fields_]


@pytest.fixture(scope="module")
def solvers(model, build_dir):
    pmodel = VehicleModel.from_file(None, free=("m0", "sigma", "C_x0"))
    return {"nominal": compiled_allocator(AllocationProblem(model), build_dir=build_dir),
            "p_free": compiled_allocator(AllocationProblem(pmodel), build_dir=build_dir)}


@pytest.fixture(scope="module")
def inputs(model):
    """Reachable cases and the same cases with targets 3x beyond (saturated: the second start)."""
    xs, taus, prevs = random_cases(model, 8, seed=21)
    return [(x, t, d) for x, t, d in zip(xs, taus, prevs)] + [(x, 3.0 * t, d) for x, t, d in zip(xs, taus, prevs)]


def _arr(v):
    return np.ascontiguousarray(v, dtype=float)


def _wrapper(c, name, x, tau, prev, roll_d=0.0, opt=None, p_free=None):
    """Call the C entry point ``name`` with its own arguments: (status, delta, info)."""
    f = getattr(c._lib, name)
    f.restype = ctypes.c_int
    x, tau, prev = _arr(x), _arr(tau), _arr(prev)
    ws = ctypes.create_string_buffer(c.workspace_bytes + 16)
    delta, info = (ctypes.c_double * 6)(), _Info()
    head = [x.ctypes.data_as(DBL), tau.ctypes.data_as(DBL)]
    tail = [delta, ctypes.byref(info), ctypes.cast(ws, ctypes.c_void_p)]
    if name == "supercav_alloc_solve":
        s = f(*head, prev.ctypes.data_as(DBL), *tail)
    elif name == "supercav_alloc_solve_roll":
        s = f(*head, ctypes.c_double(roll_d), prev.ctypes.data_as(DBL), *tail)
    elif name == "supercav_alloc_solve_opt":
        s = f(*head, ctypes.c_double(roll_d), prev.ctypes.data_as(DBL), opt, *tail)
    else:  # supercav_alloc_solve_theta
        s = f(*head, ctypes.c_double(roll_d), prev.ctypes.data_as(DBL), _arr(p_free).ctypes.data_as(DBL), opt, *tail)
    return s, np.array(delta[:]), info


def _same(a, b):
    """Same status, deflections and every diagnostic, bit for bit (NaNs included)."""
    (sa, da, ia), (sb, db, ib) = a, b
    assert sa == sb and da.tobytes() == db.tobytes()
    assert ctypes.sizeof(_Info) == 168  # no padding: the bytes are the fields
    assert bytes(ia) == bytes(ib), [n for n in INFO_FIELDS if bytes(memoryview(ia)) != bytes(memoryview(ib))]


@pytest.mark.parametrize("variant", ["nominal", "p_free"])
def test_every_entry_point_is_the_one_python_binds(solvers, inputs, variant):
    c = solvers[variant]
    lim = np.full(6, math.radians(12.0))
    n_called = 0
    for k, (x, t, d) in enumerate(inputs):
        _same(_wrapper(c, "supercav_alloc_solve", x, t, d), c.solve_raw(x, t, d))
        _same(_wrapper(c, "supercav_alloc_solve_roll", x, t, d, roll_d=2.5), c.solve_raw(x, t, d, roll_d=2.5))
        _same(_wrapper(c, "supercav_alloc_solve_opt", x, t, d, roll_d=-1.0, opt=None), c.solve_raw(x, t, d, -1.0))
        opt = _Options(lim.ctypes.data_as(DBL), k % 4, k % 2)
        _same(_wrapper(c, "supercav_alloc_solve_opt", x, t, d, roll_d=1.0, opt=ctypes.byref(opt)),
              c.solve_raw(x, t, d, 1.0, delta_max=lim, max_iter=k % 4, rti=bool(k % 2)))
        n_called += 4
        if variant == "p_free":
            th = c.p_free_nominal * (1.0 + 0.03 * np.array([1.0, -1.0, 0.5]))
            _same(_wrapper(c, "supercav_alloc_solve_theta", x, t, d, roll_d=1.0, opt=ctypes.byref(opt), p_free=th),
                  c.solve_raw(x, t, d, 1.0, delta_max=lim, max_iter=k % 4, rti=bool(k % 2), p_free=th))
            # p_free = NULL in the one entry point: the model file's values
            _same(_wrapper(c, "supercav_alloc_solve_theta", x, t, d, p_free=c.p_free_nominal), c.solve_raw(x, t, d, 0.0))
            n_called += 2
    assert n_called == len(inputs) * (6 if variant == "p_free" else 4)
    statuses = {c.solve_raw(x, t, d)[0] for x, t, d in inputs}
    assert statuses >= {0, 2}  # reachable and saturated targets both compared (else the test checks less)


@pytest.mark.parametrize("variant", ["nominal", "p_free"])
def test_every_casadi_external_is_the_one_solve_entry_point(solvers, inputs, variant):
    import casadi as ca

    c = solvers[variant]
    ext = {n: ca.external(n, str(c.library)) for n in
           ("supercav_alloc_solve_ext", "supercav_alloc_ext", "supercav_alloc_opt_ext", "supercav_alloc_theta_ext")
           if variant == "p_free" or n != "supercav_alloc_theta_ext"}
    one = ext["supercav_alloc_solve_ext"]
    assert one.name_in()[-1] == "p_free" and one.size_in(6) == (c.n_theta, 1)
    lim = np.full(6, math.radians(12.0))
    th = c.p_free_nominal * (1.0 + 0.03 * np.array([1.0, -1.0, 0.5])[: c.n_theta])

    def same(out, raw):
        s, d, info = raw
        assert np.array(out[0]).ravel().tobytes() == d.tobytes()
        assert float(out[1]) == s and float(out[2]) == info.iterations
        if len(out) > 3:
            st = float(out[3])
            assert st == info.stationarity or (math.isnan(st) and math.isnan(info.stationarity))

    for k, (x, t, d) in enumerate(inputs[::3]):
        n = k % 3  # converged, RTI with 1 and 2 iterations
        raw = c.solve_raw(x, t, d, 1.0, delta_max=lim, rti=n > 0, max_iter=n, p_free=th if c.n_theta else None)
        same(one(x, t, d, 1.0, lim, n, th), raw)
        same(ext["supercav_alloc_opt_ext"](x, t, d, 1.0, lim, n), c.solve_raw(x, t, d, 1.0, delta_max=lim,
                                                                             rti=n > 0, max_iter=n))
        same(ext["supercav_alloc_ext"](x, t, d, 0.0), c.solve_raw(x, t, d))
        if c.n_theta:
            same(ext["supercav_alloc_theta_ext"](x, t, d, 1.0, lim, n, th), raw)


def test_a_nominal_build_does_not_read_theta(solvers, inputs):
    c = solvers["nominal"]
    assert c.n_theta == 0 and not hasattr(c._lib, "supercav_alloc_solve_theta")
    nan = np.full(3, np.nan)
    for x, t, d in inputs[:4]:
        xa, ta, pa = _arr(x), _arr(t), _arr(d)
        ws = ctypes.create_string_buffer(c.workspace_bytes + 16)
        delta, info = (ctypes.c_double * 6)(), _Info()
        s = c._solve(xa.ctypes.data_as(DBL), ta.ctypes.data_as(DBL), ctypes.c_double(0.0), pa.ctypes.data_as(DBL),
                     nan.ctypes.data_as(DBL), None, delta, ctypes.byref(info), ctypes.cast(ws, ctypes.c_void_p))
        _same((s, np.array(delta[:]), info), c.solve_raw(x, t, d))
        assert s == 0


def test_the_loop_and_its_c_solver_follow_build_dir(model, tmp_path, monkeypatch):
    """With a build folder, the closed loop's library and the C solver it calls are both
    compiled there by the one compile step (same code flags, build records); the per-user
    cache is not touched."""
    monkeypatch.setenv("SUPERCAV_CACHE", str(tmp_path / "cache"))
    bd = tmp_path / "bd"
    cl = ClosedLoop(model, load_scenario(yaw_rate=math.radians(20.0), duration=0.05))
    fr = FastRunner(cl, chunk=5, build_dir=bd)
    assert not (tmp_path / "cache").exists() or not any((tmp_path / "cache").rglob("*.so"))
    (solver,) = bd.glob("alloc-*")
    assert fr.library.parent == bd and fr.library.name.startswith("cl_loop-")
    # the chunk is a run-time argument of the loop: another chunk is the same library, not compiled again
    mtime = fr.library.stat().st_mtime_ns
    assert FastRunner(cl, chunk=7, build_dir=bd).library == fr.library and fr.library.stat().st_mtime_ns == mtime
    assert len(list(bd.glob("*.so"))) == 1
    assert cl.c_solver(bd).folder == solver and (solver / LIBRARY).is_file()
    for lib in (fr.library, solver / LIBRARY):
        rec = verify.read_record(lib)
        assert rec["flags"][:len(build.CC_FLAGS)] == list(build.CC_FLAGS), rec["flags"]
        verify.verify(lib, source=rec["source"])
    # the solver's files are compiled into the loop with their checks: both records list them
    loop_flags, solver_flags = (set(verify.read_record(lib)["flags"]) for lib in (fr.library, solver / LIBRARY))
    assert {f for f in solver_flags if ": " in f} <= loop_flags


@pytest.mark.parametrize("controller", [False, True])
def test_codegen_passes_build_dir_on(tmp_path, monkeypatch, controller):
    """``supercav codegen --build-dir DIR`` (its recorded closed-loop runs compile): the folder
    reaches the generator, checked private first (a folder others may write is refused)."""
    from supercav_casadi.cli import main
    from supercav_casadi.codegen import allocator as cg_alloc
    from supercav_casadi.codegen import controller as cg_ctrl

    seen = {}

    def fake(model, *args, **kw):
        seen.update(kw)
        out = tmp_path / "out"
        out.mkdir(exist_ok=True)
        return out

    monkeypatch.setattr(cg_ctrl if controller else cg_alloc, "generate_controller" if controller else
                        "generate_allocator", fake)
    argv = ["codegen", "--out", str(tmp_path / "out"), "--build-dir", str(tmp_path / "bd"), "--json"]
    assert main(argv + (["--controller"] if controller else [])) == 0
    assert seen["build_dir"] == str(tmp_path / "bd")
    (tmp_path / "open").mkdir(mode=0o777)
    (tmp_path / "open").chmod(0o777)
    seen.clear()
    assert main(["codegen", "--out", str(tmp_path / "out2"), "--build-dir", str(tmp_path / "open")]) == 2
    assert not seen
