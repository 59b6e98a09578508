"""Generate the self-contained C allocator, build it, and load it from Python.

``generate_allocator(model, out_dir)`` writes

* ``supercav_alloc_gen.c/.h``: CasADi-generated ``alloc_solve`` (the bounded
  Gauss-Newton SQP with qrqp), ``alloc_kkt`` and ``alloc_residuals``;
* ``supercav_alloc.h/.c``: the documented API (status codes, input checks,
  clipping, our own convergence test);
* ``alloc_cases.h`` and ``test_alloc.c``: reference cases solved by Ipopt and a
  program that checks and times the allocator in a pure C loop;
* ``Makefile``.

Nothing is generated or compiled on import or when a solver is built.
"""

from __future__ import annotations

import ctypes
import hashlib
import json
import shutil
import time
from pathlib import Path

import casadi as ca
import numpy as np

from ..allocation.ipopt_allocator import IpoptAllocator
from ..allocation.problem import REACH_TOL, AllocationProblem, AllocationWeights
from ..allocation.result import AllocationResult
from ..allocation.sqp_allocator import KKT_TOL, roll_projection, sqp_solve_function
from ..build import find_c_compiler, run_make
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
        tau, _ = model.actuators(x, d)
        xs.append(x)
        taus.append(np.array(tau).ravel())
        prevs.append(np.clip(d + rng.normal(0, 0.02, 6), -ub, ub))
    return np.array(xs), np.array(taus), np.array(prevs)


def _c_array(name: str, a: np.ndarray) -> str:
    a = np.atleast_2d(a)
    rows = ",\n  ".join("{" + ", ".join(f"{v:.17g}" for v in row) + "}" for row in a)
    return f"static const double {name}[{a.shape[0]}][{a.shape[1]}] = {{\n  {rows}\n}};\n"


def generate_allocator(
    model: VehicleModel,
    out_dir: str | Path,
    max_iter: int = 20,
    weights: AllocationWeights | None = None,
    n_cases: int = 200,
    seed: int = 0,
    reach_tol: float = REACH_TOL,
) -> Path:
    """Write the C allocator and its test program into ``out_dir``.

    Returns the output folder. Reference solutions come from
    :class:`IpoptAllocator` (reachable random cases, :func:`random_cases`).
    """
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    problem = AllocationProblem(model, weights)
    solve = sqp_solve_function(problem, max_iter)
    kkt = problem.kkt_function()
    cg = ca.CodeGenerator("supercav_alloc_gen.c", {"with_header": True, "casadi_int": "long long int"})
    for f in (solve, kkt, problem.residuals):
        cg.add(f)
    cg.generate(str(out) + "/")

    sizes = [0, 0, 0, 0]
    for f in (solve, kkt, problem.residuals):
        sizes = [max(a, b) for a, b in zip(sizes, (f.sz_arg(), f.sz_res(), f.sz_iw(), f.sz_w()))]
    subs = {
        "@MODEL@": Path(model.params.source).name if model.params.source else "(params)",
        "@MAX_ITER@": str(max_iter),
        "@KKT_TOL@": repr(KKT_TOL),
        "@REACH_TOL@": repr(reach_tol),
        "@SZ_ARG@": str(sizes[0]),
        "@SZ_RES@": str(sizes[1]),
        "@SZ_IW@": str(sizes[2]),
        "@SZ_W@": str(sizes[3]),
        "@DELTA_MAX@": ", ".join(f"{v:.17g}" for v in problem.ubx),
        "@SCALE@": ", ".join(f"{v:.17g}" for v in problem.scales),
    }
    for name in ("supercav_alloc.h", "supercav_alloc.c", "test_alloc.c", "Makefile"):
        text = (TEMPLATES / name).read_text()
        for k, v in subs.items():
            text = text.replace(k, v)
        (out / name).write_text(text)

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
        "#endif",
    ]
    (out / "alloc_cases.h").write_text("\n".join(body) + "\n")
    (out / "manifest.json").write_text(json.dumps({
        "model": str(model.params.source), "max_iter": max_iter, "kkt_tol": KKT_TOL, "reach_tol": reach_tol,
        "n_cases": n_cases, "seed": seed, "weights": {"w": list(problem.weights.w), "mu": problem.weights.mu},
        "generated_utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
    }, indent=2) + "\n")
    return out


