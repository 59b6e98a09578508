"""Generate the self-contained C allocator, build it, and load it from Python.

``generate_allocator(model, out_dir, target="host")`` writes

* ``supercav_alloc_gen.c/.h``: CasADi-generated pure model functions of
  ``(delta, x)`` (forces, roll moment, Jacobians, Hessians; no state);
* ``supercav_alloc.h/.c``: the hand-written bounded SQP solver and its API
  (status codes, input checks, caller workspace, no static data);
* ``alloc_cases.h``, ``test_alloc.c``, ``test_threads.c``: reference cases solved
  by Ipopt, a program that checks and times the allocator in a pure C loop,
  and a two-thread reentrancy test; ``m7_main.c``: a bare-metal stub;
* ``Makefile`` for the chosen target (``host`` or ``cortex-m7``) and
  ``Makefile.host`` (the host rules, always).

Nothing is generated or compiled on import or when a solver is built.
"""

from __future__ import annotations

import ctypes
import hashlib
import json
import os
import shutil
import subprocess
import tempfile
import time
from pathlib import Path

import casadi as ca
import numpy as np

from ..allocation.ipopt_allocator import IpoptAllocator
from ..allocation.problem import (REACH_TOL, ROLL_TOL, AllocationProblem, AllocationWeights, check_inputs,
                                  check_vector)
from ..allocation.result import AllocationResult
from ..allocation.sqp_allocator import KKT_TOL, roll_projection
from .. import verify
from ..build import CACHE_WHAT, cache_folder, content_named_copy, find_c_compiler, load_made, run_make
from ..checks import count, flag, real_scalar, real_vector
from ..layout import STATE
from ..model import VehicleModel

__all__ = [
    "generate_allocator",
    "build_allocator",
    "GeneratedAllocator",
    "random_cases",
    "STATUS_NAMES",
    "find_c_compiler",
]

TEMPLATES = Path(__file__).resolve().parent / "templates"
STATUS_NAMES = {0: "converged", 1: "not_converged", 2: "clipped", 3: "invalid_input"}
# test programs and target stubs copied verbatim; Makefiles per target
TEMPLATE_FILES = ("test_alloc.c", "test_threads.c", "search_alloc.c", "m7_main.c")
TARGETS = {"host": "Makefile.host", "cortex-m7": "Makefile.cortex-m7"}


def random_cases(model: VehicleModel, n: int, seed: int = 0, max_deflection: float = 0.6):
    """Seeded random *reachable* allocation cases.

    States: u = V, sway/heave velocities up to ~0.5 m/s, rates up to 45 deg/s
    in yaw; targets are the forces of random deflections within
    ``max_deflection`` of the bounds (so reachable by construction);
    previous deflections are those perturbed.

    Returns
    -------
    xs (n, 12), taus (n, 4), prevs (n, 6)
    """
    rng = np.random.default_rng(seed)
    p = model.params
    ub = np.array(p.deflection_limits)
    problem = AllocationProblem(model)
    project = roll_projection(problem, steps=4)
    xs, taus, prevs = [], [], []
    for _ in range(n):
        x = STATE.pack(
            u=p.V,
            v=rng.normal(0, 0.2),
            w=rng.normal(0, 0.3),
            p=rng.normal(0, 0.05),
            q=rng.uniform(-0.8, 0.8),
            r=rng.normal(0, 0.05),
            phi=rng.normal(0, 0.02),
            theta=rng.normal(0, 0.05),
            psi=rng.uniform(-np.pi, np.pi),
        )
        d = rng.uniform(-max_deflection, max_deflection, 6) * ub
        # make the deflections satisfy the roll equality, so the target is reachable under it
        d = np.array(project(d, problem.pack(x, np.zeros(4), d))).ravel()
        tau, _ = model.actuators(x, d, *model.theta_args())  # nominal theta of a parametric model
        xs.append(x)
        taus.append(np.array(tau).ravel())
        prevs.append(np.clip(d + rng.normal(0, 0.02, 6), -ub, ub))
    return np.array(xs), np.array(taus), np.array(prevs)


