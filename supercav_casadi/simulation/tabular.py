"""A run's series as a table or a labelled array, and a quick plot: what ``SimResult.to_pandas``,
``SimResult.to_xarray`` and ``SimResult.plot`` return.

Every column is a named entry of a layout: the plant state (``STATE``), the applied
deflections (``DEFLECTIONS``) and the per-step log (``LOG``), with the unit and the
description the layout declares. Column names are the bare entry names (``q``,
``delta_r1``, ``h_p``); units are not in the names but in ``df.attrs["units"]`` and the
descriptions in ``df.attrs["descriptions"]`` (``{column: text}``), the convention of the
study tables as well; in a Dataset they are each variable's ``units`` and ``long_name``.

Time alignment: rows are the state times ``t`` (N+1 of them, index ``t`` [s]). A state and
a deflection row are at ``t[k]`` (the deflection applied over the step that ends there); a log
row is what was computed at the start of step k, also at ``t[k]``, so the log columns have
NaN in the last row (no step starts there).

pandas, xarray and matplotlib are imported here, on first use, and nowhere else in the
simulation: the run itself needs none of them.
"""

from __future__ import annotations

import importlib

import numpy as np

from ..layout import DEFLECTIONS, STATE
from .closed_loop import LOG

__all__ = ["signal_table", "columns", "to_pandas", "to_xarray", "plot", "DATA_EXTRA"]

DATA_EXTRA = "pip install 'supercav-casadi[data]'"
"""What to install for :func:`to_pandas` and :func:`to_xarray`."""

_BLOCKS = (("x", STATE), ("delta", DEFLECTIONS), ("log", LOG))
_ANGLE_UNITS = {"rad": "deg", "rad/s": "deg/s", "rad/s^2": "deg/s^2"}


def signal_table() -> dict:
    """``{name: (unit, description)}`` of every column, in the table's order (STATE,
    DEFLECTIONS, LOG), read from the layouts."""
    out = {}
    for _, lay in _BLOCKS:
        for n, u, d in zip(lay.names, lay.units, lay.doc):
            out[n] = (u, d)  # the three layouts share no name (tests/test_tabular.py)
    return out


def _column(res, name: str, n: int) -> np.ndarray:
    """The column ``name`` on the N+1 state times (a log column NaN-padded at the end)."""
    if name in LOG.names:
        v = np.full(n, np.nan)
        col = res.log[:, LOG.index(name)]
        v[: len(col)] = col
        return v
    if name in DEFLECTIONS.names:
        return np.asarray(res.delta[:, DEFLECTIONS.index(name)], float)
    return np.asarray(res.x[:, STATE.index(name)], float)


def columns(res) -> dict:
    """``{name: (N+1,) array}`` of every signal of a result, on its state times ``res.t``."""
    n = len(res.t)
    return {name: _column(res, name, n) for name in signal_table()}


def _require(module: str):
    try:
        return importlib.import_module(module)
    except ImportError:
        raise ImportError(f"SimResult.to_{module}() needs {module}: {DATA_EXTRA}") from None


def _summary_attrs(res) -> dict:
    """The run's scalar summary numbers (netCDF-storable attributes: no None, no dicts, bool as int)."""
    out = {}
    for k, v in (res.summary or {}).items():
        if isinstance(v, bool):
            out[k] = int(v)
        elif isinstance(v, (int, float, str)):
            out[k] = v
    return out


def to_pandas(res):
    """The run as a ``pandas.DataFrame`` indexed by ``t`` [s], one column a signal.

    ``df.attrs["units"]`` and ``df.attrs["descriptions"]`` map each column (and ``t``) to its
    SI unit and one-line description, from the layouts; ``df.attrs["stopped"]`` is the
    run's stop reason ("" for a complete run).
    """
    pd = _require("pandas")
    sig = signal_table()
    df = pd.DataFrame(columns(res), index=pd.Index(np.asarray(res.t, float), name="t"))
    df.attrs["units"] = {"t": "s", **{k: u for k, (u, _) in sig.items()}}
    df.attrs["descriptions"] = {"t": "time since the start of the run", **{k: d for k, (_, d) in sig.items()}}
    df.attrs["stopped"] = res.stopped
    return df


def to_xarray(res):
    """The run as an ``xarray.Dataset``: dimension ``time`` [s], one variable a signal, each with
    the attributes ``units`` and ``long_name`` from the layouts; the dataset's attributes hold
    ``stopped`` and the scalar entries of the run's summary."""
    xr = _require("xarray")
    time = xr.DataArray(np.asarray(res.t, float), dims="time",
                        attrs={"units": "s", "long_name": "time since the start of the run"})
    data = {name: xr.DataArray(v, dims="time", attrs={"units": u, "long_name": d})
            for (name, v), (u, d) in zip(columns(res).items(), signal_table().values())}
    return xr.Dataset(data, coords={"time": time}, attrs={"stopped": res.stopped, **_summary_attrs(res)})


def plot(res, ax=None, signals=("q",), degrees: bool = True, **style):
    """Draw signals of one run against time on ``ax`` (default: new axes of a new figure).

    Parameters
    ----------
    res : SimResult
    ax : matplotlib Axes, optional
    signals : str or sequence of str
        Names of STATE, DEFLECTIONS or LOG entries (:func:`signal_table`).
    degrees : bool
        Draw angles, rates and angular accelerations in degrees (rad -> deg), else in SI.
    **style
        Passed to ``Axes.plot`` for every line (a ``label`` replaces the default ``name [unit]``).

    Returns
    -------
    list of matplotlib.lines.Line2D
        One line per signal, labelled ``name [unit]``; ``lines[0].axes`` is the axes.
    """
    sig = signal_table()
    names = (signals,) if isinstance(signals, str) else tuple(signals)
    bad = [n for n in names if n not in sig]
    if bad or not names:
        raise ValueError(f"SimResult.plot: no signal named {bad[0]!r}; a signal is a STATE, DEFLECTIONS or LOG "
                         f"name (simulation.tabular.signal_table())" if bad else "SimResult.plot: signals is empty")
    if ax is None:
        # deferred: matplotlib only when a figure is drawn (the user's backend: this module never selects one)
        import matplotlib.pyplot as plt

        _, ax = plt.subplots()
    n = len(res.t)
    lines, shown = [], []
    for name in names:
        unit = sig[name][0]
        v = _column(res, name, n)
        if degrees and unit in _ANGLE_UNITS:
            v, unit = np.degrees(v), _ANGLE_UNITS[unit]
        lines += ax.plot(res.t, v, **{"label": f"{name} [{unit}]", **style})
        shown.append(unit)
    ax.set_xlabel("t [s]")
    if len(set(shown)) == 1:
        ax.set_ylabel(f"[{shown[0]}]")
    ax.legend()
    return lines
