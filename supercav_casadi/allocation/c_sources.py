"""The C solver's sources: the templates in ``allocation/templates/`` made concrete for one problem.

The run-time C solver of the allocation (Yang, Lu & Xu 2023, eqs. 58-59) is
five files: ``supercav_alloc_gen.c/.h``, CasADi code of the pure model
functions of ``(delta, x[, p_free])`` (:meth:`AllocationProblem.model_functions`:
forces, roll moment, Jacobians, Hessians), and ``supercav_alloc.c/.h`` and
``supercav_alloc_casadi.c``, the hand-written bounded SQP, its C API and its
CasADi external entry points, with the problem's constants (limits [rad],
residual scales [N, N m], weights, tolerances, work bounds) substituted for
the templates' ``@KEY@`` fields. The same five files are compiled into the
cached solver (:mod:`.c_solver`), into the closed loop's library and into a
generated bundle (``supercav codegen``).
"""

from __future__ import annotations

import tempfile
from pathlib import Path

import casadi as ca

from ..build import GENERATED, STRICT
from .problem import KKT_TOL, REACH_TOL, ROLL_TOL, AllocationProblem

__all__ = ["TEMPLATES", "LIBRARY_SOURCES", "EXT_SOURCES", "LIBRARY_CHECKS", "QP_MAX_ITER", "QP_BUDGET",
           "EVAL_BUDGET", "LS_MAX", "RTI_ITER", "select_variant", "write_library_sources", "library_sources"]

TEMPLATES = Path(__file__).resolve().parent / "templates"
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
# each compiled file's checks, those of the generated Makefiles (build.STRICT, build.GENERATED)
LIBRARY_CHECKS = {"supercav_alloc.c": STRICT, "supercav_alloc_gen.c": GENERATED, "supercav_alloc_casadi.c": STRICT}
TEMPLATED = ("supercav_alloc.h", "supercav_alloc.c", "supercav_alloc_casadi.c")


def select_variant(text: str, p_free: bool) -> str:
    """The nominal or the theta variant of a C template.

    A line ending in ``/*@theta*/`` is kept (marker removed) only when the
    model functions take free model parameters, one ending in ``/*@nominal*/``
    only when they do not; the lines between ``/*@theta{*/`` and ``/*}@theta*/``
    (marker lines removed) only with p_free. Both variants offer the same solve
    entry point, ``supercav_alloc_solve_full``, with the same arguments.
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
        if block and not p_free:
            continue
        for mark, keep in ((" /*@theta*/", p_free), (" /*@nominal*/", not p_free)):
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
    ``supercav_alloc_solve_ext`` (``supercav_alloc_theta_ext`` wraps it) take them at run time.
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
    for name in TEMPLATED:
        text = select_variant((TEMPLATES / name).read_text(), bool(problem.p_free_model))
        for k, v in _substitutions(problem, max_iter, reach_tol, sizes).items():
            text = text.replace(k, v)
        (out / name).write_text(text)
    return out


def library_sources(problem: AllocationProblem, max_iter: int = 40, reach_tol: float = REACH_TOL) -> dict[str, bytes]:
    """The five library sources of :func:`write_library_sources`, file name -> bytes."""
    with tempfile.TemporaryDirectory(prefix="supercav-alloc-") as tmp:
        write_library_sources(problem, tmp, max_iter, reach_tol)
        return {name: (Path(tmp) / name).read_bytes() for name in LIBRARY_SOURCES}


def _substitutions(problem: AllocationProblem, max_iter: int, reach_tol: float, sizes) -> dict[str, str]:
    """The templates' ``@KEY@`` fields: the problem's constants, the bounds on the work and the
    workspace sizes of the generated functions (``sizes``: sz_arg, sz_res, sz_iw, sz_w)."""
    model = problem.model
    return {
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
        "@NTHETA@": str(len(problem.p_free_model)),
        "@THETA_NOMINAL@": ", ".join(f"{v:.17g}" for v in problem.model_p_free()),
        "@THETA_DOC@": ", ".join(f"{problem.free_layout.names[i]} [{problem.free_layout.units[i]}]" for i in problem.p_free_model),
    }
