"""MATLAB / GNU Octave MEX gateways of the generated bundles: ``supercav codegen [--controller] --mex``.

The gateways are hand-written C (``templates/supercav_controller_mex.c``,
``templates/supercav_alloc_mex.c``) around the bundles' reentrant C APIs: pure
functions, the controller's state passed in and out, nothing kept between calls.
Into a generated folder they add

* the gateway ``supercav_controller_mex.c`` (or ``supercav_alloc_mex.c``) and a
  wrapper ``supercav_controller.m`` (``supercav_allocator.m``) whose help text
  names every input and output, its size and unit;
* ``build_mex.m``: compiles the gateway with the bundle's C sources
  (``mkoctfile --mex`` in Octave, ``mex`` in MATLAB) and ``Makefile.mex``
  (``make -f Makefile.mex``: the same through ``mkoctfile``);
* the replay cases as plain text readable by ``load`` in both
  (``ctrl_cases.txt``, ``alloc_cases.txt``) and an example that drives the
  MEX function over them and prints the largest difference (``example_replay.m``,
  ``example_alloc.m``).

Nothing here runs on import, and nothing is compiled unless asked
(:func:`build_mex`). The MATLAB build line is documented but not tested here:
only GNU Octave is.
"""

from __future__ import annotations

import shutil
import subprocess
from pathlib import Path

import numpy as np

from ..layout import DEFLECTIONS, STATE, Composite

__all__ = ["write_controller_mex", "write_allocator_mex", "build_mex", "find_octave", "run_octave",
           "CONTROLLER_SOURCES", "ALLOCATOR_SOURCES"]

TEMPLATES = Path(__file__).resolve().parent / "templates"
# the bundle's C compiled into each MEX file, after its gateway
CONTROLLER_SOURCES = ("supercav_controller.c", "supercav_ctrl_gen.c", "supercav_alloc.c", "supercav_alloc_gen.c",
                      "supercav_alloc_casadi.c")
ALLOCATOR_SOURCES = ("supercav_alloc.c", "supercav_alloc_gen.c")
# the code flags of the bundles' Makefiles (one rounding per operation: the fast path's numbers)
MEX_CFLAGS = "-std=c99 -O2 -ffp-contract=off -fno-fast-math -fPIC"


def _fill(name: str, subs: dict) -> str:
    text = (TEMPLATES / name).read_text()
    for k, v in subs.items():
        text = text.replace(k, v)
    return text


def _text_table(path: Path, header: list[str], rows: np.ndarray) -> None:
    """Numbers in ``%.17g`` (read back exactly), ``%`` comment lines first: ``load(path)`` reads it."""
    lines = [f"% {h}" for h in header] + [" ".join(f"{v:.17g}" for v in row) for row in np.atleast_2d(rows)]
    path.write_text("\n".join(lines) + "\n")


def _build_files(out: Path, gateway: str, sources: tuple[str, ...]) -> None:
    srcs = (f"{gateway}.c",) + sources
    subs = {"@GATEWAY@": gateway, "@SOURCES@": ", ".join(f"'{s}'" for s in srcs), "@SOURCE_LIST@": " ".join(srcs),
            "@CFLAGS@": MEX_CFLAGS}
    (out / "build_mex.m").write_text(_fill("build_mex.m", subs))
    (out / "Makefile.mex").write_text(_fill("Makefile.mex", subs))


def _block_ranges(Z: Composite) -> list[tuple[str, int, int]]:
    """(block, first, last) of z, 1-based and inclusive (MATLAB's); an empty block has last = first - 1."""
    return [(b, Z.offset(b) + 1, Z.offset(b) + Z.block_size(b)) for b in Z.block_names]