# The closed-loop cases shipped with the generated C (speed and RTI checks): the
# 20 deg/s circle spin-up (3 s) and the disturbed circle at the maximum yaw rate
# (34 deg/s for the default vehicle; 3 s of it), every `CL_STRIDE`-th step.
CL_SCENARIOS = (("circle_20", 20.0, "none", 3.0), ("disturbed_circle", None, "paper", 3.0))
CL_STRIDE = 3


def closed_loop_cases(model: VehicleModel, stride: int = CL_STRIDE, scenario=None, build_dir=None):
    """Allocation inputs recorded from closed-loop runs (fast path).

    For every ``stride``-th control step of each of :data:`CL_SCENARIOS` (run with
    ``roll_hold="sample"``), the allocation's inputs as the closed loop forms them:
    the measured state (no noise in these scenarios), the control laws'
    ``tau_d``, the deflections applied over the previous step (warm start and
    regularisation target) and the roll-damping moment ``roll_d``.

    Returns
    -------
    dict with ``x`` (n, 12), ``tau`` (n, 4), ``prev`` (n, 6), ``roll`` (n,),
    ``next`` (n, 6, the deflections the closed loop applied: its C solver, converged) and ``source``
    (n,, index into :data:`CL_SCENARIOS`).
    """
    import math

    from ..physics.rigid_body import inertia
    from ..simulation.closed_loop import LOG, ClosedLoop
    from ..simulation.runner import simulate
    from ..simulation.scenario import load_scenario
    from ..allocation.trim import default_disturbed_yaw_rate

    base = scenario or load_scenario()
    J_xx = inertia(model.params)[0]
    out = {k: [] for k in ("x", "tau", "prev", "roll", "next", "source")}
    ides = [LOG.index(n) for n in ("F_h_d", "M_h_d", "F_L_d", "M_L_d")]
    for i, (_, rate, dist, dur) in enumerate(CL_SCENARIOS):
        y = math.radians(rate) if rate is not None else default_disturbed_yaw_rate(model)
        sc = base.with_(yaw_rate=y, duration=dur, disturbance=dist, noise_q=0.0)
        # allocation at the sampling instant, so that the inputs are exactly those of the
        # kept rows (the default mid-interval state needs the delay buffer, not kept)
        r = simulate(model, sc, build_dir=build_dir, closed_loop=ClosedLoop(model, sc, roll_hold="sample"))
        n = len(r.log)
        ks = np.arange(0, n, stride)
        xs = r.x[ks]
        S = {nm: xs[:, STATE.index(nm)] for nm in ("p", "phi")}
        roll = (-J_xx * (sc.roll_kp * S["p"] + sc.roll_kphi * S["phi"]) if sc.roll_feedback
                else np.zeros(len(ks)))
        out["x"].append(xs)
        out["tau"].append(r.log[ks][:, ides])
        out["prev"].append(r.delta[ks])
        out["roll"].append(roll)
        out["next"].append(r.delta[ks + 1])
        out["source"].append(np.full(len(ks), i))
    return {k: np.concatenate(v) for k, v in out.items()}


def _c_array(name: str, a: np.ndarray) -> str:
    a = np.atleast_2d(a)
    rows = ",\n  ".join("{" + ", ".join(f"{v:.17g}" for v in row) + "}" for row in a)
    return f"static const double {name}[{a.shape[0]}][{a.shape[1]}] = {{\n  {rows}\n}};\n"


QP_MAX_ITER = 40  # active-set changes per QP (6 bounds: a few suffice; the bound is for the worst case)
# active-set iterations of all the QPs of one SQP start: the bound on a call's work (2 starts).
# Reachable and saturated targets (2x-1000x) use at most 94 per call (measured,
# docs/allocation.md); only absurd inputs reach it, and end not_converged (flag 256).
QP_BUDGET = 500
# model evaluations (values, Jacobians, Hessians; line searches included) of one start
EVAL_BUDGET = 400
LS_MAX = 30  # line-search halvings per SQP iteration
RTI_ITER = 2  # SQP iterations per call in the real-time-iteration mode (measured: docs/allocation.md)
EXT_SOURCES = ("supercav_alloc.c", "supercav_alloc_gen.c", "supercav_alloc_casadi.c")  # what a graph links
LIBRARY_SOURCES = ("supercav_alloc.h", "supercav_alloc.c", "supercav_alloc_gen.c", "supercav_alloc_gen.h",
                   "supercav_alloc_casadi.c")


