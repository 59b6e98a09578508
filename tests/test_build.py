"""The build step (supercav_casadi.build): per-user cache, content-hash names, concurrent builds."""

from __future__ import annotations

import os
import subprocess
import sys
import textwrap
from pathlib import Path

import casadi as ca
import numpy as np
import pytest

from supercav_casadi import build

pytestmark = pytest.mark.skipif(build.find_c_compiler() is None, reason="needs a C compiler")


def test_cache_dir_follows_the_environment(monkeypatch, tmp_path):
    monkeypatch.setenv("SUPERCAV_CACHE", str(tmp_path / "a"))
    assert build.cache_dir() == tmp_path / "a"
    monkeypatch.delenv("SUPERCAV_CACHE")
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "xdg"))
    if sys.platform.startswith("linux"):
        assert build.cache_dir() == tmp_path / "xdg" / "supercav"
    monkeypatch.delenv("XDG_CACHE_HOME")
    monkeypatch.setenv("HOME", str(tmp_path / "home"))
    if sys.platform.startswith("linux"):
        assert build.cache_dir() == tmp_path / "home" / ".cache" / "supercav"


def _fn(k: float) -> ca.Function:
    x = ca.SX.sym("x", 3)
    return ca.Function("sc_test_fn", [x], [k * ca.sin(x) + x**2], ["x"], ["y"])


def test_build_caches_by_content_and_loads(tmp_path):
    f1, lib1 = build.build_function(_fn(2.0), tmp_path)
    f2, lib2 = build.build_function(_fn(2.0), tmp_path)
    f3, lib3 = build.build_function(_fn(3.0), tmp_path)
    assert lib1 == lib2 and lib1 != lib3  # same code, same library; other code, another name
    x = np.array([0.1, -0.4, 2.0])
    np.testing.assert_allclose(np.array(f1(x)).ravel(), 2.0 * np.sin(x) + x**2, rtol=1e-14)
    np.testing.assert_allclose(np.array(f3(x)).ravel(), 3.0 * np.sin(x) + x**2, rtol=1e-14)
    # each library and its build record, no leftovers
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted(
        n for lib in (lib1, lib3) for n in (lib.name, build.verify.record_path(lib).name))


def test_unwritable_folder_is_one_line_value_error(tmp_path):
    f = tmp_path / "file"
    f.write_text("x")
    with pytest.raises(ValueError, match="is a file, not a directory"):
        build.compile_function(_fn(1.0), f)
    with pytest.raises(ValueError, match="cannot write there|is a file"):
        build.compile_function(_fn(1.0), f / "sub")


CHILD = textwrap.dedent("""
    import sys, time
    import casadi as ca
    from supercav_casadi import build
    x = ca.SX.sym("x", 40)
    y = x
    for i in range(60):  # enough code that the two compilations overlap
        y = ca.sin(y) * (1.0 + 0.01 * i) + ca.cos(y[::-1])
    fn = ca.Function("sc_race", [x], [y])
    compile_units = build._compile_units
    def counted(*a):  # says on stderr that this process compiled
        print("compiled", file=sys.stderr, flush=True)
        return compile_units(*a)
    build._compile_units = counted
    t_start = float(sys.argv[1])
    while time.time() < t_start:
        time.sleep(0.001)
    f, lib = build.build_function(fn, progress=lambda m: print(m, file=sys.stderr, flush=True))
    print(lib, float(f(ca.DM.ones(40))[0]))
""")


