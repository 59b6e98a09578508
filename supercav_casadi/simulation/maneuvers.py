"""The maneuver catalogue: every maneuver a study, the code generator or the CLI flies, named once.

A maneuver is the physics of a run that a base :class:`~.scenario.Scenario` leaves open: its kind
(a path, a steady circle, Section 4.2's disturbed circle), the commanded yaw rate, the duration,
the disturbance, the yaw-rate measurement noise and the controller. The entries live in
``models/maneuvers.toml`` (one table a maneuver, read through :mod:`supercav_casadi.schema`, keys in
docs/parameter_files.md); :func:`load_maneuvers` reads it (or a copy) and
:meth:`Maneuver.scenario` turns an entry into the scenario of a run.

A consumer names the entries it uses (``supercav robustness --maneuver``: any entry;
the roll-hold study: ``circle_20`` and ``disturbed_circle``; the generated allocator's recorded
closed-loop cases, :data:`supercav_casadi.codegen.allocator.CL_SCENARIOS`: the same two), so adding
a maneuver is a table in the TOML and, for a consumer with a fixed list, its name there.

Kinds (the yaw rate is the scenario's commanded ``yaw_rate``, same sign; SI inside):

``path``
    Section 4.3: LOS guidance along ``path_file`` (default duration: the path's length / V).
``circle``
    A steady turn at ``yaw_rate`` (absent: the maximum steady yaw rate less 1 deg/s,
    :func:`~supercav_casadi.allocation.trim.default_disturbed_yaw_rate`) under ``disturbance``
    (absent: the base scenario's).
``disturbed-circle``
    Section 4.2: a circle under the base scenario's disturbance, or ``disturbance`` when the base
    has none (the maneuver is about a disturbance).

Absent ``noise_q_deg_s`` and ``controller`` keep the base scenario's.

This module reads only TOML (no CasADi) at import and load: the CLI's parser lists
the entries' names (:func:`maneuver_names`) without building a model.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

from ..params import MODELS_DIR
from ..schema import Key, SchemaError, Table, check_table, file_label, read_toml

__all__ = ["KINDS", "MANEUVER_TABLE", "Maneuver", "Catalogue", "load_maneuvers", "maneuver_names",
           "default_maneuvers_path"]

KINDS = ("path", "circle", "disturbed-circle")
_DEG = math.pi / 180.0  # as the scenario file's degrees (math.radians gives the same double)

MANEUVER_TABLE = Table("<name>", (
    Key("kind", "choice", "path: LOS along path_file (Section 4.3); circle: a steady turn; disturbed-circle: "
        "a turn under the base scenario's disturbance, this one's when the base has none (Section 4.2)",
        choices=KINDS),
    Key("description", "string", "what the maneuver is and who flies it", nonempty=True),
    Key("yaw_rate_deg_s", "number", "commanded yaw rate of a circle, the scenario's yaw_rate (absent: the "
        "maximum steady yaw rate less 1 deg/s); not for a path", unit="deg/s", si=_DEG, default=None, range=(-573.0, 573.0)),
    Key("duration", "number", "simulated time (absent: a path's length / V; a circle must give it)",
        unit="s", gt=0.0, default=None, range=(0.0, 1e9)),
    Key("disturbance", "string", "disturbance name, as a scenario's (absent: the base scenario's; a "
        "disturbed-circle's only when the base has none)",
        default=None, nonempty=True),
    Key("noise_q_deg_s", "number", "std of white noise on the yaw-rate measurement (absent: the base "
        "scenario's)", unit="deg/s", si=_DEG, ge=0.0, default=None, range=(0.0, 100.0)),
    Key("controller", "string", "controller kind, as a scenario's (absent: the base scenario's)",
        default=None, nonempty=True),
    Key("path_file", "string", "a path's file, relative to the package's models/ folder or absolute; "
        "only for a path", default=None, nonempty=True),
), "one table a maneuver, named as the studies, the code generator and `--maneuver` call it")


@dataclass(frozen=True)
class Maneuver:
    """One catalogue entry (SI units; None: the base scenario's, see :data:`MANEUVER_TABLE`).

    Attributes
    ----------
    name : str, the table's name: the key its consumers call it by and write in their outputs
    kind : str, one of :data:`KINDS`
    description : str, what it is and who flies it
    yaw_rate : float or None, commanded yaw rate [rad/s] of a circle (None: the maximum steady less 1 deg/s)
    duration : float or None, simulated time [s] (None: a path's length / V)
    disturbance : str or None, the disturbance (:data:`~.disturbances.DISTURBANCES`)
    noise_q : float or None, std of the yaw-rate measurement noise [rad/s]
    controller : str or None, the controller kind (:data:`~supercav_casadi.control.laws.CONTROLLERS`)
    path_file : str or None, the path file of a ``path`` (absolute)
    file : str, the catalogue file it came from (for messages)
    """

    name: str
    kind: str
    description: str
    yaw_rate: float | None = None
    duration: float | None = None
    disturbance: str | None = None
    noise_q: float | None = None
    controller: str | None = None
    path_file: str | None = None
    file: str = "models/maneuvers.toml"

    def scenario(self, model, base, yaw_rate: float | None = None, duration: float | None = None,
                 controller: str | None = None):
        """The scenario of a run of this maneuver from ``base`` (a :class:`~.scenario.Scenario`).

        ``yaw_rate`` [rad/s], ``duration`` [s], ``controller``: the caller's overrides of the
        entry's (None: the entry's, then the base's). ``model``: the vehicle whose maximum steady
        yaw rate a circle without a yaw rate flies and whose speed V sets a path's duration.
        """
        # deferred: this module is read by `supercav --help`; the disturbances, laws, trim and path import CasADi
        from .disturbances import DISTURBANCES
        from ..control.laws import CONTROLLERS

        for key, value, allowed in (("disturbance", self.disturbance, DISTURBANCES),
                                    ("controller", self.controller, CONTROLLERS)):
            if value is not None and value not in allowed:
                raise SchemaError(self.file, self.name, key, f"must be one of {list(allowed)}, got {value!r}")
        kw = {"controller": controller or self.controller or base.controller}
        if self.noise_q is not None:
            kw["noise_q"] = self.noise_q
        if self.kind == "path":
            return self._path(model, base, duration, kw)
        if yaw_rate is None:
            yaw_rate = self.yaw_rate
        if yaw_rate is None:
            # deferred: this module is read by `supercav --help`; the disturbances, laws, trim and path import CasADi
            from ..allocation.trim import default_disturbed_yaw_rate

            yaw_rate = default_disturbed_yaw_rate(model)
        dist = self.disturbance or base.disturbance
        if self.kind == "disturbed-circle" and base.disturbance != "none":
            dist = base.disturbance  # Section 4.2 is about a disturbance: the base's own is kept
        return base.with_(yaw_rate=yaw_rate, duration=duration or self.duration, disturbance=dist, **kw)

    def _path(self, model, base, duration, kw):
        # deferred: this module is read by `supercav --help`; the disturbances, laws, trim and path import CasADi
        from ..guidance.path import load_path

        path_file = self.path_file or base.path_file
        if duration is None:
            duration = self.duration or load_path(path_file).length / model.params.V
        return base.with_(guidance="los", path_file=path_file, duration=duration,
                          disturbance=self.disturbance or base.disturbance, **kw)


@dataclass(frozen=True)
class Catalogue:
    """The maneuvers of one catalogue file, by name (file order)."""

    entries: tuple[Maneuver, ...]
    file: str

    @property
    def names(self) -> tuple[str, ...]:
        return tuple(m.name for m in self.entries)

    def __getitem__(self, name: str) -> Maneuver:
        for m in self.entries:
            if m.name == name:
                return m
        raise ValueError(f"maneuver must be one of {list(self.names)} ({self.file}), got {name!r}")

    def __contains__(self, name) -> bool:
        return name in self.names


def default_maneuvers_path() -> Path:
    """The package's catalogue, ``models/maneuvers.toml``."""
    return MODELS_DIR / "maneuvers.toml"


def load_maneuvers(path=None) -> Catalogue:
    """Read a maneuver catalogue (default :func:`default_maneuvers_path`, read once and cached).

    Every table is an entry checked against :data:`MANEUVER_TABLE`; an unknown key, a missing
    ``kind`` or ``description``, a yaw rate on a path, a path file on a circle or a circle
    without a duration is refused in one line naming the file, the table and the key.
    """
    return _load(str(Path(path) if path is not None else default_maneuvers_path()))


@lru_cache(maxsize=8)
def _load(path: str) -> Catalogue:
    data, _ = read_toml(path, "maneuver catalogue")
    file = file_label(path)
    entries = []
    for name, table in data.items():
        if not isinstance(table, dict):
            raise SchemaError(file, "", name, "must be a table [name] of a maneuver's keys")
        v = check_table(MANEUVER_TABLE, table, file, label=name)
        if v["kind"] == "path" and v["yaw_rate_deg_s"] is not None:
            raise SchemaError(file, name, "yaw_rate_deg_s", "a path's yaw rate comes from its guidance; remove it")
        if v["kind"] != "path" and v["path_file"] is not None:
            raise SchemaError(file, name, "path_file", f"only a path has one, this is a {v['kind']}")
        if v["kind"] != "path" and v["duration"] is None:
            raise SchemaError(file, name, "duration", "a circle must give its duration")
        pf = v["path_file"]
        if pf is not None and not Path(pf).is_absolute():
            pf = str(MODELS_DIR.joinpath(*Path(pf).parts))
        entries.append(Maneuver(name, v["kind"], v["description"], v["yaw_rate_deg_s"], v["duration"],
                                v["disturbance"], v["noise_q_deg_s"], v["controller"], pf, file))
    if not entries:
        raise SchemaError(file, "", "", "a catalogue needs at least one maneuver table")
    return Catalogue(tuple(entries), file)


def maneuver_names(path=None) -> tuple[str, ...]:
    """The names of a catalogue's maneuvers, in file order (the CLI's ``--maneuver`` choices)."""
    return load_maneuvers(path).names
