"""Command line: ``supercav <command>`` (also ``python -m supercav_casadi``).

``supercav --help`` lists the commands, ``supercav <command> --help`` their
options. A bad file or option exits with status 2 and one line naming the
file, key or option; Ctrl-C exits with status 130 and one line.
"""

from __future__ import annotations

import errno
import os
import signal
import sys
import threading

from . import checks
from .commands import command
from .parser import build_parser

__all__ = ["main", "build_parser"]

_DISK_FULL = (errno.ENOSPC, errno.EDQUOT)


def main(argv: list[str] | None = None) -> int:
    # the commands write PNG files: Agg, unless the user chose a backend (the package itself never selects one)
    os.environ.setdefault("MPLBACKEND", "Agg")
    parser, subs = build_parser()
    try:
        args, extra = parser.parse_known_args(argv)
        if extra:  # report a wrong flag with the usage of the command it was given to
            subs[args.command].error(f"unrecognized arguments: {' '.join(extra)}")
    except SystemExit as exc:  # --help, --version (0) or a usage error (2)
        return int(exc.code or 0)
    interrupted: list[KeyboardInterrupt] = []

    def on_sigint(signum, frame):
        # remembered, because CasADi can turn the KeyboardInterrupt raised here into a
        # RuntimeError or a None result that then fails elsewhere
        interrupted.append(KeyboardInterrupt())
        raise interrupted[-1]

    in_main = threading.current_thread() is threading.main_thread()
    previous = signal.signal(signal.SIGINT, on_sigint) if in_main else None
    made = checks.created_by_us(args)  # removed again if the command is refused
    rc = 2
    try:
        checks.precheck(args)
        rc = command(args.command)(args)
        if interrupted:
            raise interrupted[-1]
        return rc
    except BrokenPipeError:  # stdout closed early (e.g. piped into head): not an error of ours
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 0
    except Exception as exc:
        if interrupted:  # whatever surfaced after Ctrl-C is the interrupt
            return _interrupted(args, None)
        if isinstance(exc, ValueError):
            print(f"supercav: error: {checks.one_line(exc)}", file=sys.stderr)
            return 2
        if isinstance(exc, OSError) and exc.errno in _DISK_FULL:  # a full disk, wherever it is met
            where = f" ({exc.filename})" if exc.filename else ""
            print(f"supercav: failed: no space left on the device{where}; no unfinished file was left "
                  f"under its final name; free some space and run the same command again (a study resumes)", file=sys.stderr)
            return 3
        rc = 3
        if isinstance(exc, RuntimeError):  # a compiler or solver failure, reported without a traceback
            print(f"supercav: failed: {checks.one_line(exc)}", file=sys.stderr)
            return 3
        if isinstance(exc, OSError):  # the system refused a file operation: say which, no traceback
            where = f" ({checks.show(exc.filename)})" if exc.filename else ""
            print(f"supercav: failed: {checks.one_line(exc.strerror or exc)}{where}", file=sys.stderr)
            return 3
        if os.environ.get("SUPERCAV_TRACEBACK"):
            raise
        # a bug of ours: one line naming it (SUPERCAV_TRACEBACK=1 shows the traceback)
        print(f"supercav: failed: internal error {type(exc).__name__}: {checks.one_line(exc, 200)} (please report "
              "it; SUPERCAV_TRACEBACK=1 shows where)", file=sys.stderr)
        return 3
    except KeyboardInterrupt as exc:
        rc = 130
        return _interrupted(args, exc)
    finally:
        # deferred: studies.lock needs fcntl (POSIX only); `supercav --help` runs without it
        from ..studies.lock import release_all

        release_all()  # the study folders this command locked (commands._study_out)
        if rc == 2:
            checks.remove_if_refused(made)
        if in_main:
            signal.signal(signal.SIGINT, previous)


def _interrupted(args, exc) -> int:
    msg = (str(exc) if exc is not None else "") or (f"{args.command} interrupted; no unfinished file was left "
                                                    "under its final name")
    print(f"supercav: {msg}", file=sys.stderr, flush=True)
    return 130


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
