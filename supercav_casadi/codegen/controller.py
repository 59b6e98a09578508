"""The whole controller as generated C: ``supercav codegen --controller``.

One control step of the closed loop without the plant: measured state, time
and command in; six deflections, the controller's updated state and a status
out. It is the simulator's own step (:class:`~supercav_casadi.simulation.closed_loop.ClosedLoop`):
``pre`` (guidance, sliding-mode and RBFNN laws, their state updates, the
mid-interval prediction) and the bounded C allocator, composed in CasADi and
generated as C; the allocator's hand-written C is compiled with it.

The controller's state ``z`` (:func:`controller_layout`) is what the loop
carries besides the plant: the deflections applied over the last step, the
control law's adaptive state, the guidance state and the delay buffer of
cavity records (the controller's model of the cavity memory), plus a flag
``pending``: from the second call on, the call first pushes the cavity record
of its measured state and the last deflections into the buffer (the loop pushes
it at the end of its step, from the plant's new state: with noise-free
measurements the two are the same numbers).

``generate_controller(model, scenario, out_dir)`` writes
``supercav_ctrl_gen.c/.h`` (CasADi), ``supercav_controller.c/.h`` (the C API,
hand-written template), the allocator's library sources, ``ctrl_cases.h``
(a recorded fast-path run to replay), ``test_controller.c``,
``test_ctrl_threads.c``, ``Makefile`` and ``manifest.json``.
"""

from __future__ import annotations

import ctypes
import json
import shutil
import time
from pathlib import Path

import casadi as ca
import numpy as np

from ..allocation.c_sources import write_library_sources
from ..layout import STATE, Composite, Layout
from ..model import VehicleModel
from ..simulation.closed_loop import APPLIED, ClosedLoop
from ..simulation.runner import SimOptions, _noise, simulate
from ..simulation.scenario import Scenario
from ..build import load_made, run_make
from ..checks import real_scalar, real_vector
from .allocator import TEMPLATES, _c_array
from .mex import write_controller_mex

__all__ = ["controller_layout", "controller_function", "generate_controller", "GeneratedController",
           "CTRL_STATUS_NAMES", "REJECTED"]

PENDING = Layout("pending", ("pending",), ("1",), ("1: push the record of this call's measured state first",))
# 3, 4 and -1: the sample was rejected, the state passed through and the last deflections held
CTRL_STATUS_NAMES = {0: "converged", 1: "not_converged", 2: "clipped", 3: "invalid_input", 4: "nonfinite_input",
                     -1: "evaluation_failed"}
REJECTED = (3, 4, -1)
CTRL_TEMPLATES = ("supercav_controller.h", "supercav_controller.c")
CTRL_COPIES = ("test_controller.c", "test_ctrl_threads.c", "m7_ctrl_main.c")
# the folder's Makefile per target; Makefile.host (the host rules) is written whatever the target
CTRL_TARGETS = {"host": "Makefile.controller", "cortex-m7": "Makefile.controller-cortex-m7"}


def controller_layout(cl: ClosedLoop) -> Composite:
    """The controller's state z: applied deflections, adaptive state, guidance state,
    delay buffer (K+1 cavity records) and the ``pending`` flag."""
    return Composite("ctrl_z", applied=APPLIED, controller=cl.ctrl.state_layout, guidance=cl.guidance.state_layout,
                     buffer=cl.delay.block, pending=PENDING)


def _check_loop(cl: ClosedLoop) -> None:
    if cl.free_layout.size:
        raise ValueError(f"the generated controller is built for the nominal vehicle; this loop has free parameters "
                         f"{cl.free_layout.names} (build it without free=...)")
    if cl.allocator != "c":
        raise ValueError("the generated controller needs the C allocator (allocator='c')")


def controller_function(cl: ClosedLoop, build_dir=None) -> ca.Function:
    """``ctrl_step(x_meas, t, command, z) -> (delta, z_next, status)``.

    ``command``: the commanded yaw rate [rad/s] of the yaw-rate guidance (the guidance
    state is set to it); ignored by the LOS guidance. ``status``: the allocator's
    (0 converged, 1 not converged, 2 clipped, 3 invalid input). ``build_dir``: where the
    C solver the graph calls is built (:meth:`ClosedLoop.c_solver`).
    """
    _check_loop(cl)
    Z = controller_layout(cl)
    x = ca.MX.sym("x_meas", STATE.size)
    t = ca.MX.sym("t")
    command = ca.MX.sym("command")
    z = Z.sym(ca.MX)
    B = Z.split(z)
    pushed = cl.delay.push(B["buffer"], cl.model.cavity_record(x, B["applied"], cl.model.p_free_nominal))
    buf = [ca.if_else(B["pending"] > 0.5, a, b) for a, b in zip(pushed, B["buffer"])]
    guidance = command if cl.guidance.kind == "yaw_rate" else B["guidance"]
    d, status, nxt = cl.controller_graph(x, t, {"applied": B["applied"], "controller": B["controller"],
                                                "guidance": guidance, "buffer": buf}, build_dir)
    z_next = Z.join(applied=d, controller=nxt["controller"], guidance=nxt["guidance"], buffer=buf, pending=1.0)
    return ca.Function("supercav_ctrl_step", [x, t, command, z], [d, z_next, status],
                       ["x_meas", "t", "command", "z"], ["delta", "z_next", "status"])


