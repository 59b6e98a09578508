"""The API reference builds from the docstrings (``scripts/build_api_docs.py``, pdoc).

The script is run as a user runs it, in a fresh interpreter (so an import error that an
earlier import in this process would hide still fails): every module of the package must
import and render with no warning but the one the script documents. A planted package with
a module that cannot be imported must fail the build, naming the module. Skipped with a
message where pdoc is not installed (it is in the ``test`` and ``docs`` extras).
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

pytest.importorskip("pdoc", reason="pdoc is not installed (pip install -e '.[docs]')")

ROOT = Path(__file__).resolve().parents[1]
SCRIPT = ROOT / "scripts" / "build_api_docs.py"


def _build(*args, env=None, timeout=900):
    return subprocess.run([sys.executable, str(SCRIPT), *args], capture_output=True, text=True,
                          timeout=timeout, env=env, cwd=ROOT)


def test_api_reference_builds_without_warnings(tmp_path):
    out = tmp_path / "api"
    r = _build("--out", str(out), "--no-source")
    assert r.returncode == 0, r.stderr[-3000:]
    pages = {p.relative_to(out).as_posix() for p in out.rglob("*.html")}
    # the floors of the stack, each with a page (a module that failed to import would have none);
    # cli/ documents its __all__ only (main, build_parser), its submodules are the command line's own
    for mod in ("params", "layout", "model", "free_params", "physics/cavity", "allocation/trim", "control/laws",
                "simulation/closed_loop", "studies/store", "plotting/render", "cli"):
        assert f"supercav_casadi/{mod}.html" in pages, mod
    assert "index.html" in pages
    laws = (out / "supercav_casadi" / "control" / "laws.html").read_text()
    assert "RBFNNController" in laws and "eqs. (44)-(45)" in laws  # docstrings rendered, not just names


def test_a_module_that_cannot_be_imported_fails_the_build(tmp_path):
    pkg = tmp_path / "src" / "brokenpkg"
    pkg.mkdir(parents=True)
    (pkg / "__init__.py").write_text('"""A package with one broken module."""\n')
    (pkg / "fine.py").write_text('"""Imports."""\n\nX = 1\n')
    (pkg / "bad.py").write_text('"""Does not import."""\n\nimport a_module_that_does_not_exist  # noqa\n')
    env = {**os.environ, "PYTHONPATH": str(tmp_path / "src")}
    r = _build("--out", str(tmp_path / "api"), "--no-source", "--module", "brokenpkg", env=env, timeout=300)
    assert r.returncode == 1
    assert "brokenpkg.bad" in r.stderr and "a_module_that_does_not_exist" in r.stderr
