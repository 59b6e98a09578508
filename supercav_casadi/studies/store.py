"""The compact study store: one folder per batch study, one table of runs.

A batch study (Monte Carlo, robustness, ...) is many runs of one
configuration. Its folder holds:

* ``manifest.json``: the resolved configuration of the study and its hash
  (:func:`.runfolder.manifest`), checked on open (:func:`.runfolder.check_manifest`):
  a manifest edited since (its configuration no longer hashes to its hash), or
  of another study, is refused with one line naming the fields
  (:class:`.runfolder.ManifestMismatch`) unless ``fresh=True``;
* ``rows.jsonl``: the table, one checksummed JSON line per record
  (:mod:`.records`: ``{"id", "attempt", "series", "row", "sha256"}``, or a series
  added later, ``{"id", "attempt", "kind": "series", "series", "sha256"}``),
  appended and ``fsync``'d as each is made. The row is any flat dict of scalars
  (``int``, ``float`` including NaN and inf, ``bool``, ``str``, ``None``; NumPy
  scalars are stored as the Python scalar they equal). Floats are written with
  ``repr``, so they read back bit-identical. ``series`` is null or the SHA-256
  of the run's series file. A new attempt of a run (:meth:`StudyStore.supersede`,
  or a run redone) is one attempt higher; the highest is in force, at the place of
  the id's first line. The series of the failed runs a study keeps are only known
  once every row is in (:class:`.series.SeriesPlan`), hence :meth:`StudyStore.add_series`;
* ``series/run_<RUN_ID>.npz``: the full time series of the runs kept
  (:class:`.series.SeriesPlan`), compressed NPZ (``np.savez_compressed``), float64 as
  simulated: the figures and every metric computed from a kept series are
  those of the run. A series is written (atomically) before its record, so a
  record that names a series always has its file;
* ``study.lock`` while a process writes the folder (:mod:`.lock`: an
  exclusive ``flock``, with the holder's pid and host; a second writer is
  refused in one line, a dead one's lock taken over) and ``rows.rejected.jsonl``
  once a damaged line was set aside (each with its line number and why).

Nothing is taken unchecked and nothing is given up for one bad record. On open
(:func:`.records.check_table`) every line is checked on its own: a line cut
short by a kill, one whose checksum does not match (edited or damaged), of the
wrong shape, of a run that is not one of the study's (``valid_id``), or a run
recorded twice (two writers, a copied line) is set aside with one line naming
its line number; every kept series is checked against its digest, and a
missing or damaged one costs its run (or, for a series added later, only the
series). Those runs are then missing, so a resume redoes exactly them, never
the others, and never asks for ``--fresh``. A series file without its record
(a kill between the two writes) and the ``.figures-*`` folders and temporary
files of a killed process are removed. :meth:`StudyStore.done_ids` then says
what not to redo, :meth:`StudyStore.series_ids` which series are in.
Appending an id twice is refused (:class:`DuplicateRun`), as is a second
series for one run, so a resumed study can never double a run. Only one
process writes a store (the client of :func:`.batch.run_batch`, holding the
lock); workers return rows and series to it. A full disk is
:class:`StoreFull` (one line; the records written are kept, no half line).
A folder whose table has no checksums (an older version) is refused by the
writer in one line and read unverified by :func:`read_study`.

Which series are kept: ``--keep-series none|first|failed|first,failed|all``
(:data:`.series.KEEP_SERIES`) bounded by ``--max-series N`` (:class:`.series.SeriesPlan`,
default :data:`.series.MAX_SERIES` = 10, 0 = no bound). The kept runs are chosen by
run id only, never by arrival order, so the same study keeps the same series
on any number of workers or any scheduler.

Size: a row of the Section 4.3 robustness study is about 0.8 kB (Monte Carlo:
0.74 kB, of which 87 B are its attempt, series digest and checksum); a kept series of its 21 s run (21,001 steps, x 12 + delta 6 +
adaptive 18 + log 34 columns, float64 of noisy numbers: they hardly compress)
is about 10 MB. About 60 % of the runs of ``models/uncertainty/yang2023.toml``
fail, so unbounded ``first,failed`` would keep some 6,000 series (60 GB) of a
10,000-run study; with the default bound of 10 series it is 10,000 x 0.8 kB +
10 x 10 MB = about 110 MB (target: 200 MB) whatever fraction fails. The 50-run
Monte Carlo (no run fails) is one series and its rows: about 10 MB (target: 30 MB).

API
---
``StudyStore.open(folder, manifest, fresh=False, valid_id=None, progress=None) -> StudyStore``
``store.done_ids() -> set``, ``store.append(run_id, row, series=None)``,
``store.add_series(run_id, series, row=None, ignore=())``,
``store.supersede(run_id, row, series=None)`` (a new attempt of a run that kept no series; the highest
attempt of an id is what reads back), ``store.problems`` (the lines set aside on open), ``store.rows() -> dict[id, row]`` (in the order written), ``store.series(run_id) -> dict``,
``store.series_ids() -> list``, ``store.close()`` (also a context manager);
``read_study(folder, valid_id=None) -> Study`` (manifest, rows, series ids, problems) without writing or locking;
(which series a study keeps: :mod:`.series`);
``flatten(row) -> dict`` (nested dicts such as a run's ``theta`` as ``theta.m0`` columns).
Run ids are ``int`` or ``str`` (``[A-Za-z0-9_.-]``).
"""

