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

Nothing is loaded unchecked (:mod:`supercav_casadi.verify`): the cache folders
are private (created 0700; one of another user or writable by others is
refused), every library gets a build record beside it (its SHA-256, the hash of
its sources, compiler and flags), and a library whose bytes or sources do not
match its record is rebuilt, or refused in one line when no compiler is there.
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

from . import verify

__all__ = ["cache_dir", "cache_folder", "find_c_compiler", "check_writable", "compile_function", "load_function",
           "content_named_copy", "build_function", "run_make", "CACHE_WHAT"]

CACHE_WHAT = "the compiled-code cache (set SUPERCAV_CACHE to move it)"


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


def cache_folder(kind: str | None = None) -> Path:
    """The cache folder (and its subfolder ``kind``), created 0700 and checked private
    (:func:`supercav_casadi.verify.secure_folder`; ValueError in one line naming it)."""
    root = verify.secure_folder(cache_dir(), CACHE_WHAT)
    return verify.secure_folder(root / kind, CACHE_WHAT) if kind else root


CC_FLAGS = ("-O2", "-ffp-contract=off", "-fPIC", "-shared")  # -ffp-contract=off: no fused multiply-add where the target has one (aarch64): one rounding per operation, as on x86-64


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
    folder = (verify.secure_folder(build_dir, "--build-dir") if build_dir is not None
              else cache_folder("closed_loop"))
    name = fn.name()
    with tempfile.TemporaryDirectory(prefix=f".{name}-", dir=folder) as tmp:
        cg = ca.CodeGenerator(f"{name}.c", {"with_header": False})
        cg.add(fn)
        try:
            cg.generate(tmp + "/")
            src = Path(tmp) / f"{name}.c"
            h = hashlib.sha1(src.read_bytes())
        except (OSError, RuntimeError):
            verify.raise_if_disk_full(folder)
            raise
        extra = [os.path.abspath(f) for f in extra_sources]
        for f in extra:
            h.update(Path(f).read_bytes())
        h.update(repr(CC_FLAGS).encode())  # the flags too: another build of the same C is another library
        digest = h.hexdigest()[:16]
        lib = folder / f"{name}-{digest}.so"
        if os.path.lexists(lib) or os.path.lexists(verify.record_path(lib)):
            # found by its content hash (compiled here, or installed by a batch worker): used
            # only if its bytes are the ones recorded when it was built, else rebuilt
            try:
                verify.verify(lib, source=digest)
                return lib
            except verify.Untrusted as exc:
                bad = exc
        else:
            bad = None
        cc = find_c_compiler()
        if cc is None:
            if bad is not None:
                raise verify.Untrusted(bad.path, f"{bad.reason}; no C compiler (gcc or cc) on PATH to rebuild it")
            raise RuntimeError("compiling needs a C compiler (gcc or cc) on PATH; use path='fast-vm'")
        if progress:
            if bad is not None:
                progress(f"{bad.path}: {bad.reason}: rebuilding it")
            progress(f"compiling {label or name} with {Path(cc).name} -O2 (once per model and settings, "
                     f"cached in {folder}) ...")
        part = f"{name}-{digest}.so"
        inc = sorted({f"-I{Path(f).parent}" for f in extra})
        # run in the temporary folder on the file's own name, other paths absolute: no
        # argument can start with '-', and no random temporary path ends up in the library
        cmd = [cc, *CC_FLAGS, *inc, src.name, *extra, "-o", part, "-lm"]
        proc = subprocess.run(cmd, cwd=tmp, capture_output=True, text=True)
        if proc.returncode != 0:
            verify.raise_if_disk_full(folder, proc.stderr)
            raise RuntimeError(f"compiling {name} failed:\n{proc.stderr[-2000:]}")
        data = (Path(tmp) / part).read_bytes()
        # rename into place: atomic, so a concurrent build of the same code either
        # finds the finished library or replaces it by an identical one; the record
        # comes after: a reader in between sees a mismatch and rebuilds, never loads
        os.replace(Path(tmp) / part, lib)
        verify.write_record(lib, digest, cc, [*CC_FLAGS, *inc, "-lm"], data=data)
    return lib


