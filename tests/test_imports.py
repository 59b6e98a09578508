"""The package's import rule, read from the source with ``ast`` (nothing is imported).

An import belongs at the top of its module. One inside a function is allowed only where it keeps a
heavy dependency (CasADi, NumPy, matplotlib, an optional extra, or a package module that pulls one of
them in) out of the start-up of a lighter module, where it breaks an import cycle, or where the module
exists on POSIX only; and then it says why, in a ``# deferred: ...`` comment in the 3 lines above its
run of consecutive import lines (a module whose docstring says that its function-level imports are
deferred, and why, states it once for all of them: cli/commands.py). docs/extending.md states the rule.
"""

from __future__ import annotations

import ast
import io
import sys
import tokenize
from pathlib import Path

PACKAGE = Path(__file__).resolve().parent.parent / "supercav_casadi"
ABOVE = 3  # lines above a run of imports in which its reason may stand
MODULE_REASON = "function-level imports are deferred"  # the docstring phrase that covers a whole module
POSIX_ONLY = {"fcntl", "grp", "pwd", "resource", "termios"}  # stdlib modules that Windows lacks


def _function_imports(tree: ast.Module) -> set[int]:
    """ids of the import statements inside a function (at any depth: methods, nested functions)."""
    inside = set()
    for fn in ast.walk(tree):
        if isinstance(fn, (ast.FunctionDef, ast.AsyncFunctionDef)):
            inside |= {id(n) for n in ast.walk(fn) if isinstance(n, (ast.Import, ast.ImportFrom))}
    return inside


def _runs(tree: ast.Module, inside: set[int]):
    """Runs of consecutive function-level import statements of one block, as lists of statements."""
    for node in ast.walk(tree):
        for field in ("body", "orelse", "finalbody"):
            block = getattr(node, field, None)
            if not isinstance(block, list):
                continue
            run = []
            for stmt in block + [None]:
                if stmt is not None and id(stmt) in inside:
                    run.append(stmt)
                elif run:
                    yield run
                    run = []


def _comments(source: str) -> dict[int, str]:
    """line number -> the text of the comment on it (real comments: not a '#' inside a string)."""
    toks = tokenize.generate_tokens(io.StringIO(source).readline)
    return {t.start[0]: t.string for t in toks if t.type == tokenize.COMMENT}


def _modules():
    for path in sorted(PACKAGE.rglob("*.py")):
        source = path.read_text()
        yield path.relative_to(PACKAGE.parent), source, ast.parse(source)


def _unexplained(source: str, tree: ast.Module) -> list[int]:
    """Line numbers of the function-level import runs with no ``deferred`` reason above them."""
    if MODULE_REASON in (ast.get_docstring(tree) or "").lower().replace("\n", " "):
        return []
    comments = _comments(source)
    bad = []
    for run in _runs(tree, _function_imports(tree)):
        first, last = run[0].lineno, run[-1].end_lineno
        said = [comments.get(i, "") for i in range(first - ABOVE, last + 1)]
        if not any("deferred" in c.lower() for c in said):
            bad.append(first)
    return bad


def test_every_function_level_import_says_why_it_is_deferred():
    bad = [f"{rel}:{line}: {source.splitlines()[line - 1].strip()}"
           for rel, source, tree in _modules() for line in _unexplained(source, tree)]
    assert not bad, ("a function-level import without a '# deferred: <reason>' comment in the "
                     f"{ABOVE} lines above it (move it to the module top, or say why; docs/extending.md):\n"
                     + "\n".join(bad))


def test_standard_library_imports_are_at_the_module_top():
    """The standard library is no heavy dependency and forms no cycle: only a POSIX-only module
    (absent on Windows, where the package still imports) may wait inside a function."""
    bad = []
    for rel, source, tree in _modules():
        inside = _function_imports(tree)
        for node in ast.walk(tree):
            if id(node) not in inside or (isinstance(node, ast.ImportFrom) and node.level):
                continue
            names = [a.name for a in node.names] if isinstance(node, ast.Import) else [node.module]
            for top in {n.split(".")[0] for n in names}:
                if top in sys.stdlib_module_names and top not in POSIX_ONLY:
                    bad.append(f"{rel}:{node.lineno}: {top}")
    assert not bad, "standard-library imports inside a function (move them to the module top):\n" + "\n".join(bad)


def test_the_rule_reads_a_reason_and_finds_a_missing_one():
    """The checker itself, on a made-up module: a reason above the run (or its first line's run
    mate) passes; a bare one fails; a '#' inside a string is no comment; the docstring covers all."""
    src = ('def f():\n    # deferred: CasADi\n    import casadi\n    import numpy\n\n\n'
           'def g():\n    x = "# deferred"\n    import casadi\n')
    tree = ast.parse(src)
    assert _unexplained(src, tree) == [9]
    covered = '"""Its function-level imports are deferred: start-up."""\n' + src
    assert _unexplained(covered, ast.parse(covered)) == []
    far = 'def h():\n    # deferred: too far\n    a = 1\n    b = 2\n    c = 3\n    import casadi\n'
    assert _unexplained(far, ast.parse(far)) == [6]
