"""The paper's study settings (Section 4), written once: used by the CLI, by
``supercav reproduce`` and by the benchmarks."""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

from ..control.registry import CONTROLLERS as _KINDS
from ..params import data_file

if TYPE_CHECKING:  # the CLI's parser reads the constants without importing the simulation
    from ..simulation.scenario import Scenario

__all__ = [
    "CONTROLLERS",
    "PAPER_CONTROLLER",
    "PATH_CONTROLLER",
    "CIRCLE_DURATION_S",
    "SWEEP_DURATION_S",
    "SWEEP_YAW_RATES_DEG",
    "SWEEP_PID_RATES_DEG",
    "DISTURBED_DURATION_S",
    "MONTECARLO_RUNS",
    "MONTECARLO_NOISE_DEG_S",
    "default_path_file",
    "disturbed_disturbance",
    "disturbed_scenario",
    "montecarlo_scenario",
]

CONTROLLERS = _KINDS
"""The controller kinds the CLI offers: a live view of the law registry
(:data:`supercav_casadi.control.registry.LAWS`, which imports no law, so the parser does not
import CasADi)."""
PAPER_CONTROLLER = "rbfnn"
"""The paper's RBFNN-SMC: the Section 4.1 sweep, the circles and the reproduction of Section 4."""
PATH_CONTROLLER = "rbfnn_robust"
"""The default of the path studies (Monte Carlo, robustness): the RBFNN-SMC with the estimator
that does not collapse (:mod:`supercav_casadi.control.robust_rbf`, docs/control.md)."""
CIRCLE_DURATION_S = 20.0
SWEEP_DURATION_S = 20.0  # Section 4.1
SWEEP_YAW_RATES_DEG = (10, 20, 30, 35, 40)  # up to and beyond the limit
SWEEP_PID_RATES_DEG = (10, 20, 30, 35)
DISTURBED_DURATION_S = 30.0  # Section 4.2
MONTECARLO_RUNS = 50  # Section 4.3
MONTECARLO_NOISE_DEG_S = 0.25  # std of the yaw-rate measurement noise


def default_path_file() -> str:
    """The Section 4.3 path shipped with the package."""
    return str(data_file("paths", "section43.toml"))


def disturbed_disturbance(disturbance: str) -> str:
    """Section 4.2 is about a disturbance: "none" means the paper's D_q = D_w = 6 sin(0.3 t)."""
    return disturbance if disturbance != "none" else "paper"


def disturbed_scenario(base: Scenario, yaw_rate: float, duration: float | None = None) -> Scenario:
    """Section 4.2: a circle at ``yaw_rate`` [rad/s] under the disturbance of the base scenario (default the paper's)."""
    return base.with_(yaw_rate=yaw_rate, duration=duration or DISTURBED_DURATION_S,
                      disturbance=disturbed_disturbance(base.disturbance))


def montecarlo_scenario(base: Scenario, speed: float, path_file: str | None = None,
                        noise_deg_s: float = MONTECARLO_NOISE_DEG_S, duration: float | None = None,
                        controller: str = PATH_CONTROLLER) -> Scenario:
    """Section 4.3: LOS path following with D_q1 and yaw-rate noise; default duration path length / V,
    default controller :data:`PATH_CONTROLLER` (the paper's: ``controller="rbfnn"``)."""
    # deferred: `supercav --help` reads the presets; the path module imports CasADi
    from ..guidance.path import load_path

    path_file = str(path_file or default_path_file())
    if duration is None:
        duration = load_path(path_file).length / speed
    return base.with_(guidance="los", path_file=path_file, duration=duration, disturbance="dq1",
                      noise_q=math.radians(noise_deg_s), controller=controller)
