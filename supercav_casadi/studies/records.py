"""The lines of a study's table (``rows.jsonl``): checksummed records, each checked on its own.

A record is one line of standard JSON (RFC 8259: no ``NaN`` or ``Infinity``
tokens, so ``JSON.parse``, ``jq`` and ``pandas.read_json`` read it as it is;
no spaces, keys in the order written, floats by ``repr``) whose last field,
``"sha256"``, is the SHA-256 of the line without that field (:func:`line`).
Two kinds (:func:`shape`):

* a run, ``{"id", "attempt", "series", "row"}``: ``attempt`` 0, 1, ... (a
  new attempt of a run is one higher, the highest is in force), ``series``
  null or the SHA-256 of the run's series file (``series/run_<id>.npz``).
  A non-finite float of the row is written as ``null`` and named in a
  ``"nonfinite"`` field after the row, ``{"key": "nan" | "inf" | "-inf"}``
  (:func:`encode_nonfinite`); reading puts the float back (:func:`restore_nonfinite`),
  bit for bit for the infinities and as Python's ``float("nan")`` for a NaN
  (what ``repr`` and the older bare ``NaN`` token kept too). Lines of an older
  version with bare ``NaN``/``Infinity`` tokens are still read, their checksums
  checked over the bytes as written;
* a series added to the run in force, ``{"id", "attempt", "kind": "series",
  "series"}``, ``series`` the digest of its file.

:func:`read_table` keeps a line only when it is whole, its checksum right,
its shape a record's, its run one of the study's, and no other line holds
the same attempt of its run (a doubled run: every line of it is set aside).
Each line set aside is one problem line naming its line number; the lines
after it are kept. :func:`check_table` (the writer, under the folder's
lock) also checks every kept series against its digest, sets the damaged
records aside into :data:`REJECTED` (each with its line number and why) and
rewrites the table without them, so those runs are missing and are redone.

A table without checksums is one of an older version: :func:`read_legacy`
reads it unverified (``supercav report``); the writer refuses it in one line.
The checksums find damage and edits; they are not signatures (anyone who
edits a line can recompute its checksum), so they do not stop forgery.
"""

from __future__ import annotations

import hashlib
import json
import math
import os
import re
import shutil
from dataclasses import dataclass, field
from pathlib import Path

from . import runfolder as rf

__all__ = ["ROWS", "SERIES", "REJECTED", "ID", "NONFINITE", "line", "shape", "read_table", "read_legacy",
           "check_table", "clean_leftovers", "series_name", "dumps", "digest", "Table", "encode_nonfinite",
           "restore_nonfinite"]

ROWS = "rows.jsonl"
SERIES = "series"
REJECTED = "rows.rejected.jsonl"  # the lines set aside on open, each with its line number and why
ID = re.compile(r"^[A-Za-z0-9_.-]{1,100}$")

#: Names a killed process can leave in a study folder: figures being drawn, atomic writes in flight.
_LEFTOVERS = (".figures-", ".write-test-")


def series_name(run_id) -> str:
    return f"run_{run_id:06d}.npz" if isinstance(run_id, int) else f"run_{run_id}.npz"


def dumps(obj) -> str:
    # allow_nan: the compact form of a value, also a non-finite one (row comparisons, rows.rejected.jsonl);
    # the lines of rows.jsonl go through encode_nonfinite first and are standard JSON (line)
    return json.dumps(obj, allow_nan=True, separators=(",", ":"))


#: How ``"nonfinite"`` names the float a ``null`` of a row stands for.
NONFINITE = {"nan": math.nan, "inf": math.inf, "-inf": -math.inf}


def encode_nonfinite(record: dict) -> dict:
    """A run record with each non-finite float of its row as ``null``, named in ``"nonfinite"``
    (``{"key": "nan" | "inf" | "-inf"}``, after the row); a record without one is returned as it is."""
    row = record.get("row")
    if not isinstance(row, dict):
        return record
    bad = {k: ("nan" if math.isnan(v) else "inf" if v > 0 else "-inf") for k, v in row.items()
           if isinstance(v, float) and not math.isfinite(v)}
    if not bad:
        return record
    return record | {"row": {k: (None if k in bad else v) for k, v in row.items()}, "nonfinite": bad}


