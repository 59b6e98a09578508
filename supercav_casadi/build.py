"""Generate C, compile it into a content-hash cache, load it: the one build step.

One compile step, :func:`compile_library`, with one set of code flags
(:data:`CC_FLAGS`), used by the fast closed loop
(:class:`~supercav_casadi.simulation.runner.FastRunner`, through
:func:`compile_function`) and by the C solver
(:func:`~supercav_casadi.allocation.c_solver.compiled_allocator`).

The cache is a per-user folder: ``$SUPERCAV_CACHE`` if set, else
``$XDG_CACHE_HOME/supercav`` (``~/.cache/supercav``; ``~/Library/Caches/supercav``
on macOS, ``%LOCALAPPDATA%\\supercav`` on Windows). A library is named after a
hash of its generated C source, so a changed model never reuses an old one,
and it is written under a temporary name and renamed into place, so two
processes building the same library at once both succeed and load the same
file. A builder holds a lock named after the library (``.<name>-<digest>.lock``
in the folder, removed when it is done) so that a second process wanting the
same library waits and loads the first one's instead of compiling it again;
the lock saves the work only, correctness never rests on it (without ``fcntl``,
or in a folder where the lock file cannot be made, both compile). Nothing is
written to the working directory.

Nothing is loaded unchecked (:mod:`supercav_casadi.verify`): the cache folders
are private (created 0700; one of another user or writable by others is
refused), every library gets a build record beside it (its SHA-256, the hash of
its sources, compiler and flags), and a library whose bytes or sources do not
match its record is rebuilt, or refused in one line when no compiler is there.
"""

from __future__ import annotations

import contextlib
import hashlib
import os
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path
from typing import Callable, Mapping, NamedTuple, Sequence

import casadi as ca

from . import verify

try:
    import fcntl
except ImportError:  # Windows: no flock; concurrent builders then both compile (still correct)
    fcntl = None

__all__ = ["cache_dir", "cache_folder", "find_c_compiler", "check_writable", "compile_library", "compile_function",
           "load_function", "content_named_copy", "build_function", "run_make", "Built", "BuildWords", "CACHE_WHAT", "CC_FLAGS",
           "STRICT", "GENERATED"]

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


# -ffp-contract=off: no fused multiply-add where the target has one (aarch64): one rounding per
# operation, as on x86-64. The flags that make the code, the same for every unit of every library.
# None of the others lets the compiler change a value (no -ffast-math, no -march: a library of the
# cache may be shipped to a batch worker on another machine): -fno-math-errno lets sqrt be the
# one correctly rounded instruction instead of a libm call that may set errno; -fno-trapping-math
# and -O3 schedule and if-convert without reassociating; -fno-semantic-interposition and -fno-plt
# call the generated functions of one library directly, not through the PLT. Measured on the
# Section 4.3 path's parametric loop: 48.1 -> 36.7 us per step (-24 %), rows bit for bit
# (docs/control.md, "Runs per second for tuning").
CC_FLAGS = ("-O3", "-ffp-contract=off", "-fPIC", "-fno-math-errno", "-fno-trapping-math",
            "-fno-semantic-interposition", "-fno-plt")
LINK_FLAGS = ("-shared",)
# the checks of the generated Makefiles (codegen/templates): C99, and every warning an error in
# hand-written C; CasADi's generator is known to leave unused `iw`, `w`, `mem` arguments
STRICT = ("-std=c99", "-Wall", "-Wextra", "-Wpedantic", "-Werror")
GENERATED = ("-std=c99", "-Wall", "-Wextra", "-Werror", "-Wno-unused-parameter")


# The functional form keeps real types in the fields (the module's postponed annotations
# would leave the generated __init__ with names the API reference cannot resolve).
Built = NamedTuple("Built", [("library", Path), ("digest", str)])
Built.__doc__ = """A library of the content-hashed cache and the hash in its name (its build record's ``source``).

Attributes
----------
library : Path, the loadable library
digest : str, the content hash in its name
"""


def _units(sources: Mapping[str, bytes], checks: Mapping[str, Sequence[str]]) -> list[tuple[str, list[str]]]:
    """The compiled files (every ``.c``, in the order given) and each one's flags after :data:`CC_FLAGS`."""
    unknown = set(checks) - set(sources)
    if unknown:
        raise ValueError(f"checks: {sorted(unknown)} are not among the sources")
    return [(n, list(checks.get(n, ()))) for n in sources if n.endswith(".c")]


def _digest(sources: Mapping[str, bytes], checks: Mapping[str, Sequence[str]]) -> str:
    """The hash of a library's build: every source (name and bytes) and every unit's flags."""
    h = hashlib.sha1(repr((CC_FLAGS, LINK_FLAGS, _units(sources, checks))).encode())
    for name in sorted(sources):
        h.update(name.encode() + b"\0" + hashlib.sha256(sources[name]).digest())
    return h.hexdigest()[:16]


