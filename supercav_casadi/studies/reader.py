"""A study folder read as data: :func:`read_study` gives a :class:`StudyData`.

What a stored batch study (Monte Carlo, robustness, sweep, envelope) holds, read
without writing or locking its folder (:func:`.store.read_study`):

* ``manifest``: its checked manifest (the resolved configuration);
* ``rows``: the rows in force, one per run: the highest attempt of each id
  (a superseded attempt is not there, nor are series records), ordered by run
  id (integer ids numerically; text ids, the sweep's cases and the envelope's
  points, in the order the study made them);
* ``series_ids``: the runs with a kept series, each loaded only when asked
  (:meth:`StudyData.series`), checked against the digest recorded with it;
* ``columns``: the unit and description of every row column, from their
  declaration (:mod:`.row_units`); ``signals()``: those of every series signal,
  from the layouts the arrays were written in (:data:`~supercav_casadi.layout.STATE`,
  :data:`~supercav_casadi.layout.DEFLECTIONS`,
  :data:`~supercav_casadi.simulation.closed_loop.LOG`, the controller's adaptive
  state, rebuilt from the manifest's scenario).

Tables: :meth:`StudyData.to_pandas` (one row per run), :meth:`StudyData.series_frame`
(one run's signals over time), :meth:`StudyData.to_xarray` (rows and series in one
Dataset). Missing values: a row without a key, or a ``null``, is NaN in a numeric
column and None (pandas) or "" (typed arrays, files) in a text column; a flag
column with a gap is float 1.0/0.0/NaN. pandas and xarray are imported only
when asked for (``pip install 'supercav_casadi[data]'``).
"""

from __future__ import annotations

import importlib
import json
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..control.registry import build_law, gains_entries, resolve
from ..layout import DEFLECTIONS, STATE, Layout
from . import redraw
from . import runfolder as rf
from .row_units import columns as declared_columns
from .store import Study, read_study as _read_store

__all__ = ["StudyData", "Signal", "read_study", "need", "BLOCKS", "TIME_UNIT"]

#: The time-series arrays of a kept series file, in the order they are tabled (``t`` is the time).
BLOCKS = ("x", "delta", "adaptive", "log")
TIME_UNIT = "s"
EXTRA = "pip install 'supercav_casadi[data]'"


def need(module: str):
    """Import an optional dependency of the data extra, or ImportError in one line naming the extra."""
    try:
        return importlib.import_module(module)
    except ImportError:
        raise ImportError(f"{module} is not installed: reading and exporting studies needs the data extra "
                          f"({EXTRA})") from None


@dataclass(frozen=True)
class Signal:
    """One column of a kept series.

    Attributes
    ----------
    name : str, the signal's name (a layout entry: ``x_E``, ``delta_r1``, ``F_h_d``, ``W_q0``)
    block : str, the array of the series file it is a column of (:data:`BLOCKS`)
    index : int, its column in that array
    unit : str, SI unit ("1": dimensionless)
    doc : str, one-line description
    """

    name: str
    block: str
    index: int
    unit: str
    doc: str


def _adaptive_layout(manifest: dict, kind: str) -> Layout:
    """The adaptive state layout of controller ``kind`` with the manifest's scenario gains."""
    cfg = manifest.get("config", {})
    sc = cfg.get("scenario") or {}
    stored = {**sc, **dict(sc.get("law_gains") or ())}  # a registered law's own table: a law_gains pair

    def gains(table, entry):
        d = stored.get(table) or {}
        return resolve(entry.gains)(**{k: (tuple(v) if isinstance(v, list) else v) for k, v in d.items()})

    try:
        ctrl = build_law(kind, {t: gains(t, e) for t, e in gains_entries().items()})
    except (TypeError, ValueError) as exc:
        raise ValueError(f"the manifest's controller {kind!r} and gains do not give an adaptive state layout "
                         f"({exc})") from None
    return ctrl.state_layout


def _ordered(st: Study) -> list:
    ids = list(st.rows)
    return sorted(ids) if all(isinstance(i, int) for i in ids) else ids


