"""The one schema of the package's TOML parameter files (vehicle, scenario, gains, path, uncertainty).

A file kind declares its tables and keys once, as :class:`Table` and
:class:`Key` values: each key's type, unit in the file and factor to SI, the
bounds outside which the value is physically impossible, its physical range,
whether it is required or its default, and what it means. :func:`read_toml`
reads a file through :func:`~supercav_casadi.inputs.read_input` (a small
regular file, UTF-8, valid TOML) and :func:`check` checks the parsed mapping
against the declaration, returning the values in SI.

Every refusal is a :class:`SchemaError` (a ``ValueError``) of one line, in one
format naming the file, the table and the key::

    models/x.toml: [cavity] sigma: must lie in (0, 1), got 1.5
    models/x.toml: [vehicle] L_b: must lie in the physical range [0.05, 100], got 200 (in m)
    models/p.toml: start: must be 2 numbers, got 3      (a key of the top-level table)
    models/x.toml: [propulsion]: unknown table; expected one of [...]

Refused: an unknown table or key, a missing required key, a value of the
wrong type (a bool is not a number), NaN or infinity, a magnitude past
:data:`MAX_MAGNITUDE`, a value outside its bounds or its physical range, and,
in files whose entries carry their unit, a unit other than the declared one.
The public result of each loader stays a frozen dataclass; this module only
checks and converts.
"""

from __future__ import annotations

import json
import math
import re
from dataclasses import dataclass, field

import tomllib  # the package needs Python >= 3.11 (pyproject.toml), which has it

from .inputs import read_input, show

__all__ = ["REQUIRED", "MAX_MAGNITUDE", "Key", "Table", "Schema", "SchemaError", "read_toml", "check",
           "check_table", "check_value", "file_label", "name_label", "markdown"]


class _Required:
    def __repr__(self) -> str:
        return "REQUIRED"


#: The default of a key that a file must give.
REQUIRED = _Required()

#: Largest magnitude of any number in a parameter file (in its unit): no quantity of this vehicle or
#: its studies comes near it, and below it every formula of the model stays finite.
MAX_MAGNITUDE = 1e12

_TYPES = ("number", "integer", "bool", "string", "choice", "numbers")
_ENTRY_FIELDS = ("value", "unit", "source")
_BARE = re.compile(r"[A-Za-z0-9_.\-]+( \d+)?")  # "segment 3": an element of an array of tables


class SchemaError(ValueError):
    """A refused parameter file: ``file: [table] key: why`` on one line.

    Attributes
    ----------
    file : str
        The file as shown (:func:`file_label`).
    table : str
        The table's name (``""`` for the top-level table).
    key : str
        The key (``""`` when the table itself is refused).
    why : str
        What is wrong, with the value found.
    """

    def __init__(self, file: str, table: str, key: str, why: str):
        self.file, self.table, self.key, self.why = file, table, key, why
        where = " ".join(p for p in ((f"[{name_label(table)}]" if table else ""), name_label(key)) if p)
        super().__init__(f"{file}: {where}: {why}" if where else f"{file}: {why}")


def file_label(path) -> str:
    """A file as messages name it: as given, or quoted (:func:`~supercav_casadi.inputs.show`) when it
    holds a character that would break the line."""
    s = str(path)
    return s if s.isprintable() and len(s) <= 200 else show(path)


def name_label(name: str) -> str:
    """A table or key name as messages show it: bare if TOML would write it bare (dots allowed, for
    sub-tables), else quoted as a TOML basic string (one line whatever it holds)."""
    return name if not name or _BARE.fullmatch(name) else json.dumps(name)


