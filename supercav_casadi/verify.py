"""Verified loading of compiled code: private folders, build records, checked bytes.

Nothing compiled is loaded on its name alone. Three checks stand between a
file and ``dlopen`` (``ctypes.CDLL``, ``casadi.external``):

* **The folder.** A folder that holds compiled code is created ``0700``
  (:func:`secure_folder`: each missing component made with ``os.mkdir(mode=0o700)``
  and then ``chmod``-ed, since the umask masks the mode) and, created or found,
  must be owned by the current user and not writable by group or others, and
  no folder above it may be writable by group or others without the sticky bit
  (:func:`check_private`; else a one-line ValueError naming it). Only then does a
  record beside a library prove anything: nobody else can write either.
* **The build record.** Beside every library the tool builds it writes
  ``<library>.json`` (:func:`write_record`), atomically and after the library:
  the library's name, its SHA-256 and size, the hash of the sources it was
  built from (the hash in its name for the content-named caches), the
  compiler, its version and the flags.
* **The bytes.** :func:`verify` reads the library, and refuses it (a
  :class:`Untrusted` error naming the file and the reason) when the record is
  missing or damaged, names another library or other sources, or when the size
  or the SHA-256 differs (a truncated, an empty, a replaced file). The callers
  rebuild when they have the sources and a compiler, else refuse in one line.

A library that must be loaded under a fresh name (the dynamic loader keeps the
first code loaded under a path) is copied to a name made of its verified
SHA-256 (:func:`private_copy`), and the copy's bytes are checked again before
it is loaded: a file planted under such a name is overwritten, never run.
"""

from __future__ import annotations

import errno
import hashlib
import json
import os
import stat
import subprocess
import tempfile
import time
from pathlib import Path

__all__ = ["RECORD_SUFFIX", "Untrusted", "secure_folder", "check_private", "record_path", "write_record",
           "verify", "private_copy", "sources_hash", "disk_full", "raise_if_disk_full", "atomic_bytes"]

RECORD_SUFFIX = ".json"
RECORD_FORMAT = 1


class Untrusted(RuntimeError):
    """A library whose bytes do not match its build record (the message names the file and why)."""

    def __init__(self, path: Path, reason: str):
        self.path, self.reason = Path(path), reason
        super().__init__(f"{path}: {reason}; not loaded")


def _euid() -> int | None:
    return os.geteuid() if hasattr(os, "geteuid") else None


def _private_group(gid: int, uid: int) -> bool:
    """Whether ``gid`` is the user-private group of ``uid`` (its name the user's, its primary
    group, no other member): a home folder group-writable under umask 002 is still private."""
    try:
        # deferred: POSIX only; the package imports on Windows
        import grp
        import pwd

        gr, pw = grp.getgrgid(gid), pwd.getpwuid(uid)
    except (ImportError, KeyError):
        return False
    return gr.gr_name == pw.pw_name and pw.pw_gid == gid and set(gr.gr_mem) <= {pw.pw_name}


def check_private(folder: str | Path, what: str) -> Path:
    """``folder`` (an existing directory) is owned by this user and writable by nobody else; else ValueError.

    Its parents may be writable by others only with the sticky bit (``/tmp``), and by
    their group only with it or when the group is the owner's private group (umask 002
    systems): otherwise another user could rename the folder and put their own in its place.
    """
    folder = Path(folder)
    st = os.stat(folder)
    euid = _euid()
    if euid is None:  # no POSIX ownership (Windows): the user's profile folders are private already
        return folder
    if st.st_uid != euid:
        raise ValueError(f"{what} {folder}: owned by uid {st.st_uid}, not by you (uid {euid}); its owner could "
                         f"replace the compiled code in it: use a folder of your own")
    if st.st_mode & 0o022:
        raise ValueError(f"{what} {folder}: writable by group or others (mode {stat.S_IMODE(st.st_mode):04o}); "
                         f"anyone who can write there could replace the compiled code: chmod go-w it or use "
                         f"a folder of your own")
    for parent in Path(os.path.realpath(folder)).parents:
        pst = os.stat(parent)
        loose = pst.st_mode & (0o020 if not _private_group(pst.st_gid, pst.st_uid) else 0) | pst.st_mode & 0o002
        if loose and not pst.st_mode & stat.S_ISVTX:
            raise ValueError(f"{what} {folder}: the folder above it, {parent}, is writable by group or others "
                             f"(mode {stat.S_IMODE(pst.st_mode):04o}, no sticky bit), so the folder itself "
                             f"could be swapped: use a folder of your own")
    return folder


