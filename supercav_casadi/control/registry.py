"""The registry of the control laws: for each controller kind, its legend name, the scenario
tables of gains it reads and the function that builds it.

The scenario (its file's tables, :class:`~supercav_casadi.simulation.scenario.Scenario`'s
validation), the closed loop, the study reader, the legends of the figures and the
command line's ``--controller`` choices read this table instead of listing the kinds; a new
law is its module (the class, its gains dataclass and their scenario table, a build
function), one :class:`LawEntry` in :data:`LAWS` and, if it wants other values than its
gains' defaults, its table in the scenario file (docs/extending.md, "Adding a control law").

Functions and tables are named ``"module:NAME"`` and imported when first used: the command
line's parser reads :data:`CONTROLLERS` at every start of ``supercav`` and must not pay for
importing CasADi to show its help; nothing here imports the laws.
"""

from __future__ import annotations

import importlib
from collections.abc import Sequence
from dataclasses import dataclass, field

__all__ = ["LawEntry", "GainsEntry", "LAWS", "GAINS", "CONTROLLERS", "law_entry", "gains_entries", "build_law",
           "resolve"]


def resolve(ref):
    """An object given as ``"module:NAME"`` (imported here) or as itself."""
    if not isinstance(ref, str):
        return ref
    module, _, name = ref.partition(":")
    try:
        return getattr(importlib.import_module(module), name)
    except (ImportError, AttributeError) as exc:
        raise ValueError(f"control law registry: {ref!r} names nothing ({type(exc).__name__}: {exc})") from None


@dataclass(frozen=True)
class GainsEntry:
    """A scenario table of gains.

    Attributes
    ----------
    table : str
        The table's name in a scenario file (``[smc]``).
    gains : str
        ``"module:Class"`` of its frozen gains dataclass (a documented field each, the defaults).
    schema : str
        ``"module:NAME"`` of its :class:`~supercav_casadi.schema.Table`
        (:func:`~supercav_casadi.control.gains.gains_table`: a unit and a meaning for each key).
    """

    table: str
    gains: str
    schema: str


@dataclass(frozen=True)
class LawEntry:
    """One controller kind.

    Attributes
    ----------
    kind : str
        Its name: a value of ``Scenario.controller`` and a choice of ``--controller``.
    label : str
        Its name in legends and reports.
    tables : tuple of str
        The gains tables it reads (:data:`GAINS`), in the order :attr:`build` takes them.
    build : str
        ``"module:function"``: ``build(*gains) -> ControlLaw``, one gains dataclass per table.
    gains : tuple of GainsEntry
        The tables of gains this law adds (none for a law that reads existing tables only).
    """

    kind: str
    label: str
    tables: tuple[str, ...]
    build: str
    gains: tuple[GainsEntry, ...] = field(default=())


_C, _G = "supercav_casadi.control.laws:", "supercav_casadi.control.gains:"
_R = "supercav_casadi.control.robust_rbf:"

LAWS: dict[str, LawEntry] = {e.kind: e for e in (
    LawEntry("rbfnn", "RBFNN-SMC", ("smc", "rbf"), _C + "rbfnn_law", (
        GainsEntry("smc", _G + "SMCGains", _G + "SMC_TABLE"), GainsEntry("rbf", _G + "RBFGains", _G + "RBF_TABLE"))),
    LawEntry("rbfnn_robust", "RBFNN-SMC, robust estimator", ("smc", "rbf", "rbf_robust"), _C + "rbfnn_robust_law",
             (GainsEntry("rbf_robust", _R + "RobustRBFGains", _R + "ROBUST_TABLE"),)),
    LawEntry("smc", "SMC", ("smc",), _C + "smc_law"),
    LawEntry("pid", "PID", ("pid", "smc"), _C + "pid_law", (GainsEntry("pid", _G + "PIDGains", _G + "PID_TABLE"),)),
)}
"""The controller kinds: the paper's RBFNN-SMC, the same law with the estimator of
:mod:`.robust_rbf`, plain SMC and the PID baseline."""


class _Kinds(Sequence):
    """The kinds of :data:`LAWS`, read when asked (a law registered later is among them)."""

    def __getitem__(self, i):
        return tuple(LAWS)[i]

    def __len__(self):
        return len(LAWS)

    def __contains__(self, kind):
        return kind in LAWS

    def __eq__(self, other):
        return tuple(self) == tuple(other) if isinstance(other, (tuple, list, Sequence)) else NotImplemented

    def __repr__(self):
        return repr(tuple(LAWS))


CONTROLLERS: Sequence[str] = _Kinds()
"""The controller kinds, in registry order (a live view of :data:`LAWS`)."""


def law_entry(kind: str) -> LawEntry:
    """The entry of ``kind``; ValueError naming the kinds for another name."""
    if kind not in LAWS:
        raise ValueError(f"controller must be one of {', '.join(LAWS)}, got {kind!r}")
    return LAWS[kind]


def gains_entries() -> dict[str, GainsEntry]:
    """``{table: GainsEntry}`` of every registered law's tables, in registry order, each once."""
    out: dict[str, GainsEntry] = {}
    for e in LAWS.values():
        for g in e.gains:
            out.setdefault(g.table, g)
    return out


def build_law(kind: str, gains: dict):
    """The control law of ``kind`` from ``gains`` (``{table: gains dataclass}``, at least its tables)."""
    e = law_entry(kind)
    missing = [t for t in e.tables if t not in gains]
    if missing:
        raise ValueError(f"controller {kind!r} reads the gains tables {list(e.tables)}; missing {missing}")
    return resolve(e.build)(*(gains[t] for t in e.tables))


GAINS = gains_entries()
"""The gains tables of the laws registered at import (:func:`gains_entries` reads later ones too)."""
