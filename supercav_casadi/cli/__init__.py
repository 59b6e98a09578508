"""Command line: ``supercav <command>`` (also ``python -m supercav_casadi``).

``supercav --help`` lists the commands, ``supercav <command> --help`` their
options. A bad file or option exits with status 2 and one line naming the
file, key or option; Ctrl-C exits with status 130 and one line.
"""

from __future__ import annotations

import sys

from .commands import COMMANDS
from .parser import build_parser

__all__ = ["main", "build_parser"]


def main(argv: list[str] | None = None) -> int:
    parser, subs = build_parser()
    try:
        args, extra = parser.parse_known_args(argv)
        if extra:  # report a wrong flag with the usage of the command it was given to
            subs[args.command].error(f"unrecognized arguments: {' '.join(extra)}")
    except SystemExit as exc:  # --help, --version (0) or a usage error (2)
        return int(exc.code or 0)
    try:
        return COMMANDS[args.command](args)
    except BrokenPipeError:  # stdout closed early (e.g. piped into head): not an error of ours
        import os

        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 0
    except KeyboardInterrupt as exc:
        msg = str(exc) or f"{args.command} interrupted; no unfinished file was left under its final name"
        print(f"supercav: {msg}", file=sys.stderr, flush=True)
        return 130
    except ValueError as exc:
        print(f"supercav: error: {exc}", file=sys.stderr)
        return 2
    except RuntimeError as exc:  # a compiler or solver failure, reported without a traceback
        print(f"supercav: failed: {exc}", file=sys.stderr)
        return 3


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
