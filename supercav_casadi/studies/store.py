"""The compact study store: one folder per batch study, one table of runs.

A batch study (Monte Carlo, robustness, ...) is many runs of one
configuration. Its folder holds:

* ``manifest.json``: the resolved configuration of the study and its hash
  (:func:`.runfolder.manifest`); opening a folder whose manifest differs is
  refused with one line naming what differs (:class:`.runfolder.ManifestMismatch`)
  unless ``fresh=True`` (see :func:`.runfolder.prepare_study_folder`);
* ``rows.jsonl``: the table, one JSON line per finished run,
  ``{"id": RUN_ID, "series": true|false, "row": {...}}``, appended and
  ``fsync``'d as each run finishes. The row is any flat dict of scalars
  (``int``, ``float`` including NaN and inf, ``bool``, ``str``, ``None``;
  NumPy scalars are stored as the Python scalar they equal). Floats are
  written with ``repr``, so they read back bit-identical;
* ``series/run_<RUN_ID>.npz``: the full time series of the runs asked
  (:func:`keep_series`), compressed NPZ (``np.savez_compressed``), float64 as
  simulated: the figures and every metric computed from a kept series are
  those of the run. A series is written (atomically) before its row, so a
  row that says ``"series": true`` always has its file.

A killed study loses only the runs in flight: on open, a last line cut short
by the kill is dropped, and a series file without its row (killed between
the two writes) is removed; :meth:`StudyStore.done_ids` then says what not to
redo. Appending an id twice is refused (:class:`DuplicateRun`), so a resumed
study can never double a run. Only one process writes a store (the client of
:func:`.batch.run_batch`); workers return rows and series to it.

Size: a row of the Section 4.3 Monte Carlo is about 0.8 kB (10,000 runs:
about 8 MB); a kept series of its 21 s run (21,001 steps, float64) is about
9 MB, so the 50-run study with the default ``--keep-series first,failed``
(one series when no run fails) is about 9 MB.

API
---
``StudyStore.open(folder, manifest, fresh=False) -> StudyStore``
``store.done_ids() -> set``, ``store.append(run_id, row, series=None)``,
``store.supersede(run_id, row, series=None)`` (a new attempt of a run that kept no series; the last line of
an id is what reads back), ``store.rows() -> dict[id, row]`` (in the order written), ``store.series(run_id) -> dict``,
``store.close()`` (also a context manager); ``read_study(folder) -> Study``
(manifest, rows, series ids) without writing; ``keep_series(policy, first, failed) -> bool``;
``flatten(row) -> dict`` (nested dicts such as a run's ``theta`` as ``theta.m0`` columns).
Run ids are ``int`` or ``str`` (``[A-Za-z0-9_.-]``).
"""

from __future__ import annotations

import json
import os
import re
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from . import runfolder as rf

__all__ = ["StudyStore", "Study", "read_study", "keep_series", "flatten", "KEEP_SERIES", "DuplicateRun", "ROWS",
           "SERIES"]

ROWS = "rows.jsonl"
SERIES = "series"
KEEP_SERIES = ("none", "first", "failed", "first,failed", "all")
_ID = re.compile(r"^[A-Za-z0-9_.-]{1,100}$")


class DuplicateRun(ValueError):
    """A run id appended twice to one store."""


def keep_series(policy: str, first: bool, failed: bool) -> bool:
    """Whether a run's series is kept under ``policy`` (one of :data:`KEEP_SERIES`)."""
    if policy not in KEEP_SERIES:
        raise ValueError(f"--keep-series {policy!r}: choose one of {', '.join(KEEP_SERIES)}")
    parts = set(policy.split(","))
    return policy == "all" or (first and "first" in parts) or (failed and "failed" in parts)


def flatten(row: dict, sep: str = ".") -> dict:
    """A row with nested dicts made flat: ``{"theta": {"m0": 1.0}}`` -> ``{"theta.m0": 1.0}``."""
    out = {}
    for k, v in row.items():
        if isinstance(v, dict):
            for kk, vv in flatten(v, sep).items():
                out[f"{k}{sep}{kk}"] = vv
        else:
            out[str(k)] = v
    return out


