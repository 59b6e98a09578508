"""The run-time C solver of the allocation: compiled once per problem, loaded, called through ctypes.

:func:`compiled_allocator` compiles the five library sources of
:mod:`.c_sources` with the package's one compile step
(:func:`supercav_casadi.build.compile_library`) into a content-hashed,
verified build folder; :class:`GeneratedAllocator` loads that library, or one
that ``make`` built in a generated bundle (``supercav codegen``), and calls its
one solve entry point, ``supercav_alloc_solve_full(x, tau_d, roll_d,
delta_prev, p_free, opt, delta, info, ws)``: p_free (the free model parameters,
NULL for the model file's values) and the options (run-time deflection limits
[rad], iteration bound, real-time mode) are optional. The C's other entry
points (``supercav_alloc_solve``, ``_solve_roll``, ``_solve_opt``,
``_solve_theta``) are thin wrappers of it for callers in C.
"""

from __future__ import annotations

import ctypes
import time
from pathlib import Path

import numpy as np

from ..build import BuildWords, compile_library, content_named_copy, load_made
from ..checks import count, flag, real_scalar, real_vector
from .c_sources import EVAL_BUDGET, LIBRARY_CHECKS, QP_BUDGET, library_sources
from .problem import REACH_TOL, ROLL_TOL, AllocationProblem, check_inputs, check_vector
from .result import AllocationResult

__all__ = ["compiled_allocator", "GeneratedAllocator", "STATUS_NAMES", "FLAGS", "flag_text", "LIBRARY"]

LIBRARY = "libsupercav_alloc.so"
ENTRY = "supercav_alloc_solve_full"
STATUS_NAMES = {0: "converged", 1: "not_converged", 2: "clipped", 3: "invalid_input"}
FLAGS = {1: "non-finite input", 2: "model forces not finite or out of range at these inputs",
         4: "target beyond 1e6 scales pulled in along its direction", 8: "SQP iteration limit",
         16: "line search found no decrease", 32: "QP Hessian not positive definite",
         64: f"roll equality not met within {ROLL_TOL:g} of the moment scale",
         128: "run-time deflection limits not finite or not > 0",
         256: f"a start's work budget spent ({QP_BUDGET} QP iterations or {EVAL_BUDGET} model evaluations)"}


def flag_text(flags: int) -> str:
    """The ``info.flags`` bits in words."""
    return "; ".join(t for b, t in FLAGS.items() if flags & b)


def compiled_allocator(problem: AllocationProblem, max_iter: int = 40, reach_tol: float = REACH_TOL,
                       build_dir=None, progress=None) -> "GeneratedAllocator":
    """The C solver for ``problem``, built once into ``alloc-<hash>/`` of ``build_dir``.

    The hash is that of the five library sources and of the compile flags
    (:func:`~supercav_casadi.build.compile_library`), so the same model and
    options reuse one build and a changed one never loads stale code. The folder
    keeps the sources (the closed loop compiles them into its own library:
    :attr:`GeneratedAllocator.sources`), the objects and the library, which is
    loaded only if the sources still hash to the name and the library matches
    its build record (:mod:`supercav_casadi.verify`); else it is rebuilt.
    ``build_dir``: ``--build-dir``; default ``allocator/`` in the per-user
    compiled-code cache (:func:`supercav_casadi.build.cache_dir`; ``$SUPERCAV_CACHE`` overrides).
    """
    sources = library_sources(problem, max_iter, reach_tol)
    built = compile_library("alloc", sources, build_dir, kind="allocator", checks=LIBRARY_CHECKS, library=LIBRARY,
                            progress=progress, words=BuildWords("the C solver", "the C solver needs a C compiler "
                                                                "(gcc or cc) on PATH to be built"))
    alloc = GeneratedAllocator(built.library.parent, library=built.library, source=built.digest)
    alloc.sources = sources
    return alloc


class _Info(ctypes.Structure):
    """``supercav_alloc_info`` (supercav_alloc.h)."""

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
    """``supercav_alloc_options`` (supercav_alloc.h); all zero: the defaults."""

    _fields_ = [("delta_max", ctypes.POINTER(ctypes.c_double)), ("max_iter", ctypes.c_int), ("rti", ctypes.c_int)]


_DBL = ctypes.POINTER(ctypes.c_double)