@dataclass
class StudyData:
    """A stored study as data (see the module docstring). Made by :func:`read_study`.

    Attributes
    ----------
    folder : Path
    manifest : dict, the checked manifest (``config``: the resolved configuration)
    study : str, the study's name (``config.study``)
    rows : dict, run id -> row (flat scalars), the rows in force, ordered by run id
    series_ids : list, the runs with a kept series, in run order
    columns : dict, column name -> :class:`.row_units.Column` for every column of the rows
    problems : list of str, the lines set aside reading the table, one line each
    verified : bool, the table was checksummed (False: an older version's, read unverified)
    """

    folder: Path
    manifest: dict
    study: str
    rows: dict
    series_ids: list
    columns: dict
    problems: list = field(default_factory=list)
    verified: bool = True
    _store: Study | None = field(default=None, repr=False)
    _signals: dict = field(default_factory=dict, repr=False)  # controller kind -> its signals

    # ------------------------------------------------------------ rows
    @property
    def config(self) -> dict:
        """The study's resolved configuration (the manifest's ``config``)."""
        return self.manifest.get("config", {})

    @property
    def column_names(self) -> list[str]:
        """The row columns in order of first use over the rows."""
        out = {}
        for r in self.rows.values():
            out.update(dict.fromkeys(r))
        return list(out)

    def typed_columns(self) -> dict[str, np.ndarray]:
        """Each row column as one array over the runs (in :attr:`rows` order): float64 (a gap NaN),
        int64, bool, or str (a gap ""); a flag column with a gap is float64 1/0/NaN."""
        rows = list(self.rows.values())
        out = {}
        for c in self.column_names:
            vals = [r.get(c) for r in rows]
            have = [v for v in vals if v is not None]
            if have and all(isinstance(v, str) for v in have):
                out[c] = np.array([("" if v is None else v) for v in vals], dtype=str)
            elif have and len(have) == len(vals) and all(isinstance(v, bool) for v in have):
                out[c] = np.array(vals, dtype=bool)
            elif have and len(have) == len(vals) and all(isinstance(v, int) and not isinstance(v, bool)
                                                         for v in have):
                out[c] = np.array(vals, dtype=np.int64)
            elif all(isinstance(v, (int, float)) for v in have):
                out[c] = np.array([math.nan if v is None else float(v) for v in vals], dtype=np.float64)
            else:
                raise ValueError(f"{self.folder}: row column {c!r} mixes text and numbers")
        return out

    def units(self) -> dict[str, str]:
        """``{column: unit}`` of every row column."""
        return {c: self.columns[c].unit for c in self.column_names}

    def descriptions(self) -> dict[str, str]:
        """``{column: description}`` of every row column."""
        return {c: self.columns[c].doc for c in self.column_names}

    def to_pandas(self):
        """The rows as a DataFrame, one row per run, indexed by run id (``run_id``), the values as stored
        (a gap NaN or None); ``df.attrs["units"]`` and ``df.attrs["descriptions"]``: ``{column: ...}``."""
        pd = need("pandas")
        cols = self.column_names
        df = pd.DataFrame.from_records([{c: r.get(c) for c in cols} for r in self.rows.values()],
                                       index=pd.Index(list(self.rows), name="run_id"), columns=cols)
        df.attrs["units"] = self.units()
        df.attrs["descriptions"] = self.descriptions()
        df.attrs["study"] = self.study
        return df

    # ------------------------------------------------------------ series
    def series(self, run_id) -> dict:
        """The arrays of one kept series (KeyError: the run kept none; ValueError: its file is damaged)."""
        return self._store.series(run_id)

    def signals(self, run_id=None) -> dict[str, Signal]:
        """The signals of one kept series (``run_id``) or of all of them (their union, in order: a sweep's
        PID cases have another adaptive state than its RBFNN cases), by name, with unit and description."""
        ids = self.series_ids if run_id is None else [run_id]
        out = {}
        for i in ids:
            kind = self.rows.get(i, {}).get("controller") or self.config.get("controller")
            if kind not in self._signals:
                self._signals[kind] = _signals(self.manifest, kind)
            out.update({k: v for k, v in self._signals[kind].items() if k not in out})
        return out

    def series_frame(self, run_id):
        """One kept series as a DataFrame indexed by time ``t`` [s], a column per signal; the LOG signals
        (per step, at the step's start) have no value at the last time (NaN)."""
        pd = need("pandas")
        arrays = self.series_table(run_id)
        t = arrays.pop("t")
        df = pd.DataFrame(arrays, index=pd.Index(t, name="t"))
        sig = self.signals()
        df.attrs["units"] = {"t": TIME_UNIT} | {n: sig[n].unit for n in df.columns}
        df.attrs["descriptions"] = {"t": "time"} | {n: sig[n].doc for n in df.columns}
        df.attrs["run_id"] = run_id
        return df

    def series_table(self, run_id) -> dict[str, np.ndarray]:
        """``{"t": times, signal: values}`` of one kept series, every array as long as ``t``."""
        d = self.series(run_id)
        n = len(d["t"])
        sig = self.signals(run_id)
        for block in BLOCKS:
            width = sum(1 for s in sig.values() if s.block == block)
            if np.shape(d[block])[-1] != width:
                raise ValueError(f"{self.folder}: series of run {run_id!r}: its {block!r} array has "
                                 f"{np.shape(d[block])[-1]} columns, its layout {width}")
        out = {"t": np.asarray(d["t"], dtype=np.float64)}
        for name, s in sig.items():
            col = np.full(n, np.nan)
            a = np.asarray(d[s.block], dtype=np.float64)
            col[: len(a)] = a[:, s.index]
            out[name] = col
        return out

    def to_xarray(self, series: bool = True):
        """Rows and (unless ``series`` is False) kept series as an ``xarray.Dataset``.

        Row columns are variables over ``run`` (its coordinate: the run ids; a ``run`` column equal to
        the ids is that coordinate). The kept series are variables over ``series_run`` (their run ids)
        and ``step`` (the control step k, NaN-padded to the longest run): ``t[series_run, step]`` is its
        time. Every variable has ``units`` and ``long_name``; the Dataset's ``config`` attribute is the
        manifest's configuration as JSON, ``study`` its name.
        """
        xr = need("xarray")
        ids = np.array(list(self.rows), dtype=(np.int64 if all(isinstance(i, int) for i in self.rows) else str))
        ds = xr.Dataset(coords={"run": ("run", ids, {"long_name": "run id", "units": "1"})})
        for c, a in self.typed_columns().items():
            if c == "run":
                if not np.array_equal(a, ids):
                    raise ValueError(f"{self.folder}: the rows' run column is not their run id")
                continue
            ds[c] = ("run", a, {"units": self.columns[c].unit, "long_name": self.columns[c].doc})
        if series and self.series_ids:
            tables = [self.series_table(i) for i in self.series_ids]
            n = max(len(tb["t"]) for tb in tables)
            sids = np.array(self.series_ids, dtype=ids.dtype)
            ds = ds.assign_coords(series_run=("series_run", sids, {"long_name": "run id of a kept series",
                                                                   "units": "1"}))
            sig = self.signals()
            meta = {"t": (TIME_UNIT, "time of the step's start")} | {k: (s.unit, s.doc) for k, s in sig.items()}
            for name, (unit, doc) in meta.items():
                v = np.full((len(tables), n), np.nan)
                for j, tb in enumerate(tables):
                    if name in tb:  # a signal of another controller's runs: NaN here
                        v[j, : len(tb[name])] = tb[name]
                var = name if name not in ds else f"series_{name}"
                ds[var] = (("series_run", "step"), v, {"units": unit, "long_name": doc})
        ds.attrs.update(study=self.study, folder=str(self.folder), config=json.dumps(self.config),
                        manifest_hash=str(self.manifest.get("hash", "")))
        return ds

    # ------------------------------------------------------------ figures
    def plot(self, out=None, ax=None, column: str | None = None, **style) -> list:
        """Draw the study again from its folder.

        Without ``ax`` or ``column``: every figure the study draws (its registry entry's ``figures``,
        :mod:`.redraw`), written into ``out`` (default: ``figures/`` inside the study's folder, so the
        study's own PNGs are not replaced); returns their paths. With ``column`` (default
        ``max_cross_track_m``, else the first numeric column) or ``ax``: that row column against the run
        ids on ``ax`` (default: new axes), ``style`` passed to matplotlib; returns the artists.
        """
        if ax is None and column is None:
            return redraw.redraw(self, Path(out) if out is not None else self.folder / "figures")
        if column is None:
            num = [c for c, a in self.typed_columns().items() if a.dtype.kind == "f"]
            column = "max_cross_track_m" if "max_cross_track_m" in num else (num[0] if num else "")
        return redraw.draw_column(self, column, ax=ax, **style)