@dataclass(frozen=True)
class Key:
    """One key of a table.

    Attributes
    ----------
    name : str
        The key in the file.
    type : str
        ``"number"`` (an int or float, not a bool), ``"integer"`` (an int, not a float or a bool), ``"bool"``,
        ``"string"``, ``"choice"`` (one of :attr:`choices`) or ``"numbers"`` (an array of numbers).
    doc : str
        What the value means (for the reader of the declaration and of generated docs).
    unit : str
        Unit of the value in the file (``"1"``: dimensionless; ``""``: not a quantity). In a table of
        entries (:attr:`Table.entries`) the entry's ``unit`` must equal it.
    default : object
        The value taken when the key is absent, already in SI; :data:`REQUIRED`: the file must give it.
    si : float
        Factor from the file's unit to SI (``pi/180`` for degrees).
    gt, ge, lt, le : float or None
        Bounds (file units) outside which the value is impossible: ``> gt``, ``>= ge``, ``< lt``, ``<= le``.
    range : (float, float) or None
        Physical range ``[lo, hi]`` (file units): what the vehicle or its environment can have.
    choices : tuple of str
        The allowed strings of a ``"choice"``.
    length : int or None
        Exact length of a ``"numbers"`` array (None: any non-empty length).
    nonempty : bool
        A ``"string"`` must hold more than blanks.
    field : str
        The dataclass field the key fills (default: its name).
    """

    name: str
    type: str
    doc: str
    unit: str = ""
    default: object = REQUIRED
    si: float = 1.0
    gt: float | None = None
    ge: float | None = None
    lt: float | None = None
    le: float | None = None
    range: tuple[float, float] | None = None
    choices: tuple[str, ...] = ()
    length: int | None = None
    nonempty: bool = False
    field: str = ""

    def __post_init__(self):
        if self.type not in _TYPES:
            raise ValueError(f"Key {self.name!r}: type must be one of {_TYPES}, got {self.type!r}")
        if self.type == "choice" and not self.choices:
            raise ValueError(f"Key {self.name!r}: a choice needs its choices")
        if not self.field:
            object.__setattr__(self, "field", self.name)

    @property
    def required(self) -> bool:
        return self.default is REQUIRED

    def bounds_text(self) -> str:
        """The bounds as an interval, e.g. ``(0, 1)`` or ``> 0`` (empty when there are none)."""
        lo = ("(", self.gt) if self.gt is not None else ("[", self.ge) if self.ge is not None else None
        hi = (")", self.lt) if self.lt is not None else ("]", self.le) if self.le is not None else None
        if lo and hi:
            return f"{lo[0]}{lo[1]:g}, {hi[1]:g}{hi[0]}"
        if lo:
            return f"{'>' if lo[0] == '(' else '>='} {lo[1]:g}"
        if hi:
            return f"{'<' if hi[0] == ')' else '<='} {hi[1]:g}"
        return ""


@dataclass(frozen=True)
class Table:
    """One table of a file.

    Attributes
    ----------
    name : str
        The table's name (``""``: the top-level table; ``"a.b"`` a sub-table).
    keys : tuple of Key
        Its keys; any other key is refused.
    doc : str
        What the table holds.
    entries : bool
        Each value is an inline table ``{value, unit, source}`` whose ``unit`` must be the key's.
    """

    name: str
    keys: tuple[Key, ...]
    doc: str = ""
    entries: bool = False

    def key(self, name: str) -> Key:
        for k in self.keys:
            if k.name == name:
                return k
        raise KeyError(name)


@dataclass(frozen=True)
class Schema:
    """A file kind: its tables, and the top-level names its loader checks itself.

    Attributes
    ----------
    what : str
        The kind, as messages name it (``"model file"``, ``"scenario file"``, ...).
    tables : tuple of Table
        The declared tables (at most one with the name ``""``, the top-level keys).
    extra : tuple of str
        Top-level names that are neither a declared table nor a key of the top-level table and that
        the loader checks with :func:`check_table` (arrays of tables, tables of free-form names).
    """

    what: str
    tables: tuple[Table, ...]
    extra: tuple[str, ...] = field(default=())

    def table(self, name: str) -> Table:
        for t in self.tables:
            if t.name == name:
                return t
        raise KeyError(name)


def read_toml(path, what: str) -> tuple[dict, bytes]:
    """The parsed TOML mapping of the file ``path`` and its bytes; :class:`SchemaError` in one line
    (:func:`~supercav_casadi.inputs.read_input`'s ``ValueError`` for what is not a small regular file)."""
    raw = read_input(path, what)
    file = file_label(path)
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise SchemaError(file, "", "", f"cannot read {what}: not UTF-8 ({exc.reason} at byte {exc.start})") \
            from None
    try:
        return tomllib.loads(text), raw
    except (tomllib.TOMLDecodeError, RecursionError) as exc:
        why = str(exc).splitlines()[0][:160] if str(exc) else type(exc).__name__
        raise SchemaError(file, "", "", f"cannot read {what}: not valid TOML ({why})") from None


