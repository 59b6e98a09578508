"""How a command's output leaves: progress on stderr, the result as text or JSON on stdout."""

from __future__ import annotations

import json
import sys

__all__ = ["progress", "emit"]


def progress(msg: str) -> None:
    """Progress lines go to stderr, so ``--json`` output on stdout stays clean."""
    print(msg, file=sys.stderr, flush=True)


def emit(args, result, as_text) -> None:
    """The one way a result leaves: JSON on stdout with ``--json``, else the text of ``as_text(result)``."""
    if args.json:
        # deferred: `supercav --help` and a refused flag import no CasADi, NumPy or study (start-up)
        from ..studies.runfolder import jsonable

        print(json.dumps(jsonable(result), indent=2))
    else:
        print(as_text(result))