def _scalar(key: str, v):
    if isinstance(v, (bool, np.bool_)):
        return bool(v)
    if isinstance(v, (int, np.integer)):
        return int(v)
    if isinstance(v, (float, np.floating)):
        return float(v)
    if v is None or isinstance(v, str):
        return v
    raise TypeError(f"row value {key!r} is a {type(v).__name__}: a row holds only scalars "
                    "(int, float, bool, str, None); flatten it first")


def _check_id(run_id):
    if isinstance(run_id, bool) or not isinstance(run_id, (int, np.integer, str)):
        raise TypeError(f"run id {run_id!r}: an int or a str")
    if isinstance(run_id, str) and not _ID.match(run_id):
        raise ValueError(f"run id {run_id!r}: letters, digits, '_', '.', '-' only")
    return int(run_id) if isinstance(run_id, np.integer) else run_id


def _series_name(run_id) -> str:
    return f"run_{run_id:06d}.npz" if isinstance(run_id, int) else f"run_{run_id}.npz"


def _dumps(obj) -> str:
    # allow_nan: NaN and inf as JSON's common extension (json.loads reads them back)
    return json.dumps(obj, allow_nan=True, separators=(",", ":"))


def _read_lines(path: Path) -> tuple[list[dict], int]:
    """The whole lines of ``rows.jsonl`` and the byte length they take (a cut last line excluded)."""
    try:
        data = path.read_bytes()
    except FileNotFoundError:
        return [], 0
    out, good = [], 0
    pos = 0
    while pos < len(data):
        end = data.find(b"\n", pos)
        if end < 0:
            break  # a line cut short by a kill
        try:
            rec = json.loads(data[pos:end])
        except (json.JSONDecodeError, UnicodeDecodeError):
            break  # a damaged line: it and what follows are redone
        if not isinstance(rec, dict) or "id" not in rec or not isinstance(rec.get("row"), dict):
            break
        out.append(rec)
        pos = good = end + 1
    return out, good


@dataclass
class Study:
    """A study as stored: its manifest, its rows by run id (in the order written) and the ids with a series."""

    folder: Path
    manifest: dict
    rows: dict = field(default_factory=dict)
    series_ids: list = field(default_factory=list)

    def series(self, run_id) -> dict:
        """The arrays of a kept series (KeyError when the run kept none)."""
        if run_id not in self.series_ids:
            raise KeyError(f"run {run_id!r} kept no series in {self.folder}")
        return rf.read_npz(self.folder / SERIES / _series_name(run_id))


def read_study(folder) -> Study:
    """Read a study folder back (nothing is written): exactly what was appended."""
    folder = Path(folder)
    man = rf.read_json(folder / rf.MANIFEST)
    if not isinstance(man, dict):
        raise ValueError(f"{folder}: no readable {rf.MANIFEST} (not a study folder)")
    lines, _ = _read_lines(folder / ROWS)
    st = Study(folder, man)
    for rec in lines:
        st.rows[rec["id"]] = rec["row"]
        if rec.get("series") and rec["id"] not in st.series_ids:
            st.series_ids.append(rec["id"])
    return st


