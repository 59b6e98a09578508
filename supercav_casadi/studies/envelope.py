"""Maneuvering envelope: the maximum steady yaw rate against the deflection
limit of the fins, the speed and the cavitation number.

Each point rebuilds the model from the base parameters with one value changed
(:meth:`VehicleParams.replace`, re-validated) and solves the max-yaw-rate NLP.
A point whose parameters the model refuses (e.g. a cavity shorter than the
body) is kept with ``max_yaw_rate_deg_s = nan`` and the reason: a sweep never
stops on one bad case.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from ..allocation.trim import max_yaw_rate
from ..model import VehicleModel
from ..params import VehicleParams
from .runfolder import write_csv

__all__ = ["ENVELOPE_AXES", "envelope", "write_envelope_csv"]

ENVELOPE_CSV_KEYS = ["axis", "value", "max_yaw_rate_deg_s", "turn_radius_m", "binding", "status"]
ENVELOPE_AXES = {
    "fin_limit_deg": np.arange(10.0, 35.01, 2.5),
    "speed_m_s": np.arange(50.0, 100.01, 5.0),
    "sigma": np.round(np.arange(0.024, 0.0341, 0.001), 4),
}


def _params_for(base: VehicleParams, axis: str, value: float) -> VehicleParams:
    if axis == "fin_limit_deg":
        return base.replace(delta_r_max=math.radians(value), delta_e_max=math.radians(value))
    if axis == "speed_m_s":
        return base.replace(V=float(value))
    if axis == "sigma":
        return base.replace(sigma=float(value))
    raise ValueError(f"unknown envelope axis {axis!r}; axes: {sorted(ENVELOPE_AXES)}")


def envelope(base: VehicleParams, axes: dict | None = None, progress=None) -> list[dict]:
    """Rows ``{axis, value, max_yaw_rate_deg_s, turn_radius_m, binding, status}``."""
    axes = axes or ENVELOPE_AXES
    rows = []
    total = sum(len(v) for v in axes.values())
    for axis, values in axes.items():
        for value in values:
            row = {"axis": axis, "value": float(value)}
            try:
                p = _params_for(base, axis, value)
                res = max_yaw_rate(VehicleModel.build(p), check=False)
                ok = res.trim.feasible
                row.update(
                    max_yaw_rate_deg_s=math.degrees(res.yaw_rate) if ok else float("nan"),
                    turn_radius_m=p.V / res.yaw_rate if ok and res.yaw_rate > 0 else float("nan"),
                    binding=";".join(res.binding),
                    status=res.status if ok else f"infeasible: {res.status}",
                )
            except ValueError as exc:
                row.update(max_yaw_rate_deg_s=float("nan"), turn_radius_m=float("nan"), binding="",
                           status=f"refused: {exc}")
            rows.append(row)
            if progress:
                progress(len(rows), total, row)
    return rows


def write_envelope_csv(rows: list[dict], path: str | Path) -> Path:
    """The envelope rows as CSV (through the one CSV writer of the run folders)."""
    return write_csv(path, ENVELOPE_CSV_KEYS, rows)