def restore_nonfinite(record: dict) -> dict:
    """The record as written (:func:`encode_nonfinite` undone): the row with its non-finite floats back,
    without ``"nonfinite"``. The record must have passed :func:`shape`."""
    bad = record.get("nonfinite")
    if bad is None:
        return record
    rec = {k: v for k, v in record.items() if k != "nonfinite"}
    rec["row"] = {k: (NONFINITE[bad[k]] if k in bad else v) for k, v in record["row"].items()}
    return rec


def line(record: dict) -> bytes:
    """A record as its line: its standard JSON (non-finite floats of the row encoded, :func:`encode_nonfinite`)
    with ``"sha256"`` (of that JSON) as the last field."""
    body = json.dumps(encode_nonfinite(record), allow_nan=False, separators=(",", ":"))
    digest = hashlib.sha256(body.encode("utf-8")).hexdigest()
    return f'{body[:-1]},"sha256":"{digest}"}}\n'.encode("utf-8")


_SUM = re.compile(rb',"sha256":"([0-9a-f]{64})"\}$')
_HEX = re.compile(r"^[0-9a-f]{64}$")


def shape(rec) -> str | None:
    """Why a checksummed record is not one of this store (None: it is)."""
    if not isinstance(rec, dict):
        return f"a JSON {type(rec).__name__}, not a record"
    rid = rec.get("id")
    if isinstance(rid, bool) or not isinstance(rid, (int, str)) or (isinstance(rid, str) and not ID.match(rid)):
        return f"its id {_short(rid)} is not a run id (an int, or letters, digits, '_', '.', '-')"
    att = rec.get("attempt")
    if isinstance(att, bool) or not isinstance(att, int) or att < 0:
        return f"its attempt {_short(att)} is not a whole number >= 0"
    sha = rec.get("series")
    if rec.get("kind") == "series":
        if set(rec) != {"id", "attempt", "kind", "series"} or not (isinstance(sha, str) and _HEX.match(sha)):
            return "a series record without the digest of its file"
        return None
    if set(rec) - {"nonfinite"} != {"id", "attempt", "series", "row"}:
        return f"its fields {sorted(rec)} are not those of a run record"
    if sha is not None and not (isinstance(sha, str) and _HEX.match(sha)):
        return f"its series {_short(sha)} is neither null nor the digest of a file"
    row = rec["row"]
    if not isinstance(row, dict):
        return f"its row is a {type(row).__name__}, not a table of scalars"
    bad = [k for k, v in row.items() if not (v is None or isinstance(v, (bool, int, float, str)))]
    if bad:
        return f"its row value {bad[0]!r} is not a scalar"
    nf = rec.get("nonfinite")
    if "nonfinite" in rec and not (isinstance(nf, dict) and nf and all(
            row.get(k, 0) is None and v in NONFINITE for k, v in nf.items())):
        return "its nonfinite field does not name null values of its row as nan, inf or -inf"
    return None


def _short(v) -> str:
    t = repr(v)
    return t if len(t) <= 40 else t[:37] + "..."


def _guess_id(raw: bytes) -> str:
    """The run a damaged line seems to be about, for its message ("" when it cannot be told)."""
    m = re.match(rb'\{"id":(-?\d{1,12}|"[A-Za-z0-9_.-]{1,100}")[,}]', raw)
    return f", run {m.group(1).decode()}" if m else ""


@dataclass
class Table:
    """What ``rows.jsonl`` holds once checked (see :func:`read_table`)."""

    rows: dict = field(default_factory=dict)       # run id -> row, at the place of the id's first line
    records: dict = field(default_factory=dict)    # run id -> (line number, record) of the row in force
    series: dict = field(default_factory=dict)     # run id -> (line number, digest) of its kept series
    attempts: dict = field(default_factory=dict)   # run id -> the highest attempt of a valid line
    keep: list = field(default_factory=list)       # the valid lines, as bytes, in file order
    set_aside: list = field(default_factory=list)  # (line number, bytes, why) of the lines not kept
    problems: list = field(default_factory=list)   # one line each
    legacy: bool = False                           # written without checksums (read unverified)
    size: int = 0                                  # bytes of the file as read


