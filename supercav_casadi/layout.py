"""State, input and record layouts, declared once by name.

Use ``STATE.index("q")`` or ``STATE.slice("u", "w")`` instead of magic numbers;
``STATE.unpack(x)`` returns a dict of the entries of a CasADi or numpy vector.

A :class:`Composite` is a vector made of named blocks (each a layout, or a run
of :class:`Records` of one layout), such as the closed-loop state: its offsets
and size are derived from the blocks, ``split(v)`` gives the blocks of a vector
by name and ``join(**blocks)`` builds one, refusing a missing or unknown block.
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np

__all__ = ["Layout", "Records", "Composite", "STATE", "DEFLECTIONS", "MEMORY", "DISTURBANCE"]


@dataclass(frozen=True)
class Layout:
    """An ordered set of named scalar entries of a vector.

    Attributes
    ----------
    name : str
        Name of the vector (used as the ``ca.Function`` input/output name).
    names : tuple of str
        Entry names in order.
    units : tuple of str
        SI unit of each entry.
    doc : tuple of str
        One-line description of each entry.
    """

    name: str
    names: tuple[str, ...]
    units: tuple[str, ...]
    doc: tuple[str, ...]

    @property
    def size(self) -> int:
        return len(self.names)

    def index(self, key: str) -> int:
        try:
            return self.names.index(key)
        except ValueError:
            raise KeyError(f"{self.name} has no entry {key!r}; entries: {self.names}") from None

    def slice(self, first: str, last: str) -> slice:
        """Slice from ``first`` to ``last`` inclusive."""
        return slice(self.index(first), self.index(last) + 1)

    def sym(self, kind=ca.SX):
        return kind.sym(self.name, self.size)

    def unpack(self, vec) -> dict:
        """Dict of named entries of a vector (CasADi symbol or numeric)."""
        return {k: vec[i] for i, k in enumerate(self.names)}

    def pack(self, **values) -> np.ndarray:
        """Numeric vector from keyword entries; missing entries are zero."""
        unknown = set(values) - set(self.names)
        if unknown:
            raise KeyError(f"{self.name} has no entries {sorted(unknown)}; entries: {self.names}")
        out = np.zeros(self.size)
        for k, v in values.items():
            out[self.index(k)] = float(v)
        return out


@dataclass(frozen=True)
class Records:
    """``count`` records of one layout stored one after another (record j at offset ``j * layout.size``).

    Attributes
    ----------
    layout : Layout
        Layout of one record.
    count : int
        Number of records.
    """

    layout: Layout
    count: int

    def __post_init__(self):
        if not (isinstance(self.count, int) and self.count >= 1):
            raise ValueError(f"Records of {self.layout.name!r}: count must be an integer >= 1, got {self.count!r}")

    @property
    def size(self) -> int:
        return self.layout.size * self.count


def _is_casadi(v) -> bool:
    return isinstance(v, (ca.SX, ca.MX, ca.DM))


def _numel(v) -> int:
    if _is_casadi(v):
        return v.numel()
    return int(np.size(v))


@dataclass(frozen=True, init=False)
class Composite(Layout):
    """A vector made of named blocks, in the order given.

    ``Composite("xc", plant=STATE, applied=DEFLECTIONS, buffer=Records(MEMORY, 26))``.
    A block is a :class:`Layout` (one record; a ``Composite`` nests) or
    :class:`Records`. The flat entry names (the :class:`Layout` interface:
    ``names``, ``index``, ``unpack``) are the blocks' entry names, and
    ``f"{block}{j}_{entry}"`` for record j of a ``Records`` block; they must be
    unique. Offsets and the size are derived from the blocks.

    Works on CasADi column vectors (SX, MX, DM) and on numpy arrays (along the
    last axis, so a history ``(N, size)`` splits into ``(N, block size)``
    blocks).
    """

    blocks: tuple = ()

    def __init__(self, name: str, /, **blocks):
        names, units, doc, parts = [], [], [], []
        for b, lay in blocks.items():
            if isinstance(lay, Records):
                rec, count = lay.layout, lay.count
                for j in range(count):
                    names += [f"{b}{j}_{n}" for n in rec.names]
                    units += list(rec.units)
                    doc += [f"{b} record {j}: {d}" for d in rec.doc]
            elif isinstance(lay, Layout):
                rec, count = lay, None
                names += list(lay.names)
                units += list(lay.units)
                doc += list(lay.doc)
            else:
                raise TypeError(f"{name}: block {b!r} must be a Layout or Records, got {type(lay).__name__}")
            parts.append((b, rec, count))
        dup = sorted({n for n in names if names.count(n) > 1})
        if dup:
            raise ValueError(f"{name}: entry names {dup} occur in more than one block")
        for k, v in (("name", name), ("names", tuple(names)), ("units", tuple(units)), ("doc", tuple(doc)),
                     ("blocks", tuple(parts))):
            object.__setattr__(self, k, v)

    def __repr__(self) -> str:
        parts = ", ".join(f"{b}={rec.name}[{rec.size}]" + ("" if c is None else f"x{c}") for b, rec, c in self.blocks)
        return f"Composite({self.name!r}, {parts})"

    # ------------------------------------------------------------ structure
    @property
    def block_names(self) -> tuple[str, ...]:
        return tuple(b for b, _, _ in self.blocks)

    def _block(self, block: str):
        for b, rec, count in self.blocks:
            if b == block:
                return rec, count
        raise KeyError(f"{self.name} has no block {block!r}; blocks: {self.block_names}")

    def block_layout(self, block: str) -> Layout:
        """Layout of the block (of one record for a ``Records`` block)."""
        return self._block(block)[0]

    def block_size(self, block: str) -> int:
        rec, count = self._block(block)
        return rec.size * (count or 1)

    def offset(self, block: str) -> int:
        self._block(block)
        off = 0
        for b, rec, count in self.blocks:
            if b == block:
                return off
            off += rec.size * (count or 1)
        raise AssertionError  # pragma: no cover

    def span(self, block: str) -> slice:
        """Slice of the block in the flat vector."""
        off = self.offset(block)
        return slice(off, off + self.block_size(block))

    def rows(self, *blocks: str) -> np.ndarray:
        """Flat indices of the named blocks, in the composite's order."""
        for b in blocks:
            self._block(b)
        keep = [b for b in self.block_names if b in blocks]
        return np.concatenate([np.arange(self.span(b).start, self.span(b).stop) for b in keep] + [np.zeros(0, int)])

    def select(self, *blocks: str, name: str | None = None) -> "Composite":
        """The composite of the named blocks only (in this composite's order): the layout of ``v[rows(*blocks)]``."""
        for b in blocks:
            self._block(b)
        kw = {b: (rec if count is None else Records(rec, count)) for b, rec, count in self.blocks if b in blocks}
        return Composite(name or self.name, **kw)

    # ------------------------------------------------------------ split / join
    def split(self, v) -> dict:
        """The blocks of ``v`` by name.

        CasADi column vector: each block a column vector, a ``Records`` block a
        list of its records. numpy (last axis the composite): each block
        ``v[..., span]``, a ``Records`` block shaped ``(..., count, record size)``.
        """
        casadi = _is_casadi(v)
        if casadi:
            if v.shape != (self.size, 1):
                raise ValueError(f"{self.name}.split: expected a column of {self.size} entries, got shape {v.shape}")
        else:
            v = np.asarray(v)
            if v.ndim == 0 or v.shape[-1] != self.size:
                raise ValueError(f"{self.name}.split: expected {self.size} entries along the last axis, "
                                 f"got shape {v.shape}")
        out, off = {}, 0
        for b, rec, count in self.blocks:
            n = rec.size
            if count is None:
                out[b] = v[off: off + n] if casadi else v[..., off: off + n]
                off += n
            elif casadi:
                out[b] = [v[off + j * n: off + (j + 1) * n] for j in range(count)]
                off += n * count
            else:
                out[b] = v[..., off: off + n * count].reshape(v.shape[:-1] + (count, n))
                off += n * count
        return out

    def join(self, **blocks):
        """The vector of the given blocks (every block, none other).

        A block is a vector or scalar of the block's size; a ``Records`` block a
        sequence of ``count`` records (or a ``(count, record size)`` array).
        Returns a CasADi column if any part is SX or MX, else a numpy vector.
        """
        missing = [b for b in self.block_names if b not in blocks]
        extra = sorted(set(blocks) - set(self.block_names))
        if missing or extra:
            what = ([f"missing block(s) {missing}"] if missing else []) + ([f"unknown block(s) {extra}"] if extra else [])
            raise ValueError(f"{self.name}.join: {'; '.join(what)}; the blocks are {self.block_names}")
        pieces = []
        for b, rec, count in self.blocks:
            part = blocks[b]
            items = [part] if count is None else list(part)
            if count is not None and len(items) != count:
                raise ValueError(f"{self.name}.join: block {b!r} needs {count} records, got {len(items)}")
            for it in items:
                if _numel(it) != rec.size:
                    raise ValueError(f"{self.name}.join: block {b!r} needs {rec.size} entries per record, "
                                     f"got {_numel(it)}")
                pieces.append(it)
        if any(isinstance(p, (ca.SX, ca.MX)) for p in pieces):
            return ca.vertcat(*[p if _is_casadi(p) else ca.DM(np.ravel(np.asarray(p, float))) for p in pieces])
        return np.concatenate([np.ravel(np.asarray(p, float)) for p in pieces] + [np.zeros(0)])