def initial_controller_state(cl: ClosedLoop, xc0) -> np.ndarray:
    """z at the first call from the loop's initial state ``xc0`` (``pending`` = 0: the
    initial buffer already holds the record of the initial state)."""
    B = cl.layout.split(np.asarray(xc0, float))
    z = controller_layout(cl).join(applied=B["applied"], controller=B["controller"], guidance=B["guidance"],
                                   buffer=B["buffer"], pending=np.zeros(PENDING.size))
    return np.asarray(z, float).ravel()


def _record_run(model, cl: ClosedLoop, scenario: Scenario, build_dir=None):
    """A fast-path run of the loop: (measured x (N, 12), t (N,), delta applied at each step (N, 6), z0).

    The measured state is what the loop's controller saw: the plant state with the
    run's yaw-rate noise sample added to q (the same stream the runner draws). A replay
    of the true states instead differs from the first step of a noisy run (by the
    controller's response to the noise: up to 1.2e-2 rad over the 4400 steps of the
    Section 4.3 path at 0.25 deg/s), although the controller computes the same numbers.
    """
    res = simulate(model, scenario, SimOptions(build_dir=build_dir), closed_loop=cl)
    if res.stopped:
        raise RuntimeError(f"the recorded run stopped: {res.stopped}")
    n = len(res.log)
    x = np.array(res.x[:n], float)
    x[:, STATE.index("q")] += _noise(scenario, scenario.n_steps)[:n]
    return x, res.t[:n], res.delta[1:n + 1], initial_controller_state(cl, cl.initial_state(
        yaw_rate=scenario.yaw_rate))


def generate_controller(model: VehicleModel, scenario: Scenario, out_dir, steps: int = 2000,
                        build_dir=None, target: str = "host", mex: bool = False) -> Path:
    """Write the generated controller and its test programs into ``out_dir`` (see the module docstring).

    The replay cases are ``steps`` control steps of the scenario's fast-path run.
    ``target``: ``"host"`` (gcc: library, replay, threads, sanitizers, qemu-arm) or
    ``"cortex-m7"`` (arm-none-eabi-gcc, newlib-nano: ``m7_ctrl.elf``, sizes, stack
    usage and call graph); both folders keep the host rules in ``Makefile.host``.
    ``mex``: also write the MATLAB/Octave MEX gateway, its build files and the replay
    cases as text (:func:`~supercav_casadi.codegen.mex.write_controller_mex`).
    """
    if not isinstance(mex, bool):
        raise ValueError(f"mex must be True or False, got {mex!r}")
    if not (isinstance(steps, int) and not isinstance(steps, bool) and steps >= 1):
        raise ValueError(f"steps must be an integer >= 1, got {steps!r}")
    if target not in CTRL_TARGETS:
        raise ValueError(f"target must be one of {sorted(CTRL_TARGETS)}, got {target!r}")
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    sc = scenario.with_(duration=steps * scenario.dt)
    cl = ClosedLoop(model, sc)
    _check_loop(cl)
    fn = controller_function(cl, build_dir)
    write_library_sources(cl.problem, out)
    cg = ca.CodeGenerator("supercav_ctrl_gen.c", {"with_header": True, "casadi_int": "long long int"})
    cg.add(fn)
    cg.generate(str(out) + "/")
    X, T, D, z0 = _record_run(model, cl, sc, build_dir)
    Z = controller_layout(cl)
    subs = {"@NZ@": str(Z.size), "@NX@": str(STATE.size), "@SZ_ARG@": str(fn.sz_arg()), "@SZ_RES@": str(fn.sz_res()),
            "@SZ_IW@": str(fn.sz_iw()), "@SZ_W@": str(fn.sz_w()), "@APPLIED@": str(Z.offset("applied")),
            "@SCENARIO@": f"{sc.controller}, {sc.guidance} guidance, dt = {sc.dt} s",
            "@Z0@": ", ".join(f"{v:.17g}" for v in z0)}
    for name in CTRL_TEMPLATES:
        text = (TEMPLATES / name).read_text()
        for k, v in subs.items():
            text = text.replace(k, v)
        (out / name).write_text(text)
    for name in CTRL_COPIES:
        shutil.copy(TEMPLATES / name, out / name)
    shutil.copy(TEMPLATES / CTRL_TARGETS[target], out / "Makefile")
    shutil.copy(TEMPLATES / CTRL_TARGETS["host"], out / "Makefile.host")
    command = sc.yaw_rate
    body = ["/* Replay cases: a fast-path closed-loop run (supercav_casadi), measured states (the",
            " * plant state, the yaw-rate noise added to q), times and the deflections the loop",
            " * applied; the command is the yaw rate [rad/s]. */",
            "#ifndef CTRL_CASES_H\n#define CTRL_CASES_H", f"#define CTRL_NSTEPS {len(T)}",
            f"static const double ctrl_command = {command:.17g};",
            _c_array("ctrl_x", X), _c_array("ctrl_delta", D),
            "static const double ctrl_t[%d] = {%s};" % (len(T), ", ".join(f"{v:.17g}" for v in T)), "#endif"]
    (out / "ctrl_cases.h").write_text("\n".join(body) + "\n")
    if mex:
        write_controller_mex(out, Z, subs["@SCENARIO@"], X, T, D, command)
    (out / "manifest.json").write_text(json.dumps({
        "model": str(model.params.source), "scenario": str(sc.source), "controller": sc.controller,
        "guidance": sc.guidance, "yaw_rate_rad_s": sc.yaw_rate, "dt": sc.dt, "nz": Z.size,
        "z_layout": list(Z.names), "steps": len(T), "rti_iter": cl.rti_iter, "roll_hold": cl.roll_hold,
        "target": target, "mex": mex,
        "generated_utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
    }, indent=2) + "\n")
    return out