def read_table(path: Path, valid_id=None) -> Table:
    """Check every line of ``rows.jsonl`` on its own: a line is kept only when whole, its checksum
    right, its shape a record's and its run one of the study's (``valid_id``), and no other line
    claims the same attempt of that run (a doubled run: every line of it is set aside, the run
    redone). A line set aside costs only its own run: the lines after it are kept."""
    t = Table()
    try:
        data = path.read_bytes()
    except FileNotFoundError:
        return t
    except IsADirectoryError:
        raise ValueError(f"{path}: is a directory, not the table of a study") from None
    t.size = len(data)
    lines = data.split(b"\n")
    tail = lines.pop()  # b"" after a final newline; else a line cut short
    if lines or tail:
        first = lines[0] if lines else tail
        if not _SUM.search(first) and all(not _SUM.search(x) for x in lines) and first.startswith(b'{"id":'):
            t.legacy = True
            return t
    where = f"{path.name} line"
    valid = []
    for n, raw in enumerate(lines, 1):
        rec, why = _check_line(raw, valid_id)
        if why is None:
            valid.append((n, raw, rec))
        else:
            t.set_aside.append((n, raw, why))
            t.problems.append(f"{where} {n}: {why}{_guess_id(raw)}: set aside")
    if tail:
        n = len(lines) + 1
        t.set_aside.append((n, tail, "cut short"))
        t.problems.append(f"{where} {n} (the last): cut short, its writer stopped mid-line{_guess_id(tail)}: "
                          "set aside")
    seen: dict = {}
    for n, raw, rec in valid:
        if "row" in rec:
            seen.setdefault((rec["id"], rec["attempt"]), []).append(n)
    doubled = {}
    for (rid, _att), ns in seen.items():
        if len(ns) > 1:
            doubled.setdefault(rid, []).extend(ns)
    for rid, ns in doubled.items():
        t.problems.append(f"{where}s {', '.join(map(str, sorted(ns)))}: run {rid!r} recorded twice (a second "
                          "writer, or a copied line): every line of it set aside, the run is redone")
    for n, raw, rec in valid:
        rid = rec["id"]
        if rid in doubled:
            t.set_aside.append((n, raw, f"run {rid!r} recorded twice"))
            continue
        if "row" in rec:
            t.attempts[rid] = max(t.attempts.get(rid, -1), rec["attempt"])
            old = t.records.get(rid)
            if old is None or rec["attempt"] > old[1]["attempt"]:
                t.records[rid] = (n, rec)
                t.rows[rid] = rec["row"]  # a dict keeps the place of the first insertion
                if rec["series"] is not None:
                    t.series[rid] = (n, rec["series"])
                else:
                    t.series.pop(rid, None)
        elif rid in t.records and t.records[rid][1]["attempt"] == rec["attempt"]:
            t.series[rid] = (n, rec["series"])  # the last series record of the row in force
        elif rec["attempt"] > t.attempts.get(rid, -1):
            t.set_aside.append((n, raw, "a series record of no stored run"))
            t.problems.append(f"{where} {n}: a series record of run {rid!r}, which has no row: set aside")
            continue
        t.keep.append(raw + b"\n")
    return t


def _check_line(raw: bytes, valid_id):
    """``(record, None)`` of a whole line with its checksum right, a record's shape and a run of
    the study; ``(None, why)`` otherwise."""
    m = _SUM.search(raw)
    if m is None:
        return None, "no checksum (not a line this store wrote, or damaged)"
    body = raw[:m.start()] + b"}"
    if hashlib.sha256(body).hexdigest() != m.group(1).decode():
        return None, "its checksum does not match (edited or damaged)"
    try:
        rec = json.loads(body)
    except (ValueError, UnicodeDecodeError):
        return None, "not JSON"
    why = shape(rec)
    if why is None and valid_id is not None and not valid_id(rec["id"]):
        why = f"run id {_short(rec['id'])} is not one of this study's runs"
    return (restore_nonfinite(rec) if why is None else rec), why


