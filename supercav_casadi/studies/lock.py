"""The exclusive lock of a study folder: one writing process at a time.

A process that writes a study folder (a :class:`.store.StudyStore`, or the
whole ``supercav`` command that runs the study, figures included) holds an
``fcntl.flock`` on :data:`LOCK` in the folder, and writes its pid, host and
start time into it. A second process on the same folder is refused at once
(:class:`StudyLocked`, a ValueError: one line naming the folder and the
holder; the CLI exits 2). The kernel releases a flock when its holder dies,
however it dies (SIGKILL included), so a lock file left by a dead process is
simply taken over by the next one, which says so (:func:`acquire` returns
that note). A clean exit removes the file.

Within one process the lock is re-entrant (the CLI holds it for the whole
command, the store takes it again while open); it is counted and released
when the last holder lets go. Readers (``supercav report``) take no lock:
they read only whole, checksummed lines (:func:`.store.read_study`) and can
say who is writing (:func:`holder`).

The lock file is removed while still locked, and a process that obtained
the lock checks that the file it locked is still the one in the folder
(else it retries): a process that opened the old file just before it was
removed can never hold a lock beside the new one's holder.
"""

from __future__ import annotations

import contextlib
import errno
import fcntl
import json
import os
import socket
import time
from pathlib import Path

__all__ = ["LOCK", "StudyLocked", "acquire", "release", "release_all", "held", "holder"]

LOCK = "study.lock"

_HELD: dict[str, list] = {}  # real path of the folder -> [fd, count, lock path]


class StudyLocked(ValueError):
    """Another process is writing this study folder."""


def _me() -> dict:
    return {"pid": os.getpid(), "host": socket.gethostname(),
            "since": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())}


def _read(fd: int) -> dict:
    try:
        d = json.loads(os.pread(fd, 4096, 0).decode("utf-8", "replace") or "null")
    except (OSError, ValueError):
        return {}
    return d if isinstance(d, dict) else {}


def _who(d: dict) -> str:
    if not d:
        return "another process (it has not written its pid yet)"
    return f"pid {d.get('pid')!s:.20} on {d.get('host')!s:.60} (since {d.get('since')!s:.30})"


def acquire(folder) -> str | None:
    """Lock ``folder`` (created if needed) for this process; re-entrant within it.

    Returns a one-line note when the lock file of a process that died was
    taken over, else None. Raises :class:`StudyLocked` when another live
    process holds it.
    """
    folder = Path(folder)
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise ValueError(f"{folder}: cannot make the study folder ({exc.strerror or exc})") from None
    key = os.path.realpath(folder)
    if key in _HELD:
        _HELD[key][1] += 1
        return None
    path = Path(key) / LOCK
    while True:
        try:
            fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o644)
        except OSError as exc:
            raise ValueError(f"{folder}: cannot lock it ({LOCK}: {exc.strerror or exc})") from None
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError as exc:
            d = _read(fd)
            os.close(fd)
            if exc.errno not in (errno.EWOULDBLOCK, errno.EAGAIN, errno.EACCES):
                raise
            raise StudyLocked(f"{folder}: in use by {_who(d)}, which holds {LOCK}; wait for it to finish, "
                              "or choose another --out") from None
        try:  # the holder may have removed the file between our open and our flock: lock the new one
            same = os.stat(path).st_ino == os.fstat(fd).st_ino
        except FileNotFoundError:
            same = False
        if same:
            break
        os.close(fd)
    prev = _read(fd)
    os.ftruncate(fd, 0)
    os.pwrite(fd, json.dumps(_me()).encode(), 0)
    _HELD[key] = [fd, 1, path]
    if prev and prev.get("pid") != os.getpid():
        return (f"{folder}: took over the lock of {_who(prev)}, which is no longer running (the kernel "
                "released its lock when it ended)")
    return None


def release(folder) -> None:
    """Let go of one hold of ``folder``'s lock; the last one removes the lock file and unlocks."""
    key = os.path.realpath(folder)
    entry = _HELD.get(key)
    if entry is None:
        return
    entry[1] -= 1
    if entry[1] > 0:
        return
    del _HELD[key]
    fd, _, path = entry
    with contextlib.suppress(OSError):
        os.unlink(path)  # while still locked (see the module docstring)
    os.close(fd)  # closing the last descriptor releases the flock


def release_all() -> None:
    """Release every lock this process holds (the CLI, on its way out)."""
    for key in list(_HELD):
        _HELD[key][1] = 1
        release(key)


@contextlib.contextmanager
def held(folder):
    """``with held(folder):`` the lock for the block (the note of :func:`acquire` is dropped)."""
    acquire(folder)
    try:
        yield
    finally:
        release(folder)


def holder(folder) -> dict | None:
    """Who is writing ``folder`` now, read without locking: the lock file's record when its pid is a
    live process of this host (or of another host: it cannot be checked from here), else None."""
    try:
        d = json.loads((Path(folder) / LOCK).read_text(encoding="utf-8", errors="replace"))
    except (OSError, ValueError):
        return None
    if not isinstance(d, dict) or type(d.get("pid")) is not int or d["pid"] <= 0:
        return None  # (a pid <= 0 would name a process group to os.kill)
    if d.get("host") == socket.gethostname():
        try:
            os.kill(d["pid"], 0)
        except ProcessLookupError:
            return None
        except OSError:
            pass  # alive, another user's
    return d