def select_variant(text: str, theta: bool) -> str:
    """The nominal or the theta variant of a C template.

    A line ending in ``/*@theta*/`` is kept (marker removed) only when the
    model functions take free model parameters, one ending in ``/*@nominal*/``
    only when they do not; the lines between ``/*@theta{*/`` and ``/*}@theta*/``
    (marker lines removed) only with theta. The nominal variant is the text the
    templates held before theta existed, byte for byte (same library hash, same
    cached build).
    """
    out, block = [], False
    for line in text.splitlines(keepends=True):
        s = line.rstrip("\n")
        if s == "/*@theta{*/":
            block = True
            continue
        if s == "/*}@theta*/":
            block = False
            continue
        if block and not theta:
            continue
        for mark, keep in ((" /*@theta*/", theta), (" /*@nominal*/", not theta)):
            if s.endswith(mark):
                if not keep:
                    break
                line = s[: -len(mark)] + line[len(s):]
        else:
            out.append(line)
    return "".join(out)


def write_library_sources(problem: AllocationProblem, out_dir: str | Path, max_iter: int = 40,
                          reach_tol: float = REACH_TOL) -> Path:
    """Write the five library sources (no test cases, no Makefile) into ``out_dir``.

    ``supercav_alloc_gen.c/.h``: CasADi code of the pure model functions
    (:meth:`AllocationProblem.model_functions`); ``supercav_alloc.c/.h`` and
    ``supercav_alloc_casadi.c``: the hand-written bounded solver and its CasADi
    external entry points, with the problem's constants substituted. A model
    with free model parameters (m0, sigma, C_x0) gets the theta variant of the
    templates (:func:`select_variant`): ``supercav_alloc_solve_theta`` and
    ``supercav_alloc_theta_ext`` take them at run time.
    """
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    if not (isinstance(max_iter, int) and max_iter >= 1):
        raise ValueError(f"max_iter must be an integer >= 1, got {max_iter!r}")
    funcs = problem.model_functions()
    cg = ca.CodeGenerator("supercav_alloc_gen.c", {"with_header": True, "casadi_int": "long long int"})
    for f in funcs:
        cg.add(f)
    cg.generate(str(out) + "/")
    sizes = [0, 0, 0, 0]
    for f in funcs:
        sizes = [max(a, b) for a, b in zip(sizes, (f.sz_arg(), f.sz_res(), f.sz_iw(), f.sz_w()))]
    model = problem.model
    subs = {
        "@MODEL@": Path(model.params.source).name if model.params.source else "(params)",
        "@MAX_ITER@": str(max_iter),
        "@RTI_ITER@": str(RTI_ITER),
        "@QP_MAX_ITER@": str(QP_MAX_ITER),
        "@QP_BUDGET@": str(QP_BUDGET),
        "@EVAL_BUDGET@": str(EVAL_BUDGET),
        "@LS_MAX@": str(LS_MAX),
        "@KKT_TOL@": repr(KKT_TOL),
        "@REACH_TOL@": repr(reach_tol),
        "@ROLL_TOL@": repr(ROLL_TOL),
        "@SZ_ARG@": str(sizes[0]),
        "@SZ_RES@": str(sizes[1]),
        "@SZ_IW@": str(sizes[2]),
        "@SZ_W@": str(sizes[3]),
        "@DELTA_MAX@": ", ".join(f"{v:.17g}" for v in problem.ubx),
        "@SCALE@": ", ".join(f"{v:.17g}" for v in problem.scales),
        "@WEIGHTS@": ", ".join(f"{v:.17g}" for v in problem.weights.w),
        "@MU@": f"{problem.weights.mu:.17g}",
        "@NTHETA@": str(len(problem.theta_model)),
        "@THETA_NOMINAL@": ", ".join(f"{v:.17g}" for v in problem.model_theta()),
        "@THETA_DOC@": ", ".join(f"{problem.theta.names[i]} [{problem.theta.units[i]}]" for i in problem.theta_model),
    }
    for name in ("supercav_alloc.h", "supercav_alloc.c", "supercav_alloc_casadi.c"):
        text = select_variant((TEMPLATES / name).read_text(), bool(problem.theta_model))
        for k, v in subs.items():
            text = text.replace(k, v)
        (out / name).write_text(text)
    return out


