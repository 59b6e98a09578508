"""The argument parser of ``supercav``: every option with plain-text help and its default.

Numeric options are checked here (finite, in range, the option named in the
message, exit status 2) before any model is loaded.
"""

from __future__ import annotations

import argparse
import math

from .. import __version__
from ..studies import presets

__all__ = ["build_parser", "YAW_RATE_MAX_DEG"]

DESCRIPTION = ("Guidance, control and maneuverability analysis of a supercavitating vehicle "
               "(Yang, Lu & Xu 2023), written once in CasADi.")
EPILOG = ("Every command that reads a vehicle takes --model FILE (default: the package's yang2023.toml) and "
          "--json for machine-readable output on stdout (progress goes to stderr). Exit status: 0 done, "
          "1 done but a result is infeasible or stopped, 2 bad input (one line naming the file, key or "
          "option), 3 a compiler or solver failure, 130 interrupted.")
YAW_RATE_MAX_DEG = math.degrees(10.0)  # the scenario's range, 10 rad/s


class _Parser(argparse.ArgumentParser):
    """A bad value of an option is refused in one line; the usage is shown only for a wrong flag or a
    missing argument. The message is cut and kept on one line (a value may be 10 MB or hold newlines)."""

    def error(self, message):
        from .checks import one_line

        if (message.startswith("argument ") and not message.startswith("argument COMMAND")
                and ": expected " not in message):  # a bad value, not a wrong or missing flag
            self.exit(2, f"{self.prog}: error: {one_line(message)}\n")
        self.print_usage(__import__("sys").stderr)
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


#: What the ``failed`` policy of --keep-series counts as failed, per command (the code's test:
#: the predicates of studies.registry: montecarlo_failed, sweep_failed, robustness_failed).
FAILED_MEANS = {
    "montecarlo": "stopped (left the model's validity), planing or an allocation failure",
    "sweep": "an error, stopped, planing or an allocation failure",
    "robustness": "did not pass the criteria, whatever the reason (cross-track above the limit alone counts)",
    "reproduce": "the Monte Carlo's: stopped, planing or an allocation failure",
}