class StudyStore:
    """The one writer of a study folder (see the module docstring). Use :meth:`open`."""

    def __init__(self, folder: Path, manifest: dict, lines: list[dict]):
        self.folder = folder
        self.manifest = manifest
        self._rows = {rec["id"]: rec["row"] for rec in lines}
        self._series = {rec["id"] for rec in lines if rec.get("series")}
        self._fd = os.open(folder / ROWS, os.O_WRONLY | os.O_APPEND | os.O_CREAT, 0o666)

    @classmethod
    def open(cls, folder, manifest: dict, fresh: bool = False) -> "StudyStore":
        """Open (create, resume or, with ``fresh``, restart) the study ``manifest`` in ``folder``.

        Refuses (:class:`.runfolder.ManifestMismatch`) a folder of another study,
        or one holding files of no study.
        """
        folder = rf.prepare_study_folder(folder, manifest, fresh=fresh)
        rows_path = folder / ROWS
        lines, good = _read_lines(rows_path)
        if rows_path.exists() and rows_path.stat().st_size != good:
            with open(rows_path, "r+b") as fh:  # drop a cut or damaged tail: those runs are redone
                fh.truncate(good)
                os.fsync(fh.fileno())
        sdir = folder / SERIES
        sdir.mkdir(exist_ok=True)
        kept = {_series_name(rec["id"]) for rec in lines if rec.get("series")}
        for f in sdir.iterdir():  # a series whose row never came, or a temporary file of a kill
            if f.name not in kept:
                f.unlink()
        for rec in lines:
            if rec.get("series") and not rf.npz_ok(sdir / _series_name(rec["id"])):
                raise ValueError(f"{sdir / _series_name(rec['id'])}: the kept series of run {rec['id']!r} is "
                                 "missing or damaged; use --fresh to start over")
        return cls(folder, manifest, lines)

    def done_ids(self) -> set:
        """The ids of the finished runs."""
        return set(self._rows)

    def append(self, run_id, row: dict, series: dict | None = None) -> None:
        """Record a finished run: its series first (atomically), then its row line (fsync'd).

        Raises :class:`DuplicateRun` for an id already stored, TypeError for a
        value that is not a scalar.
        """
        run_id = _check_id(run_id)
        if run_id in self._rows:
            raise DuplicateRun(f"run {run_id!r} is already in {self.folder / ROWS}")
        clean = {str(k): _scalar(k, v) for k, v in row.items()}
        if series is not None:
            rf.write_npz(self.folder / SERIES / _series_name(run_id), **series)
        line = _dumps({"id": run_id, "series": series is not None, "row": clean}) + "\n"
        data = line.encode("utf-8")
        n = os.write(self._fd, data)
        if n != len(data):  # a full disk: the short line is dropped on the next open
            raise OSError(f"{self.folder / ROWS}: short write ({n} of {len(data)} bytes)")
        os.fsync(self._fd)
        self._rows[run_id] = clean
        if series is not None:
            self._series.add(run_id)

    def supersede(self, run_id, row: dict, series: dict | None = None) -> None:
        """Record a new attempt of a stored run that kept no series (the sweep retrying a failed case).

        A second line for the id is appended (the series first, as in
        :meth:`append`); reading takes an id's last line, at the place of
        its first (:func:`read_study` and :meth:`open` alike). KeyError for an
        id not stored, ValueError for one that kept a series.
        """
        run_id = _check_id(run_id)
        if run_id not in self._rows:
            raise KeyError(f"run {run_id!r} is not in {self.folder / ROWS}")
        if run_id in self._series:
            raise ValueError(f"run {run_id!r} kept a series: it is finished and cannot be superseded")
        order = list(self._rows)
        old = self._rows.pop(run_id)
        try:
            self.append(run_id, row, series)
        except BaseException:
            self._rows[run_id] = old
            raise
        finally:  # the place of the first line, as a read gives it
            self._rows = {i: self._rows[i] for i in order}

    def rows(self) -> dict:
        """Rows by run id, in the order written."""
        return dict(self._rows)

    def series(self, run_id) -> dict:
        """The arrays of a kept series."""
        if run_id not in self._series:
            raise KeyError(f"run {run_id!r} kept no series in {self.folder}")
        return rf.read_npz(self.folder / SERIES / _series_name(run_id))

    def series_ids(self) -> list:
        return [i for i in self._rows if i in self._series]

    def close(self) -> None:
        if self._fd is not None:
            os.close(self._fd)
            self._fd = None

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    def __del__(self):
        try:
            self.close()
        except Exception:
            pass