from __future__ import annotations

import errno
import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from . import runfolder as rf
from .records import (ID as _ID, REJECTED, ROWS, SERIES, Table as _Table, check_table as _check_table,
                      clean_leftovers as _clean_leftovers, digest as _digest, dumps as _dumps, line as _line,
                      read_legacy as _read_legacy, read_table as _read_table, series_name as _series_name)

__all__ = ["StudyStore", "Study", "read_study", "flatten", "DuplicateRun", "ROWS", "SERIES", "SeriesMismatch",
           "same_row"]

class DuplicateRun(ValueError):
    """A run id appended twice to one store (or a second series for one run)."""


class SeriesMismatch(RuntimeError):
    """A run re-run for its series gave another row than the one stored: the loop is not
    deterministic, which is a bug (the study stops, the store keeps what it had)."""


def same_row(a: dict, b: dict, ignore=()) -> list:
    """The keys whose values differ between two rows as the store holds them (bit for bit:
    NaN equals NaN, -0.0 is not 0.0), ``ignore`` left out; empty when they are the same."""
    a = {str(k): _scalar(k, v) for k, v in a.items() if k not in ignore}
    b = {str(k): _scalar(k, v) for k, v in b.items() if k not in ignore}
    return sorted(k for k in set(a) | set(b) if k not in a or k not in b or _dumps(a[k]) != _dumps(b[k])
                  or type(a[k]) is not type(b[k]))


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


@dataclass
class Study:
    """A study as stored: its manifest, its rows by run id (in the order written), the ids with a series,
    the problems found reading it (one line each) and whether its lines were checksummed."""

    folder: Path
    manifest: dict
    rows: dict = field(default_factory=dict)
    series_ids: list = field(default_factory=list)
    problems: list = field(default_factory=list)
    verified: bool = True
    digests: dict = field(default_factory=dict)

    def series(self, run_id) -> dict:
        """The arrays of a kept series (KeyError when the run kept none; ValueError when its file
        does not match the digest recorded with it)."""
        if run_id not in self.series_ids:
            raise KeyError(f"run {run_id!r} kept no series in {self.folder}")
        path = self.folder / SERIES / _series_name(run_id)
        if run_id in self.digests and _digest(path) != self.digests[run_id]:
            raise ValueError(f"{path}: missing or damaged (it does not match the digest recorded with it)")
        return rf.read_npz(path)