def test_two_processes_building_the_same_library_at_once(tmp_path):
    """Into an empty cache, two processes build the same loop at the same moment: both
    succeed and load the same library (written under a temporary name, renamed); one compiles
    it, the other waits for the library's lock and loads that one."""
    import time

    env = dict(os.environ, SUPERCAV_CACHE=str(tmp_path / "cache"))
    start = time.time() + 2.0
    procs = [subprocess.Popen([sys.executable, "-c", CHILD, str(start)], env=env, stdout=subprocess.PIPE,
                              stderr=subprocess.PIPE, text=True) for _ in range(2)]
    outs = [p.communicate(timeout=300) for p in procs]
    for p, (out, err) in zip(procs, outs):
        assert p.returncode == 0, err
    (lib_a, val_a), (lib_b, val_b) = (o[0].split() for o in outs)
    assert lib_a == lib_b and val_a == val_b
    errs = [e.splitlines() for _, e in outs]
    assert sum(e.count("compiled") for e in errs) == 1, errs  # the other waited (or came after): loaded it
    names = sorted(p.name for p in (tmp_path / "cache" / "closed_loop").iterdir())
    assert names == [Path(lib_a).name, Path(lib_a).name + ".json"]  # one library, its record, no lock, no temporary
    build.verify.verify(lib_a)  # whichever process renamed last, library and record agree


# --- the one compile step (build.compile_library) ----------------------------------------
UNUSED = b"#include \"a.h\"\nint a_twice(int v) { int unused; return 2 * v; }\n"


def test_each_file_gets_its_checks_and_every_flag_is_in_the_name(tmp_path, monkeypatch):
    """A file is compiled with build.CC_FLAGS and its own checks (an unused variable is an
    error under build.STRICT, not without it); the checks and the code flags are part of the hash."""
    sources = {"a.h": b"int a_twice(int v);\n", "a.c": UNUSED}
    loose = build.compile_library("a", sources, tmp_path)
    assert loose.library == tmp_path / f"a-{loose.digest}.so"
    rec = build.verify.read_record(loose.library)
    assert rec["source"] == loose.digest and rec["flags"][:len(build.CC_FLAGS)] == list(build.CC_FLAGS)
    assert "-march=native" not in build.CC_FLAGS  # a cached library may be shipped to another machine
    with monkeypatch.context() as m:  # a library of other code flags is another library
        m.setattr(build, "CC_FLAGS", ("-O2", "-ffp-contract=off", "-fPIC"))
        assert build._digest(sources, {}) != loose.digest
    with pytest.raises(RuntimeError, match="unused"):
        build.compile_library("a", sources, tmp_path, checks={"a.c": build.STRICT})
    assert build._digest(sources, {"a.c": build.STRICT}) != loose.digest
    with pytest.raises(ValueError, match="b.c"):
        build.compile_library("a", sources, tmp_path, checks={"b.c": build.STRICT})


def test_a_build_folder_keeps_its_sources_and_is_rebuilt_when_they_change(tmp_path, monkeypatch):
    """``library=``: a folder <name>-<digest>/ with the sources, objects and library; a source
    edited there no longer hashes to the name: rebuilt and put back; cached, it loads without
    a compiler."""
    sources = {"a.h": b"int a_twice(int v);\n", "a.c": b"#include \"a.h\"\nint a_twice(int v) { return 2 * v; }\n"}
    first = build.compile_library("a", sources, tmp_path, library="liba.so", checks={"a.c": build.STRICT})
    folder = tmp_path / f"a-{first.digest}"
    assert first.library == folder / "liba.so"
    assert {p.name for p in folder.iterdir()} >= {"a.h", "a.c", "a.o", "liba.so", "liba.so.json"}
    (folder / "a.c").write_bytes(sources["a.c"] + b"/* edited */\n")
    again = build.compile_library("a", sources, tmp_path, library="liba.so", checks={"a.c": build.STRICT})
    assert again == first and (folder / "a.c").read_bytes() == sources["a.c"]
    monkeypatch.setattr(build, "find_c_compiler", lambda: None)
    assert build.compile_library("a", sources, tmp_path, library="liba.so", checks={"a.c": build.STRICT}) == first
    with pytest.raises(RuntimeError, match="no compiler here"):
        build.compile_library("b", sources, tmp_path, library="libb.so", words=build.BuildWords(missing="no compiler here"))
