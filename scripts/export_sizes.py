"""The sizes of ``supercav export`` of one study folder in every format (docs/studies.md).

    python scripts/export_sizes.py STUDY_DIR OUT_DIR

exports STUDY_DIR (read only) into OUT_DIR as csv, parquet, netcdf and mat, with and without
the kept series, and prints one JSON object: the study's runs, kept series and folder size,
and per format the bytes of every file written and the wall time of the export.
"""

from __future__ import annotations

import json
import os
import sys
import time
from pathlib import Path

from supercav_casadi.studies.export import FORMATS, export
from supercav_casadi.studies.reader import read_study

_EXT = {"csv": "csv", "parquet": "parquet", "netcdf": "nc", "mat": "mat"}


def _machine() -> str:
    """The CPU model and count, from /proc/cpuinfo (Linux)."""
    try:
        name = next(x.split(":", 1)[1].strip() for x in open("/proc/cpuinfo") if x.startswith("model name"))
    except (OSError, StopIteration):
        name = "unknown CPU"
    return f"{os.cpu_count()} x {name}"


def main(study: str, out: str) -> dict:
    data = read_study(study)
    folder = Path(study)
    rows = (folder / "rows.jsonl").stat().st_size
    series = sum(p.stat().st_size for p in (folder / "series").glob("*.npz"))
    got = {"study": data.study, "runs": len(data.rows), "kept_series": len(data.series_ids),
           "rows_jsonl_bytes": rows, "series_npz_bytes": series, "machine": _machine(),
           "formats": {}}
    for fmt in FORMATS:
        for with_series in (True, False):
            t0 = time.perf_counter()
            name = f"{'all' if with_series else 'rows'}.{_EXT[fmt]}"
            paths = export(data, fmt, Path(out) / name, series=with_series)
            got["formats"][f"{fmt}{'' if with_series else ' --no-series'}"] = {
                "bytes": sum(p.stat().st_size for p in paths), "files": len(paths),
                "wall_s": round(time.perf_counter() - t0, 1)}
    return got


if __name__ == "__main__":
    print(json.dumps(main(*sys.argv[1:3]), indent=1))
