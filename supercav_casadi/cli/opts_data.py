"""The options of ``supercav export`` and ``supercav plot`` (a study folder read as data)."""

from __future__ import annotations

import argparse

from ..studies.export_formats import FORMATS

__all__ = ["opts_export", "opts_plot"]


def opts_export(p: argparse.ArgumentParser) -> None:
    """Options of ``supercav export``."""
    p.add_argument("folder", metavar="DIR", help="the study folder (holding manifest.json and rows.jsonl)")
    p.add_argument("--format", required=True, choices=FORMATS,
                   help="csv (rows with a units line, a file per kept series), parquet (pyarrow), netcdf "
                        "(xarray with h5netcdf), mat (scipy.io, MATLAB 5: also GNU Octave)")
    p.add_argument("--out", dest="out_file", metavar="FILE", required=True,
                   help="the file to write (csv and parquet write companion files beside it: docs/studies.md)")
    p.add_argument("--no-series", dest="series", action="store_false",
                   help="the rows only, without the kept series")
    p.add_argument("--json", action="store_true", help="print the files written as JSON on stdout")


def opts_plot(p: argparse.ArgumentParser) -> None:
    """Options of ``supercav plot``."""
    p.add_argument("folder", metavar="DIR", help="the study folder (holding manifest.json and rows.jsonl)")
    p.add_argument("--out", metavar="FOLDER", default=None,
                   help="where the figures go (default: DIR/figures; the PNGs the study wrote into DIR "
                        "are never replaced)")
    p.add_argument("--json", action="store_true", help="print the files written as JSON on stdout")
