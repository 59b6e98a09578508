"""The building blocks of the ``supercav`` options: the parser and help classes, the checked
number types and the options many commands share (``--model``, ``--out``, ``--workers``, the series
policy, ...).

Numeric options are checked here (finite, in range, the option named in the message, exit status
2) before any model is loaded. What ``--keep-series failed`` counts as failed is the study's own
words, read from the study registry (:mod:`..studies.registry`).
"""

from __future__ import annotations

import argparse
import math
import sys

from ..studies import presets
from ..studies.registry import entry
from .checks import one_line

YAW_RATE_MAX_DEG = math.degrees(10.0)  # the scenario's range, 10 rad/s


class _Parser(argparse.ArgumentParser):
    """A bad value of an option is refused in one line; the usage is shown only for a wrong flag or a
    missing argument. The message is cut and kept on one line (a value may be 10 MB or hold newlines)."""

    def error(self, message):
        if (message.startswith("argument ") and not message.startswith("argument COMMAND")
                and ": expected " not in message):  # a bad value, not a wrong or missing flag
            self.exit(2, f"{self.prog}: error: {one_line(message)}\n")
        self.print_usage(sys.stderr)
        self.exit(2, f"{self.prog}: error: {one_line(message)}\n")


class _Formatter(argparse.HelpFormatter):
    """Shows each option's default unless the help text already states it."""

    def _get_help_string(self, action):
        h = action.help or ""
        if ("%(default)" not in h and "default" not in h and action.option_strings
                and action.default is not None and action.default is not False
                and action.default is not argparse.SUPPRESS):
            h += " (default: %(default)s)"
        return h


def number(lo: float | None = None, hi: float | None = None, unit: str = "", integer: bool = False,
           lo_open: bool = False):
    """An argparse type: a finite number (or whole number) in [lo, hi] (``lo_open``: lo excluded)."""
    u = f" {unit}" if unit else ""

    def parse(text: str):
        try:
            v = int(text) if integer else float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{text!r} is not a {'whole ' if integer else ''}number") from None
        try:
            finite = math.isfinite(v)
        except OverflowError:  # a whole number of hundreds of digits
            finite = False
        if not finite:
            raise argparse.ArgumentTypeError(f"{text!r} is not a finite number")
        if lo is not None and (v <= lo if lo_open else v < lo):
            raise argparse.ArgumentTypeError(f"{text}{u} must be {'>' if lo_open else '>='} {lo:g}{u}")
        if hi is not None and v > hi:
            raise argparse.ArgumentTypeError(f"{text}{u} must be <= {hi:g}{u}")
        return v
    parse.__name__ = "number"
    return parse


def yaw_rate(text: str) -> float:
    v = number(unit="deg/s")(text)
    if abs(v) > YAW_RATE_MAX_DEG:
        raise argparse.ArgumentTypeError(
            f"{text} deg/s is out of range: |yaw rate| must be <= {YAW_RATE_MAX_DEG:.1f} deg/s (10 rad/s)")
    return v


class _Disturbances:
    """The names of the one registry of disturbances (:data:`simulation.disturbances.DISTURBANCES`, used by
    the scenario check too), read when first needed: importing it imports CasADi, which every command
    would otherwise pay for at start-up, even one refusing a bad file."""

    def _names(self):
        # deferred: `supercav --help` and a refused flag import no CasADi, NumPy or study (start-up)
        from ..simulation.disturbances import DISTURBANCES

        return DISTURBANCES

    def __iter__(self):
        return iter(self._names())

    def __contains__(self, name):
        return name in self._names()

    def __len__(self):
        return len(self._names())


def _path_controller_arg(p):
    p.add_argument("--controller", choices=presets.CONTROLLERS, default=presets.PATH_CONTROLLER,
                   help="controller: rbfnn_robust (the RBFNN-SMC whose estimator does not collapse) or rbfnn "
                        "(the paper's network), smc, pid")


DURATION = number(0.0, 1e9, "s", lo_open=True)  # 1e9 s (31 years): far past any fuel; a step count that fits
WORKERS = number(1, 1024, integer=True)


def _model_arg(p):
    p.add_argument("--model", metavar="FILE", default=None,
                   help="vehicle TOML file (default: the package's yang2023.toml)")
    p.add_argument("--json", action="store_true", help="print the result as JSON on stdout instead of a table")


