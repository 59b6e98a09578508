"""The self-contained C allocator as a bundle for an embedded user: ``supercav codegen``.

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

Nothing is generated or compiled on import. The library sources are those of
the run-time solver (:mod:`supercav_casadi.allocation.c_sources`); a bundle built
with :func:`build_allocator` is loaded by
:class:`~supercav_casadi.allocation.c_solver.GeneratedAllocator`.
"""

from __future__ import annotations

import json
import shutil
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..allocation.c_sources import EVAL_BUDGET, LS_MAX, QP_BUDGET, QP_MAX_ITER, RTI_ITER, write_library_sources
from ..allocation.ipopt_allocator import IpoptAllocator
from ..allocation.problem import KKT_TOL, REACH_TOL, AllocationProblem, AllocationWeights
from ..allocation.sqp_allocator import roll_projection
from ..build import find_c_compiler, run_make
from ..layout import STATE
from ..model import VehicleModel
from ..physics.rigid_body import inertia
from ..simulation.closed_loop import LOG, ClosedLoop
from ..simulation.maneuvers import load_maneuvers
from ..simulation.runner import SimOptions, simulate
from ..simulation.scenario import load_scenario
from .mex import write_allocator_mex

__all__ = ["generate_allocator", "AllocatorTuning", "build_allocator", "random_cases", "closed_loop_cases", "CL_SCENARIOS", "TEMPLATES"]

# the bundle's own files: test programs, target stubs, Makefiles (the library's: allocation/templates)
TEMPLATES = Path(__file__).resolve().parent / "templates"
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
        tau, _ = model.actuators(x, d, model.p_free_nominal)
        xs.append(x)
        taus.append(np.array(tau).ravel())
        prevs.append(np.clip(d + rng.normal(0, 0.02, 6), -ub, ub))
    return np.array(xs), np.array(taus), np.array(prevs)


# The closed-loop cases shipped with the generated C (speed and RTI checks), by their names in the
# maneuver catalogue (models/maneuvers.toml): the 20 deg/s circle spin-up (3 s) and the disturbed
# circle at the maximum yaw rate (34 deg/s for the default vehicle; 3 s of it), no noise, every
# `CL_STRIDE`-th step.
CL_SCENARIOS = ("circle_20", "disturbed_circle")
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
    base = scenario or load_scenario()
    J_xx = inertia(model.params)[0]
    out = {k: [] for k in ("x", "tau", "prev", "roll", "next", "source")}
    ides = [LOG.index(n) for n in ("F_h_d", "M_h_d", "F_L_d", "M_L_d")]
    catalogue = load_maneuvers()
    for i, name in enumerate(CL_SCENARIOS):
        sc = catalogue[name].scenario(model, base)
        # allocation at the sampling instant, so that the inputs are exactly those of the
        # kept rows (the default mid-interval state needs the delay buffer, not kept)
        r = simulate(model, sc, SimOptions(build_dir=build_dir),
                     closed_loop=ClosedLoop(model, sc, roll_hold="sample"))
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


@dataclass(frozen=True)
class AllocatorTuning:
    """The settings of a generated allocator that the command line leaves at their defaults.

    Attributes
    ----------
    weights : AllocationWeights or None, the allocation NLP's weights (None: the defaults)
    reach_tol : float, the scaled residual above which a target is unreachable (:data:`REACH_TOL`)
    seed : int, the seed of the random reference cases (:func:`random_cases`)
    cl_stride : int or None, record every ``cl_stride``-th step of the closed-loop runs as
        reference cases (:func:`closed_loop_cases`); None: no closed-loop cases
    """

    weights: AllocationWeights | None = None
    reach_tol: float = REACH_TOL
    seed: int = 0
    cl_stride: int | None = CL_STRIDE


def _closed_loop_body(model: VehicleModel, cl_stride, build_dir, body: list) -> int:
    """Append the closed-loop cases of ``alloc_cases.h`` to ``body`` (the speed of the converged
    and real-time modes on what a control loop asks); their number (0 for ``cl_stride=None``)."""
    if not cl_stride:
        body += ["#define ALLOC_NCL 0 /* no closed-loop cases (AllocatorTuning(cl_stride=None)) */"]
        return 0
    cl = closed_loop_cases(model, cl_stride, build_dir=build_dir)
    n_cl = len(cl["x"])
    body += [
        "/* Closed-loop cases: allocation inputs recorded from fast-path runs (CL_SCENARIOS in",
        " * supercav_casadi/codegen/allocator.py: %s), every %d-th step; cl_next: the deflections"
        % (", ".join(CL_SCENARIOS), cl_stride),
        " * the closed loop applied (the same C solver, converged mode, roll_hold = sample). */",
        f"#define ALLOC_NCL {n_cl}",
        _c_array("cl_x", cl["x"]), _c_array("cl_tau", cl["tau"]), _c_array("cl_prev", cl["prev"]),
        _c_array("cl_next", cl["next"]),
        "static const double cl_roll[%d] = {%s};" % (n_cl, ", ".join(f"{v:.17g}" for v in cl["roll"])),
    ]
    return n_cl


def generate_allocator(
    model: VehicleModel,
    out_dir: str | Path,
    max_iter: int = 40,
    n_cases: int = 200,
    target: str = "host",
    build_dir=None,
    tuning: AllocatorTuning = AllocatorTuning(),
    mex: bool = False,
) -> Path:
    """Write the C allocator and its test programs into ``out_dir``.

    Returns the output folder. Reference solutions come from
    :class:`IpoptAllocator` (reachable random cases, :func:`random_cases`,
    with ``tuning``'s weights, reach tolerance and seed).
    ``target`` selects the Makefile: ``"host"`` (gcc, shared library, test
    programs, sanitizers) or ``"cortex-m7"`` (arm-none-eabi-gcc, newlib-nano,
    sizes and stack depth; it also keeps the host rules). ``mex``: also write the
    MATLAB/Octave MEX gateway, its build files and the reference cases as text
    (:func:`~supercav_casadi.codegen.mex.write_allocator_mex`).
    """
    if not isinstance(mex, bool):
        raise ValueError(f"mex must be True or False, got {mex!r}")
    if target not in TARGETS:
        raise ValueError(f"target must be one of {sorted(TARGETS)}, got {target!r}")
    if not (isinstance(n_cases, int) and n_cases >= 1):
        raise ValueError(f"n_cases must be an integer >= 1, got {n_cases!r}")
    out = Path(out_dir)
    weights, reach_tol, seed, cl_stride = tuning.weights, tuning.reach_tol, tuning.seed, tuning.cl_stride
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
    n_cl = _closed_loop_body(model, cl_stride, build_dir, body)
    body.append("#endif")
    (out / "alloc_cases.h").write_text("\n".join(body) + "\n")
    if mex:
        write_allocator_mex(out, xs, taus, prevs, np.array(refs))
    (out / "manifest.json").write_text(json.dumps({
        "model": str(model.params.source), "max_iter": max_iter, "qp_max_iter": QP_MAX_ITER,
        "qp_budget": QP_BUDGET, "eval_budget": EVAL_BUDGET, "ls_max": LS_MAX,
        "kkt_tol": KKT_TOL, "reach_tol": reach_tol, "target": target, "mex": mex,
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
