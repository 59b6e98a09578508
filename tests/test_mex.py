"""The MATLAB/Octave MEX gateways of the generated controller and allocator, run in GNU Octave.

What is checked (GNU Octave's ``mkoctfile --mex``; skipped with a message without it):

* the controller bundle of the 20 deg/s circle with its gateway is built in Octave, and
  its example ``example_replay.m``, fed the recorded measured states of the
  Python fast path's first 1000 steps, gives the fast path's deflections and controller
  (adaptive) states to 1e-12 (measured: bit for bit, both on the same glibc libm), and
  every step's whole state z and status equal the C library's (ctypes) bit for bit;
* ``supercav codegen --controller --mex --build`` writes and builds the bundle, and the
  Python API writes the same gateway, help and build files (and the first rows of the
  same replay cases);
* the allocator's gateway solves reference cases (default, roll_d, run-time limits,
  real-time iteration) as ``supercav_alloc_solve_full`` through ctypes does, bit for bit;
* both gateways compile without a warning, also under the strict flags of the bundles'
  hand-written C (``-std=c99 -Wall -Wextra -Wpedantic -Werror``);
* the theta variant (a vehicle with free model parameters) passes ``opts.p_free`` on;
* a wrong size, type or option is an Octave error naming the argument (exit status 1,
  a one-line message), not a crash.

Without Octave, the files the gateways are made of are still checked (placeholders
filled, the text cases read back exactly, the help's layout that of z).
"""

from __future__ import annotations

import math
import re
import shutil
import subprocess

import numpy as np
import pytest

from supercav_casadi.allocation.c_solver import GeneratedAllocator
from supercav_casadi.build import STRICT
from supercav_casadi.cli import main as cli_main
from supercav_casadi.codegen.allocator import AllocatorTuning, generate_allocator
from supercav_casadi.codegen.controller import controller_layout, generate_controller
from supercav_casadi.codegen.mex import build_mex, find_octave, run_octave, write_controller_mex
from supercav_casadi.layout import STATE, Composite, Layout
from supercav_casadi.model import VehicleModel
from supercav_casadi.simulation.closed_loop import ClosedLoop
from supercav_casadi.simulation.runner import SimOptions, simulate
from supercav_casadi.simulation.scenario import load_scenario
from supercav_casadi.studies.presets import PATH_CONTROLLER

CC = shutil.which("gcc") or shutil.which("cc")
needs_octave = pytest.mark.skipif(
    find_octave() is None or CC is None,
    reason="GNU Octave with mkoctfile (apt-get install octave liboctave-dev) or a C compiler is missing: "
           "the MEX gateways are not built or run")
STEPS = 1000
YAW_DEG = 20.0
CTRL, Z0 = "supercav_controller_mex", "supercav_controller_mex('z0')"
MEX_FILES = ("supercav_controller_mex.c", "supercav_controller.m", "example_replay.m", "build_mex.m", "Makefile.mex")


def _strict(folder, gateway):
    """The hand-written gateway under the bundles' strict checks (build.STRICT), against Octave's mex.h."""
    inc = subprocess.run(["mkoctfile", "-p", "INCFLAGS"], capture_output=True, text=True, timeout=120).stdout.split()
    r = subprocess.run([CC, "-fsyntax-only", *STRICT, *inc, gateway], cwd=folder, capture_output=True, text=True,
                       timeout=120)
    assert r.returncode == 0 and not r.stderr, r.stderr


def _octave_ok(folder, code):
    r = run_octave(folder, code, timeout=600)
    assert r.returncode == 0, r.stdout + r.stderr
    return r


@pytest.fixture(scope="module")
def circle():
    return load_scenario(yaw_rate=math.radians(YAW_DEG), duration=STEPS * 0.001, controller=PATH_CONTROLLER)


