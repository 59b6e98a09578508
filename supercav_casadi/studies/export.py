"""A stored study written to an open format with its units (``supercav export DIR --format F --out FILE``).

Every format holds exactly the study's rows in force (:func:`.reader.read_study`:
one per run, no superseded attempt) and, unless ``series=False``, its kept
series; floats are float64, bit for bit as stored. Gaps follow
:meth:`.reader.StudyData.typed_columns` (NaN in a number column, "" in a text one).

``csv``
    ``FILE``: the rows, a line of column names, then a line of their units
    (a spreadsheet shows the unit under each name; ``pandas.read_csv(FILE,
    header=[0, 1])`` reads both), floats by ``repr`` (exact), ``nan``/``inf``
    as pandas reads them. Each kept series is ``FILE`` with ``.csv`` replaced
    by ``.series-<run id>.csv``, in the same two-header form (``t`` first).
    CSV has no room for descriptions: ``FILE.units.json`` holds the units and
    descriptions of every column and signal.
``parquet`` (pyarrow)
    ``FILE``: the rows; each field's metadata has ``unit`` and ``description``,
    the schema's ``units``, ``descriptions`` (JSON) and ``config`` (the
    manifest's). The kept series: ``FILE`` with ``.parquet`` replaced by
    ``.series.parquet``, one table in long form (``run_id``, ``t``, a column per
    signal; a signal of another controller's runs is NaN), with the same metadata.
``netcdf`` (xarray, engine h5netcdf)
    One file: :meth:`.reader.StudyData.to_xarray` (rows over ``run``, series over
    ``series_run`` x ``step``), ``units`` and ``long_name`` on every variable.
``mat`` (scipy.io, MATLAB 5 format, also read by GNU Octave)
    ``rows``: a struct of column vectors (a text column a cell array); ``units``,
    ``descriptions``: structs of the same fields; ``column_names``: a cell array
    of the columns' names as stored (a field name is the name with each
    character that MATLAB does not allow in one made ``_``: ``params.m0`` is
    ``params_m0``); ``run_id``; ``series``: ``run_id``, ``t`` (kept runs x steps)
    and a (kept runs x steps x columns) array per block (``x``, ``delta``,
    ``adaptive``, ``log``), NaN-padded, with ``<block>_names`` and
    ``<block>_units``; ``config``: the manifest's configuration as JSON text.
"""

from __future__ import annotations

import csv
import json
import re
from pathlib import Path

import numpy as np

from . import runfolder as rf
from .export_formats import FORMATS
from .reader import BLOCKS, TIME_UNIT, StudyData, need

__all__ = ["FORMATS", "export", "companions", "mat_field"]


_SUFFIX = {"csv": ".csv", "parquet": ".parquet", "netcdf": ".nc", "mat": ".mat"}


def mat_field(name: str) -> str:
    """A column name as a MATLAB struct field: every character other than a letter, digit or ``_`` made ``_``."""
    f = re.sub(r"\W", "_", name)
    return f if re.match(r"[A-Za-z]", f) else f"c_{f}"


def companions(fmt: str, out: Path, data: StudyData, series: bool = True) -> list[Path]:
    """The files an export to ``out`` writes besides ``out`` itself."""
    if fmt == "csv":
        return [out.with_name(out.name + ".units.json")] + (
            [_csv_series(out, i) for i in data.series_ids] if series else [])
    if fmt == "parquet" and series and data.series_ids:
        return [_stem(out, ".parquet").with_name(_stem(out, ".parquet").name + ".series.parquet")]
    return []


def _stem(out: Path, suffix: str) -> Path:
    return out.with_name(out.name[: -len(suffix)]) if out.name.endswith(suffix) else out


def _csv_series(out: Path, run_id) -> Path:
    base = _stem(out, ".csv")
    return base.with_name(f"{base.name}.series-{run_id}.csv")


def export(data: StudyData, fmt: str, out, series: bool = True) -> list[Path]:
    """Write the study ``data`` as ``fmt`` (:data:`FORMATS`) to ``out``; the paths written (``out`` first).

    Raises ValueError in one line for an unknown format, ImportError in one line naming the extra
    for a missing pyarrow, xarray, h5netcdf or scipy.
    """
    if fmt not in FORMATS:
        raise ValueError(f"--format {fmt!r}: one of {', '.join(FORMATS)}")
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    return {"csv": _to_csv, "parquet": _to_parquet, "netcdf": _to_netcdf, "mat": _to_mat}[fmt](data, out, series)


def _cell(v) -> str:
    if isinstance(v, float):
        return repr(v)
    if isinstance(v, (bool, np.bool_)):
        return str(bool(v))
    if isinstance(v, (np.floating,)):
        return repr(float(v))
    return str(v)


def _write_csv(path: Path, cols: dict, units: list) -> None:
    names = list(cols)
    n = len(next(iter(cols.values()))) if cols else 0
    tmp = path.with_name(f".{path.name}.tmp")
    with open(tmp, "w", newline="", encoding="utf-8") as fh:
        w = csv.writer(fh)
        w.writerow(names)
        w.writerow(units)
        if names and all(cols[c].dtype == np.float64 for c in names):  # a series: floats only, written faster
            for r in np.column_stack([cols[c] for c in names]).tolist():
                fh.write(",".join(map(repr, r)) + "\r\n")  # csv.writer's line end
        else:
            for k in range(n):
                w.writerow([_cell(cols[c][k].item() if isinstance(cols[c][k], np.generic) else cols[c][k])
                            for c in names])
    tmp.replace(path)