def build_controller(out_dir, target: str = "all") -> Path:
    """``make`` in a generated controller folder (RuntimeError with the compiler output)."""
    return run_make(out_dir, target)


class GeneratedController:
    """The generated controller's library through ctypes (``supercav_controller_step``).

    ``step(x_meas, t, command, z) -> (delta, z_next, status)``; each call has its own
    workspace (the C keeps no state), so an instance may be shared between threads.
    A sample with NaN or inf in ``x_meas``, ``t``, ``command`` or ``z`` reaches the C,
    which rejects it with status 4 (``nonfinite_input``): ``z_next`` is ``z`` bit for
    bit and ``delta`` the last applied deflections (:data:`REJECTED` statuses).
    Anything that is not real numbers of the right shape is a ValueError naming
    the argument (:mod:`supercav_casadi.checks`).
    """

    def __init__(self, out_dir):
        if not isinstance(out_dir, (str, Path)) or not str(out_dir):
            raise ValueError(f"out_dir must be a folder path, got {out_dir!r}")
        out = Path(out_dir)
        # (re)built with make unless the library matches its build record and the folder's
        # sources; loaded under a name of its bytes (a re-loaded path would keep the old code)
        unique = load_made(out, "libsupercav_controller.so")
        self._lib = ctypes.CDLL(str(unique))
        dbl = ctypes.POINTER(ctypes.c_double)
        f = self._lib.supercav_controller_step
        f.restype = ctypes.c_int
        f.argtypes = [dbl, ctypes.c_double, ctypes.c_double, dbl, dbl, dbl, ctypes.c_void_p]
        self._lib.supercav_controller_workspace_size.restype = ctypes.c_ulong
        self.ws_bytes = int(self._lib.supercav_controller_workspace_size())
        self.nz = int(ctypes.c_int.in_dll(self._lib, "SUPERCAV_CTRL_NZ_VALUE").value)
        self.z0 = np.array((ctypes.c_double * self.nz).in_dll(self._lib, "SUPERCAV_CTRL_Z0")[:])

    def step(self, x_meas, t: float, command: float, z):
        x = real_vector("x_meas", x_meas, STATE.size, finite=False)
        tt = real_scalar("t", t, finite=False)
        cmd = real_scalar("command", command, finite=False)
        zi = real_vector("z", z, self.nz, finite=False)
        dbl = ctypes.POINTER(ctypes.c_double)
        d = np.empty(6)
        zo = np.empty(self.nz)
        ws = ctypes.create_string_buffer(self.ws_bytes + 16)
        s = self._lib.supercav_controller_step(x.ctypes.data_as(dbl), tt, cmd, zi.ctypes.data_as(dbl),
                                               d.ctypes.data_as(dbl), zo.ctypes.data_as(dbl),
                                               ctypes.cast(ws, ctypes.c_void_p))
        return d, zo, int(s)