def secure_folder(folder: str | Path, what: str) -> Path:
    """Create ``folder`` (and missing parents) with mode 0700, check it (:func:`check_private`)
    and prove it writable; return it as an absolute path.

    ValueError in one line naming ``what`` and the folder for an empty path, a
    file in the way, a folder of another user or writable by others, or one
    that cannot be written.
    """
    if str(folder) == "":
        raise ValueError(f"{what}: an empty path")
    # absolute, so that no path handed to the compiler can start with '-'
    folder = Path(os.path.abspath(Path(folder).expanduser()))
    missing = []
    p = folder
    while not os.path.lexists(p):
        missing.append(p)
        p = p.parent
    if not p.is_dir():
        where = "is a file" if p == folder else f"{p} is a file"
        raise ValueError(f"{what} {folder}: {where}, not a directory")
    try:
        for d in reversed(missing):
            try:
                os.mkdir(d, 0o700)
            except FileExistsError:  # made by a concurrent process: checked below like any found folder
                continue
            os.chmod(d, 0o700)
        check_private(folder, what)
        fd, probe = tempfile.mkstemp(prefix=".write-test-", dir=folder)
        os.close(fd)
        os.unlink(probe)
    except OSError as exc:
        if exc.errno in (errno.ENOSPC, errno.EDQUOT):
            raise
        raise ValueError(f"{what} {folder}: cannot write there ({exc.strerror or exc})") from None
    return folder


def record_path(lib: str | Path) -> Path:
    """The build record beside ``lib``: ``<lib>.json``."""
    lib = Path(lib)
    return lib.with_name(lib.name + RECORD_SUFFIX)


def atomic_bytes(path: Path, data: bytes, fsync: bool = True, mode: int | None = None, suffix: str = ".part") -> None:
    """``data`` into ``path``: a temporary file beside it (``fsync``: on disk first), renamed, so no
    partial file is ever under the name. ``mode``: its permission bits (default mkstemp's 0600)."""
    path = Path(path)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=suffix, dir=path.parent)
    try:
        with os.fdopen(fd, "wb") as fh:
            fh.write(data)
            if fsync:
                fh.flush()
                os.fsync(fh.fileno())
        if mode is not None:
            os.chmod(tmp, mode)
        os.replace(tmp, path)
    except BaseException:
        try:
            os.unlink(tmp)
        except OSError:
            pass
        raise


_VERSIONS: dict[str, str] = {}


def _compiler_version(cc: str) -> str:
    if cc not in _VERSIONS:
        try:  # Popen, not run: a build counted by wrapping subprocess.run stays one build
            with subprocess.Popen([cc, "--version"], stdout=subprocess.PIPE, stderr=subprocess.DEVNULL,
                                  text=True) as proc:
                out = proc.communicate(timeout=30)[0]
        except (OSError, subprocess.SubprocessError):
            out = ""
        _VERSIONS[cc] = (out.splitlines() or ["unknown"])[0]
    return _VERSIONS[cc]


