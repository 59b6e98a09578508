"""The options of the study commands (``envelope``, ``sweep``, ``montecarlo``, ``robustness``,
``reproduce``): ``_opts_<command>``, the default options function of a study registry entry with a
command (:class:`..studies.registry.StudyEntry`)."""

from __future__ import annotations

import argparse

from ..simulation.maneuvers import maneuver_names
from ..studies import presets
from .options_common import (DURATION, _build_arg, _fresh_arg, _keep_series_arg, _model_arg, _no_figures_arg, _out_arg,
                             _path_controller_arg, _scheduler_arg, _series_args, _sim_common, _workers_arg, number,
                             yaw_rate)


def _opts_envelope(p: argparse.ArgumentParser) -> None:
    """Options of ``supercav envelope``."""
    _out_arg(p, "runs/envelope", "envelope.csv, envelope.json and the figures")
    _fresh_arg(p)
    _workers_arg(p, 1)
    _scheduler_arg(p)
    _model_arg(p)



def _opts_sweep(p: argparse.ArgumentParser) -> None:
    """Options of ``supercav sweep``."""
    p.add_argument("--yaw-rates", type=yaw_rate, nargs="+", default=list(presets.SWEEP_YAW_RATES_DEG),
                   metavar="DEG", help="yaw rates of the chosen controller [deg/s]")
    p.add_argument("--pid-rates", type=yaw_rate, nargs="+", default=list(presets.SWEEP_PID_RATES_DEG),
                   metavar="DEG", help="yaw rates of the PID baseline [deg/s]")
    p.add_argument("--duration", type=DURATION, default=presets.SWEEP_DURATION_S, metavar="S",
                   help="simulated time of each turn [s]")
    _workers_arg(p, 1)
    _scheduler_arg(p)
    _keep_series_arg(p, "all", "; the figures are drawn from the kept series", command="sweep")
    _sim_common(p, "runs/sweep", "the sweep (resumable)")


def _opts_montecarlo(p: argparse.ArgumentParser) -> None:
    """Options of ``supercav montecarlo``."""
    p.add_argument("--runs", type=number(1, 100000, integer=True), default=presets.MONTECARLO_RUNS, metavar="N",
                   help="number of runs (seeds seed, seed+1, ...)")
    _workers_arg(p)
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
    p.add_argument("--maneuver", choices=maneuver_names(), default="path",
                   help="an entry of the maneuver catalogue (models/maneuvers.toml; docs/extending.md): path: the "
                        "Section 4.3 path (LOS, D_q1, noise); circle: a steady turn at --yaw-rate; "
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
    _workers_arg(p)
    _model_arg(p)
    p.add_argument("--scenario", metavar="FILE", default=None,
                   help="gains and settings (default: the package's scenarios/paper.toml)")
    _out_arg(p, "runs/robustness", "the study (resumable)")
    _build_arg(p)
    _no_figures_arg(p)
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
    _workers_arg(p)
    _scheduler_arg(p)
    _series_args(p, "reproduce")
    _build_arg(p)
    _fresh_arg(p)
