"""The command line's checks of what it was given, before anything is created or computed.

:func:`precheck` runs first in every command: the input files are small regular
files (:func:`..inputs.read_input`), ``--out`` and ``--build-dir`` are folders a
study may be written into (not ``/``, a system folder or a home folder itself),
``--workers`` is at most the CPU count unless ``--oversubscribe``. A refused
command then leaves nothing behind: :func:`created_by_us` notes which part of
``--out`` did not exist, :func:`remove_if_refused` removes it again when it holds
nothing but the study lock. :func:`warn_above_steady_max` says, before a run, that
a commanded yaw rate is above the vehicle's steady maximum.
"""

from __future__ import annotations

import math
import os
import sys
from pathlib import Path

from ..inputs import read_input, show

__all__ = ["precheck", "created_by_us", "remove_if_refused", "warn_above_steady_max", "one_line",
           "SYSTEM_FOLDERS"]

#: Folders never taken as --out or --build-dir themselves (the user's home is added at run time).
SYSTEM_FOLDERS = frozenset(("/", "/bin", "/boot", "/dev", "/etc", "/home", "/lib", "/lib32", "/lib64", "/libx32",
                            "/media", "/mnt", "/opt", "/proc", "/root", "/run", "/sbin", "/srv", "/sys", "/tmp",
                            "/usr", "/var", "/usr/bin", "/usr/lib", "/usr/local", "/usr/share", "/var/tmp"))
#: Trees no output goes into (the kernel's and devices' pseudo file systems, the system's programs).
SYSTEM_TREES = ("/proc", "/sys", "/dev", "/boot", "/etc", "/usr", "/bin", "/sbin", "/lib", "/lib64")

_INPUTS = (("model", "--model"), ("scenario", "--scenario"), ("path_file", "--path-file"),
           ("uncertainty", "--uncertainty"))
_NAME_MAX = 255  # bytes of one path component on Linux file systems


def one_line(msg: str, n: int = 400) -> str:
    """A message as one line of at most about ``n`` characters (a raw newline would split it)."""
    s = str(msg).replace("\r", "\\r").replace("\n", "\\n")
    return s if len(s) <= n else s[: n - 20] + f"... ({len(s)} chars)"


def _cpus() -> int:
    try:
        return len(os.sched_getaffinity(0))
    except (AttributeError, OSError):
        return os.cpu_count() or 1


def _check_name(text: str, flag: str) -> Path:
    if text == "" or text.strip() == "":
        raise ValueError(f"{flag} {show(text)}: an empty name; give a folder")
    if "\0" in text:
        raise ValueError(f"{flag} {show(text)}: holds a NUL byte")
    for part in Path(text).parts:
        if len(os.fsencode(part)) > _NAME_MAX:
            raise ValueError(f"{flag} {show(text)}: a name of {len(os.fsencode(part))} bytes in it, more than "
                             f"the {_NAME_MAX} a file system takes")
    return Path(text)


def check_folder(text: str, flag: str) -> Path:
    """An output folder: a valid name, not a system folder, not a home folder itself, not inside /proc etc."""
    p = _check_name(text, flag)
    real = os.path.realpath(os.path.abspath(p))
    homes = {os.path.realpath(os.path.expanduser("~"))}
    if real in SYSTEM_FOLDERS or real in homes or os.path.dirname(real) == "/home":
        kind = "a system folder" if real in SYSTEM_FOLDERS else "a home folder itself"
        raise ValueError(f"{flag} {show(text)}: is {kind} ({show(real)}); a study writes files into it and "
                         "--fresh removes them: give a folder of its own")
    for tree in SYSTEM_TREES:
        if real.startswith(tree + "/"):
            raise ValueError(f"{flag} {show(text)}: is inside {tree}, a system folder; give a folder of your own")
    return p


def precheck(args) -> None:
    """Every check of the command's arguments that needs no model; ValueError in one line."""
    for dest, flag in _INPUTS:
        v = getattr(args, dest, None)
        if v is not None:
            _check_name(v, flag)
            read_input(v, f"{flag}")  # opened and checked, not yet parsed: that is the loaders'
    if getattr(args, "out", None) is not None:
        check_folder(args.out, "--out")
    if getattr(args, "build_dir", None) is not None:
        check_folder(args.build_dir, "--build-dir")
        if args.build_dir.startswith("-"):
            args.build_dir = os.path.join(".", args.build_dir)
    if getattr(args, "write", None) is not None:
        _check_name(args.write, "--write")
    if args.command == "report":
        _check_name(args.folder, "report")
    workers = getattr(args, "workers", None)
    if workers is not None and workers > _cpus() and not getattr(args, "oversubscribe", False):
        raise ValueError(f"--workers {workers}: this machine has {_cpus()} CPU(s); more worker processes than "
                         "CPUs only share them (each also holds its own compiled loop in memory); add "
                         "--oversubscribe to run them anyway")


def created_by_us(args) -> Path | None:
    """The outermost part of ``--out`` that does not exist yet (what this command would create), or None."""
    if args.command == "simulate" and args.out is None:  # the default folder, named here once
        if args.maneuver == "disturbed-circle":
            args.out = "runs/disturbed_circle"
        elif args.yaw_rate is not None:
            args.out = f"runs/circle_{args.yaw_rate:g}_{args.controller}"
    out = getattr(args, "out", None)
    if not out:
        return None
    try:
        p = Path(os.path.abspath(out))
        if p.exists():
            return None
        top = p
        while not top.parent.exists() and top.parent != top:
            top = top.parent
        return top
    except (OSError, ValueError):
        return None


def remove_if_refused(top: Path | None) -> None:
    """Remove ``top`` (made by a command that was then refused) if it holds only folders and the study lock."""
    # deferred: studies.lock needs fcntl (POSIX only); `supercav --help` runs without it
    from ..studies.lock import LOCK

    if top is None or not top.is_dir():
        return
    try:
        for dirpath, dirs, files in os.walk(top):
            if any(f != LOCK for f in files):
                return
        for dirpath, dirs, files in os.walk(top, topdown=False):
            for f in files:
                os.unlink(os.path.join(dirpath, f))
            os.rmdir(dirpath)
    except OSError:  # whatever cannot be removed stays: it is empty but for the lock
        pass


def warn_above_steady_max(model, yaw_rate_deg: float) -> None:
    """One line on stderr when |yaw_rate_deg| is above the steady-turn maximum of ``model`` (the trim NLP,
    about a second): the run still goes, as an experiment beyond the steady envelope."""
    # deferred: `supercav --help` and a refused flag import no CasADi, NumPy or study (start-up)
    from ..allocation.trim import max_yaw_rate

    res = max_yaw_rate(model, check=False)
    top = math.degrees(res.yaw_rate)
    if res.trim.feasible and abs(yaw_rate_deg) > top:
        print(f"supercav: warning: --yaw-rate {yaw_rate_deg:g} deg/s is above this vehicle's steady maximum "
              f"of {top:.1f} deg/s (supercav max-yaw-rate): no trim holds it, the run shows what the controller "
              "does beyond the envelope", file=sys.stderr, flush=True)