def generate_allocator(
    model: VehicleModel,
    out_dir: str | Path,
    max_iter: int = 40,
    weights: AllocationWeights | None = None,
    n_cases: int = 200,
    seed: int = 0,
    reach_tol: float = REACH_TOL,
    target: str = "host",
    cl_stride: int | None = CL_STRIDE,
    build_dir=None,
) -> Path:
    """Write the C allocator and its test programs into ``out_dir``.

    Returns the output folder. Reference solutions come from
    :class:`IpoptAllocator` (reachable random cases, :func:`random_cases`).
    ``target`` selects the Makefile: ``"host"`` (gcc, shared library, test
    programs, sanitizers) or ``"cortex-m7"`` (arm-none-eabi-gcc, newlib-nano,
    sizes and stack depth; it also keeps the host rules).
    """
    if target not in TARGETS:
        raise ValueError(f"target must be one of {sorted(TARGETS)}, got {target!r}")
    if not (isinstance(n_cases, int) and n_cases >= 1):
        raise ValueError(f"n_cases must be an integer >= 1, got {n_cases!r}")
    out = Path(out_dir)
    problem = AllocationProblem(model, weights)
    write_library_sources(problem, out, max_iter, reach_tol)
    for name in TEMPLATE_FILES:
        shutil.copy(TEMPLATES / name, out / name)
    shutil.copy(TEMPLATES / TARGETS[target], out / "Makefile")
    shutil.copy(TEMPLATES / TARGETS["host"], out / "Makefile.host")  # the host rules, whatever the target

    xs, taus, prevs = random_cases(model, n_cases, seed)
    ref = IpoptAllocator(model, weights, reach_tol=reach_tol)
    refs, objs = [], []
    for x, t, d0 in zip(xs, taus, prevs):
        r = ref.solve(x, t, d0)
        refs.append(r.delta)
        objs.append(r.objective)
    body = [
        "/* Reference cases: random reachable targets, solved by Ipopt (supercav_casadi). */",
        "#ifndef ALLOC_CASES_H\n#define ALLOC_CASES_H",
        f"#define ALLOC_NCASES {n_cases}",
        _c_array("alloc_x", xs),
        _c_array("alloc_tau", taus),
        _c_array("alloc_prev", prevs),
        _c_array("alloc_ref", np.array(refs)),
        "static const double alloc_ref_obj[%d] = {%s};" % (n_cases, ", ".join(f"{v:.17g}" for v in objs)),
    ]
    # closed-loop cases (speed of the converged and real-time modes on what a control loop asks)
    if cl_stride:
        cl = closed_loop_cases(model, cl_stride, build_dir=build_dir)
        n_cl = len(cl["x"])
        body += [
            "/* Closed-loop cases: allocation inputs recorded from fast-path runs (CL_SCENARIOS in",
            " * supercav_casadi/codegen/allocator.py: %s), every %d-th step; cl_next: the deflections"
            % (", ".join(c[0] for c in CL_SCENARIOS), cl_stride),
            " * the closed loop applied (the same C solver, converged mode, roll_hold = sample). */",
            f"#define ALLOC_NCL {n_cl}",
            _c_array("cl_x", cl["x"]), _c_array("cl_tau", cl["tau"]), _c_array("cl_prev", cl["prev"]),
            _c_array("cl_next", cl["next"]),
            "static const double cl_roll[%d] = {%s};" % (n_cl, ", ".join(f"{v:.17g}" for v in cl["roll"])),
        ]
    else:
        n_cl = 0
        body += ["#define ALLOC_NCL 0 /* no closed-loop cases (generate_allocator(cl_stride=None)) */"]
    body.append("#endif")
    (out / "alloc_cases.h").write_text("\n".join(body) + "\n")
    (out / "manifest.json").write_text(json.dumps({
        "model": str(model.params.source), "max_iter": max_iter, "qp_max_iter": QP_MAX_ITER,
        "qp_budget": QP_BUDGET, "eval_budget": EVAL_BUDGET, "ls_max": LS_MAX,
        "kkt_tol": KKT_TOL, "reach_tol": reach_tol, "target": target,
        "n_cases": n_cases, "seed": seed, "closed_loop_cases": n_cl, "closed_loop_stride": cl_stride,
        "rti_iter": RTI_ITER, "weights": {"w": list(problem.weights.w), "mu": problem.weights.mu},
        "generated_utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
    }, indent=2) + "\n")
    return out