class BuildWords(NamedTuple):
    """How a build names itself to the user: ``label``, the library in the progress line (None: its
    name); ``missing``, the one-line error when no C compiler is there for a library not cached."""

    label: str | None = None
    missing: str = "compiling needs a C compiler (gcc or cc) on PATH"


def compile_library(name: str, sources: Mapping[str, bytes], build_dir: str | Path | None = None, *,
                    kind: str = "closed_loop", checks: Mapping[str, Sequence[str]] | None = None,
                    library: str | None = None, progress: Callable[[str], None] | None = None,
                    words: BuildWords = BuildWords()) -> Built:
    """Compile C ``sources`` into a library of the content-hashed cache (once), return it.

    The one compile step of the package (the closed loop, the C solver). ``sources``:
    file name -> bytes, headers included; every ``.c`` is compiled with
    :data:`CC_FLAGS` and its ``checks`` (:data:`STRICT`, :data:`GENERATED`; none
    by default) and the objects are linked (:data:`LINK_FLAGS`, ``-lm``). The name
    carries ``<digest>``, the hash of the sources and of every flag
    (:func:`_digest`): ``<name>-<digest>.so`` in the folder, or, with ``library``
    (a file name), a folder ``<name>-<digest>/`` holding the sources, the
    objects and ``library`` (a build a reader can open, whose sources can be
    compiled into another library). A library found under its name is used only
    if its bytes match its build record (:mod:`supercav_casadi.verify`) and, for
    a folder, its sources still hash to its name; else it is rebuilt, or refused
    in one line without a compiler (``words.missing``, :class:`BuildWords`). Built under a
    temporary name and renamed into place: concurrent builders of the same library both succeed.

    ``build_dir``: the folder (``--build-dir``), default ``kind/`` in the per-user
    cache (:func:`cache_folder`). Raises RuntimeError when compiling fails,
    ValueError when the folder cannot be used, OSError(ENOSPC) for a full disk.
    """
    label, missing = words
    checks = dict(checks or {})
    units = _units(sources, checks)
    folder = (verify.secure_folder(build_dir, "--build-dir") if build_dir is not None else cache_folder(kind))
    digest = _digest(sources, checks)
    out = folder / f"{name}-{digest}"
    lib = out / library if library else folder / f"{name}-{digest}.so"
    usable, bad = _cached(lib, out if library else None, sources, checks, digest)
    if usable:
        return Built(lib, digest)
    cc = find_c_compiler()  # needed only when the library is not cached (a batch worker may have none)
    if cc is None:
        if bad is not None:
            raise verify.Untrusted(bad.path, f"{bad.reason}; no C compiler (gcc or cc) on PATH to rebuild it")
        raise RuntimeError(missing)
    with _build_lock(folder, out.name, progress, label or name):
        # another process may have built it while this one waited for the lock
        if _cached(lib, out if library else None, sources, checks, digest)[0]:
            return Built(lib, digest)
        if progress:
            if bad is not None:
                progress(f"{bad.path}: {bad.reason}: rebuilding it")
            progress(f"compiling {label or name} with {Path(cc).name} {CC_FLAGS[0]} (once per model and settings, "
                     f"cached in {folder}) ...")
        data = _build(cc, folder, sources, units, lib, out if library else None, label or name)
        verify.write_record(lib, digest, cc, [*CC_FLAGS, *LINK_FLAGS, "-lm"]
                            + [f"{n}: {' '.join(flags)}" for n, flags in units if flags], data=data)
    return Built(lib, digest)


def _cached(lib: Path, out: Path | None, sources, checks, digest: str) -> tuple[bool, verify.Untrusted | None]:
    """``(usable, why not)``: whether ``lib`` (in its build folder ``out``, if any) is cached and
    matches its record, and if something under its name is not used, the
    :class:`~supercav_casadi.verify.Untrusted` that says why (None when nothing is there)."""
    if not (os.path.lexists(lib) or os.path.lexists(verify.record_path(lib)) or (out and os.path.lexists(out))):
        return False, None
    # found by its content hash (compiled here, or installed by a batch worker): used
    # only if its bytes are the ones recorded when it was built, else rebuilt
    try:
        if out:
            _check_folder(out, sources, checks, digest)
        verify.verify(lib, source=digest)
        return True, None
    except verify.Untrusted as exc:
        return False, exc


@contextlib.contextmanager
def _build_lock(folder: Path, stem: str, progress, what: str):
    """Hold the lock of the library ``stem`` in ``folder`` (waiting for another builder, saying so)."""
    path = folder / f".{stem}.lock"
    try:
        fd = os.open(path, os.O_RDWR | os.O_CREAT | os.O_CLOEXEC, 0o600) if fcntl else None
    except OSError:  # e.g. a full disk: the build itself says so
        fd = None
    if fd is None:
        yield
        return
    try:
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            if progress:
                progress(f"waiting for another process compiling {what} into {folder} ...")
            fcntl.flock(fd, fcntl.LOCK_EX)
        yield
    finally:
        # removed while held, only if it is still the file this process locked (a waiter that
        # opened it before gets the lock of a removed file, finds the library and returns)
        with contextlib.suppress(OSError):
            if os.stat(path).st_ino == os.fstat(fd).st_ino:
                os.unlink(path)
        os.close(fd)