def _meta(data: StudyData) -> dict:
    sig = data.signals()
    return {"study": data.study,
            "columns": {c: {"unit": data.columns[c].unit, "description": data.columns[c].doc}
                        for c in data.column_names},
            "signals": {"t": {"unit": TIME_UNIT, "description": "time"}} | {
                k: {"unit": s.unit, "description": s.doc} for k, s in sig.items()}}


def _to_csv(data: StudyData, out: Path, series: bool) -> list[Path]:
    cols = {"run_id": np.array([str(i) for i in data.rows])} | data.typed_columns()
    _write_csv(out, cols, ["1"] + [data.columns[c].unit for c in data.column_names])
    paths = [out]
    meta = out.with_name(out.name + ".units.json")
    rf.write_json(meta, _meta(data) | {"run_id": {"unit": "1", "description": "run id"}})
    paths.append(meta)
    if series:
        for i in data.series_ids:
            tb = data.series_table(i)
            sig = data.signals(i)
            p = _csv_series(out, i)
            _write_csv(p, tb, [TIME_UNIT] + [sig[k].unit for k in tb if k != "t"])
            paths.append(p)
    return paths


def _to_parquet(data: StudyData, out: Path, series: bool) -> list[Path]:
    pa = need("pyarrow")
    pq = need("pyarrow.parquet")
    ids = list(data.rows)
    int_ids = all(isinstance(i, int) for i in ids)
    meta = {"config": json.dumps(data.config), "study": data.study}

    def table(cols: dict, units: dict, docs: dict):
        fields, arrays = [], []
        for c, a in cols.items():
            arr = pa.array(a)
            fields.append(pa.field(c, arr.type, metadata={"unit": units[c], "description": docs[c]}))
            arrays.append(arr)
        md = meta | {"units": json.dumps(units), "descriptions": json.dumps(docs)}
        return pa.Table.from_arrays(arrays, schema=pa.schema(fields, metadata=md))

    rid = np.array(ids, dtype=np.int64 if int_ids else str)
    cols = {"run_id": rid} | data.typed_columns()
    units = {"run_id": "1"} | data.units()
    docs = {"run_id": "run id"} | data.descriptions()
    pq.write_table(table(cols, units, docs), out)
    paths = [out]
    if series and data.series_ids:
        sig = data.signals()
        parts = {k: [] for k in ["run_id", "t", *sig]}
        for i in data.series_ids:
            tb = data.series_table(i)
            n = len(tb["t"])
            parts["run_id"].append(np.full(n, i, dtype=rid.dtype) if int_ids else np.array([str(i)] * n))
            for k in ["t", *sig]:
                parts[k].append(tb[k] if k in tb else np.full(n, np.nan))
        scols = {k: np.concatenate(v) for k, v in parts.items()}
        su = {"run_id": "1", "t": TIME_UNIT} | {k: s.unit for k, s in sig.items()}
        sd = {"run_id": "run id", "t": "time"} | {k: s.doc for k, s in sig.items()}
        p = companions("parquet", out, data, series)[0]
        pq.write_table(table(scols, su, sd), p)
        paths.append(p)
    return paths


def _to_netcdf(data: StudyData, out: Path, series: bool) -> list[Path]:
    need("h5netcdf")
    ds = data.to_xarray(series=series)
    ds.to_netcdf(out, engine="h5netcdf")
    return [out]


def _to_mat(data: StudyData, out: Path, series: bool) -> list[Path]:
    sio = need("scipy.io")
    names = data.column_names
    fields = [mat_field(c) for c in names]
    if len(set(fields)) != len(fields):
        raise ValueError(f"{data.folder}: two row columns make the same MATLAB field name")

    def col(a):
        return np.array(a, dtype=object) if a.dtype.kind == "U" else a.reshape(-1, 1)

    typed = data.typed_columns()
    d = {"rows": {f: col(typed[c]) for f, c in zip(fields, names)},
         "units": {f: data.columns[c].unit for f, c in zip(fields, names)},
         "descriptions": {f: data.columns[c].doc for f, c in zip(fields, names)},
         "column_names": np.array(names, dtype=object),
         "run_id": col(np.array(list(data.rows), dtype=np.int64 if all(isinstance(i, int) for i in data.rows)
                                else str)),
         "study": data.study, "config": json.dumps(data.config)}
    if series and data.series_ids:
        d["series"] = _mat_series(data)
    sio.savemat(out, d, do_compression=True, oned_as="column")
    return [out]


def _mat_series(data: StudyData) -> dict:
    ids = data.series_ids
    arrays = [data.series(i) for i in ids]
    n = max(len(a["t"]) for a in arrays)
    out = {"run_id": np.array(ids, dtype=object if not all(isinstance(i, int) for i in ids) else np.int64)}
    t = np.full((len(ids), n), np.nan)
    for j, a in enumerate(arrays):
        t[j, : len(a["t"])] = a["t"]
    out["t"] = t
    sig = data.signals()
    for block in BLOCKS:
        names = [k for k, s in sig.items() if s.block == block]
        v = np.full((len(ids), n, len(names)), np.nan)
        for j, (i, a) in enumerate(zip(ids, arrays)):
            own = data.signals(i)
            for m, k in enumerate(names):
                if k in own:
                    col = np.asarray(a[block], dtype=np.float64)[:, own[k].index]
                    v[j, : len(col), m] = col
        out[block] = v
        out[f"{block}_names"] = np.array(names, dtype=object)
        out[f"{block}_units"] = np.array([sig[k].unit for k in names], dtype=object)
    return out