def read_study(folder, valid_id=None) -> Study:
    """Read a study folder back without writing or locking it: its checked manifest and the rows of
    its whole, checksummed lines (a folder being written reads as the runs finished so far).

    ``problems``: the lines set aside (:func:`_read_table`), one line each. A folder written without
    checksums (an older version) is read as it was, ``verified = False``.
    """
    folder = Path(folder)
    man = rf.check_manifest(folder)
    st = Study(folder, man)
    path = folder / ROWS
    t = _read_table(path, valid_id)
    if t.legacy:
        st.verified = False
        st.problems.append(f"{path}: written without checksums (an older version): read unverified")
        lines = _read_legacy(path)
        for rec in lines:
            if "row" in rec:
                st.rows[rec["id"]] = rec["row"]
        kept = {rec["id"] for rec in lines if rec.get("kind") == "series" or (rec.get("series") and "row" in rec)}
        st.series_ids = [i for i in st.rows if i in kept]
        return st
    st.rows, st.problems = dict(t.rows), list(t.problems)
    st.digests = {i: d for i, (_, d) in t.series.items()}
    st.series_ids = [i for i in st.rows if i in t.series]  # in the order of their rows, as StudyStore.series_ids
    return st


class StoreFull(RuntimeError):
    """The disk filled while a record was written: what was recorded is kept (the CLI exits 3)."""


def _full(exc: OSError) -> bool:
    return exc.errno in (errno.ENOSPC, errno.EDQUOT)