def write_record(lib: str | Path, source: str, compiler: str | None = None, flags=(),
                 data: bytes | None = None) -> dict:
    """Write the build record of the finished library ``lib`` (call it after ``lib`` has its final name).

    ``source``: the hash of the sources ``lib`` was built from; ``data``: its
    bytes when at hand (else read). Returns the record.
    """
    lib = Path(lib)
    if data is None:
        data = lib.read_bytes()
    rec = {"format": RECORD_FORMAT, "library": lib.name, "sha256": hashlib.sha256(data).hexdigest(),
           "bytes": len(data), "source": source, "compiler": compiler,
           "compiler_version": _compiler_version(compiler) if compiler else None, "flags": list(flags),
           "built_utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())}
    atomic_bytes(record_path(lib), (json.dumps(rec, indent=1) + "\n").encode())
    return rec


def read_record(lib: str | Path) -> dict:
    """The build record of ``lib``; :class:`Untrusted` when missing or damaged."""
    lib = Path(lib)
    try:
        rec = json.loads(record_path(lib).read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise Untrusted(lib, f"no build record ({record_path(lib).name})") from None
    except (OSError, UnicodeDecodeError, ValueError) as exc:
        raise Untrusted(lib, f"damaged build record {record_path(lib).name} ({exc})") from None
    if not (isinstance(rec, dict) and rec.get("format") == RECORD_FORMAT and isinstance(rec.get("sha256"), str)
            and isinstance(rec.get("bytes"), int)):
        raise Untrusted(lib, f"damaged build record {record_path(lib).name}")
    return rec


def verify(lib: str | Path, source: str | None = None, record: dict | None = None) -> bytes:
    """The bytes of ``lib`` after they matched its build record (or ``record``); else :class:`Untrusted`.

    ``source``: the hash of the sources it must have been built from (the one
    in its name, for a content-named library). The folder is checked first
    (:func:`check_private`, a ValueError).
    """
    lib = Path(lib)
    check_private(lib.parent, "the folder of compiled code")
    rec = record if record is not None else read_record(lib)
    if rec.get("library") != lib.name:
        raise Untrusted(lib, f"its build record is for {rec.get('library')!r}")
    if source is not None and rec.get("source") != source:
        raise Untrusted(lib, f"built from other sources ({rec.get('source')!r}, expected {source!r})")
    try:
        data = lib.read_bytes()
    except FileNotFoundError:
        raise Untrusted(lib, "missing") from None
    if not data:
        raise Untrusted(lib, "empty file")
    if len(data) != rec["bytes"]:
        raise Untrusted(lib, f"{len(data)} bytes, its build record says {rec['bytes']} (truncated or replaced)")
    if hashlib.sha256(data).hexdigest() != rec["sha256"]:
        raise Untrusted(lib, "its SHA-256 differs from its build record (replaced or damaged)")
    return data


def private_copy(lib: str | Path, data: bytes) -> Path:
    """A copy of the verified library bytes ``data`` beside ``lib``, named by their SHA-256
    (``.<stem>-<sha256[:16]>.so``), to load instead of ``lib``.

    A file already under that name is used only if its bytes are ``data``;
    anything else there (planted, damaged) is replaced atomically first.
    """
    lib = Path(lib)
    digest = hashlib.sha256(data).hexdigest()
    unique = lib.parent / f".{lib.stem}-{digest[:16]}.so"
    try:
        same = unique.read_bytes() == data
    except OSError:
        same = False
    if not same:
        atomic_bytes(unique, data)
    return unique


def sources_hash(folder: str | Path, names=None) -> str:
    """SHA-256 of the named files (default every ``*.c``, ``*.h`` and ``Makefile*`` of ``folder``), in name order."""
    folder = Path(folder)
    if names is None:
        names = sorted(p.name for p in folder.iterdir() if p.is_file() and not p.name.startswith(".")
                       and (p.suffix in (".c", ".h") or p.name.startswith("Makefile")))
    h = hashlib.sha256()
    for n in names:
        h.update(n.encode() + b"\0")
        h.update((folder / n).read_bytes())
    return h.hexdigest()


DISK_FULL_BYTES = 1 << 20  # less free space than this after a failed compile: the disk was the cause


def disk_full(folder: str | Path) -> bool:
    """Whether the file system of ``folder`` has (almost) no space or inodes left."""
    try:
        s = os.statvfs(folder)
    except (OSError, AttributeError):
        return False
    return s.f_bavail * s.f_frsize < DISK_FULL_BYTES or (s.f_files > 0 and s.f_favail == 0)


def raise_if_disk_full(folder: str | Path, output: str = "") -> None:
    """A failed compile in ``folder``: raise OSError(ENOSPC) when the disk (not the code) is why."""
    if "No space left on device" in output or "Disk quota exceeded" in output or disk_full(folder):
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC), str(folder))