def _is_number(v) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool)


def check_value(key: Key, v, file: str, table: str):
    """``v`` checked against ``key`` and converted to SI (a number times :attr:`Key.si`)."""
    def bad(why):
        return SchemaError(file, table, key.name, why)

    got = show(v, 60)
    if key.type == "bool":
        if not isinstance(v, bool):
            raise bad(f"must be true or false, got {got}")
        return v
    if key.type in ("string", "choice"):
        if not isinstance(v, str):
            raise bad(f"must be a string, got {got}" if key.type == "string"
                      else f"must be one of {list(key.choices)}, got {got}")
        if key.type == "choice" and v not in key.choices:
            raise bad(f"must be one of {list(key.choices)}, got {got}")
        if key.nonempty and not v.strip():
            raise bad(f"must not be empty ({key.doc})")
        return v
    if key.type == "numbers":
        if not isinstance(v, list) or not v:
            raise bad(f"must be a non-empty array of numbers, got {got}")
        if key.length is not None and len(v) != key.length:
            raise bad(f"must be {key.length} numbers, got {len(v)}")
        return tuple(_number(key, x, bad) for x in v)
    if key.type == "integer":
        if isinstance(v, bool) or not isinstance(v, int):
            raise bad(f"must be an integer, got {got}")
        _number(key, v, bad)
        return v
    return _number(key, v, bad) * key.si


def _number(key: Key, v, bad) -> float:
    """A finite number within the key's bounds and range, in the file's unit."""
    unit = "" if key.unit in ("", "1") else f" (in {key.unit})"
    if not _is_number(v):
        raise bad(f"must be a number, got {show(v, 60)}")
    try:
        x = float(v)
    except OverflowError:
        raise bad("must be a number that fits a double, got an integer too large for one") from None
    if not math.isfinite(x):
        raise bad(f"must be finite, got {x}")
    if abs(x) > MAX_MAGNITUDE:
        raise bad(f"is physically impossible (|value| > {MAX_MAGNITUDE:g}), got {x:g}{unit}")
    if not ((key.gt is None or x > key.gt) and (key.ge is None or x >= key.ge)
            and (key.lt is None or x < key.lt) and (key.le is None or x <= key.le)):
        b = key.bounds_text()
        raise bad(f"must be {b}, got {x:g}{unit}" if b[0] in "<>" else f"must lie in {b}, got {x:g}{unit}")
    if key.range is not None and not key.range[0] <= x <= key.range[1]:
        lo, hi = key.range
        raise bad(f"must lie in the physical range [{lo:g}, {hi:g}], got {x:g}{unit}")
    return x


def _entry(key: Key, v, file: str, table: str):
    """The value of an entry ``{value, unit, source}`` after checking its fields and unit."""
    def bad(why):
        return SchemaError(file, table, key.name, why)

    if not isinstance(v, dict):
        raise bad(f"must be an inline table {{value = ..., unit = \"{key.unit}\", source = \"...\"}}, "
                  f"got {show(v, 60)}")
    extra = sorted(set(v) - set(_ENTRY_FIELDS))
    if extra:
        raise bad(f"unknown field(s) {show(extra, 80)}; an entry takes value, unit, source")
    for req in ("value", "unit"):
        if req not in v:
            raise bad(f"missing field '{req}'")
    if v["unit"] != key.unit:
        raise bad(f"unit {show(v['unit'], 40)} is not the expected {key.unit!r}")
    if "source" in v and not isinstance(v["source"], str):
        raise bad(f"source must be a string, got {show(v['source'], 40)}")
    return check_value(key, v["value"], file, table)


