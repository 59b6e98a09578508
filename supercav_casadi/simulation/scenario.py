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

try:
    import tomllib
except ModuleNotFoundError:  # Python 3.10
    import tomli as tomllib

from ..control.gains import PIDGains, RBFGains, SMCGains, gains_from_table
from ..control.laws import CONTROLLERS
from ..control.robust_rbf import RobustRBFGains
from ..params import data_file
from .disturbances import DISTURBANCES
from .plant_step import INTEGRATORS

__all__ = ["Scenario", "LoopShape", "RUNTIME", "load_scenario", "DISTURBANCES", "default_scenario_path",
           "check_duration"]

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
    controller : "rbfnn" (the paper's network), "rbfnn_robust" (the estimator
        of :mod:`~supercav_casadi.control.robust_rbf`), "smc" or "pid"
    smc, rbf, pid : gains
    rbf_robust : gains of the "rbfnn_robust" estimator (table ``[rbf_robust]``)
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


_SECTIONS = {"smc", "rbf", "rbf_robust", "pid", "simulation", "guidance", "roll"}
_ROLL_KEYS = {"feedback", "k_p", "k_phi"}
_SIM_KEYS = {"dt", "substeps", "integrator", "noise_q_deg_s", "disturbance_units"}
_GUIDE_KEYS = {"lookahead_m", "filter_omega", "filter_zeta", "preview_m"}


def load_scenario(path: str | Path | None = None, **overrides) -> Scenario:
    """Load a scenario file; ValueError names the file and key on bad input."""
    path = Path(path) if path is not None else default_scenario_path()
    from ..inputs import read_input

    raw = read_input(path, "scenario file")
    try:
        data = tomllib.loads(raw.decode("utf-8"))
    except (UnicodeDecodeError, tomllib.TOMLDecodeError, RecursionError) as exc:
        raise ValueError(f"{path}: cannot read scenario ({exc})") from None
    unknown = set(data) - _SECTIONS
    if unknown:
        raise ValueError(f"{path}: unknown section(s) {sorted(unknown)}; allowed {sorted(_SECTIONS)}")
    sim, guide = data.get("simulation", {}), data.get("guidance", {})
    roll = data.get("roll", {})
    for tbl, allowed, name in ((sim, _SIM_KEYS, "simulation"), (guide, _GUIDE_KEYS, "guidance"),
                               (roll, _ROLL_KEYS, "roll")):
        bad = set(tbl) - allowed
        if bad:
            raise ValueError(f"{path}: [{name}] unknown key(s) {sorted(bad)}; allowed {sorted(allowed)}")
    kw = dict(
        smc=gains_from_table(SMCGains, data.get("smc"), f"{path}: smc"),
        rbf=gains_from_table(RBFGains, data.get("rbf"), f"{path}: rbf"),
        pid=gains_from_table(PIDGains, data.get("pid"), f"{path}: pid"),
        rbf_robust=gains_from_table(RobustRBFGains, data.get("rbf_robust"), f"{path}: rbf_robust"),
        source=str(path),
    )
    def num(tbl, key, name, cast=float):
        v = tbl[key]
        if isinstance(v, bool) or not isinstance(v, (int, float)):
            raise ValueError(f"{path}: [{name}] {key} must be a number, got {v!r}")
        if cast is int and float(v) != int(v):
            raise ValueError(f"{path}: [{name}] {key} must be a whole number, got {v!r}")
        return cast(v)

    if "dt" in sim:
        kw["dt"] = num(sim, "dt", "simulation")
    if "substeps" in sim:
        kw["substeps"] = num(sim, "substeps", "simulation", int)
    if "integrator" in sim:
        kw["integrator"] = str(sim["integrator"])
    if "disturbance_units" in sim:
        kw["disturbance_units"] = str(sim["disturbance_units"])
    if "noise_q_deg_s" in sim:
        kw["noise_q"] = math.radians(num(sim, "noise_q_deg_s", "simulation"))
    for key, field_ in (("lookahead_m", "lookahead"), ("filter_omega", "filter_omega"), ("filter_zeta", "filter_zeta"),
                        ("preview_m", "preview")):
        if key in guide:
            kw[field_] = num(guide, key, "guidance")
    if "feedback" in roll:
        if not isinstance(roll["feedback"], bool):
            raise ValueError(f"{path}: [roll] feedback must be true or false, got {roll['feedback']!r}")
        kw["roll_feedback"] = roll["feedback"]
    for key, field_ in (("k_p", "roll_kp"), ("k_phi", "roll_kphi")):
        if key in roll:
            kw[field_] = num(roll, key, "roll")
    kw.update(overrides)
    try:
        return Scenario(**kw)
    except ValueError as exc:
        raise ValueError(f"{path}: {exc}") from None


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
