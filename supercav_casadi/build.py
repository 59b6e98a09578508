"""Generate C, compile it into a content-hash cache, load it: the one build step.

Used by the fast closed loop (:class:`~supercav_casadi.simulation.runner.FastRunner`)
and by the C allocator (:mod:`supercav_casadi.codegen.allocator`).

The cache is a per-user folder: ``$SUPERCAV_CACHE`` if set, else
``$XDG_CACHE_HOME/supercav`` (``~/.cache/supercav``; ``~/Library/Caches/supercav``
on macOS, ``%LOCALAPPDATA%\\supercav`` on Windows). A library is named after a
hash of its generated C source, so a changed model never reuses an old one,
and it is written under a temporary name and renamed into place, so two
processes building the same library at once both succeed and load the same
file. Nothing is written to the working directory.
"""

from __future__ import annotations

import hashlib
import os
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path
from typing import Callable

import casadi as ca

__all__ = ["cache_dir", "find_c_compiler", "check_writable", "compile_function", "load_function", "content_named_copy",
           "build_function", "run_make"]


def cache_dir() -> Path:
    """The per-user cache folder (not created)."""
    env = os.environ.get("SUPERCAV_CACHE")
    if env:
        return Path(env).expanduser()
    if sys.platform == "darwin":
        return Path.home() / "Library" / "Caches" / "supercav"
    if os.name == "nt":
        return Path(os.environ.get("LOCALAPPDATA", Path.home() / "AppData" / "Local")) / "supercav"
    xdg = os.environ.get("XDG_CACHE_HOME")
    return (Path(xdg).expanduser() if xdg else Path.home() / ".cache") / "supercav"


def find_c_compiler() -> str | None:
    """Path of gcc or cc, or None."""
    return shutil.which("gcc") or shutil.which("cc")


def check_writable(folder: str | Path, what: str) -> Path:
    """Create ``folder`` if needed and prove it writable; ValueError in one line naming ``what``."""
    folder = Path(folder)
    if folder.exists() and not folder.is_dir():
        raise ValueError(f"{what} {folder}: is a file, not a directory")
    for parent in folder.parents:
        if parent.exists():
            if not parent.is_dir():
                raise ValueError(f"{what} {folder}: {parent} is a file, not a directory")
            break
    try:
        folder.mkdir(parents=True, exist_ok=True)
        fd, probe = tempfile.mkstemp(prefix=".write-test-", dir=folder)
        os.close(fd)
        os.unlink(probe)
    except OSError as exc:
        raise ValueError(f"{what} {folder}: cannot write there ({exc.strerror or exc})") from None
    return folder


def _default_folder(kind: str) -> Path:
    return cache_dir() / kind


def compile_function(fn: ca.Function, build_dir: str | Path | None = None,
                     progress: Callable[[str], None] | None = None, label: str | None = None,
                     extra_sources=()) -> Path:
    """Generate C for ``fn``, compile it with ``-O2`` (once per content hash), return the library path.

    ``extra_sources``: C files compiled into the same library (the C allocator that ``fn``
    calls as a ``casadi.external``), their folder on the include path; part of the hash.

    ``build_dir`` overrides the cache folder (default ``cache_dir()/closed_loop``).
    Raises RuntimeError without a compiler or when compiling fails, ValueError
    when the folder cannot be written.
    """
    folder = Path(build_dir) if build_dir is not None else _default_folder("closed_loop")
    what = "--build-dir" if build_dir is not None else "the compiled-code cache (set SUPERCAV_CACHE to move it)"
    check_writable(folder, what)
    name = fn.name()
    with tempfile.TemporaryDirectory(prefix=f".{name}-", dir=folder) as tmp:
        cg = ca.CodeGenerator(f"{name}.c", {"with_header": False})
        cg.add(fn)
        cg.generate(tmp + "/")
        src = Path(tmp) / f"{name}.c"
        h = hashlib.sha1(src.read_bytes())
        extra = [str(f) for f in extra_sources]
        for f in extra:
            h.update(Path(f).read_bytes())
        digest = h.hexdigest()[:16]
        lib = folder / f"{name}-{digest}.so"
        if lib.exists():  # found by its content hash (compiled here, or installed by a batch worker)
            return lib
        cc = find_c_compiler()
        if cc is None:
            raise RuntimeError("compiling needs a C compiler (gcc or cc) on PATH; use path='fast-vm'")
        if progress:
            progress(f"compiling {label or name} with {Path(cc).name} -O2 (once per model and settings, "
                     f"cached in {folder}) ...")
        part = Path(tmp) / f"{name}-{digest}.so"
        inc = sorted({f"-I{Path(f).parent}" for f in extra})
        # -ffp-contract=off: no fused multiply-add where the target has one (aarch64), so the
        # library computes what the C says, one rounding per operation, as on x86-64
        proc = subprocess.run([cc, "-O2", "-ffp-contract=off", "-fPIC", "-shared", *inc, str(src), *extra, "-o",
                               str(part), "-lm"],
                              capture_output=True, text=True)
        if proc.returncode != 0:
            raise RuntimeError(f"compiling {name} failed:\n{proc.stderr[-2000:]}")
        # rename into place: atomic, so a concurrent build of the same code either
        # finds the finished library or replaces it by an identical one
        os.replace(part, lib)
    return lib


def content_named_copy(lib: str | Path) -> Path:
    """A copy of the shared library ``lib`` beside it, named by a hash of its bytes
    (``.<stem>-<sha1[:12]>.so``), made atomically once; load that path, not ``lib``.

    A library re-loaded under the same path keeps the old code (the dynamic loader
    returns the handle it already has), so a rebuilt ``lib`` must be loaded under a
    new name.
    """
    lib = Path(lib)
    digest = hashlib.sha1(lib.read_bytes()).hexdigest()[:12]
    unique = lib.parent / f".{lib.stem}-{digest}.so"
    if not unique.exists():
        tmp = unique.with_suffix(f".{os.getpid()}.tmp")
        shutil.copy(lib, tmp)
        os.replace(tmp, unique)
    return unique


def load_function(name: str, lib: str | Path) -> ca.Function:
    """Load the compiled function ``name`` from a shared library."""
    return ca.external(name, str(lib))


def build_function(fn: ca.Function, build_dir: str | Path | None = None,
                   progress: Callable[[str], None] | None = None, label: str | None = None, extra_sources=()):
    """Generate, compile (cached) and load ``fn``. Returns ``(loaded Function, library path)``."""
    lib = compile_function(fn, build_dir, progress=progress, label=label, extra_sources=extra_sources)
    return load_function(fn.name(), lib), lib


def run_make(out_dir: str | Path, target: str = "all") -> Path:
    """Run ``make`` in a generated folder (RuntimeError with the compiler output)."""
    out = Path(out_dir)
    cc = find_c_compiler()
    if cc is None:
        raise RuntimeError("no C compiler (gcc or cc) on PATH")
    proc = subprocess.run(["make", "-s", f"CC={cc}", target], cwd=out, capture_output=True, text=True)
    if proc.returncode != 0:
        raise RuntimeError(f"make {target} failed in {out}:\n{proc.stdout}\n{proc.stderr}")
    return out