def read_legacy(path: Path) -> list[dict]:
    """The records of a ``rows.jsonl`` written without checksums (an older version), up to the first
    line that is not one; read unverified."""
    out = []
    for raw in path.read_bytes().split(b"\n")[:-1]:
        try:
            rec = json.loads(raw)
        except (ValueError, UnicodeDecodeError):
            break
        rid = rec.get("id") if isinstance(rec, dict) else None
        if isinstance(rid, bool) or not isinstance(rid, (int, str)):
            break
        if not (rec.get("kind") == "series" or (isinstance(rec.get("row"), dict) and shape(
                {"id": rid, "attempt": 0, "series": None, "row": rec["row"]}) is None)):
            break
        out.append(rec)
    return out


def digest(path: Path) -> str | None:
    """SHA-256 of a file, None when it is missing or unreadable."""
    try:
        return rf.file_digest(path) if path.is_file() else None
    except OSError:
        return None


def clean_leftovers(folder: Path) -> None:
    """Remove what a killed process left in the folder: a ``.figures-*`` folder of figures being drawn,
    the temporary file of an atomic write (``.NAME.*.tmp``), a write probe."""
    for f in folder.iterdir():
        n = f.name
        if n.startswith(_LEFTOVERS) or (n.startswith(".") and n.endswith(".tmp")):
            if f.is_dir() and not f.is_symlink():
                shutil.rmtree(f, ignore_errors=True)
            else:
                f.unlink(missing_ok=True)


def check_table(folder: Path, valid_id) -> Table:
    """The table of ``folder`` checked line by line (:func:`read_table`) and every kept series by its
    digest; the damaged records are set aside (in :data:`REJECTED`), the table rewritten without them."""
    path = folder / ROWS
    t = read_table(path, valid_id)
    if t.legacy:
        raise ValueError(f"{path}: written without checksums (by an older version), so it cannot be "
                         "verified and is not resumed; supercav report still reads it (unverified); use "
                         "--fresh to start over, or another --out")
    sdir = folder / SERIES
    if sdir.exists() and not sdir.is_dir():
        raise ValueError(f"{sdir}: is a file, not the folder of the kept series; remove it")
    sdir.mkdir(exist_ok=True)
    entries = {}
    for f in sdir.iterdir():
        if f.is_symlink() or not f.is_file():
            raise ValueError(f"{f}: a {'symbolic link' if f.is_symlink() else 'directory or special file'} "
                             f"where only series files written by supercav belong; remove it")
        entries[f.name] = f
    for rid, (n, want) in list(t.series.items()):
        name = series_name(rid)
        if name in entries and digest(entries[name]) == want:
            continue
        state = "is missing" if name not in entries else "does not match the digest recorded with it"
        from_row = t.records[rid][0] == n
        t.problems.append(f"{SERIES}/{name} {state} ({ROWS} line {n}): "
                          + (f"run {rid!r} is redone" if from_row else f"the series of run {rid!r} is made again"))
        del t.series[rid]
        if from_row:  # the row and its series are one record: both are redone
            del t.rows[rid]
            del t.records[rid]
    kept = {series_name(i) for i in t.series}
    for name, f in entries.items():  # a series whose record never came, a damaged one, a temporary file
        if name not in kept:
            f.unlink()
    if t.set_aside:
        with open(folder / REJECTED, "ab") as fh:
            for n, raw, why in t.set_aside:
                fh.write(dumps({"line": n, "why": why, "text": raw.decode("utf-8", "replace")}).encode() + b"\n")
            fh.flush()
            os.fsync(fh.fileno())
        rf.atomic_write_bytes(path, b"".join(t.keep), fsync=True)
    return t
