"""A stored study's figures drawn again from its folder (``supercav plot DIR``, :meth:`.reader.StudyData.plot`).

Each study draws its figures with the plotting function its registry entry names
(:attr:`.registry.StudyEntry.figures`); :data:`REDRAW` gives, per study, the
arguments that function was given, rebuilt from the folder: the rows in run
order, ``summary.json``, the kept series (with the reference path sampled into
them) and the manifest. The figures are the study's own (same names, same
data); they are written into a folder of their own, by default ``figures/``
inside the study's folder, so the PNGs the study wrote are never replaced.

:func:`draw_column` draws one row column against the run ids on the caller's
axes and returns the artists.
"""

from __future__ import annotations

import importlib
import math
from pathlib import Path

from ..layout import STATE
from . import runfolder as rf
from .registry import entry

__all__ = ["REDRAW", "redraw", "draw_column"]


def _function(name: str, k: int = 0):
    """The ``k``-th plotting function of the registry entry of study ``name``."""
    figs = entry(name).figures
    if len(figs) <= k:
        raise ValueError(f"a {name or 'unnamed'} study draws no figures")
    mod, fn = figs[k].split(":")
    return getattr(importlib.import_module(mod), fn)


def _montecarlo(data, out: Path) -> list:
    if 0 not in data.series_ids:
        raise ValueError(f"{data.folder}: the Monte Carlo's figures need the series of run 0, which it did not keep")
    first = rf.result_from_arrays(data.series(0))
    others = []
    for i in data.series_ids[1:]:
        x = data.series(i)["x"]
        others.append((x[:, STATE.index("x_E")], x[:, STATE.index("z_E")]))
    runs = int(data.config.get("runs", len(data.rows)))
    ordered = [data.rows[i] for i in range(runs) if i in data.rows]
    return _function("montecarlo")(first, ordered, out, others=others)


def _robustness(data, out: Path) -> list:
    # deferred: the registry is read at every start of `supercav`; the studies import CasADi
    from .robustness_report import unstore_row

    summ = rf.read_json(data.folder / "summary.json")
    if not isinstance(summ, dict):
        raise ValueError(f"{data.folder}: no readable summary.json, which the robustness figures draw from")
    runs = int(data.config.get("runs", len(data.rows)))
    ordered = [unstore_row(data.rows[i]) for i in range(runs) if i in data.rows]
    return _function("robustness")(ordered, summ, out)


def _sweep(data, out: Path) -> list:
    # deferred: the registry is read at every start of `supercav`; the studies import CasADi
    from .sweep import read_sweep

    got = read_sweep(data.folder)
    if not got["results"]:
        raise ValueError(f"{data.folder}: the sweep kept no series of its {data.config.get('controller')} cases "
                         "to draw")
    return _function("sweep")(got["results"], out, pid_results=got["pid"] or None)


def _envelope(data, out: Path) -> list:
    # deferred: the registry is read at every start of `supercav`; the studies import CasADi
    from .envelope import envelope_order

    p = data.config.get("model", {}).get("params", {})
    defaults = {"fin_limit_deg": math.degrees(p["delta_r_max"]), "speed_m_s": p["V"], "sigma": p["sigma"]}
    rows = [data.rows[i] for i in envelope_order(data.rows)]
    return _function("envelope")(rows, out, defaults=defaults)


#: How each stored study's figures are drawn again: ``f(StudyData, out folder) -> [paths]``.
REDRAW = {"montecarlo": _montecarlo, "robustness": _robustness, "sweep": _sweep, "envelope": _envelope}


def redraw(data, out: Path, ax=None) -> list:
    """Every figure of the study ``data`` (:class:`.reader.StudyData`) written into ``out`` (created);
    their paths. ValueError in one line for a study without figures or what they need."""
    try:
        f = entry(data.study).redraw or REDRAW[data.study]
    except KeyError:
        raise ValueError(f"{data.folder}: a {data.study or 'unnamed'} study: no figures are drawn from a "
                         f"folder of this kind (studies: {', '.join(REDRAW)})") from None
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    return [Path(p) for p in f(data, out)]


def draw_column(data, column: str, ax=None, **style) -> list:
    """Row ``column`` of every run against its run id on ``ax`` (default: new axes); the artists.
    The y label carries the column's declared unit."""
    # deferred: matplotlib only when figures are drawn
    import matplotlib.pyplot as plt
    import numpy as np

    if column not in data.columns or column not in data.column_names:
        raise ValueError(f"column {column!r}: not a column of this {data.study} study's rows (columns: "
                         f"{', '.join(data.column_names)})")
    if ax is None:
        _, ax = plt.subplots()
    v = data.typed_columns()[column]
    if v.dtype.kind not in "fiub":
        raise ValueError(f"column {column!r} is text, not a number to draw")
    ids = list(data.rows)
    x = np.array(ids, float) if all(isinstance(i, int) for i in ids) else np.arange(len(ids))
    arts = ax.plot(x, v.astype(float), **({"marker": "o", "ls": ""} | style))
    unit = data.columns[column].unit
    ax.set_xlabel("run")
    ax.set_ylabel(f"{column} [{unit}]" if unit not in ("", "1") else column)
    if not all(isinstance(i, int) for i in ids):
        ax.set_xticks(x, [str(i) for i in ids], rotation=90)
    return arts