def _build(cc: str, folder: Path, sources, units, lib: Path, out: Path | None, what: str) -> bytes:
    """Compile ``sources`` in a temporary folder of ``folder``, rename the result into place
    (``lib``, or the build folder ``out`` holding it) and return the library's bytes as made."""
    with tempfile.TemporaryDirectory(prefix=".build-", dir=folder) as tmp:
        work = Path(tmp) / "work"
        made = work / lib.name
        try:
            work.mkdir()
            for n, text in sources.items():
                (work / n).write_bytes(text)
        except OSError:
            verify.raise_if_disk_full(folder)
            raise
        _compile_units(cc, work, units, made.name, folder, what)
        data = made.read_bytes()
        # rename into place: atomic, so a concurrent build of the same code either finds the
        # finished library or replaces it by an identical one; the record comes after: a reader
        # in between sees a mismatch and rebuilds, never loads
        if out:
            _into_place(work, out)
        else:
            os.replace(made, lib)
    return data


def _compile_units(cc: str, work: Path, units, library: str, folder: Path, what: str) -> None:
    """Compile every unit in ``work`` to its object and link them into ``library``; RuntimeError
    with the compiler's output (OSError(ENOSPC) when the disk of ``folder`` is full)."""
    # in the build folder on the files' own names: no argument can start with '-', and no
    # random temporary path ends up in the library
    objects = [str(Path(n).with_suffix(".o")) for n, _ in units]
    cmds = [[cc, *CC_FLAGS, *flags, "-c", n, "-o", o] for (n, flags), o in zip(units, objects)]
    cmds.append([cc, *LINK_FLAGS, *objects, "-o", library, "-lm"])
    for cmd in cmds:
        proc = subprocess.run(cmd, cwd=work, capture_output=True, text=True)
        if proc.returncode != 0:
            verify.raise_if_disk_full(folder, proc.stderr)
            raise RuntimeError(f"compiling {what} failed ({' '.join(cmd)}):\n{proc.stderr[-2000:]}")


def _check_folder(out: Path, sources: Mapping[str, bytes], checks, digest: str) -> None:
    """A cached build folder whose sources no longer hash to its name: :class:`~supercav_casadi.verify.Untrusted`."""
    if not out.is_dir():
        raise verify.Untrusted(out, "missing")
    verify.check_private(out, CACHE_WHAT)
    try:
        found = {n: (out / n).read_bytes() for n in sources}
    except OSError:
        raise verify.Untrusted(out, "a source file is missing") from None
    if _digest(found, checks) != digest:
        raise verify.Untrusted(out, "its sources do not hash to its name")


def _into_place(work: Path, out: Path) -> None:
    """The finished build folder ``work`` renamed to ``out``; a damaged ``out``, or one a
    concurrent builder just made, keeps its name and gets every file of ``work`` (atomically
    each: a concurrent loader sees the old or the new file, and checks it against the record)."""
    try:
        os.replace(work, out)
    except OSError:
        if not out.is_dir():
            raise
        for f in sorted(work.iterdir(), key=lambda f: (f.suffix == ".so", f.name)):  # the library last, as made
            os.replace(f, out / f.name)


def compile_function(fn: ca.Function, build_dir: str | Path | None = None,
                     progress: Callable[[str], None] | None = None, label: str | None = None,
                     extra_sources: Mapping[str, bytes] | None = None,
                     checks: Mapping[str, Sequence[str]] | None = None) -> Path:
    """Generate C for ``fn``, compile it (once per content hash, :func:`compile_library`), return the library path.

    ``extra_sources``: C files (name -> bytes) compiled into the same library, e.g. the
    C solver that ``fn`` calls as a ``casadi.external``, with their ``checks``.

    ``build_dir`` overrides the cache folder (default ``cache_dir()/closed_loop``).
    Raises RuntimeError without a compiler or when compiling fails, ValueError
    when the folder cannot be written.
    """
    name = fn.name()
    cg = ca.CodeGenerator(f"{name}.c", {"with_header": False})
    cg.add(fn)
    sources = {f"{name}.c": cg.dump().encode(), **(extra_sources or {})}
    words = BuildWords(label, "compiling needs a C compiler (gcc or cc) on PATH; use path='fast-vm'")
    return compile_library(name, sources, build_dir, checks=checks, progress=progress, words=words).library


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
                   progress: Callable[[str], None] | None = None, label: str | None = None, extra_sources=None):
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