@pytest.fixture(scope="module")
def ctrl_mex(tmp_path_factory, build_dir):
    """The controller bundle with its MEX gateway, written and built by the CLI (once for the module)."""
    out = tmp_path_factory.mktemp("ctrl_mex")
    assert cli_main(["codegen", "--controller", "--mex", "--build", "--out", str(out), "--steps", str(STEPS),
                     "--yaw-rate", str(YAW_DEG), "--build-dir", str(build_dir)]) == 0
    return out


@pytest.fixture(scope="module")
def replay(ctrl_mex):
    """example_replay.m's rows: delta (6), z_next (nz), status, one row per step."""
    out = ctrl_mex
    r = _octave_ok(out, "example_replay('replay_out.txt');")
    return r.stdout, np.loadtxt(out / "replay_out.txt")


@needs_octave
def test_octave_replay_of_the_circle_is_the_fast_path(model, circle, ctrl_mex, replay, build_dir):
    stdout, rows = replay
    cl = ClosedLoop(model, circle)
    Z = controller_layout(cl)
    ref = simulate(model, circle, SimOptions(build_dir=build_dir), closed_loop=cl)
    assert rows.shape == (STEPS, 6 + Z.size + 1)
    delta, z = rows[:, :6], rows[:, 6:6 + Z.size]
    status = rows[:, -1]
    assert np.all((status >= 0) & (status < 3)), np.unique(status)  # no rejected sample
    d_diff = float(np.max(np.abs(delta - ref.delta[1:STEPS + 1])))
    z_diff = float(np.max(np.abs(z[:, Z.span("controller")] - ref.adaptive[1:STEPS + 1])))
    print(f"Octave MEX replay of {STEPS} steps of the {YAW_DEG:g} deg/s circle: max |delta - fast path| = "
          f"{d_diff:.3e} rad, max |controller state - fast path| = {z_diff:.3e}")
    assert d_diff <= 1e-12 and z_diff <= 1e-12, (d_diff, z_diff)
    # the example's own report (recorded deflections) says the same
    m = re.search(r"(\d+) steps, max \|delta - recorded\| = (\S+) rad, (\d+) rejected", stdout)
    assert m and int(m[1]) == STEPS and float(m[2]) <= 1e-12 and int(m[3]) == 0, stdout
    # the deflections move: a replay of zeros would not be a test
    assert np.ptp(delta[:, 0]) > 1e-3


@needs_octave
def test_the_gateway_builds_without_warnings_and_reports_its_layout(model, circle, ctrl_mex):
    out = ctrl_mex
    build = (out / "build_mex.log").read_text()
    assert "warning" not in build.lower(), build
    _strict(out, "supercav_controller_mex.c")
    Z = controller_layout(ClosedLoop(model, circle))
    r = _octave_ok(out, "i = supercav_controller('info'); z0 = supercav_controller('z0'); "
                        "printf('%d %d %d %d %d\\n', i.nx, i.nz, i.ndelta, i.blocks.buffer, numel(z0)); "
                        "printf('%s\\n', i.status_names{[1 2 6]});")
    lines = r.stdout.split()
    lo, hi = Z.offset("buffer") + 1, Z.offset("buffer") + Z.block_size("buffer")
    assert lines[:6] == [str(STATE.size), str(Z.size), "6", str(lo), str(hi), str(Z.size)] and lines[6:] == [
        "evaluation_failed", "converged", "nonfinite_input"], r.stdout
    assert (out / "supercav_controller_mex.mex").exists()


@needs_octave
def test_the_python_api_writes_the_same_gateway(model, circle, ctrl_mex, tmp_path, build_dir):
    n = 20
    generate_controller(model, circle, tmp_path, steps=n, build_dir=build_dir, mex=True)
    for name in MEX_FILES:
        assert (tmp_path / name).read_bytes() == (ctrl_mex / name).read_bytes(), name
    cli = (ctrl_mex / "ctrl_cases.txt").read_text().splitlines()
    api = (tmp_path / "ctrl_cases.txt").read_text().splitlines()
    assert len(api) == len(cli) - STEPS + n and api[3:] == cli[3:3 + n]