def build_allocator(out_dir: str | Path, target: str = "all") -> Path:
    """Run ``make`` in a generated folder (raises RuntimeError with the compiler output)."""
    out = Path(out_dir)
    cc = find_c_compiler()
    if cc is None:
        raise RuntimeError("no C compiler (gcc or cc) on PATH")
    manifest = out / "manifest.json"
    if target == "all" and manifest.exists() and json.loads(manifest.read_text()).get("target") == "cortex-m7":
        if shutil.which("arm-none-eabi-gcc") is None:
            raise RuntimeError("the cortex-m7 Makefile needs arm-none-eabi-gcc on PATH "
                               "(Debian: apt-get install gcc-arm-none-eabi libnewlib-arm-none-eabi)")
    return run_make(out, target)


def compiled_allocator(problem: AllocationProblem, max_iter: int = 40, reach_tol: float = REACH_TOL,
                       build_dir=None) -> "GeneratedAllocator":
    """The C solver for ``problem``, built once into ``build_dir/alloc-<hash>``.

    The folder name is the hash of the five library sources, so the same model
    and options reuse one build and a changed one never loads stale code; a
    folder found under that name is used only if its sources still hash to its
    name and its library matches its build record (:mod:`supercav_casadi.verify`),
    else the library is rebuilt. Default folder: ``allocator/`` in the per-user
    compiled-code cache (:func:`supercav_casadi.build.cache_dir`; ``$SUPERCAV_CACHE`` overrides).
    """
    root = (verify.secure_folder(build_dir, "the allocator build folder") if build_dir is not None
            else cache_folder("allocator"))
    with tempfile.TemporaryDirectory(dir=root, prefix=".src-") as tmp:
        write_library_sources(problem, tmp, max_iter, reach_tol)
        h = hashlib.sha1(repr(_ALLOC_FLAGS).encode())  # the flags too: another build of the same C is another library
        for name in LIBRARY_SOURCES:
            h.update((Path(tmp) / name).read_bytes())
        digest = h.hexdigest()[:16]
        out = root / f"alloc-{digest}"
        lib = out / "libsupercav_alloc.so"
        try:
            _check_built(out, digest)
            return GeneratedAllocator(out, source=digest)
        except verify.Untrusted as exc:
            bad = exc if os.path.lexists(out) else None
        # a compiler is needed only when the build is not cached (a batch worker may have none)
        cc = find_c_compiler()
        if cc is None:
            if bad is not None:
                raise verify.Untrusted(bad.path, f"{bad.reason}; no C compiler (gcc or cc) on PATH to rebuild it")
            raise RuntimeError("SqpAllocator needs a C compiler (gcc or cc) on PATH to build its C solver")
        work = Path(tempfile.mkdtemp(dir=root, prefix=".build-"))
        try:
            for name in LIBRARY_SOURCES:
                shutil.copy(Path(tmp) / name, work / name)
            _compile_library(cc, work)
            data = (work / lib.name).read_bytes()
            try:
                os.replace(work, out)  # atomic: concurrent builders of the same hash are harmless
            except OSError:
                if not out.is_dir():
                    raise
                # a damaged folder, or one a concurrent builder just made, keeps its name: its
                # sources are put back and the library replaced (atomically: a concurrent
                # loader sees the old or the new file, and checks it against the record)
                for name in LIBRARY_SOURCES:
                    verify.atomic_bytes(out / name, (work / name).read_bytes())
                os.replace(work / lib.name, lib)
        finally:
            shutil.rmtree(work, ignore_errors=True)  # no half-built folder left in the cache
        verify.write_record(lib, digest, cc, list(_ALLOC_FLAGS), data=data)
    return GeneratedAllocator(out, source=digest)