def _out_arg(p, default: str | None, what: str, default_text: str | None = None):
    """``--out``: required when there is no default and no ``default_text``."""
    shown = default_text or default
    p.add_argument("--out", metavar="DIR", default=default, required=shown is None,
                   help=f"output folder for {what}" + (" (required)" if shown is None else
                                                       f" (default: {shown}, relative to the working directory)"))


def _workers_arg(p, default: int | None = None):
    """``--workers N``, 1 to 1024 (above the CPU count only with ``--oversubscribe``, added by the parser to
    every command that has it); ``default`` None: the number of CPUs, 1: the runs go in this process."""
    shown = "the number of CPUs" if default is None else "1, in this process" if default == 1 else str(default)
    p.add_argument("--workers", type=WORKERS, default=default, metavar="N",
                   help=f"parallel worker processes (default: {shown})")


def _no_figures_arg(p):
    p.add_argument("--no-figures", action="store_true", help="write no PNG figures")


def _fresh_arg(p):
    p.add_argument("--fresh", action="store_true",
                   help="start over: remove the study previously written into --out (without it, a folder "
                        "holding a study made with other settings is refused)")


def _build_arg(p):
    p.add_argument("--build-dir", metavar="DIR", default=None,
                   help="where the fast path compiles (default: the per-user cache, $SUPERCAV_CACHE or "
                        "$XDG_CACHE_HOME/supercav)")


def _scheduler_arg(p):
    p.add_argument("--scheduler", metavar="ADDRESS", default=None,
                   help="run the batch on Dask: local:N for a LocalCluster of N worker processes (N at most "
                        "the machine's CPU count), or the address of a Dask scheduler (tcp://host:port, which "
                        "must answer within 20 s); needs the cluster extra "
                        "(pip install 'supercav_casadi[cluster]') (default: local processes, --workers)")


MAX_SERIES = 10  # = studies.series.MAX_SERIES (not imported here: it imports NumPy)


def _keep_series_arg(p, default: str = "first,failed", why: str = "", command: str = "montecarlo"):
    p.add_argument("--keep-series", choices=("none", "first", "failed", "first,failed", "all"),
                   default=default, metavar="POLICY",
                   help="which runs keep their full time series (compressed NPZ in series/), one of: none; "
                        "first (run 0); failed (the runs that failed: " + entry(command).failed_means + "); "
                        "first,failed (both); all. Every run keeps its row "
                        f"(default: {default}{why})")


def _series_args(p, command: str):
    """``--keep-series`` and ``--max-series`` of the Monte Carlo and robustness studies."""
    _keep_series_arg(p, command=command)
    p.add_argument("--max-series", type=number(0, 10**9, integer=True), default=MAX_SERIES, metavar="N",
                   help="keep at most N series in all, chosen by run id whatever the workers: run 0 for first, "
                        "then the failed runs with the smallest ids (re-run for their series once every row is "
                        "in), runs 0..N-1 for all; 0: no bound. A series of the 21 s Section 4.3 path is about "
                        "10 MB and a row 0.7 kB, so a 10,000-run study keeps 10,000 x 0.7 kB + 10 x 10 MB = about "
                        "110 MB with the default (unbounded, with 60 %% of its runs failing: 60 GB) "
                        "(default: %(default)s)")


def _sim_common(p, out_default: str | None, what: str, default_text: str | None = None):
    _model_arg(p)
    p.add_argument("--scenario", metavar="FILE", default=None,
                   help="gains and settings (default: the package's scenarios/paper.toml)")
    _out_arg(p, out_default, what, default_text)
    p.add_argument("--backend", choices=("fast", "ipopt", "fast-vm"), default="fast",
                   help="fast: compiled step with the generated SQP allocator; ipopt: the Python-stepped "
                        "reference; fast-vm: the fast step in CasADi's virtual machine, no compiler")
    p.add_argument("--integrator", choices=("rk", "cvodes", "idas"), default=None,
                   help="the plant's integrator over a control step: rk (fixed-step RK4, compiled) or the "
                        "variable-step reference cvodes/idas (abstol 1e-16, reltol 1e-10; not compiled: "
                        "with --backend fast-vm or ipopt) (default: the scenario file's, rk)")
    _build_arg(p)
    _no_figures_arg(p)
    p.add_argument("--disturbance-units", choices=("force", "acceleration"), default=None,
                   help="read the paper's disturbance numbers as N, N m or as m/s^2, rad/s^2 "
                        "(default: the scenario file's, force)")
    _fresh_arg(p)
