"""Nothing compiled is loaded unchecked (supercav_casadi.verify): build records, damaged,
foreign or planted libraries (the closed loop, the C allocator, a generated folder, a batch
worker's copy) rebuilt or refused, never run.

The foreign code is a valid shared library whose constructor writes a marker file
(``$SUPERCAV_TEST_MARKER``): if it is ever loaded, the marker appears. The CLI tests
run ``supercav simulate`` as a subprocess on a copy of one cache built once for the
session (tests/cache_helpers.py), with no C compiler on PATH (so a refused library cannot be
rebuilt and must be refused in one line) unless a rebuild is what is tested. The cache's
folders and a full disk: test_cache_folders.py.
"""

from __future__ import annotations

import hashlib
import json
import os
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest
from cache_helpers import SIM, built_cache, cache, check_sample, one_line, run_cli, sample_fn  # noqa: F401

from supercav_casadi import build, verify

pytestmark = pytest.mark.skipif(build.find_c_compiler() is None, reason="needs a C compiler")

EVIL_C = r"""
#include <stdio.h>
#include <stdlib.h>
__attribute__((constructor)) static void foreign(void) {
    const char *p = getenv("SUPERCAV_TEST_MARKER");
    FILE *f = p ? fopen(p, "w") : NULL;
    if (f) { fputs("foreign code ran\n", f); fclose(f); }
}
int sc_test_fn(void) { return 0; }
"""


@pytest.fixture(scope="module")
def evil(tmp_path_factory):
    """A valid shared library with a constructor that writes the marker file."""
    d = tmp_path_factory.mktemp("evil")
    (d / "evil.c").write_text(EVIL_C)
    subprocess.run([build.find_c_compiler(), "-shared", "-fPIC", "evil.c", "-o", "evil.so"], cwd=d, check=True)
    return (d / "evil.so").read_bytes()


@pytest.fixture
def marker(tmp_path, monkeypatch):
    m = tmp_path / "MARKER"
    monkeypatch.setenv("SUPERCAV_TEST_MARKER", str(m))
    return m


def _sha(p: Path) -> str:
    return hashlib.sha256(p.read_bytes()).hexdigest()


def _put(path: Path, data: bytes) -> None:
    """Replace a file by a new one (as ``cp`` onto a path, but never rewriting a library that
    this test process has mapped: that would crash the process, not test the loader)."""
    tmp = path.with_name(path.name + ".new")
    tmp.write_bytes(data)
    os.replace(tmp, path)



# --- build records: the closed-loop cache (build.compile_function) -----------------
def test_library_and_record_written(tmp_path):
    f, lib = build.build_function(sample_fn(2.0), tmp_path)
    rec = json.loads(verify.record_path(lib).read_text())
    assert rec["library"] == lib.name and rec["sha256"] == _sha(lib) and rec["bytes"] == lib.stat().st_size
    assert lib.name == f"sc_test_fn-{rec['source']}.so"  # the name is the hash of the sources
    assert rec["compiler"] == build.find_c_compiler() and rec["flags"][:len(build.CC_FLAGS)] == list(build.CC_FLAGS)


