"""The few user-facing wrappers of the top-level API (``import supercav_casadi as sc``).

Everything else the top level offers is the package's own function under its own
signature (:data:`supercav_casadi.__all__`); these wrappers exist only where the
underlying call is awkward from a notebook: a model from a file in one call,
and a trim at a yaw rate given in deg/s.
"""

from __future__ import annotations

import math
from pathlib import Path

from .allocation.trim import TrimResult, TurnTrim
from .model import VehicleModel
from .params import load_params

__all__ = ["load_model", "trim"]


def load_model(path: str | Path | None = None, free=()) -> VehicleModel:
    """The vehicle of a parameter file, built once (default: the paper's ``models/yang2023.toml``).

    Parameters
    ----------
    path : str or Path, optional
        A vehicle parameter file (docs/parameter_files.md); None: the default vehicle.
    free : sequence of str
        Names of :data:`~supercav_casadi.free_params.FREE_PARAMETERS` to make run-time inputs.

    Raises
    ------
    ValueError
        In one line naming the file and key, for a bad parameter file (read before the
        CasADi model is built).
    """
    return VehicleModel.build(load_params(path), free=free)


def trim(model: VehicleModel, yaw_rate_deg_s: float, t: float = 0.0) -> TrimResult:
    """The steady level-turn trim of ``model`` at a yaw rate given in deg/s (``supercav trim``).

    Parameters
    ----------
    model : VehicleModel
    yaw_rate_deg_s : float
        Commanded yaw rate Omega = q [deg/s] about Y_b (up); positive turns to port
        (docs/model.md, signs).
    t : float
        Time [s] at which the mass m0 + mdot t is taken.

    Returns
    -------
    TrimResult
        Deflections [rad], fin efficiencies, thrust [N]; ``feasible`` says whether the trim
        exists within the deflection limits without planing (``.as_dict()`` in degrees).
    """
    if isinstance(yaw_rate_deg_s, bool) or not isinstance(yaw_rate_deg_s, (int, float)) \
            or not math.isfinite(yaw_rate_deg_s):
        raise ValueError(f"trim: yaw_rate_deg_s must be a finite number of deg/s, got {yaw_rate_deg_s!r}")
    p = model.params
    if p.mdot < 0 and t >= p.m0 / -p.mdot:
        raise ValueError(f"trim: t = {t:g} s is past the fuel (the mass reaches zero at {p.m0 / -p.mdot:.1f} s)")
    return TurnTrim(model, t=t).solve(math.radians(yaw_rate_deg_s))
