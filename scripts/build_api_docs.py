#!/usr/bin/env python3
"""Build the API reference of supercav_casadi from its docstrings (HTML, with pdoc).

Usage::

    pip install -e '.[docs]'
    python scripts/build_api_docs.py                 # docs/api/index.html (git-ignored)
    python scripts/build_api_docs.py --out DIR --no-source

Every module of the package is imported and rendered (numpydoc docstrings). A module that
cannot be imported, or any other warning pdoc raises, fails the build (exit 1, the warnings on
stderr): ``tests/test_api_docs.py`` runs this script so that the reference cannot rot. The one
warning let through is pdoc's "Cannot determine where ... is taken from" for the fields of
classes made by ``dataclasses.make_dataclass`` (``simulation.scenario.LoopShape``), whose
source pdoc cannot locate; their docs are rendered all the same.
"""

from __future__ import annotations

import argparse
import importlib.util
import pkgutil
import re
import sys
import warnings
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
DEFAULT_OUT = ROOT / "docs" / "api"
#: pdoc warnings that do not fail the build (see the module docstring).
TOLERATED = (re.compile(r"^Cannot determine where \S+ is taken from, assuming current file\.$"),)


def _with_submodules(modules) -> list[str]:
    """The modules and the direct submodules of each package among them: pdoc leaves out the
    submodules that a package's ``__all__`` does not name, and the top level's ``__all__`` lists
    its API (docs/api.md), not its floors."""
    out = []
    for m in modules:
        out.append(m)
        spec = importlib.util.find_spec(m)
        if spec is not None and spec.submodule_search_locations:
            out += [f"{m}.{i.name}" for i in pkgutil.iter_modules(spec.submodule_search_locations)
                    if i.name != "__main__"]  # running it is the CLI, not a module to document
    return out


def build(out: Path, modules=("supercav_casadi",), show_source: bool = True) -> list[str]:
    """Render ``modules`` (and their submodules) into ``out``; return the warnings that count."""
    try:
        import pdoc
        import pdoc.render
    except ImportError:
        raise SystemExit("build_api_docs: pdoc is not installed; pip install -e '.[docs]'") from None
    pdoc.render.configure(docformat="numpy", show_source=show_source, math=True,
                          footer_text="supercav_casadi API reference")
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        pdoc.pdoc(*_with_submodules(modules), output_directory=Path(out))
    return [str(w.message) for w in caught if not any(t.match(str(w.message)) for t in TOLERATED)]


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", type=Path, default=DEFAULT_OUT, help=f"output folder (default {DEFAULT_OUT})")
    ap.add_argument("--module", action="append", default=None,
                    help="module to document (repeatable; default supercav_casadi)")
    ap.add_argument("--no-source", action="store_true", help="leave the source code out of the pages")
    args = ap.parse_args(argv)
    bad = build(args.out, tuple(args.module or ("supercav_casadi",)), show_source=not args.no_source)
    for msg in bad:
        print(f"build_api_docs: {msg}", file=sys.stderr)
    if bad:
        print(f"build_api_docs: {len(bad)} warning(s); the reference is incomplete", file=sys.stderr)
        return 1
    print(f"build_api_docs: wrote {args.out / 'index.html'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