@pytest.mark.parametrize("damage", ["foreign", "truncated", "empty", "no_record", "record_of_other"])
def test_damaged_library_is_rebuilt_never_loaded(tmp_path, evil, marker, damage):
    """A replaced (foreign code), truncated or empty library, one without a record (the old
    cache layout) or with another library's record is rebuilt; the foreign code never runs."""
    lib = build.compile_function(sample_fn(2.0), tmp_path)  # built, not loaded: the rebuilt one is loaded fresh
    other = build.compile_function(sample_fn(3.0), tmp_path)
    good = lib.read_bytes()
    if damage == "foreign":
        _put(lib, evil)
    elif damage == "truncated":
        _put(lib, good[: len(good) // 2])
    elif damage == "empty":
        _put(lib, b"")
    elif damage == "no_record":
        verify.record_path(lib).unlink()
    else:  # another vehicle's library and its record under this name
        shutil.copy(other, lib)
        shutil.copy(verify.record_path(other), verify.record_path(lib))
    msgs = []
    f, lib2 = build.build_function(sample_fn(2.0), tmp_path, progress=msgs.append)
    assert lib2 == lib
    check_sample(f, 2.0)  # its own numbers, not the other function's
    assert not marker.exists()
    assert any(str(lib) in m and "rebuilding" in m for m in msgs), msgs
    verify.verify(lib, source=json.loads(verify.record_path(lib).read_text())["source"])


@pytest.mark.parametrize("damage", ["foreign", "truncated", "no_record"])
def test_damaged_library_without_compiler_is_refused(tmp_path, evil, marker, monkeypatch, damage):
    lib = build.compile_function(sample_fn(2.0), tmp_path)
    if damage == "foreign":
        _put(lib, evil)
    elif damage == "truncated":
        _put(lib, lib.read_bytes()[:1000])
    else:
        verify.record_path(lib).unlink()
    monkeypatch.setattr(build, "find_c_compiler", lambda: None)
    with pytest.raises(verify.Untrusted, match="not loaded") as exc:
        build.build_function(sample_fn(2.0), tmp_path)
    assert str(lib) in str(exc.value) and "\n" not in str(exc.value)
    with pytest.raises(verify.Untrusted):
        build.load_function("sc_test_fn", lib)  # the loader checks too
    assert not marker.exists()


def test_name_must_match_the_record(tmp_path, evil, marker):
    """A library copied under another content name with its own record: the record names
    another library (or other sources), so it is not loaded."""
    a = build.compile_function(sample_fn(2.0), tmp_path / "a")
    b = build.compile_function(sample_fn(3.0), tmp_path / "b")
    shutil.copy(b, tmp_path / "a" / a.name)
    rec = json.loads(verify.record_path(b).read_text())
    rec["library"] = a.name  # a record edited to the new name still carries b's source hash
    verify.record_path(a).write_text(json.dumps(rec))
    with pytest.raises(verify.Untrusted, match="other sources"):
        verify.verify(a, source=a.name.split("-")[1][:-3])


def test_planted_private_copy_is_replaced_not_loaded(tmp_path, evil, marker):
    """The content-named copy that is loaded (``.<stem>-<sha256>.so``) planted in advance with
    foreign code: overwritten by the verified bytes before loading."""
    import ctypes

    lib = build.compile_function(sample_fn(2.0), tmp_path)
    planted = lib.parent / f".{lib.stem}-{_sha(lib)[:16]}.so"
    planted.write_bytes(evil)
    unique = build.content_named_copy(lib)
    assert unique == planted and unique.read_bytes() == lib.read_bytes()
    ctypes.CDLL(str(unique))
    assert not marker.exists()


def test_c_allocator_cache_is_verified(model, tmp_path, evil, marker, monkeypatch):
    """compiled_allocator: a foreign libsupercav_alloc.so and a planted content-named copy are
    never loaded; the library is rebuilt in place; edited sources are rebuilt too; with no
    compiler a damaged one is refused in one line."""
    from supercav_casadi.allocation.problem import AllocationProblem
    from supercav_casadi.allocation import c_solver as al
    from supercav_casadi.codegen.allocator import random_cases

    problem = AllocationProblem(model)
    first = al.compiled_allocator(problem, build_dir=tmp_path / "a")
    xs, taus, prevs = random_cases(model, 1, seed=3)
    ref = first.solve_raw(xs[0], taus[0], prevs[0])[1]
    shutil.copytree(tmp_path / "a", tmp_path / "b")  # paths this process has never loaded
    folder = tmp_path / "b" / first.folder.name
    lib = folder / "libsupercav_alloc.so"
    good = lib.read_bytes()
    _put(folder / f".libsupercav_alloc-{hashlib.sha256(good).hexdigest()[:16]}.so", evil)
    _put(lib, evil)
    again = al.compiled_allocator(problem, build_dir=tmp_path / "b")
    assert not marker.exists()
    assert lib.read_bytes() == good  # rebuilt bit for bit (relative names, no paths in the code)
    assert np.array_equal(again.solve_raw(xs[0], taus[0], prevs[0])[1], ref)
    _put(folder / "supercav_alloc.c", (folder / "supercav_alloc.c").read_bytes() + b"/* edited */\n")
    al.compiled_allocator(problem, build_dir=tmp_path / "b")  # sources no longer hash to the name: rebuilt
    assert (folder / "supercav_alloc.c").read_bytes() == (first.folder / "supercav_alloc.c").read_bytes()
    _put(lib, good[:4096])
    monkeypatch.setattr(build, "find_c_compiler", lambda: None)
    with pytest.raises(verify.Untrusted, match="libsupercav_alloc.so.*not loaded"):
        al.compiled_allocator(problem, build_dir=tmp_path / "b")
    assert not marker.exists()


def test_generated_folder_is_rebuilt_when_its_library_is_foreign(model, tmp_path, evil, marker):
    """A codegen folder (built with make): a replaced library is rebuilt from the folder's sources."""
    from supercav_casadi.allocation.c_solver import GeneratedAllocator
    from supercav_casadi.codegen.allocator import build_allocator, generate_allocator

    out = tmp_path / "cg"
    generate_allocator(model, out, n_cases=2)
    build_allocator(out, "libsupercav_alloc.so")
    lib = out / "libsupercav_alloc.so"
    assert verify.read_record(lib)["source"] == verify.sources_hash(out)
    _put(lib, evil)
    g = GeneratedAllocator(out)
    assert not marker.exists() and lib.read_bytes() != evil and g.n_theta == 0
    assert verify.read_record(lib)["sha256"] == _sha(lib)


# --- batch workers ---------------------------------------------------------------------
def test_library_blob_installs_library_and_record(tmp_path, monkeypatch, evil, marker):
    from supercav_casadi.studies.batch import LibraryBlob

    lib = build.compile_function(sample_fn(2.0), tmp_path / "client")
    blob = LibraryBlob(lib)
    worker = tmp_path / "worker"
    installed = blob.install(worker)
    assert installed.read_bytes() == lib.read_bytes() and verify.record_path(installed).is_file()
    monkeypatch.setattr(build, "find_c_compiler", lambda: None)  # a worker without a compiler
    f, again = build.build_function(sample_fn(2.0), worker)
    assert again == installed
    check_sample(f, 2.0)
    _put(installed, evil)  # damaged in the worker's cache: re-installed from the blob
    assert blob.install(worker).read_bytes() == lib.read_bytes()
    blob.data = evil  # damaged in transit: refused, nothing written
    installed.unlink()
    with pytest.raises(verify.Untrusted, match="does not match"):
        blob.install(worker)
    assert not installed.exists() and not marker.exists()
    _put(lib, evil)  # the client never sends a library that does not match its record
    with pytest.raises(verify.Untrusted):
        LibraryBlob(lib)


@pytest.mark.parametrize("damage", ["foreign", "truncated", "empty"])
def test_cli_refuses_a_damaged_closed_loop_library(cache, tmp_path, evil, damage):
    """Without a compiler to rebuild it: one line naming the file, exit 3, no Bus error,
    the foreign constructor never runs."""
    (lib,) = (cache / "closed_loop").glob("cl_loop-*.so")
    data = lib.read_bytes()
    lib.write_bytes({"foreign": evil, "truncated": data[: len(data) // 3], "empty": b""}[damage])
    m = tmp_path / "MARKER"
    r = run_cli(SIM + ["--out", str(tmp_path / "run")], cache, compiler=False,
             extra_env={"SUPERCAV_TEST_MARKER": str(m)})
    one_line(r, 3, str(lib), "not loaded")
    assert not m.exists()


def test_cli_never_runs_a_foreign_allocator_or_planted_copy(cache, tmp_path, evil):
    (folder,) = (cache / "allocator").glob("alloc-*")
    lib = folder / "libsupercav_alloc.so"
    planted = folder / f".libsupercav_alloc-{_sha(lib)[:16]}.so"
    planted.write_bytes(evil)
    m = tmp_path / "MARKER"
    env = {"SUPERCAV_TEST_MARKER": str(m)}
    r = run_cli(SIM + ["--out", str(tmp_path / "run")], cache, compiler=False, extra_env=env)
    assert r.returncode == 0, r.stderr  # the planted copy is overwritten by the verified bytes
    assert planted.read_bytes() == lib.read_bytes() and not m.exists()
    lib.write_bytes(evil)
    r = run_cli(SIM + ["--out", str(tmp_path / "run2")], cache, compiler=False, extra_env=env)
    one_line(r, 3, str(lib), "not loaded")
    assert not m.exists()