def test_mex_build_without_octave_is_refused_in_one_line(tmp_path, capsys, monkeypatch):
    monkeypatch.setattr("supercav_casadi.codegen.mex.find_octave", lambda: None)
    out = tmp_path / "c"
    assert cli_main(["codegen", "--mex", "--build", "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--mex --build needs GNU Octave" in err[0], err
    assert not out.exists()


CTRL_BAD = [  # (call, identifier, message)
    (f"{CTRL}(zeros(11, 1), 0, 0, {Z0})", "x_meas", "x_meas must have 12 elements, got 11"),
    (f"{CTRL}(zeros(12, 1), 'a', 0, {Z0})", "t", "t must be a real double array"),
    (f"{CTRL}(zeros(12, 1), 0, 1i, {Z0})", "command", "command must be a real double array"),
    (f"{CTRL}(zeros(12, 1), 0, [1 2], {Z0})", "command", "command must be a scalar, got 2 elements"),
    (f"{CTRL}(single(zeros(12, 1)), 0, 0, {Z0})", "x_meas", "x_meas must be a real double array"),
    (f"{CTRL}(sparse(zeros(12, 1)), 0, 0, {Z0})", "x_meas", "x_meas must be a real double array"),
    (f"{CTRL}(zeros(12, 1), 0, 0, zeros(3))", "z", "z must have "),
    (f"{CTRL}('z1')", "query", "the query must be 'z0' or 'info'"),
    (f"{CTRL}(1, 2)", "nargin", "got 2 arguments"),
    (f"[a, b, c, d] = {CTRL}(zeros(12, 1), 0, 0, {Z0})", "nargout", "at most 3 outputs"),
]
ALLOC_BAD = [
    ("supercav_alloc_mex(zeros(12, 1), zeros(5, 1), zeros(6, 1))", "tau_d", "tau_d must have 4 elements, got 5"),
    ("supercav_alloc_mex(zeros(12, 1), zeros(4, 1), zeros(6, 1), [1 2])", "roll_d",
     "roll_d must be a scalar, got 2 elements"),
    ("supercav_alloc_mex(zeros(12, 1), zeros(4, 1), zeros(6, 1), 0, struct('rtii', 1))", "opts",
     "opts.rtii is not an option (known: delta_max, max_iter, rti)"),
    ("supercav_alloc_mex(zeros(12, 1), zeros(4, 1), zeros(6, 1), 0, struct('max_iter', 2.5))", "opts",
     "opts.max_iter must be a whole number in [0, 1e+06]"),
    ("supercav_alloc_mex(zeros(12, 1), zeros(4, 1), zeros(6, 1), 0, struct('delta_max', 1))", "opts",
     "opts.delta_max must have 6 elements, got 1"),
    ("supercav_alloc_mex(zeros(12, 1), zeros(4, 1), zeros(6, 1), 0, 7)", "opts", "opts must be a 1 x 1 struct"),
    ("supercav_alloc_mex('delta')", "query", "query must be 'delta_max'"),
    ("supercav_alloc_mex(zeros(12, 1), zeros(4, 1))", "nargin", "got 2 arguments"),
]


def _named_errors(folder, cases, prefix):
    """Each bad call in one Octave run (try/catch: identifier and message), then the first one uncaught:
    an error exits with status 1 and one line naming the argument; a crash would end the run early."""
    code = "".join(f"try; {call}; disp('no error'); catch e; printf('%s|%s\\n', e.identifier, e.message); end; "
                   for call, _, _ in cases) + "disp('all caught'); " + cases[0][0]
    r = run_octave(folder, code, timeout=300)
    lines = r.stdout.splitlines()
    assert lines[-1] == "all caught" and len(lines) == len(cases) + 1, r.stdout + r.stderr
    for line, (call, ident, message) in zip(lines, cases):
        assert line.split("|", 1)[0] == f"supercav:{prefix}:{ident}" and message in line.split("|", 1)[1], (call, line)
    err = [ln for ln in r.stderr.splitlines() if ln.strip()]
    assert r.returncode == 1 and err == [f"error: {cases[0][0].split('(')[0]}: {cases[0][2]}"], r.stderr


@needs_octave
def test_bad_input_to_the_controller_is_a_named_error(ctrl_mex):
    """Called directly (through the .m wrapper Octave adds its "called from" lines)."""
    _named_errors(ctrl_mex, CTRL_BAD, "controller")


@needs_octave
def test_a_nonfinite_sample_is_rejected_not_kept(ctrl_mex):
    """NaN in x_meas: status 4, z passed through bit for bit (the C API's contract, through the gateway)."""
    out = ctrl_mex
    r = _octave_ok(out, "z = supercav_controller('z0'); [d, z1, s] = supercav_controller(nan(12, 1), 0, 0, z); "
                        "printf('%d %d %d\\n', s, isequal(z1, z), isequal(d, z(1:6)));")
    assert r.stdout.split() == ["4", "1", "1"], r.stdout


@pytest.fixture(scope="module")
def alloc_mex(model, tmp_path_factory):
    out = generate_allocator(model, tmp_path_factory.mktemp("alloc_mex"), n_cases=6, tuning=AllocatorTuning(cl_stride=None), mex=True)
    assert build_mex(out) == out / "supercav_alloc_mex.mex"
    assert "warning" not in (out / "build_mex.log").read_text().lower()
    _strict(out, "supercav_alloc_mex.c")
    return out


@needs_octave
def test_octave_allocator_is_the_c_solve_bit_for_bit(alloc_mex):
    out = alloc_mex
    _octave_ok(out, "example_alloc('alloc_out.txt'); C = load('alloc_cases.txt'); rows = zeros(3, 7);"
                    "[d, s] = supercav_allocator(C(1, 1:12), C(1, 13:16), C(1, 17:22), 150.0); rows(1, :) = [d', s];"
                    "o = struct('delta_max', 0.5 * supercav_allocator('delta_max'));"
                    "[d, s] = supercav_allocator(C(2, 1:12), C(2, 13:16), C(2, 17:22), 0, o); rows(2, :) = [d', s];"
                    "[d, s, i] = supercav_allocator(C(3, 1:12), C(3, 13:16), C(3, 17:22), 0, struct('rti', 1));"
                    "rows(3, :) = [d', s]; fid = fopen('alloc_opts.txt', 'w');"
                    "fprintf(fid, '%.17g %.17g %.17g %.17g %.17g %.17g %.17g\\n', rows'); fclose(fid);"
                    "printf('%d %s\\n', i.iterations, i.status_name);")
    C = np.loadtxt(out / "alloc_cases.txt", comments="%")
    got, opts = np.loadtxt(out / "alloc_out.txt"), np.loadtxt(out / "alloc_opts.txt")
    g = GeneratedAllocator(out)
    for k, row in enumerate(C):
        s, d, _ = g.solve_raw(row[:12], row[12:16], row[16:22])
        np.testing.assert_array_equal(got[k, :6], d, err_msg=f"case {k}")
        assert got[k, 6] == s
        assert np.max(np.abs(d - row[22:28])) < 1e-4  # and they are Ipopt's solutions, to its tolerance
    calls = [dict(roll_d=150.0), dict(delta_max=0.5 * g.ubx), dict(rti=True)]
    for k, kw in enumerate(calls):
        s, d, _ = g.solve_raw(C[k, :12], C[k, 12:16], C[k, 16:22], **kw)
        np.testing.assert_array_equal(opts[k, :6], d, err_msg=str(kw))
        assert opts[k, 6] == s
    assert np.all(np.abs(opts[1, :6]) <= 0.5 * g.ubx)


@needs_octave
def test_bad_input_to_the_allocator_is_a_named_error(alloc_mex):
    _named_errors(alloc_mex, ALLOC_BAD, "alloc")


@needs_octave
def test_the_theta_build_takes_the_free_parameters(tmp_path):
    """A vehicle with free model parameters: the gateway's opts.p_free is supercav_alloc_solve_full's p_free.

    ~12 s of CPU (the theta variant compiled twice, for Octave and for ctypes): the only test of
    the gateway's p_free branch."""
    out = generate_allocator(VehicleModel.from_file(None, free=("m0", "sigma", "C_x0")), tmp_path, n_cases=1,
                             tuning=AllocatorTuning(cl_stride=None), mex=True)
    build_mex(out)
    g = GeneratedAllocator(out)
    p_free = g.p_free_nominal * np.array([1.04, 0.9, 1.1])
    row = np.loadtxt(out / "alloc_cases.txt", comments="%", ndmin=2)[0]
    r = _octave_ok(out, "C = load('alloc_cases.txt'); [d, s] = supercav_alloc_mex(C(1, 1:12), C(1, 13:16), "
                        f"C(1, 17:22), 0, struct('p_free', [{' '.join(f'{v:.17g}' for v in p_free)}]));"
                        "printf('%.17g ', [d; s]);")
    got = np.array(r.stdout.split(), float)
    s, d, _ = g.solve_raw(row[:12], row[12:16], row[16:22], p_free=p_free)
    np.testing.assert_array_equal(got[:6], d)
    assert got[6] == s
    assert not np.array_equal(d, g.solve_raw(row[:12], row[12:16], row[16:22])[1])  # p_free is read
    r = run_octave(out, "supercav_alloc_mex(zeros(12, 1), zeros(4, 1), zeros(6, 1), 0, struct('p_free', 1))")
    assert r.returncode == 1 and "opts.p_free must have 3 elements, got 1" in r.stderr, r.stderr


# ------------------------------------------------------------------ without Octave


def test_the_gateway_files_are_filled_and_the_cases_read_back_exactly(tmp_path):
    Z = Composite("z", applied=Layout("a", tuple(f"d{i}" for i in range(6)), ("rad",) * 6, ("",) * 6),
                  empty=Layout("e", (), (), ()), pending=Layout("p", ("pending",), ("1",), ("",)))
    rng = np.random.default_rng(3)
    X, T, D = rng.normal(size=(5, 12)) * 1e3, np.arange(5) * 1e-3, rng.normal(size=(5, 6)) / 7
    write_controller_mex(tmp_path, Z, "test scenario", X, T, D, 0.1)
    for name in MEX_FILES:
        assert not re.search(r"@[A-Z_]+@", (tmp_path / name).read_text()), name
    C = np.loadtxt(tmp_path / "ctrl_cases.txt", comments="%")
    np.testing.assert_array_equal(C, np.column_stack([T, np.full(5, 0.1), X, D]))
    helptext = (tmp_path / "supercav_controller.m").read_text()
    # 1-based inclusive ranges; an empty block is first:first-1
    assert "applied      z(1:6)" in helptext and "empty        z(7:6)" in helptext and "pending      z(7:7)" in helptext
    gw = (tmp_path / "supercav_controller_mex.c").read_text()
    assert '{"applied", "empty", "pending"}' in gw and "{{1, 6}, {7, 6}, {7, 7}}" in gw


def test_mex_must_be_a_bool(model, tmp_path):
    with pytest.raises(ValueError, match="mex must be True or False"):
        generate_controller(model, load_scenario(), tmp_path, steps=1, mex="yes")
    with pytest.raises(ValueError, match="mex must be True or False"):
        generate_allocator(model, tmp_path, n_cases=1, mex=1)


def test_build_mex_needs_the_gateway(tmp_path):
    with pytest.raises(ValueError, match="no build_mex.m"):
        build_mex(tmp_path)
