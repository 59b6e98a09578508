"""The options of the commands that are not studies of the registry: ``params``, ``trim``,
``max-yaw-rate``, ``sensitivity``, ``calibrate``, ``simulate``, ``report``, ``bench``
(``codegen``'s are in :mod:`.parser`)."""

from __future__ import annotations

import argparse

from ..studies import presets
from .options_common import (DURATION, YAW_RATE_MAX_DEG, _Disturbances, _model_arg, _sim_common, _workers_arg,
                             number, yaw_rate)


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
    p.add_argument("--speed-runs", type=number(0, 1000, integer=True), default=6, metavar="N",
                   help="samples per round of the runs-per-second bench (nominal, parametric, real time side by "
                        "side; 3 rounds); 0 skips it")
    _workers_arg(p)
    p.add_argument("--batch-runs", type=number(0, 100000, integer=True), default=200, metavar="N",
                   help="runs of the Dask speed-up study (1 against 2 LocalCluster workers; 0 skips it, as "
                        "does a missing Dask)")
    p.add_argument("--batch-repeats", type=number(1, 100, integer=True), default=3, metavar="N",
                   help="repeats of that study on 1 and on 2 workers (alternating); the speed-up is the ratio "
                        "of the median wall times")
    _model_arg(p)


# (command, one-line help, its options), in the order of ``supercav --help``
