"""Maneuvering envelope: the maximum steady yaw rate against the deflection
limit of the fins, the speed and the cavitation number.

Each point rebuilds the model from the base parameters with one value changed
(:meth:`VehicleParams.replace`, re-validated) and solves the max-yaw-rate NLP.
A point whose parameters the model refuses (e.g. a cavity shorter than the
body) is kept with ``max_yaw_rate_deg_s = nan`` and the reason: a sweep never
stops on one bad case. ``supercav envelope`` keeps its points in a study
store (:mod:`.store`), so an interrupted envelope resumes, and takes
``--workers`` and ``--scheduler`` (:mod:`.batch`); its points are stored in
the order they arrive and read back in axis order (:func:`envelope_order`),
its wall time is the total over every call (:class:`.engine.WallClock`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import partial
from pathlib import Path

import numpy as np

from ..allocation.trim import max_yaw_rate
from ..free_params import FREE_PARAMETERS, params_with
from ..model import VehicleModel
from ..params import VehicleParams
from . import runfolder as rf
from .batch import run_batch
from .engine import WallClock, model_config, study_wall_time
from .options import RunOptions
from .runfolder import write_csv
from .store import StudyStore

__all__ = ["EnvelopeAxis", "ENVELOPE_AXIS", "ENVELOPE_AXES", "envelope", "envelope_study", "envelope_manifest", "envelope_order", "write_envelope_csv"]

ENVELOPE_CSV_KEYS = ["axis", "value", "max_yaw_rate_deg_s", "turn_radius_m", "binding", "status"]


@dataclass(frozen=True)
class EnvelopeAxis:
    """One axis of the envelope: a grid of one vehicle parameter.

    Attributes
    ----------
    name : str
        The axis's name in ``envelope.csv``/``envelope.json`` and the figures.
    parameter : str
        The :data:`~supercav_casadi.free_params.FREE_PARAMETERS` entry it varies (its unit,
        its file unit and the factor to SI, the fields it sets come from that one declaration),
        or ``"V"``: the speed, a vehicle parameter that is not a free parameter (it sets the
        cavity-memory delay and so the closed loop's buffer length) but is one of the trim's.
    grid : np.ndarray
        The values, in the parameter's file unit (degrees for a limit).
    """

    name: str
    parameter: str
    grid: np.ndarray

    def params(self, base: VehicleParams, value: float) -> VehicleParams:
        """``base`` with this axis at ``value`` (file unit), re-validated."""
        if self.parameter == "V":
            return base.replace(V=float(value))
        fp = FREE_PARAMETERS[self.parameter]
        return params_with(base, **{fp.name: float(value) * fp.to_si})

    def nominal(self, base: VehicleParams) -> float:
        """The base vehicle's value on this axis, in the file unit."""
        if self.parameter == "V":
            return base.V
        fp = FREE_PARAMETERS[self.parameter]
        return getattr(base, fp.fields[0]) / fp.to_si


_AXES = (
    EnvelopeAxis("fin_limit_deg", "delta_f_max", np.arange(10.0, 35.01, 2.5)),  # all four fins
    EnvelopeAxis("speed_m_s", "V", np.arange(50.0, 100.01, 5.0)),
    EnvelopeAxis("sigma", "sigma", np.round(np.arange(0.024, 0.0341, 0.001), 4)),
)
for _a in _AXES:  # an axis varies a declared vehicle parameter (or the speed)
    assert _a.parameter == "V" or FREE_PARAMETERS[_a.parameter].vehicle, _a
#: The envelope's axes by name (the grid of each, in its parameter's file unit).
ENVELOPE_AXIS = {a.name: a for a in _AXES}
#: ``{axis name: grid}``, the default ``axes`` of :func:`envelope`.
ENVELOPE_AXES = {a.name: a.grid for a in _AXES}


def _params_for(base: VehicleParams, axis: str, value: float) -> VehicleParams:
    if axis not in ENVELOPE_AXIS:
        raise ValueError(f"unknown envelope axis {axis!r}; axes: {sorted(ENVELOPE_AXIS)}")
    return ENVELOPE_AXIS[axis].params(base, value)


def _point(base: VehicleParams, task) -> dict:
    """One envelope point: the max-yaw-rate NLP of the vehicle with one value changed."""
    axis, value = task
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
    return row


def envelope(base: VehicleParams, axes: dict | None = None, opts: RunOptions | None = None,
             manifest: dict | None = None) -> list[dict]:
    """Rows ``{axis, value, max_yaw_rate_deg_s, turn_radius_m, binding, status}``, in axis and value order.

    The points run through :func:`.batch.run_batch` (``opts.workers`` local
    processes, default this one, or Dask with ``opts.scheduler``); ``opts.progress``
    hears a line per point. With ``opts.out`` each point is a row of a
    :class:`.store.StudyStore` there (run id ``<axis>-<index>``; its manifest
    ``manifest``, default :func:`envelope_manifest` of ``base``) as soon as it is
    solved, and a resumed envelope solves only the missing points.
    """
    opts = opts or RunOptions()
    axes = axes or ENVELOPE_AXES
    unknown = [a for a in axes if a not in ENVELOPE_AXIS]
    if unknown:  # refused before any point is solved (a point of a bad axis is no vehicle)
        raise ValueError(f"unknown envelope axis {unknown[0]!r}; axes: {sorted(ENVELOPE_AXIS)}")
    tasks = [(f"{axis}-{k}", (axis, float(v))) for axis, values in axes.items() for k, v in enumerate(values)]
    st = None
    if opts.out is not None:  # the store's progress hears of the records set aside
        st = StudyStore.open(opts.out, manifest or envelope_manifest(base), opts.fresh,
                             valid_id={t[0] for t in tasks}.__contains__, progress=opts.progress)
    rows = dict(st.rows()) if st is not None else {}
    total = len(tasks)

    def on_result(run_id, row):
        rows[run_id] = row
        if st is not None:
            st.append(run_id, row)
        opts.say(f"[{len(rows)}/{total}] {row['axis']}={row['value']:g}: {row['max_yaw_rate_deg_s']:.2f} deg/s")
    before = len(rows)
    clock = WallClock(st.folder) if st is not None else None  # the envelope's wall time over every call
    try:
        run_batch([t for t in tasks if t[0] not in rows], partial(_make_point, base), on_result,
                  workers=opts.workers, scheduler=opts.scheduler)
    finally:
        if st is not None:
            st.close()
            clock.record(len(rows) - before)  # also on Ctrl-C
    return [rows[run_id] for run_id, _ in tasks]


def envelope_study(base: VehicleParams, opts: RunOptions, axes: dict | None = None) -> dict:
    """``supercav envelope``: :func:`envelope` into the study store ``opts.out``, then
    ``envelope.csv``, the figures (one per axis, the base vehicle's value marked) and
    ``envelope.json`` (the CSV's and figures' paths, the rows, the wall times); the latter returned."""
    out = opts.folder("envelope")
    rows = envelope(base, axes, opts)
    csv_path = write_envelope_csv(rows, out / "envelope.csv")
    pngs = []
    if opts.figures:
        # deferred: matplotlib only when figures are drawn
        from ..plotting.envelope import plot_envelope

        opts.say(f"envelope: figures into {out}")
        pngs = plot_envelope(rows, out, defaults={a.name: a.nominal(base) for a in _AXES})
    walls = study_wall_time(out)
    walls.pop("wall_time_calls", None)
    summary = {"csv": str(csv_path), "figures": [str(x) for x in pngs], "rows": rows, **walls}
    rf.write_json(out / "envelope.json", summary)
    return summary


def envelope_manifest(base: VehicleParams) -> dict:
    """The envelope's manifest: the vehicle it starts from, every parameter and effect switch."""
    return rf.manifest("envelope", {"model": model_config(VehicleModel.build(base))})


def envelope_order(run_ids, axes: dict | None = None) -> list:
    """Envelope run ids (``<axis>-<index>``) in the envelope's order: axis by axis as in
    ``axes`` (default :data:`ENVELOPE_AXES`; other axes after, by name), each by index.

    The store's rows are in the order the points arrived (on several workers
    not the axis order); a study read back lists them in this order.
    """
    names = list(axes or ENVELOPE_AXES)

    def key(run_id):
        axis, _, k = str(run_id).rpartition("-")
        known = axis in names
        return (0 if known else 1, names.index(axis) if known else 0, axis, int(k) if k.isdigit() else -1, str(run_id))
    return sorted(run_ids, key=key)


def _make_point(base: VehicleParams):
    return partial(_point, base)


def write_envelope_csv(rows: list[dict], path: str | Path) -> Path:
    """The envelope rows as CSV (through the one CSV writer of the run folders)."""
    return write_csv(path, ENVELOPE_CSV_KEYS, rows)
