"""Test helpers written independently of the package (no package code is used)."""

import math
import os

import numpy as np

#: ``SUPERCAV_FULL_TESTS=1`` runs the long loops (repeats, fuzz counts, search sizes, study
#: lengths) at their full size; by default they run a fixed, seeded subset of it.
FULL_TESTS = os.environ.get("SUPERCAV_FULL_TESTS", "").strip() not in ("", "0")


def fast_or_full(default, full):
    """``full`` under ``SUPERCAV_FULL_TESTS=1``, else ``default`` (the default run's size)."""
    return full if FULL_TESTS else default


def rot_np(phi, psi, theta):
    """R_b^E = R_y(psi) R_z(theta) R_x(phi), written out independently of the package."""
    c, s = math.cos, math.sin
    Ry = np.array([[c(psi), 0, s(psi)], [0, 1, 0], [-s(psi), 0, c(psi)]])
    Rz = np.array([[c(theta), -s(theta), 0], [s(theta), c(theta), 0], [0, 0, 1]])
    Rx = np.array([[1, 0, 0], [0, c(phi), -s(phi)], [0, s(phi), c(phi)]])
    return Ry @ Rz @ Rx


def regression_script(name: str = "make_closed_loop_npz"):
    """The module of a script in tests/regression/ (they are scripts, not a package)."""
    import importlib.util
    from pathlib import Path

    path = Path(__file__).resolve().parent / "regression" / f"{name}.py"
    spec = importlib.util.spec_from_file_location(name, path)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def run_tsan(cc, folder, tmp_path, target="tsan"):
    """``make <target>`` (a ThreadSanitizer build and run) in ``folder``; skips the calling test
    where the compiler cannot build with -fsanitize=thread or the TSan runtime cannot run on
    this kernel. Returns the CompletedProcess."""
    import subprocess

    import pytest

    probe = tmp_path / "p.c"
    probe.write_text("int main(void){return 0;}\n")
    if subprocess.run([cc, "-fsanitize=thread", str(probe), "-o", str(tmp_path / "p")],
                      capture_output=True).returncode != 0:
        pytest.skip("the C compiler cannot build with -fsanitize=thread")
    r = subprocess.run(["make", "-s", target], cwd=folder, capture_output=True, text=True, timeout=600)
    if "unexpected memory mapping" in r.stderr:  # TSan runtime vs this kernel's ASLR, not our code
        pytest.skip("ThreadSanitizer cannot run on this kernel (unexpected memory mapping)")
    return r