def content_named_copy(lib: str | Path, source: str | None = None) -> Path:
    """The verified library ``lib`` copied beside it under a name made of its SHA-256
    (``.<stem>-<sha256[:16]>.so``); load that path, not ``lib``.

    A library re-loaded under the same path keeps the old code (the dynamic loader
    returns the handle it already has), so a rebuilt ``lib`` must be loaded under a
    new name. ``lib`` must match its build record (``source``: the hash of its
    sources), and the copy is checked byte for byte: :class:`~supercav_casadi.verify.Untrusted` otherwise.
    """
    return verify.private_copy(lib, verify.verify(lib, source=source))


def load_function(name: str, lib: str | Path) -> ca.Function:
    """Load the compiled function ``name`` from a shared library, once its bytes match its build record."""
    verify.verify(lib)
    return ca.external(name, str(lib))


def build_function(fn: ca.Function, build_dir: str | Path | None = None,
                   progress: Callable[[str], None] | None = None, label: str | None = None, extra_sources=()):
    """Generate, compile (cached) and load ``fn``. Returns ``(loaded Function, library path)``."""
    lib = compile_function(fn, build_dir, progress=progress, label=label, extra_sources=extra_sources)
    return load_function(fn.name(), lib), lib


def run_make(out_dir: str | Path, target: str = "all") -> Path:
    """Run ``make`` in a generated folder (RuntimeError with the compiler output).

    The shared libraries the target makes (``all``: every ``lib*.so``; a
    ``lib*.so`` target: that one) are removed first, so the ones ``make`` leaves
    were linked now from the folder's objects, and each gets a build record (the
    hash of the folder's sources, :func:`supercav_casadi.verify.sources_hash`).
    """
    out = Path(os.path.abspath(out_dir))
    cc = find_c_compiler()
    if cc is None:
        raise RuntimeError("no C compiler (gcc or cc) on PATH")
    libs = (sorted(out.glob("lib*.so")) if target == "all"
            else [out / target] if target.startswith("lib") and target.endswith(".so") else [])
    for lib in libs:
        lib.unlink(missing_ok=True)
        verify.record_path(lib).unlink(missing_ok=True)
    proc = subprocess.run(["make", "-s", f"CC={cc}", "--", target], cwd=out, capture_output=True, text=True)
    if proc.returncode != 0:
        verify.raise_if_disk_full(out, proc.stdout + proc.stderr)
        raise RuntimeError(f"make {target} failed in {out}:\n{proc.stdout}\n{proc.stderr}")
    source = verify.sources_hash(out)
    made = sorted(out.glob("lib*.so")) if target == "all" else [lib for lib in libs if lib.is_file()]
    for lib in made:
        verify.write_record(lib, source, cc, ["make", target])
    return out


def load_made(out_dir: str | Path, lib_name: str, make_target: str | None = None,
              progress: Callable[[str], None] | None = None) -> Path:
    """The content-named, verified copy of ``out_dir/lib_name``, a library built by
    :func:`run_make` from the folder's current sources: (re)built with ``make`` when
    missing, unrecorded, built from other sources or changed; refused
    (:class:`~supercav_casadi.verify.Untrusted`, one line) when that is impossible."""
    out = Path(out_dir)
    lib = out / lib_name
    try:
        return content_named_copy(lib, source=verify.sources_hash(out))
    except verify.Untrusted as exc:
        if not (out / "Makefile").is_file() or find_c_compiler() is None:
            raise
        if progress and os.path.lexists(lib):
            progress(f"{exc.path}: {exc.reason}: rebuilding it")
    run_make(out, make_target or lib_name)
    return content_named_copy(lib, source=verify.sources_hash(out))
