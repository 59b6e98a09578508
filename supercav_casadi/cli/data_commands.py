"""``supercav export DIR`` and ``supercav plot DIR``: a stored study as open files, and its figures again."""

from __future__ import annotations

import os

from .output import emit, progress

__all__ = ["cmd_export", "cmd_plot"]


def _files_text(d: dict) -> str:
    return "\n".join(f"wrote {f['path']} ({f['bytes']:,} bytes)" for f in d["files"])


def _result(paths) -> dict:
    return {"files": [{"path": str(p), "bytes": os.path.getsize(p)} for p in paths]}


def _read(folder):
    # deferred: `supercav --help` and a refused flag import no CasADi, NumPy or study (start-up)
    from ..studies.reader import read_study

    data = read_study(folder)
    for msg in data.problems:
        progress(f"{folder}: {msg}")
    return data


def cmd_export(args) -> int:
    # deferred: `supercav --help` and a refused flag import no CasADi, NumPy or study (start-up)
    from ..studies.export import export

    data = _read(args.folder)
    try:
        paths = export(data, args.format, args.out_file, series=args.series)
    except ImportError as exc:  # an optional dependency: one line naming the extra, exit 2
        raise ValueError(str(exc)) from None
    emit(args, _result(paths), _files_text)
    return 0


def cmd_plot(args) -> int:
    data = _read(args.folder)
    try:
        paths = data.plot(out=args.out)
    except ImportError as exc:
        raise ValueError(str(exc)) from None
    emit(args, _result(paths), _files_text)
    return 0