class GeneratedAllocator:
    """The C solver, compiled, called through ctypes.

    The shared library is copied to a name unique to its contents before it is
    loaded: a library re-loaded under the same path would keep the old code.
    Each call uses its own workspace and output buffers (the C keeps no state),
    so one instance may be used from several threads; ctypes releases the GIL
    during the call.

    A library built for free model parameters (``n_theta > 0``) takes them as
    ``p_free`` (the :attr:`AllocationProblem.p_free_model` entries, order and
    units of ``p_free_names``; default :attr:`p_free_nominal`).

    ``sources``: the library's sources (file name -> bytes) when it was built by
    :func:`compiled_allocator`, else None.
    """

    def __init__(self, out_dir: str | Path, library: str | Path | None = None, source: str | None = None):
        out = Path(out_dir)
        if library is not None or source is not None:  # a library with a record: loaded only if it matches
            lib = Path(library) if library is not None else out / LIBRARY
            unique = content_named_copy(lib, source=source)
        else:  # a generated folder: (re)built with make unless its library matches the folder's sources
            unique = load_made(out, LIBRARY)
        self.folder = out
        self.library = unique  # the content-named copy (casadi.external loads it as well)
        self.sources: dict[str, bytes] | None = None
        self._lib = ctypes.CDLL(str(unique))
        if not hasattr(self._lib, ENTRY):
            raise RuntimeError(f"{out}: the C solver has no {ENTRY} (written by an older supercav_casadi): "
                               f"generate it again")
        self._solve = getattr(self._lib, ENTRY)
        self._solve.restype = ctypes.c_int
        self._solve.argtypes = [_DBL, _DBL, ctypes.c_double, _DBL, _DBL, ctypes.POINTER(_Options), _DBL,
                                ctypes.POINTER(_Info), ctypes.c_void_p]
        self._lib.supercav_alloc_workspace_size.restype = ctypes.c_ulong
        self.workspace_bytes = int(self._lib.supercav_alloc_workspace_size())
        self.ubx = np.array((ctypes.c_double * 6).in_dll(self._lib, "SUPERCAV_ALLOC_DELTA_MAX")[:])
        self.lbx = -self.ubx
        self.scales = np.array((ctypes.c_double * 4).in_dll(self._lib, "SUPERCAV_ALLOC_SCALE")[:])
        # the p_free size and values exist only in a build with free model parameters
        self.n_theta = int(self._lib.supercav_alloc_theta_size()) if hasattr(self._lib, "supercav_alloc_theta_size") else 0
        self.p_free_nominal = np.zeros(0)
        if self.n_theta:
            self.p_free_nominal = np.array((ctypes.c_double * self.n_theta).in_dll(
                self._lib, "SUPERCAV_ALLOC_THETA_NOMINAL")[:])

    def solve_raw(self, x, tau_d, delta_prev, roll_d: float | None = None, delta_max=None, rti: bool = False,
                  max_iter: int = 0, p_free=None):
        """Call the C solver, ``supercav_alloc_solve_full``. Returns (status code, delta, info).

        ``roll_d`` [N m] (None: 0, as ``supercav_alloc_solve``); run-time limits
        ``delta_max`` (6, rad; default the model file's), the real-time mode
        ``rti``, an iteration bound ``max_iter`` (0: the default) and ``p_free``
        (``n_theta`` free model parameters; default the model file's values):
        each call gives what the C entry point of those inputs
        (``supercav_alloc_solve``, ``_solve_roll``, ``_solve_opt``,
        ``_solve_theta``) gives, bit for bit. Raises ValueError (naming the
        argument) for a wrong shape (the C reads exactly 12, 4, 6, and 6 and
        ``n_theta``, doubles) or anything that is not real numbers
        (:mod:`supercav_casadi.checks`); ``rti`` must be a bool and ``max_iter``
        an int >= 0.
        """
        xa, ta, pa, rd = check_inputs(x, tau_d, delta_prev, 0.0 if roll_d is None else roll_d)
        # NaN/inf limits or p_free reach the C, which reports them as a status
        lim = real_vector("delta_max", delta_max, 6, finite=False) if delta_max is not None else None
        th = None
        if p_free is not None and not self.n_theta and np.size(p_free):
            raise ValueError("p_free: this C allocator was built for a model without free model parameters")
        if p_free is not None and self.n_theta:  # an empty p_free of a nominal build: nothing to pass
            th = real_vector("p_free", p_free, self.n_theta, finite=False)
        rti = flag("rti", rti)
        max_iter = count("max_iter", max_iter)
        opt = _Options(lim.ctypes.data_as(_DBL) if lim is not None else None, int(max_iter), int(bool(rti)))
        ws = ctypes.create_string_buffer(self.workspace_bytes + 16)
        delta = (ctypes.c_double * 6)()
        info = _Info()
        s = self._solve(xa.ctypes.data_as(_DBL), ta.ctypes.data_as(_DBL), ctypes.c_double(rd), pa.ctypes.data_as(_DBL),
                        th.ctypes.data_as(_DBL) if th is not None else None, ctypes.byref(opt), delta,
                        ctypes.byref(info), ctypes.cast(ws, ctypes.c_void_p))
        return s, np.array(delta[:]), info

    def solve(self, x, tau_d, delta_prev, delta_init=None, roll_d: float = 0.0, p_free=None,
              **run) -> AllocationResult:
        """Same interface and result as :class:`~.ipopt_allocator.IpoptAllocator.solve` (``delta_init`` is
        not used: the C warm-starts from ``delta_prev``). ``run``: the run-time options of
        :meth:`solve_raw`, by name: ``delta_max``: run-time
        deflection limits [rad] (default: the model file's); ``rti``: the
        real-time-iteration mode (a fixed small number of SQP iterations from
        ``delta_prev``, no second start; status from the KKT conditions at the
        returned point); ``max_iter``: the iteration bound (0: default);
        ``p_free``: the free model parameters of a p_free build (default nominal)."""
        t0 = time.perf_counter()
        roll_d = real_scalar("roll_d", roll_d, finite=False)  # None refused, as by every allocator
        if delta_init is not None:  # not used, but a bad one is still an error
            check_vector("delta_init", delta_init, 6)
        s, delta, info = self.solve_raw(x, tau_d, delta_prev, None if roll_d == 0.0 else roll_d, p_free=p_free, **run)
        dt = time.perf_counter() - t0
        name = STATUS_NAMES.get(s, f"status {s}")
        status = {"clipped": "unreachable"}.get(name, name)
        why = flag_text(info.flags)
        reasons = {
            "converged": "",
            "not_converged": f"KKT conditions not met ({why or 'stopped'}) after {info.iterations} iterations",
            "unreachable": "target not reachable within the bounds: best feasible deflections"
                           + (f" ({why})" if why else ""),
            "invalid_input": "state, target, previous deflections or p_free contain NaN or inf"
                             if info.flags & 1 else f"invalid input: {why}",
        }
        return AllocationResult(
            delta, np.array(info.tau[:]), np.array(info.residual[:]), float(info.roll), s == 0, status,
            reasons.get(status, name), int(info.iterations), dt, float(info.objective), "generated-c",
            float(info.lam_g), np.array(info.lam_x[:]),
        )
