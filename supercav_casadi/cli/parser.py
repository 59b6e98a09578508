"""The argument parser of ``supercav``: every option with plain-text help and its default.

The commands are the rows of :data:`COMMANDS` and, after them, the studies of the study registry
that have a command (:func:`..studies.registry.study_commands`: its name, help and options
function), so a new study's command needs no edit here. The options are in ``options_*.py``:
the shared ones and the checked number types in :mod:`.options_common`, the studies' in
:mod:`.options_studies`, the others' in :mod:`.options_tools`.
"""

from __future__ import annotations

import argparse

from .. import __version__
from ..studies import presets
from ..studies.registry import resolve, study_commands
from .options_common import (DURATION, MAX_SERIES, WORKERS, YAW_RATE_MAX_DEG, _build_arg, _Disturbances,  # noqa: F401
                             _fresh_arg, _Formatter, _keep_series_arg, _model_arg, _out_arg, _Parser,
                             _no_figures_arg, _path_controller_arg, _scheduler_arg, _series_args, _sim_common,
                             _workers_arg, number, yaw_rate)
from .options_studies import (_opts_envelope, _opts_montecarlo, _opts_reproduce, _opts_robustness,  # noqa: F401
                              _opts_sweep)
from .options_tools import (_opts_bench, _opts_calibrate, _opts_max_yaw_rate, _opts_params, _opts_report,
                            _opts_sensitivity, _opts_simulate, _opts_trim)
from . import options_studies, opts_data
from .opts_mex import add_mex_option

__all__ = ["build_parser", "YAW_RATE_MAX_DEG"]

DESCRIPTION = ("Guidance, control and maneuverability analysis of a supercavitating vehicle "
               "(Yang, Lu & Xu 2023), written once in CasADi.")
EPILOG = ("Every command that reads a vehicle takes --model FILE (default: the package's yang2023.toml) and "
          "--json for machine-readable output on stdout (progress goes to stderr). Exit status: 0 done, "
          "1 done but a result is infeasible or stopped, 2 bad input (one line naming the file, key or "
          "option), 3 a compiler or solver failure, 130 interrupted.")


def _opts_codegen(p: argparse.ArgumentParser) -> None:
    """Options of ``supercav codegen``."""
    _out_arg(p, None, "the generated C sources")
    p.add_argument("--max-iter", type=number(1, 1000, integer=True), default=40, metavar="N",
                   help="SQP iteration bound of one solve")
    p.add_argument("--target", choices=("host", "cortex-m7"), default="host",
                   help="which Makefile to write: host (gcc: library, tests, sanitizers, qemu-arm) or "
                        "cortex-m7 (arm-none-eabi-gcc, newlib-nano, sizes and stack depth; the allocator or, "
                        "with --controller, the whole controller)")
    p.add_argument("--cases", type=number(1, 100000, integer=True), default=200, metavar="N",
                   help="reference cases for the C test program")
    p.add_argument("--build", action="store_true", help="also run make")
    p.add_argument("--controller", action="store_true",
                   help="write the whole controller (guidance, control laws, adaptation, allocation) as one C "
                        "function instead of the allocator alone")
    p.add_argument("--scenario", metavar="FILE", default=None,
                   help="--controller: gains and settings (default: the package's scenarios/paper.toml)")
    p.add_argument("--kind", choices=presets.CONTROLLERS, default=presets.PATH_CONTROLLER,
                   help="--controller: which control law (rbfnn: the paper's network)")
    p.add_argument("--yaw-rate", type=yaw_rate, metavar="DEG", default=20.0,
                   help="--controller: commanded yaw rate of the recorded replay run [deg/s]")
    p.add_argument("--steps", type=number(1, 100000, integer=True), default=2000, metavar="N",
                   help="--controller: control steps of the recorded replay run")
    add_mex_option(p)
    _build_arg(p)
    _model_arg(p)


# (command, one-line help, its options), in the order of ``supercav --help``; the studies' commands
# follow, from the study registry
COMMANDS = (
    ("params", "print the derived quantities of a vehicle file", _opts_params),
    ("trim", "steady level-turn trim at a yaw rate", _opts_trim),
    ("max-yaw-rate", "largest yaw rate with a trim within the bounds, no planing", _opts_max_yaw_rate),
    ("sensitivity", "exact d(max yaw rate)/d(parameter): which parameter limits the turn", _opts_sensitivity),
    ("calibrate", "value of one parameter at which the max steady yaw rate is a target", _opts_calibrate),
    ("codegen", "write the self-contained C allocator (or, --controller, the whole controller)", _opts_codegen),
    ("simulate", "closed-loop simulations: circle, disturbed-circle", _opts_simulate),
    ("report", "a study's summary from its folder (written by montecarlo, sweep, envelope, ...)", _opts_report),
    ("export", "a study's rows and kept series as csv, parquet, netcdf or mat, with units", opts_data.opts_export),
    ("plot", "every figure of a stored study drawn again from its folder", opts_data.opts_plot),
    ("bench", "benchmarks (medians over repeated runs, paths side by side)", _opts_bench),
)


def all_commands() -> list[tuple]:
    """:data:`COMMANDS` and then the registry's study commands, as (name, help, options function);
    a study entry naming no options function gets ``_opts_<command>`` of :mod:`.options_studies`."""
    studies = [(e.command, e.help, resolve(e.options) if e.options else
                getattr(options_studies, "_opts_" + e.command.replace("-", "_"))) for e in study_commands()]
    return list(COMMANDS) + studies


def build_parser() -> tuple[argparse.ArgumentParser, dict]:
    """The parser and its sub-parsers by command name."""
    parser = _Parser(prog="supercav", description=DESCRIPTION, epilog=EPILOG,
                                     formatter_class=_Formatter, allow_abbrev=False)
    parser.add_argument("--version", action="version", version=f"supercav_casadi {__version__}",
                        help="print the package version and exit")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    subs = {}

    for name, help_text, options in all_commands():
        p = sub.add_parser(name, help=help_text, description=help_text, formatter_class=_Formatter,
                           allow_abbrev=False)  # a misspelt flag is refused, never taken for another
        options(p)
        if any(a.dest == "workers" for a in p._actions):
            p.add_argument("--oversubscribe", action="store_true",
                           help="allow --workers above the machine's CPU count (refused without it)")
        subs[name] = p
    return parser, subs