def check_table(table: Table, mapping, file: str, label: str | None = None) -> dict:
    """``{field: SI value}`` of one table's mapping (defaults for absent optional keys).

    ``label``: the table's name in messages when it is not :attr:`Table.name` (an element of an array
    of tables, e.g. ``segment 3``).
    """
    name = table.name if label is None else label
    if mapping is None:
        mapping = {}
    if not isinstance(mapping, dict):
        if name:
            raise SchemaError(file, name, "", f"must be a table, got {show(mapping, 60)}")
        raise SchemaError(file, "", "", "the top level must be a table")
    known = [k.name for k in table.keys]
    for k in mapping:
        if k not in known:
            raise SchemaError(file, name, k, f"unknown key; {f'[{name}]' if name else 'the top level'} "
                                             f"takes {', '.join(known)}")
    out = {}
    for key in table.keys:
        if key.name not in mapping:
            if key.required:
                raise SchemaError(file, name, key.name, f"missing key ({key.doc})")
            out[key.field] = key.default
        elif table.entries:
            out[key.field] = _entry(key, mapping[key.name], file, name)
        else:
            out[key.field] = check_value(key, mapping[key.name], file, name)
    return out


def check(schema: Schema, data, file: str) -> dict[str, dict]:
    """``{table name: {field: SI value}}`` of a parsed file (``""``: the top-level keys).

    Unknown top-level names (neither a table, a top-level key nor one of :attr:`Schema.extra`) are
    refused first, then each declared table is checked in declaration order (an absent table takes
    its defaults, or is refused for its first required key).
    """
    if not isinstance(data, dict):
        raise SchemaError(file, "", "", "the top level must be a table")
    root = next((t for t in schema.tables if t.name == ""), None)
    top_keys = [k.name for k in root.keys] if root else []
    tables = [t.name for t in schema.tables if t.name]
    # a sub-table "a.b" is the key b of the TOML table a
    heads = list(dict.fromkeys(n.split(".", 1)[0] for n in tables))
    for name in data:
        if name in top_keys or name in heads or name in schema.extra:
            continue
        has = ", ".join(top_keys + heads + list(schema.extra))
        if isinstance(data[name], dict):
            raise SchemaError(file, name, "", f"unknown table; a {schema.what} has {has}")
        raise SchemaError(file, "", name, f"unknown key; a {schema.what} has {has}")
    for head in heads:
        if head in data and not isinstance(data[head], dict):
            raise SchemaError(file, head, "", f"must be a table, got {show(data[head], 60)}")
        subs = {n.split(".", 1)[1] for n in tables if n.startswith(head + ".")}
        for sub in data.get(head, {}):
            if subs and sub not in subs:
                raise SchemaError(file, f"{head}.{sub}", "", f"unknown table; [{head}] has {', '.join(sorted(subs))}")
    out = {}
    for t in schema.tables:
        if t.name == "":
            out[""] = check_table(t, {k: v for k, v in data.items() if k in top_keys}, file)
            continue
        head, _, sub = t.name.partition(".")
        mapping = data.get(head, {}).get(sub) if sub else data.get(head)
        out[t.name] = check_table(t, mapping, file)
    return out


def markdown(tables, heading: str) -> str:
    """The reference of ``tables`` as a Markdown section (``docs/parameter_files.md`` is made of these
    by ``scripts/parameter_files_doc.py``): per table, every key's type, unit, bounds, physical range,
    default (in the file's unit) and meaning."""
    out = [f"## {heading}", ""]
    for t in tables:
        title = f"`[{t.name}]`" if t.name else "Top level"
        entry = " Every value is an inline table `{value, unit, source}` with the unit below." if t.entries else ""
        out += [f"{title}{': ' + t.doc if t.doc else ''}.{entry}", "",
                "| key | type | unit | bounds | physical range | default | meaning |",
                "| --- | --- | --- | --- | --- | --- | --- |"]
        for k in t.keys:
            kind = " \\| ".join(f'"{c}"' for c in k.choices) if k.type == "choice" else k.type
            if k.required:
                default = "required"
            elif isinstance(k.default, (int, float)) and not isinstance(k.default, bool) and k.si != 1.0:
                default = f"{k.default / k.si:g}"
            elif isinstance(k.default, str):
                default = f'"{k.default}"'
            else:
                default = json.dumps(list(k.default) if isinstance(k.default, tuple) else k.default)
            rng = f"[{k.range[0]:g}, {k.range[1]:g}]" if k.range else ""
            out.append(f"| `{k.name}` | {kind} | {k.unit} | {k.bounds_text()} | {rng} | {default} | {k.doc} |")
        out.append("")
    return "\n".join(out)