def _signals(manifest: dict, kind: str) -> dict[str, Signal]:
    """The signals of a series of a run of controller ``kind``, in the order of :data:`BLOCKS`."""
    # deferred: the closed loop's module (allocation, control, guidance: some 50 modules) only when a series is read
    from ..simulation.closed_loop import LOG

    layouts = {"x": STATE, "delta": DEFLECTIONS, "adaptive": _adaptive_layout(manifest, kind), "log": LOG}
    out = {}
    for block in BLOCKS:
        lay = layouts[block]
        for j, (n, u, d) in enumerate(zip(lay.names, lay.units, lay.doc)):
            name = n if n not in out else f"{block}.{n}"
            out[name] = Signal(name, block, j, u, d)
    return out


def read_study(folder) -> StudyData:
    """Read a stored study (see the module docstring) without writing or locking its folder.

    Raises
    ------
    ValueError
        In one line: not a folder, not a study folder (no manifest, or a damaged or edited one),
        a study without a table of runs, or a row column without a declared unit.
    """
    folder = Path(folder)
    if not folder.is_dir():
        raise ValueError(f"{folder}: not a folder")
    try:
        st = _read_store(folder)
    except rf.ManifestMismatch as exc:
        raise ValueError(str(exc)) from None
    name = str(st.manifest.get("config", {}).get("study", ""))
    if not (folder / "rows.jsonl").is_file():
        raise ValueError(f"{folder}: a {name or 'unnamed'} study without a table of runs (rows.jsonl): "
                         "nothing to read as data")
    cols = declared_columns(name, st.manifest)
    ids = _ordered(st)
    rows = {i: st.rows[i] for i in ids}
    missing = [k for r in rows.values() for k in r if k not in cols]
    if missing:
        raise ValueError(f"{folder}: row column {missing[0]!r} of the {name} study has no declared unit "
                         "(studies/row_units.py)")
    return StudyData(folder, st.manifest, name, rows, [i for i in ids if i in st.series_ids], cols,
                     list(st.problems), st.verified, st)