class StudyStore:
    """The one writer of a study folder (see the module docstring). Use :meth:`open`."""

    def __init__(self, folder: Path, manifest: dict, table: _Table):
        self.folder = folder
        self.manifest = manifest
        self._rows = dict(table.rows)
        self._series = set(table.series)
        self._attempts = dict(table.attempts)
        self._att = {i: rec["attempt"] for i, (_, rec) in table.records.items()}
        self.problems = list(table.problems)
        self._fd = os.open(folder / ROWS, os.O_WRONLY | os.O_APPEND | os.O_CREAT, 0o666)

    @classmethod
    def open(cls, folder, manifest: dict, fresh: bool = False, valid_id=None, progress=None) -> "StudyStore":
        """Lock, check and open (create, resume or, with ``fresh``, restart) the study ``manifest`` in ``folder``.

        Refuses (:class:`.runfolder.ManifestMismatch`) a folder of another study, an edited manifest,
        or one holding files of no study; :class:`.lock.StudyLocked` when another process writes it.
        ``valid_id(run_id)``: whether an id is one of the study's runs (a line of another id is set
        aside). Every line set aside and every damaged series is said through ``progress`` (one line
        each) and kept in :attr:`problems`; those runs are then missing, so a resume redoes them.
        """
        # deferred: lock needs fcntl (POSIX only); a study is read (read_study) without it
        from . import lock

        folder = Path(folder)
        note = lock.acquire(folder)
        try:
            if note and progress:
                progress(note)
            folder = rf.prepare_study_folder(folder, manifest, fresh=fresh)
            _clean_leftovers(folder)
            table = _check_table(folder, valid_id)
            store = cls(folder, manifest, table)
        except BaseException:
            lock.release(folder)
            raise
        if progress:
            for msg in store.problems[:10]:
                progress(f"{folder}: {msg}")
            if len(store.problems) > 10:
                progress(f"{folder}: ... and {len(store.problems) - 10} more (the lines set aside are in {REJECTED})")
        return store

    def done_ids(self) -> set:
        """The ids of the finished runs."""
        return set(self._rows)

    def append(self, run_id, row: dict, series: dict | None = None) -> None:
        """Record a finished run: its series first (atomically), then its row line (fsync'd).

        Raises :class:`DuplicateRun` for an id already stored, TypeError for a
        value that is not a scalar, :class:`StoreFull` when the disk is full.
        """
        run_id = _check_id(run_id)
        if run_id in self._rows:
            raise DuplicateRun(f"run {run_id!r} is already in {self.folder / ROWS}")
        clean = {str(k): _scalar(k, v) for k, v in row.items()}
        digest = self._write_series(run_id, series) if series is not None else None
        att = self._attempts.get(run_id, -1) + 1  # above every line of the id, set aside or superseded
        self._write({"id": run_id, "attempt": att, "series": digest, "row": clean})
        self._rows[run_id] = clean
        self._attempts[run_id] = self._att[run_id] = att
        if series is not None:
            self._series.add(run_id)

    def add_series(self, run_id, series: dict, row: dict | None = None, ignore=()) -> None:
        """Add the series of a run already stored: the file first (atomically), then its
        ``{"id", "attempt", "kind": "series", "series": digest}`` record (fsync'd).

        ``row``: the row of the run that made ``series``; it must equal the stored
        row (:func:`same_row`, keys in ``ignore`` such as a wall time left out),
        else :class:`SeriesMismatch` and nothing is written. Raises KeyError for
        a run not stored, :class:`DuplicateRun` for a run with a series already.
        """
        run_id = _check_id(run_id)
        if run_id not in self._rows:
            raise KeyError(f"run {run_id!r} is not in {self.folder / ROWS}: append its row first")
        if run_id in self._series:
            raise DuplicateRun(f"run {run_id!r} already has its series in {self.folder / SERIES}")
        if row is not None:
            diff = same_row(self._rows[run_id], row, ignore)
            if diff:
                k = diff[0]
                raise SeriesMismatch(
                    f"run {run_id!r} re-run for its series gave another row than the stored one ({len(diff)} "
                    f"value(s) differ, e.g. {k}: {self._rows[run_id].get(k)!r} stored, {row.get(k)!r} now): the "
                    "closed loop is meant to be deterministic, this is a bug; the store keeps what it had")
        digest = self._write_series(run_id, series)
        self._write({"id": run_id, "attempt": self._att[run_id], "kind": "series", "series": digest})
        self._series.add(run_id)

    def _write_series(self, run_id, series: dict) -> str:
        path = self.folder / SERIES / _series_name(run_id)
        try:
            rf.write_npz(path, **series)
        except OSError as exc:
            if _full(exc):
                raise self._full(path.name, exc) from None
            raise
        return rf.file_digest(path)

    def _full(self, what: str, exc: OSError) -> StoreFull:
        return StoreFull(f"{self.folder}: the disk is full ({exc.strerror or exc}) writing {what}; the "
                         f"{len(self._rows)} runs recorded are kept: free some space and run the same command "
                         "again to resume")

    def _write(self, record: dict) -> None:
        data = _line(record)
        end = os.lseek(self._fd, 0, os.SEEK_END)
        try:
            n = os.write(self._fd, data)
            if n != len(data):
                raise OSError(errno.ENOSPC, f"short write ({n} of {len(data)} bytes)")
            os.fsync(self._fd)
        except OSError as exc:
            try:  # no half line for the next record to be glued to
                os.ftruncate(self._fd, end)
            except OSError:
                pass  # the next open sets a cut line aside
            if _full(exc):
                raise self._full(ROWS, exc) from None
            raise

    def supersede(self, run_id, row: dict, series: dict | None = None) -> None:
        """Record a new attempt of a stored run that kept no series (the sweep retrying a failed case).

        A second line for the id is appended, one attempt higher (the series first,
        as in :meth:`append`); reading takes an id's highest attempt, at the place of
        its first line (:func:`read_study` and :meth:`open` alike). KeyError for an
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
        """The ids with a kept series, in the order of their rows."""
        return [i for i in self._rows if i in self._series]

    def close(self) -> None:
        """Close the table and release the folder's lock (once)."""
        if self._fd is not None:
            # deferred: lock needs fcntl (POSIX only); a study is read (read_study) without it
            from . import lock

            os.close(self._fd)
            self._fd = None
            lock.release(self.folder)

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    def __del__(self):
        try:
            self.close()
        except Exception:
            pass