def write_controller_mex(out_dir, Z: Composite, scenario_text: str, X, T, D, command: float) -> Path:
    """Add the controller's MEX gateway, its build files, the replay cases as text and the example.

    ``Z``: the controller state's layout; ``X`` (N, 12) measured states, ``T`` (N,) times [s],
    ``D`` (N, 6) the deflections the fast path applied [rad], ``command`` the yaw rate [rad/s].
    """
    out = Path(out_dir)
    blocks = _block_ranges(Z)
    block_doc = "\n".join(f"%     {b:<12s} z({lo}:{hi})" for b, lo, hi in blocks)
    subs = {"@SCENARIO@": scenario_text, "@NZ@": str(Z.size),
            "@BLOCK_NAMES@": ", ".join(f'"{b}"' for b, _, _ in blocks),
            "@BLOCK_RANGES@": ", ".join(f"{{{lo}, {hi}}}" for _, lo, hi in blocks),
            "@BLOCK_DOC@": block_doc}
    (out / "supercav_controller_mex.c").write_text(_fill("supercav_controller_mex.c", subs))
    (out / "supercav_controller.m").write_text(_fill("supercav_controller.m", subs))
    (out / "example_replay.m").write_text(_fill("example_replay.m", subs))
    _build_files(out, "supercav_controller_mex", CONTROLLER_SOURCES)
    T = np.asarray(T, float)
    rows = np.column_stack([T, np.full(len(T), float(command)), np.asarray(X, float), np.asarray(D, float)])
    _text_table(out / "ctrl_cases.txt", [
        "Replay cases of the generated controller (supercav_casadi): a fast-path closed-loop run,",
        f"{scenario_text}. One row per control step, columns:",
        "1 t [s] | 2 command: yaw rate [rad/s] | 3-14 measured state " + " ".join(STATE.names)
        + " (SI, rad; the run's yaw-rate noise added to q) | 15-20 the deflections the loop applied "
        + " ".join(DEFLECTIONS.names) + " [rad]"], rows)
    return out


def write_allocator_mex(out_dir, xs, taus, prevs, refs) -> Path:
    """Add the allocator's MEX gateway, its build files, reference cases as text and the example.

    ``xs`` (n, 12) states, ``taus`` (n, 4) targets, ``prevs`` (n, 6) previous deflections,
    ``refs`` (n, 6) Ipopt's solutions [rad].
    """
    out = Path(out_dir)
    for name in ("supercav_alloc_mex.c", "supercav_allocator.m", "example_alloc.m"):
        shutil.copy(TEMPLATES / name, out / name)
    _build_files(out, "supercav_alloc_mex", ALLOCATOR_SOURCES)
    rows = np.column_stack([np.asarray(a, float) for a in (xs, taus, prevs, refs)])
    _text_table(out / "alloc_cases.txt", [
        "Reference cases of the generated allocator (supercav_casadi): random reachable targets solved by Ipopt.",
        "Columns: 1-12 state " + " ".join(STATE.names) + " | 13-16 tau_d F_h [N] M_h [N m] F_L [N] M_L [N m]"
        " | 17-22 delta_prev [rad] | 23-28 Ipopt's deflections [rad]"], rows)
    return out


def find_octave() -> str | None:
    """``octave-cli`` (or ``octave``) on PATH with ``mkoctfile`` beside it, or None."""
    if shutil.which("mkoctfile") is None:
        return None
    return shutil.which("octave-cli") or shutil.which("octave")


def run_octave(folder, code: str, timeout: float = 600) -> subprocess.CompletedProcess:
    """Run ``code`` in Octave in ``folder``; RuntimeError without Octave.

    No GUI, no init files, no history file (with one, Octave 7 ends every run with
    "error: ignoring const execution_exception& while preparing to exit").
    """
    octave = find_octave()
    if octave is None:
        raise RuntimeError("GNU Octave with mkoctfile is not on PATH (Debian: apt-get install octave liboctave-dev)")
    return subprocess.run([octave, "--no-gui", "--quiet", "--norc", "--no-history", "--eval", code],
                          cwd=str(folder), capture_output=True, text=True, timeout=timeout)


def build_mex(out_dir, timeout: float = 900) -> Path:
    """Compile a bundle's MEX gateway in Octave (``build_mex.m``); the MEX file's path.

    Octave's output (mkoctfile's warnings, if any) goes to ``build_mex.log`` in the folder.
    Raises RuntimeError with that output when the build fails or Octave is absent.
    """
    out = Path(out_dir)
    if not (out / "build_mex.m").exists():
        raise ValueError(f"{out} has no build_mex.m: generate it with --mex (mex=True)")
    r = run_octave(out, "build_mex", timeout)
    (out / "build_mex.log").write_text(r.stdout + r.stderr)
    built = sorted(out.glob("*_mex.mex"))
    if r.returncode != 0 or not built:
        raise RuntimeError(f"the MEX build in {out} failed:\n{r.stdout}\n{r.stderr}")
    return built[0]