STATE = Layout(
    "x",
    ("x_E", "y_E", "z_E", "phi", "psi", "theta", "u", "v", "w", "p", "q", "r"),
    ("m", "m", "m", "rad", "rad", "rad", "m/s", "m/s", "m/s", "rad/s", "rad/s", "rad/s"),
    (
        "CG position along X_E (initial heading)",
        "CG position along Y_E (up)",
        "CG position along Z_E",
        "roll angle about X_b",
        "yaw angle about Y (up)",
        "pitch angle about Z",
        "surge velocity along X_b",
        "heave ('longitudinal') velocity along Y_b (up)",
        "sway velocity along Z_b (starboard)",
        "roll rate about X_b",
        "yaw rate about Y_b",
        "pitch rate about Z_b",
    ),
)

DEFLECTIONS = Layout(
    "delta",
    ("delta_psi", "delta_theta", "delta_r1", "delta_r2", "delta_e3", "delta_e4"),
    ("rad",) * 6,
    (
        "cavitator yaw deflection (disk rotated about Y_b)",
        "cavitator pitch deflection (disk rotated about Z_b)",
        "upper rudder (+Y_b) rotated about Y_b",
        "lower rudder (-Y_b) rotated about Y_b",
        "starboard elevator (+Z_b) rotated about Z_b",
        "port elevator (-Z_b) rotated about Z_b",
    ),
)

MEMORY = Layout(
    "memory",
    ("xc_E", "yc_E", "zc_E", "ex_E", "ey_E", "ez_E", "sx_E", "sy_E", "sz_E"),
    ("m", "m", "m", "1", "1", "1", "m", "m", "m"),
    (
        "cavitator position at t - tau, X_E",
        "cavitator position at t - tau, Y_E",
        "cavitator position at t - tau, Z_E",
        "unit direction of the cavitator velocity at t - tau (axis of the laid section), X_E",
        "same, Y_E",
        "same, Z_E",
        "hydrodynamic shift of that section at age tau (eq. 7, terms 2-3), X_E",
        "same, Y_E",
        "same, Z_E",
    ),
)

DISTURBANCE = Layout(
    "dist",
    ("D_v", "D_w", "D_p", "D_q", "D_r"),
    ("m/s^2", "m/s^2", "rad/s^2", "rad/s^2", "rad/s^2"),
    (
        "acceleration added to the v equation",
        "acceleration added to the w equation (D_w of eq. 42)",
        "angular acceleration added to the p equation",
        "angular acceleration added to the q equation (D_q of eq. 43)",
        "angular acceleration added to the r equation",
    ),
)