def _keep_series_arg(p, default: str = "first,failed", why: str = "", command: str = "montecarlo"):
    p.add_argument("--keep-series", choices=("none", "first", "failed", "first,failed", "all"),
                   default=default, metavar="POLICY",
                   help="which runs keep their full time series (compressed NPZ in series/), one of: none; "
                        "first (run 0); failed (the runs that failed: " + FAILED_MEANS[command] + "); "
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
    p.add_argument("--no-figures", action="store_true", help="write no PNG figures")
    p.add_argument("--disturbance-units", choices=("force", "acceleration"), default=None,
                   help="read the paper's disturbance numbers as N, N m or as m/s^2, rad/s^2 "
                        "(default: the scenario file's, force)")
    _fresh_arg(p)


def _opts_params(p: argparse.ArgumentParser) -> None:
    """Options of ``supercav params``."""
    _model_arg(p)


def _opts_trim(p: argparse.ArgumentParser) -> None:
    """Options of ``supercav trim``."""
    p.add_argument("--yaw-rate", type=yaw_rate, required=True, metavar="DEG",
                   help=f"yaw rate [deg/s], |value| <= {YAW_RATE_MAX_DEG:.1f} (required, no default)")
    p.add_argument("--time", type=number(0.0, unit="s"), default=0.0, metavar="S",
                   help="time t for the mass m0 + mdot t [s], before the fuel runs out")
    _model_arg(p)


def _opts_max_yaw_rate(p: argparse.ArgumentParser) -> None:
    """Options of ``supercav max-yaw-rate``."""
    p.add_argument("--time", type=number(0.0, unit="s"), default=0.0, metavar="S",
                   help="time t for the mass m0 + mdot t [s], before the fuel runs out")
    p.add_argument("--no-check", action="store_true", help="skip the bisection cross-check")
    _model_arg(p)


def _opts_envelope(p: argparse.ArgumentParser) -> None:
    """Options of ``supercav envelope``."""
    _out_arg(p, "runs/envelope", "envelope.csv, envelope.json and the figures")
    _fresh_arg(p)
    p.add_argument("--workers", type=WORKERS, default=1, metavar="N",
                   help="parallel worker processes (default: 1, in this process)")
    _scheduler_arg(p)
    _model_arg(p)


def _opts_sensitivity(p: argparse.ArgumentParser) -> None:
    """Options of ``supercav sensitivity``."""
    p.add_argument("--params", nargs="+", default=None, metavar="NAME",
                   help="parameters to differentiate by (default: all vehicle parameters)")
    p.add_argument("--fd", action="store_true", help="also central finite differences (rebuilt models)")
    _model_arg(p)


def _opts_calibrate(p: argparse.ArgumentParser) -> None:
    """Options of ``supercav calibrate``."""
    p.add_argument("--param", required=True, metavar="NAME",
                   help="parameter to calibrate, e.g. delta_r_max, delta_f_max, sigma, C_x0, m0 (required)")
    p.add_argument("--target-yaw-rate", type=yaw_rate, required=True, metavar="DEG",
                   help="target maximum steady yaw rate [deg/s] (required)")
    p.add_argument("--low", type=number(), default=None, metavar="X",
                   help="search range low end, deg for limits, else SI (default: the parameter's own range)")
    p.add_argument("--high", type=number(), default=None, metavar="X",
                   help="search range high end (default: the parameter's own range)")
    p.add_argument("--write", metavar="FILE", default=None,
                   help="write the model file with the calibrated value (default: write nothing)")
    _model_arg(p)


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
    _build_arg(p)
    _model_arg(p)


def _opts_simulate(p: argparse.ArgumentParser) -> None:
    """Options of ``supercav simulate``."""
    p.add_argument("maneuver", choices=("circle", "disturbed-circle"), help="circle: one steady turn; "
                   "disturbed-circle: Section 4.2, RBFNN-SMC against SMC under a disturbance")
    p.add_argument("--yaw-rate", type=yaw_rate, metavar="DEG", default=None,
                   help="commanded yaw rate [deg/s] (default: required for circle; for disturbed-circle the "
                        "largest whole deg/s at least 1 below the maximum steady yaw rate)")
    p.add_argument("--duration", type=DURATION, metavar="S", default=None,
                   help=f"simulated time [s] (default: {presets.CIRCLE_DURATION_S:g} for circle, "
                        f"{presets.DISTURBED_DURATION_S:g} for disturbed-circle)")
    p.add_argument("--controller", choices=presets.CONTROLLERS, default=presets.PAPER_CONTROLLER,
                   help="controller of the circle")
    p.add_argument("--disturbance", choices=_Disturbances(), default="none", metavar="NAME",
                   help="disturbance, one of %(choices)s (default: none; disturbed-circle reads none as paper)")
    _sim_common(p, None, "the run folder",
                "runs/circle_<yaw rate>_<controller> or runs/disturbed_circle")


def _opts_sweep(p: argparse.ArgumentParser) -> None:
    """Options of ``supercav sweep``."""
    p.add_argument("--yaw-rates", type=yaw_rate, nargs="+", default=list(presets.SWEEP_YAW_RATES_DEG),
                   metavar="DEG", help="yaw rates of the chosen controller [deg/s]")
    p.add_argument("--pid-rates", type=yaw_rate, nargs="+", default=list(presets.SWEEP_PID_RATES_DEG),
                   metavar="DEG", help="yaw rates of the PID baseline [deg/s]")
    p.add_argument("--duration", type=DURATION, default=presets.SWEEP_DURATION_S, metavar="S",
                   help="simulated time of each turn [s]")
    p.add_argument("--workers", type=WORKERS, default=1, metavar="N",
                   help="parallel worker processes (default: 1, in this process)")
    _scheduler_arg(p)
    _keep_series_arg(p, "all", "; the figures are drawn from the kept series", command="sweep")
    _sim_common(p, "runs/sweep", "the sweep (resumable)")


def _opts_montecarlo(p: argparse.ArgumentParser) -> None:
    """Options of ``supercav montecarlo``."""
    p.add_argument("--runs", type=number(1, 100000, integer=True), default=presets.MONTECARLO_RUNS, metavar="N",
                   help="number of runs (seeds seed, seed+1, ...)")
    p.add_argument("--workers", type=WORKERS, default=None, metavar="N",
                   help="parallel worker processes (default: the number of CPUs)")
    p.add_argument("--seed", type=number(0, 2**32 - 100001, integer=True), default=0, metavar="N",
                   help="seed of the first run")
    p.add_argument("--path-file", default=None, metavar="FILE",
                   help="path to follow (default: the package's paths/section43.toml)")
    p.add_argument("--noise-deg-s", type=number(0.0, 100.0, "deg/s"), default=presets.MONTECARLO_NOISE_DEG_S,
                   metavar="DEG", help="std of the white noise on the yaw-rate measurement [deg/s]")
    p.add_argument("--duration", type=DURATION, default=None, metavar="S",
                   help="simulated time of each run [s] (default: path length / V)")
    _path_controller_arg(p)
    _scheduler_arg(p)
    _series_args(p, "montecarlo")
    _sim_common(p, "runs/montecarlo", "the study (resumable)")


def _opts_robustness(p: argparse.ArgumentParser) -> None:
    """Options of ``supercav robustness``."""
    p.add_argument("--uncertainty", metavar="FILE", default=None,
                   help="uncertainty ranges and criteria (default: the package's uncertainty/yang2023.toml)")
    p.add_argument("--runs", type=number(1, 1000000, integer=True), default=100, metavar="N",
                   help="number of samples (run i: sample i, noise seed seed+i)")
    p.add_argument("--seed", type=number(0, 2**32 - 1000001, integer=True), default=0, metavar="S",
                   help="seed of the sampler and of the first run's noise")
    p.add_argument("--sampler", choices=("lhs", "random"), default="lhs",
                   help="lhs: Latin hypercube (one sample per stratum in each parameter); random: plain random")
    p.add_argument("--maneuver", choices=("path", "circle", "disturbed-circle"), default="path",
                   help="path: the Section 4.3 path (LOS, D_q1, noise); circle: a steady turn at --yaw-rate; "
                        "disturbed-circle: Section 4.2's disturbed turn")
    p.add_argument("--yaw-rate", type=yaw_rate, default=None, metavar="DEG",
                   help="yaw rate of the circle maneuvers [deg/s] (default: 30 for circle, the maximum "
                        "steady yaw rate less 1 deg/s for disturbed-circle; not for path)")
    p.add_argument("--duration", type=DURATION, default=None, metavar="S",
                   help="simulated time of each run [s] (default: the maneuver's: path length / V, 20 s, 30 s)")
    _path_controller_arg(p)
    p.add_argument("--controller-knows-vehicle", action="store_true",
                   help="the controller and allocation use the sampled vehicle (default: model mismatch, "
                        "they use the nominal vehicle and the sampled deflection limits)")
    p.add_argument("--max-cross-track", type=number(0.0, None, "m", lo_open=True), default=None, metavar="M",
                   help="pass/fail limit on the max cross-track [m] (default: the uncertainty file's)")
    p.add_argument("--workers", type=WORKERS, default=None, metavar="N",
                   help="parallel worker processes (default: the number of CPUs)")
    _model_arg(p)
    p.add_argument("--scenario", metavar="FILE", default=None,
                   help="gains and settings (default: the package's scenarios/paper.toml)")
    _out_arg(p, "runs/robustness", "the study (resumable)")
    _build_arg(p)
    p.add_argument("--no-figures", action="store_true", help="write no PNG figures")
    _fresh_arg(p)
    _scheduler_arg(p)
    _series_args(p, "robustness")


def _opts_reproduce(p: argparse.ArgumentParser) -> None:
    """Options of ``supercav reproduce``."""
    _model_arg(p)
    p.add_argument("--scenario", metavar="FILE", default=None,
                   help="gains and settings (default: the package's scenarios/paper.toml)")
    _out_arg(p, None, "the report and every study")
    p.add_argument("--runs", type=number(1, 100000, integer=True), default=presets.MONTECARLO_RUNS, metavar="N",
                   help="Monte Carlo runs")
    p.add_argument("--workers", type=WORKERS, default=None, metavar="N",
                   help="parallel worker processes (default: the number of CPUs)")
    _scheduler_arg(p)
    _series_args(p, "reproduce")
    _build_arg(p)
    _fresh_arg(p)


def _opts_report(p: argparse.ArgumentParser) -> None:
    """Options of ``supercav report``."""
    p.add_argument("folder", metavar="DIR", help="the study folder (holding manifest.json), or a supercav "
                   "reproduce folder (holding report.json)")
    p.add_argument("--json", action="store_true", help="print the result as JSON on stdout instead of a table")


def _opts_bench(p: argparse.ArgumentParser) -> None:
    """Options of ``supercav bench``."""
    p.add_argument("--cases", type=number(1, 100000, integer=True), default=200, metavar="N",
                   help="allocation cases")
    p.add_argument("--repeats", type=number(1, 1000, integer=True), default=5, metavar="N",
                   help="repeats for each median")
    p.add_argument("--allocation-only", action="store_true", help="skip the closed-loop part")
    p.add_argument("--montecarlo-runs", type=number(0, 100000, integer=True), default=50, metavar="N",
                   help="Monte Carlo runs to time; 0 skips the Monte Carlo timing")
    p.add_argument("--robustness-runs", type=number(0, 1000000, integer=True), default=1000, metavar="N",
                   help="runs of the Section 4.3 robustness study to time (issue target: 1000 in <= 3 min on "
                        "2 cores); 0 skips it")
    p.add_argument("--workers", type=WORKERS, default=None, metavar="N",
                   help="parallel worker processes (default: the number of CPUs)")
    p.add_argument("--batch-runs", type=number(0, 100000, integer=True), default=200, metavar="N",
                   help="runs of the Dask speed-up study (1 against 2 LocalCluster workers; 0 skips it, as "
                        "does a missing Dask)")
    p.add_argument("--batch-repeats", type=number(1, 100, integer=True), default=3, metavar="N",
                   help="repeats of that study on 1 and on 2 workers (alternating); the speed-up is the ratio "
                        "of the median wall times")
    _model_arg(p)


# (command, one-line help, its options), in the order of ``supercav --help``
COMMANDS = (
    ("params", "print the derived quantities of a vehicle file", _opts_params),
    ("trim", "steady level-turn trim at a yaw rate", _opts_trim),
    ("max-yaw-rate", "largest yaw rate with a trim within the bounds, no planing", _opts_max_yaw_rate),
    ("envelope", "max yaw rate vs fin limit, speed and cavitation number (CSV, PNG)", _opts_envelope),
    ("sensitivity", "exact d(max yaw rate)/d(parameter): which parameter limits the turn", _opts_sensitivity),
    ("calibrate", "value of one parameter at which the max steady yaw rate is a target", _opts_calibrate),
    ("codegen", "write the self-contained C allocator (or, --controller, the whole controller)", _opts_codegen),
    ("simulate", "closed-loop simulations: circle, disturbed-circle", _opts_simulate),
    ("sweep", "Section 4.1: steady turns at several yaw rates, and the PID comparison", _opts_sweep),
    ("montecarlo", "Section 4.3: path following, D_q1 and yaw-rate noise, many seeds", _opts_montecarlo),
    ("robustness", "Monte Carlo over parameter uncertainty and seeds: success probability, what drives failures", _opts_robustness),
    ("reproduce", "all studies into one folder with a table of ours beside the paper's", _opts_reproduce),
    ("report", "a study's summary from its folder (written by montecarlo, sweep, envelope, ...)", _opts_report),
    ("bench", "benchmarks (medians over repeated runs, paths side by side)", _opts_bench),
)


def build_parser() -> tuple[argparse.ArgumentParser, dict]:
    """The parser and its sub-parsers by command name."""
    parser = _Parser(prog="supercav", description=DESCRIPTION, epilog=EPILOG,
                                     formatter_class=_Formatter, allow_abbrev=False)
    parser.add_argument("--version", action="version", version=f"supercav_casadi {__version__}",
                        help="print the package version and exit")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    subs = {}

    for name, help_text, options in COMMANDS:
        p = sub.add_parser(name, help=help_text, description=help_text, formatter_class=_Formatter,
                           allow_abbrev=False)  # a misspelt flag is refused, never taken for another
        options(p)
        if any(a.dest == "workers" for a in p._actions):
            p.add_argument("--oversubscribe", action="store_true",
                           help="allow --workers above the machine's CPU count (refused without it)")
        subs[name] = p
    return parser, subs