_ALLOC_FLAGS = ("-std=c99", "-O2", "-ffp-contract=off", "-fPIC", "-Wall", "-Wextra", "-Werror")  # no fused multiply-add (build.py)


def _compile_library(cc: str, work: Path) -> None:
    """Compile the five library sources in ``work`` into ``libsupercav_alloc.so`` (file names relative to it)."""
    cmds = [[cc, *_ALLOC_FLAGS, "-Wpedantic", "-c", "supercav_alloc.c", "-o", "a.o"],
            [cc, *_ALLOC_FLAGS, "-Wno-unused-parameter", "-c", "supercav_alloc_gen.c", "-o", "g.o"],
            [cc, *_ALLOC_FLAGS, "-Wpedantic", "-c", "supercav_alloc_casadi.c", "-o", "e.o"],
            [cc, "-shared", "a.o", "g.o", "e.o", "-o", "libsupercav_alloc.so", "-lm"]]
    for cmd in cmds:
        proc = subprocess.run(cmd, cwd=work, capture_output=True, text=True)
        if proc.returncode != 0:
            verify.raise_if_disk_full(work, proc.stderr)
            raise RuntimeError(f"building the C solver failed ({' '.join(cmd)}):\n{proc.stderr}")


def _check_built(out: Path, digest: str) -> None:
    """A cached solver folder whose sources no longer hash to its name: :class:`~supercav_casadi.verify.Untrusted`
    (the closed loop compiles these sources into its own library)."""
    if not out.is_dir():
        raise verify.Untrusted(out, "missing")
    verify.check_private(out, CACHE_WHAT)
    h = hashlib.sha1(repr(_ALLOC_FLAGS).encode())
    try:
        for name in LIBRARY_SOURCES:
            h.update((out / name).read_bytes())
    except OSError:
        raise verify.Untrusted(out, "a source file is missing") from None
    if h.hexdigest()[:16] != digest:
        raise verify.Untrusted(out, "its sources do not hash to its name")


class _Info(ctypes.Structure):
    _fields_ = [
        ("tau", ctypes.c_double * 4),
        ("residual", ctypes.c_double * 4),
        ("roll", ctypes.c_double),
        ("stationarity", ctypes.c_double),
        ("objective", ctypes.c_double),
        ("lam_g", ctypes.c_double),
        ("lam_x", ctypes.c_double * 6),
        ("iterations", ctypes.c_int),
        ("qp_iterations", ctypes.c_int),
        ("exact_hessian_steps", ctypes.c_int),
        ("flags", ctypes.c_int),
        ("starts", ctypes.c_int),
        ("evaluations", ctypes.c_int),
    ]


class _Options(ctypes.Structure):
    _fields_ = [("delta_max", ctypes.POINTER(ctypes.c_double)), ("max_iter", ctypes.c_int), ("rti", ctypes.c_int)]


FLAGS = {1: "non-finite input", 2: "model forces not finite or out of range at these inputs",
         4: "target beyond 1e6 scales pulled in along its direction", 8: "SQP iteration limit",
         16: "line search found no decrease", 32: "QP Hessian not positive definite",
         64: f"roll equality not met within {ROLL_TOL:g} of the moment scale",
         128: "run-time deflection limits not finite or not > 0",
         256: f"a start's work budget spent ({QP_BUDGET} QP iterations or {EVAL_BUDGET} model evaluations)"}


def flag_text(flags: int) -> str:
    """The ``info.flags`` bits in words."""
    return "; ".join(t for b, t in FLAGS.items() if flags & b)


