"""The ``--mex`` option of ``supercav codegen`` (its own module: the parser's is being split)."""

from __future__ import annotations

import argparse

__all__ = ["add_mex_option"]


def add_mex_option(p: argparse.ArgumentParser) -> None:
    """``--mex``: also write the MATLAB/GNU Octave MEX gateway of the bundle."""
    p.add_argument("--mex", action="store_true",
                   help="also write a MATLAB/GNU Octave MEX gateway (supercav_alloc_mex.c or, with --controller, "
                        "supercav_controller_mex.c), its .m help wrapper, build_mex.m and Makefile.mex, the cases "
                        "as text and an example .m script; with --build, also compile it with mkoctfile "
                        "(GNU Octave; the MATLAB build line is not tested here)")
