"""A simulation scenario: controller, gains, guidance, disturbance, noise.

Gains and settings come from a scenario file (``models/scenarios/paper.toml``
by default); the study commands fill in the maneuver.

A scenario splits into what shapes the compiled closed loop and what is given
to it at run time (:data:`RUNTIME`): ``scenario.loop_shape()`` is a
:class:`LoopShape` of every other field, so "does this compiled loop fit this
scenario" is the one comparison ``a.loop_shape() == b.loop_shape()``. A field
added to :class:`Scenario` shapes the loop unless it is listed in
:data:`RUNTIME`, so the comparison can only err on the safe side.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass, field, fields, make_dataclass, replace
from pathlib import Path

from ..control.gains import PIDGains, RBFGains, SMCGains
from ..control.registry import CONTROLLERS, gains_entries, resolve
from ..control.robust_rbf import RobustRBFGains
from ..params import data_file
from ..schema import Key, Schema, Table, check, file_label, read_toml
from .disturbances import DISTURBANCES
from .plant_step import INTEGRATORS

__all__ = ["Scenario", "LoopShape", "RUNTIME", "SCHEMA", "scenario_schema", "load_scenario", "DISTURBANCES",
           "default_scenario_path", "check_duration"]

RUNTIME = frozenset({"duration", "yaw_rate", "noise_q", "seed", "source"})
"""Scenario fields a compiled closed loop takes at run time: ``duration`` (the
number of steps), ``yaw_rate`` (a state of the yaw-rate guidance), ``noise_q``
and ``seed`` (the noise samples are an input), ``source`` (provenance only).
Every other field shapes the compiled loop (:class:`LoopShape`)."""


def default_scenario_path() -> Path:
    return data_file("scenarios", "paper.toml")


@dataclass(frozen=True)
class Scenario:
    """Everything a closed-loop run needs besides the vehicle.

    Attributes
    ----------
    controller : a kind of :data:`~supercav_casadi.control.registry.LAWS`: "rbfnn" (the paper's
        network), "rbfnn_robust" (the estimator of :mod:`~supercav_casadi.control.robust_rbf`),
        "smc" or "pid"
    smc, rbf, pid : gains
    rbf_robust : gains of the "rbfnn_robust" estimator (table ``[rbf_robust]``)
    law_gains : ``((table, gains), ...)``: the gains tables of registered laws that have no field
        of their own (a law added by its module and registry entry); empty, it is left out of
        manifests and run configs, which therefore read as before such a law existed
    dt : control step [s]
    substeps : RK4 steps per control step (integrator "rk")
    integrator : the plant's integrator over a control step
        (:mod:`~supercav_casadi.simulation.plant_step`): "rk" (fixed-step RK4,
        compiled; default) or "cvodes"/"idas" (variable-step reference, tight
        tolerances, not compiled)
    duration : simulated time [s]
    guidance : "yaw_rate" (psi_d = Omega t, Sections 4.1-4.2) or "los" (path)
    yaw_rate : commanded yaw rate [rad/s] (guidance "yaw_rate")
    path_file : path TOML (guidance "los"); None for the circle of the yaw rate
    lookahead : LOS lookahead [m]
    filter_omega, filter_zeta : heading reference filter
    preview : curvature preview distance L [m] of the LOS guidance: the path's
        curvature averaged over [S - L, S + L] about the projection's arc length S
        (:mod:`supercav_casadi.guidance.preview`); 0: none (the curvature steps at each join)
    disturbance : "none", "paper" (D_q = D_w = 6 sin 0.3t, Section 4.2) or
        "dq1" (D_q = 3 + 5 sin 0.2t + 10 cos 0.2t, Section 4.3)
    disturbance_units : "force" (default: the printed numbers read as N and N m,
        divided by m and J_yy) or "acceleration" (eqs. 42-43 literally: m/s^2,
        rad/s^2). See docs/control.md for why the default is "force".
    noise_q : std of white noise on the yaw-rate measurement [rad/s]
    seed : random seed of the noise
    roll_feedback : pass a roll-damping moment ``-J_xx (roll_kp p + roll_kphi phi)``
        to the allocation's roll equality instead of 0 (our addition; False is
        the paper's eq. 59 as printed)
    roll_kp, roll_kphi : its gains [1/s], [1/s^2] (critically damped at 200 rad/s)
    """

    controller: str = "rbfnn"
    smc: SMCGains = field(default_factory=SMCGains)
    rbf: RBFGains = field(default_factory=RBFGains)
    pid: PIDGains = field(default_factory=PIDGains)
    rbf_robust: RobustRBFGains = field(default_factory=RobustRBFGains)
    law_gains: tuple = field(default=(), metadata={"omit_empty": True})
    dt: float = 0.001
    substeps: int = 1
    integrator: str = "rk"
    duration: float = 10.0
    guidance: str = "yaw_rate"
    yaw_rate: float = math.radians(20.0)
    path_file: str | None = None
    lookahead: float = 60.0
    filter_omega: float = 3.0
    filter_zeta: float = 1.0
    preview: float = 10.0
    disturbance: str = "none"
    disturbance_units: str = "force"
    noise_q: float = 0.0
    seed: int = 0
    roll_feedback: bool = True
    roll_kp: float = 400.0
    roll_kphi: float = 40000.0
    source: str = ""

    def __post_init__(self):
        if self.controller not in CONTROLLERS:
            raise ValueError(f"controller must be one of {', '.join(CONTROLLERS)}, got {self.controller!r}")
        if self.guidance not in ("yaw_rate", "los"):
            raise ValueError(f"guidance must be yaw_rate or los, got {self.guidance!r}")
        if self.disturbance_units not in ("acceleration", "force"):
            raise ValueError(f"disturbance_units must be acceleration or force, got {self.disturbance_units!r}")
        if self.disturbance not in DISTURBANCES:
            raise ValueError(f"disturbance must be one of {DISTURBANCES}, got {self.disturbance!r}")
        for k in ("dt", "duration", "lookahead", "filter_omega", "filter_zeta", "roll_kp", "roll_kphi"):
            v = getattr(self, k)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise ValueError(f"scenario {k} must be a positive number, got {v!r}")
        pv = self.preview
        if isinstance(pv, bool) or not (isinstance(pv, (int, float)) and math.isfinite(pv) and pv >= 0):
            raise ValueError(f"scenario preview must be a number >= 0 [m], got {self.preview!r}")
        if not (isinstance(self.substeps, int) and self.substeps >= 1):
            raise ValueError(f"scenario substeps must be an integer >= 1, got {self.substeps!r}")
        if self.integrator not in INTEGRATORS:
            raise ValueError(f"scenario integrator must be one of {', '.join(INTEGRATORS)}, got {self.integrator!r}")
        if not (math.isfinite(self.noise_q) and self.noise_q >= 0):
            raise ValueError(f"scenario noise_q must be >= 0, got {self.noise_q!r}")
        if not (math.isfinite(self.yaw_rate) and abs(self.yaw_rate) <= 10.0):
            raise ValueError(f"scenario yaw_rate must be finite and at most 10 rad/s (573 deg/s), got {self.yaw_rate!r}")
        if not self.duration / self.dt <= 1e15:  # a step count that fits an integer (and no run lasts longer)
            raise ValueError(f"scenario duration {self.duration:g} s is {self.duration / self.dt:.3g} control steps "
                             f"of dt = {self.dt:g} s, more than 1e15")
        if round(self.duration / self.dt) < 1:
            raise ValueError(f"scenario duration {self.duration} s is shorter than one control step dt = {self.dt} s")

    def gains_of(self, table: str):
        """The gains of the scenario table ``table`` (a field, or an entry of :attr:`law_gains`, or the
        defaults of its registered gains dataclass)."""
        if table in _GAINS_FIELDS:
            return getattr(self, table)
        found = dict(self.law_gains).get(table)
        if found is not None:
            return found
        entry = gains_entries().get(table)
        if entry is None:
            raise ValueError(f"no gains table [{table}]; registered: {', '.join(gains_entries())}")
        return resolve(entry.gains)()

    def gains(self) -> dict:
        """``{table: gains}`` of every registered gains table (what a law is built from)."""
        return {t: self.gains_of(t) for t in gains_entries()}

    def with_(self, **kw) -> "Scenario":
        return replace(self, **kw)

    @property
    def n_steps(self) -> int:
        return int(round(self.duration / self.dt))

    def loop_shape(self) -> "LoopShape":
        """The fields that shape the compiled closed loop (all but :data:`RUNTIME`)."""
        return LoopShape(**{f.name: getattr(self, f.name) for f in fields(LoopShape)})


def _differences(self, other) -> list[str]:
    """Names of the fields in which two loop shapes differ."""
    return [f.name for f in fields(self) if getattr(self, f.name) != getattr(other, f.name)]


LoopShape = make_dataclass(
    "LoopShape", [(f.name, f.type) for f in fields(Scenario) if f.name not in RUNTIME], frozen=True,
    namespace={"differences": _differences, "__module__": __name__,
               "__doc__": "The fields of a Scenario that shape its compiled closed loop (derived: every field "
                          "not in RUNTIME); equal shapes mean one compiled loop serves both scenarios."})


_D = {f.name: f.default for f in fields(Scenario) if not callable(f.default_factory)}
_DEG = math.pi / 180.0
_GAINS_FIELDS = frozenset(f.name for f in fields(Scenario) if callable(f.default_factory))  # tables with a field

_SETTINGS = (
    Table("simulation", (
        Key("dt", "number", "control step", unit="s", default=_D["dt"], gt=0.0),
        Key("substeps", "integer", "RK4 steps per control step", unit="1", default=_D["substeps"], ge=1),
        Key("integrator", "choice", "plant integrator (rk: fixed-step RK4, the compiled fast path; "
            "cvodes/idas: variable-step reference)", default=_D["integrator"], choices=tuple(INTEGRATORS)),
        Key("noise_q_deg_s", "number", "std of white noise on the yaw-rate measurement", unit="deg/s", si=_DEG,
            default=_D["noise_q"], ge=0.0, field="noise_q"),
        Key("disturbance_units", "choice", "how the printed disturbances are read (docs/control.md)",
            default=_D["disturbance_units"], choices=("force", "acceleration")),
    ), "the time step and the sensor"),
    Table("guidance", (
        Key("lookahead_m", "number", "LOS lookahead distance", unit="m", default=_D["lookahead"], gt=0.0,
            field="lookahead"),
        Key("filter_omega", "number", "heading reference filter natural frequency", unit="rad/s",
            default=_D["filter_omega"], gt=0.0),
        Key("filter_zeta", "number", "heading reference filter damping", unit="1", default=_D["filter_zeta"],
            gt=0.0),
        Key("preview_m", "number", "curvature preview distance (0: none)", unit="m", default=_D["preview"],
            ge=0.0, field="preview"),
    ), "the LOS guidance"),
    Table("roll", (
        Key("feedback", "bool", "roll-damping moment to the allocation's roll equality (false: eq. 59 as printed)",
            default=_D["roll_feedback"], field="roll_feedback"),
        Key("k_p", "number", "roll-rate gain", unit="1/s", default=_D["roll_kp"], gt=0.0, field="roll_kp"),
        Key("k_phi", "number", "roll-angle gain", unit="1/s^2", default=_D["roll_kphi"], gt=0.0, field="roll_kphi"),
    ), "the roll feedback (our addition)"),
)


def scenario_schema() -> Schema:
    """The scenario file's tables: the gains tables of the registered laws
    (:func:`~supercav_casadi.control.registry.gains_entries`), then the settings."""
    return Schema("scenario file", (*(resolve(g.schema) for g in gains_entries().values()), *_SETTINGS))


SCHEMA = scenario_schema()
"""The scenario file: its tables and keys (:mod:`~supercav_casadi.schema`); absent keys take the
:class:`Scenario` defaults (the laws registered at import; :func:`scenario_schema` reads later ones)."""


def load_scenario(path: str | Path | None = None, **overrides) -> Scenario:
    """Load a scenario file (:data:`SCHEMA`), then apply ``overrides`` (:class:`Scenario` fields).

    Raises
    ------
    ValueError
        In one line naming the file, the table and the key for a bad file
        (:class:`~supercav_casadi.schema.SchemaError`); naming the field for a bad override.
    """
    path = Path(path) if path is not None else default_scenario_path()
    data, _ = read_toml(path, "scenario file")
    file = file_label(path)
    tables = check(scenario_schema(), data, file)
    gains = {t: resolve(g.gains)(**tables[t]) for t, g in gains_entries().items()}
    kw = {t: v for t, v in gains.items() if t in _GAINS_FIELDS}
    extra = tuple((t, v) for t, v in gains.items() if t not in _GAINS_FIELDS)
    if extra:
        kw["law_gains"] = extra
    for name in ("simulation", "guidance", "roll"):
        kw.update(tables[name])
    kw["source"] = str(path)
    kw.update(overrides)
    try:
        return Scenario(**kw)
    except ValueError as exc:
        raise ValueError(f"{file}: {exc}") from None


# Memory a run keeps per control step [bytes]: the kept closed-loop rows, the
# log, and the copies made while assembling the result (measured: ~1.6 kB).
_BYTES_PER_STEP = 4096


def _memory_bytes() -> int:
    try:
        return os.sysconf("SC_PHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")
    except (ValueError, OSError, AttributeError):
        return 8 << 30


def check_duration(scenario: Scenario, params, what: str = "duration") -> None:
    """Refuse, before a run, a duration that outlasts the fuel or whose time series cannot fit in memory.

    ``params`` is the vehicle's :class:`~supercav_casadi.params.VehicleParams`
    (the mass m0 + mdot t reaches zero at t = m0/|mdot|).
    """
    if params.mdot < 0.0:
        t_empty = params.m0 / -params.mdot
        if scenario.duration >= t_empty:
            raise ValueError(f"{what} {scenario.duration:g} s outlasts the fuel: the mass m0 + mdot t = "
                             f"{params.m0:g} kg - {-params.mdot:g} kg/s t reaches zero at t = m0/|mdot| = "
                             f"{t_empty:.1f} s")
    need = scenario.n_steps * _BYTES_PER_STEP
    have = _memory_bytes()
    if need > have // 2:
        raise ValueError(f"{what} {scenario.duration:g} s at dt = {scenario.dt:g} s is {scenario.n_steps:.3g} steps, "
                         f"whose time series (~{need / 2**30:.3g} GiB) cannot fit in memory "
                         f"({have / 2**30:.3g} GiB)")