class GeneratedAllocator:
    """The generated C allocator, compiled and called through ctypes.

    The shared library is copied to a name unique to its contents before it is
    loaded: a library re-loaded under the same path would keep the old code.
    Each call uses its own workspace and output buffers (the C keeps no state),
    so one instance may be used from several threads; ctypes releases the GIL
    during the call.

    A library built for free model parameters (``n_theta > 0``) takes them as
    ``theta`` (the :attr:`AllocationProblem.theta_model` entries, order and
    units of ``theta_names``; default :attr:`theta_nominal`).
    """

    def __init__(self, out_dir: str | Path, library: str | Path | None = None, source: str | None = None):
        out = Path(out_dir)
        if library is not None or source is not None:  # a library with a record: loaded only if it matches
            lib = Path(library) if library is not None else out / "libsupercav_alloc.so"
            unique = content_named_copy(lib, source=source)
        else:  # a generated folder: (re)built with make unless its library matches the folder's sources
            unique = load_made(out, "libsupercav_alloc.so")
        self.folder = out
        self.library = unique  # the content-named copy (casadi.external loads it as well)
        self._lib = ctypes.CDLL(str(unique))
        self._lib.supercav_alloc_solve.restype = ctypes.c_int
        dbl = ctypes.POINTER(ctypes.c_double)
        self._lib.supercav_alloc_solve.argtypes = [dbl, dbl, dbl, dbl, ctypes.POINTER(_Info), ctypes.c_void_p]
        self._lib.supercav_alloc_solve_roll.restype = ctypes.c_int
        self._lib.supercav_alloc_solve_roll.argtypes = [dbl, dbl, ctypes.c_double, dbl, dbl,
                                                        ctypes.POINTER(_Info), ctypes.c_void_p]
        self._lib.supercav_alloc_solve_opt.restype = ctypes.c_int
        self._lib.supercav_alloc_solve_opt.argtypes = [dbl, dbl, ctypes.c_double, dbl, ctypes.POINTER(_Options), dbl,
                                                       ctypes.POINTER(_Info), ctypes.c_void_p]
        self._lib.supercav_alloc_workspace_size.restype = ctypes.c_ulong
        self.workspace_bytes = int(self._lib.supercav_alloc_workspace_size())
        arr = (ctypes.c_double * 6).in_dll(self._lib, "SUPERCAV_ALLOC_DELTA_MAX")
        self.ubx = np.array(arr[:])
        self.lbx = -self.ubx
        self.scales = np.array((ctypes.c_double * 4).in_dll(self._lib, "SUPERCAV_ALLOC_SCALE")[:])
        # the theta entry points exist only in a build with free model parameters
        self.n_theta = int(self._lib.supercav_alloc_theta_size()) if hasattr(self._lib, "supercav_alloc_theta_size") else 0
        self.theta_nominal = np.zeros(0)
        if self.n_theta:
            self.theta_nominal = np.array((ctypes.c_double * self.n_theta).in_dll(
                self._lib, "SUPERCAV_ALLOC_THETA_NOMINAL")[:])
            self._lib.supercav_alloc_solve_theta.restype = ctypes.c_int
            self._lib.supercav_alloc_solve_theta.argtypes = [dbl, dbl, ctypes.c_double, dbl, dbl,
                                                             ctypes.POINTER(_Options), dbl, ctypes.POINTER(_Info),
                                                             ctypes.c_void_p]

    def solve_raw(self, x, tau_d, delta_prev, roll_d: float | None = None, delta_max=None, rti: bool = False,
                  max_iter: int = 0, theta=None):
        """Call the C API. Returns (status code, delta, info).

        ``supercav_alloc_solve`` (or ``_solve_roll`` when ``roll_d`` is given)
        by default; ``supercav_alloc_solve_opt`` when run-time limits
        ``delta_max`` (6, rad), the real-time mode ``rti`` or an iteration bound
        ``max_iter`` (0: the default) are asked for; ``supercav_alloc_solve_theta``
        when ``theta`` (``n_theta`` free model parameters) is given. Raises
        ValueError (naming the argument) for a wrong shape (the C reads exactly
        12, 4, 6, and 6 and ``n_theta``, doubles) or anything that is not real
        numbers (:mod:`supercav_casadi.checks`); ``rti`` must be a bool and
        ``max_iter`` an int >= 0. ``roll_d = None`` (here only) selects the entry
        point without roll_d, ``supercav_alloc_solve`` (roll_d = 0 by definition).
        """
        xa, ta, pa, rd = check_inputs(x, tau_d, delta_prev, 0.0 if roll_d is None else roll_d)
        # NaN/inf limits or theta reach the C, which reports them as a status
        lim = real_vector("delta_max", delta_max, 6, finite=False) if delta_max is not None else None
        if theta is not None:
            if not self.n_theta:
                raise ValueError("theta: this C allocator was built for a model without free model parameters")
            th = real_vector("theta", theta, self.n_theta, finite=False)
        rti = flag("rti", rti)
        max_iter = count("max_iter", max_iter)
        dbl = ctypes.POINTER(ctypes.c_double)
        ws = ctypes.create_string_buffer(self.workspace_bytes + 16)
        delta = (ctypes.c_double * 6)()
        info = _Info()
        if theta is not None:
            opt = _Options(lim.ctypes.data_as(dbl) if lim is not None else None, int(max_iter), int(bool(rti)))
            s = self._lib.supercav_alloc_solve_theta(
                xa.ctypes.data_as(dbl), ta.ctypes.data_as(dbl), ctypes.c_double(rd), pa.ctypes.data_as(dbl),
                th.ctypes.data_as(dbl), ctypes.byref(opt), delta, ctypes.byref(info), ctypes.cast(ws, ctypes.c_void_p),
            )
        elif delta_max is not None or rti or max_iter:
            opt = _Options(lim.ctypes.data_as(dbl) if delta_max is not None else None, int(max_iter), int(bool(rti)))
            s = self._lib.supercav_alloc_solve_opt(
                xa.ctypes.data_as(dbl), ta.ctypes.data_as(dbl), ctypes.c_double(rd), pa.ctypes.data_as(dbl),
                ctypes.byref(opt), delta, ctypes.byref(info), ctypes.cast(ws, ctypes.c_void_p),
            )
        elif roll_d is None:
            s = self._lib.supercav_alloc_solve(
                xa.ctypes.data_as(dbl), ta.ctypes.data_as(dbl), pa.ctypes.data_as(dbl),
                delta, ctypes.byref(info), ctypes.cast(ws, ctypes.c_void_p),
            )
        else:
            s = self._lib.supercav_alloc_solve_roll(
                xa.ctypes.data_as(dbl), ta.ctypes.data_as(dbl), ctypes.c_double(rd),
                pa.ctypes.data_as(dbl), delta, ctypes.byref(info), ctypes.cast(ws, ctypes.c_void_p),
            )
        return s, np.array(delta[:]), info

    def solve(self, x, tau_d, delta_prev, delta_init=None, roll_d: float = 0.0, delta_max=None,
              rti: bool = False, max_iter: int = 0, theta=None) -> AllocationResult:
        """Same interface and result as :class:`IpoptAllocator.solve` (``delta_init`` is
        not used: the C warm-starts from ``delta_prev``). ``delta_max``: run-time
        deflection limits [rad] (default: the model file's); ``rti``: the
        real-time-iteration mode (a fixed small number of SQP iterations from
        ``delta_prev``, no second start; status from the KKT conditions at the
        returned point); ``max_iter``: the iteration bound (0: default);
        ``theta``: the free model parameters of a theta build (default nominal)."""
        t0 = time.perf_counter()
        roll_d = real_scalar("roll_d", roll_d, finite=False)  # None refused, as by every allocator
        if delta_init is not None:  # not used, but a bad one is still an error
            check_vector("delta_init", delta_init, 6)
        s, delta, info = self.solve_raw(x, tau_d, delta_prev, None if roll_d == 0.0 else roll_d,
                                        delta_max=delta_max, rti=rti, max_iter=max_iter, theta=theta)
        dt = time.perf_counter() - t0
        name = STATUS_NAMES.get(s, f"status {s}")
        status = {"clipped": "unreachable"}.get(name, name)
        why = flag_text(info.flags)
        reasons = {
            "converged": "",
            "not_converged": f"KKT conditions not met ({why or 'stopped'}) after {info.iterations} iterations",
            "unreachable": "target not reachable within the bounds: best feasible deflections"
                           + (f" ({why})" if why else ""),
            "invalid_input": "state, target, previous deflections or theta contain NaN or inf"
                             if info.flags & 1 else f"invalid input: {why}",
        }
        return AllocationResult(
            delta, np.array(info.tau[:]), np.array(info.residual[:]), float(info.roll), s == 0, status,
            reasons.get(status, name), int(info.iterations), dt, float(info.objective), "generated-c",
            float(info.lam_g), np.array(info.lam_x[:]),
        )