def build_allocator(out_dir: str | Path, target: str = "all") -> Path:
    """Run ``make`` in a generated folder (raises RuntimeError with the compiler output)."""
    return run_make(out_dir, target)


class _Info(ctypes.Structure):
    _fields_ = [
        ("tau", ctypes.c_double * 4),
        ("residual", ctypes.c_double * 4),
        ("roll", ctypes.c_double),
        ("stationarity", ctypes.c_double),
        ("objective", ctypes.c_double),
    ]


class GeneratedAllocator:
    """The generated C allocator, compiled and called through ctypes.

    The shared library is copied to a name unique to its contents before it is
    loaded: a library re-loaded under the same path would keep the old code.
    """

    def __init__(self, out_dir: str | Path):
        out = Path(out_dir)
        lib = out / "libsupercav_alloc.so"
        if not lib.exists():
            build_allocator(out)
        digest = hashlib.sha1(lib.read_bytes()).hexdigest()[:12]
        unique = out / f".libsupercav_alloc-{digest}.so"
        if not unique.exists():
            shutil.copy(lib, unique)
        self._lib = ctypes.CDLL(str(unique))
        self._lib.supercav_alloc_solve.restype = ctypes.c_int
        dbl = ctypes.POINTER(ctypes.c_double)
        self._lib.supercav_alloc_solve.argtypes = [dbl, dbl, dbl, dbl, ctypes.POINTER(_Info), ctypes.c_void_p]
        self._lib.supercav_alloc_solve_roll.restype = ctypes.c_int
        self._lib.supercav_alloc_solve_roll.argtypes = [dbl, dbl, ctypes.c_double, dbl, dbl,
                                                        ctypes.POINTER(_Info), ctypes.c_void_p]
        self._ws = ctypes.create_string_buffer(1 << 20)  # > sizeof(supercav_alloc_workspace)
        self._delta = (ctypes.c_double * 6)()
        self._info = _Info()
        arr = (ctypes.c_double * 6).in_dll(self._lib, "SUPERCAV_ALLOC_DELTA_MAX")
        self.ubx = np.array(arr[:])
        self.lbx = -self.ubx
        self.scales = np.array((ctypes.c_double * 4).in_dll(self._lib, "SUPERCAV_ALLOC_SCALE")[:])

    def solve_raw(self, x, tau_d, delta_prev, roll_d: float | None = None):
        """Call the C API (``supercav_alloc_solve``, or ``_solve_roll`` when
        ``roll_d`` is given). Returns (status code, delta, info)."""
        xa = np.ascontiguousarray(x, dtype=float)
        ta = np.ascontiguousarray(tau_d, dtype=float)
        pa = np.ascontiguousarray(delta_prev, dtype=float)
        dbl = ctypes.POINTER(ctypes.c_double)
        if roll_d is None:
            s = self._lib.supercav_alloc_solve(
                xa.ctypes.data_as(dbl), ta.ctypes.data_as(dbl), pa.ctypes.data_as(dbl),
                self._delta, ctypes.byref(self._info), ctypes.cast(self._ws, ctypes.c_void_p),
            )
        else:
            s = self._lib.supercav_alloc_solve_roll(
                xa.ctypes.data_as(dbl), ta.ctypes.data_as(dbl), ctypes.c_double(float(roll_d)),
                pa.ctypes.data_as(dbl), self._delta, ctypes.byref(self._info),
                ctypes.cast(self._ws, ctypes.c_void_p),
            )
        return s, np.array(self._delta[:]), self._info

    def solve(self, x, tau_d, delta_prev, delta_init=None, roll_d: float = 0.0) -> AllocationResult:
        """Same interface and result as :class:`IpoptAllocator.solve`."""
        t0 = time.perf_counter()
        s, delta, info = self.solve_raw(x, tau_d, delta_prev, None if roll_d == 0.0 else roll_d)
        dt = time.perf_counter() - t0
        name = STATUS_NAMES.get(s, f"status {s}")
        status = {"clipped": "unreachable"}.get(name, name)
        reasons = {
            "converged": "",
            "not_converged": "KKT conditions not met within the iteration limit",
            "unreachable": "target not reachable within the bounds: best feasible deflections",
            "invalid_input": "state, target or previous deflections contain NaN or inf",
        }
        return AllocationResult(
            delta, np.array(info.tau[:]), np.array(info.residual[:]), float(info.roll), s == 0, status,
            reasons.get(status, name), 0, dt, float(info.objective), "generated-c",
        )
