"""The vehicle model, assembled once into named ``ca.Function`` objects.

>>> from supercav_casadi.model import VehicleModel
>>> model = VehicleModel.from_file()          # models/yang2023.toml
>>> xdot = model.dynamics(x, delta, memory, t, dist, model.p_free_nominal)

Functions (inputs and outputs named; layouts in :mod:`supercav_casadi.layout`):

``dynamics(x, delta, memory, t, dist) -> xdot``
    The 12-state derivative. ``memory`` is the cavity record at t - tau (a
    delay buffer supplies it in simulation; ``steady_memory`` in a trim).
``forces(x, delta, memory, t) -> ...``
    Each effect's force and moment (body frame, about the CG) separately, the
    fin efficiencies, the centre-line offsets at the fins, the transom offset,
    planing immersion and angle, thrust and mass. See :data:`FORCE_OUTPUTS`.
``cavity_record(x, delta) -> memory``
    The record the cavitator lays down now (what the buffer stores).
``steady_memory(x, delta) -> memory``
    The exact record of t - tau for a motion steady over the last tau.
``past_memory(x, delta, lag) -> memory``
    The record laid ``lag`` seconds ago if the motion has been steady since
    (``steady_memory`` is ``lag = tau``); fills the simulator's delay buffer.
``actuators(x, delta) -> tau, roll``
    The generalized forces the six actuators (cavitator and fins) produce,
    ``tau = (F_h, M_h, F_L, M_L)`` = (F_z, M_y, F_y, M_z) of cavitator + fins
    (eq. 58), and their roll moment M_x (eq. 59). Independent of the memory
    and of time.

Free parameters: every function above takes a run-time input ``p_free`` as its
LAST input, e.g. ``dynamics(x, delta, memory, t, dist, p_free)``.
``VehicleModel.build(params, free=("sigma", "m0"))`` makes the named parameters
its entries (layout ``model.free_layout``, :mod:`supercav_casadi.free_params`);
with ``free=()`` (the default) it is a (0,) vector and the graph is the nominal
one. Pass it always (a named call without ``p_free`` would evaluate at p_free = 0);
``model.p_free_nominal`` holds the parameter file's values.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import casadi as ca
import numpy as np

from .layout import DEFLECTIONS, DISTURBANCE, MEMORY, STATE, Layout
from .params import VehicleParams, load_params
from .checks import real_scalar
from .schema import SchemaError, file_label
from .free_params import EMPTY_FREE, check_p_free, nominal_p_free, symbolic_params, free_layout_of
from .physics import cavity as cav
from .physics.cavitator import cavitator_force
from .physics.fins import fin_efficiencies, fin_forces, fin_radius
from .physics.frames import rotation_body_to_earth
from .physics.friction import friction_force
from .physics.memory import cavity_record, fin_offsets, steady_record
from .physics.planing import planing_clearance, planing_force, transom_geometry
from .physics.rigid_body import (RigidBodyInputs, gravity_force, inertia, mass_at, rigid_body_rates,
                                  thrust_holding_speed)

__all__ = ["VehicleModel", "Effects", "FORCE_OUTPUTS", "model_validity"]


@dataclass(frozen=True)
class Effects:
    """Which physical effects the model includes (all on by default).

    Switching an effect off removes its force and moment from ``dynamics``
    and ``forces`` (its diagnostics, such as fin efficiencies, are still
    reported). With ``thrust=False`` the surge speed is free (u_dot from the
    x-force balance) instead of held.

    Attributes
    ----------
    gravity, cavitator, fins, planing, friction, thrust : bool
    """

    gravity: bool = True
    cavitator: bool = True
    fins: bool = True
    planing: bool = True
    friction: bool = True
    thrust: bool = True

    @classmethod
    def none(cls) -> "Effects":
        """No external force at all: a free rigid body."""
        return cls(False, False, False, False, False, False)

FORCE_OUTPUTS = (
    ("F_gravity", "gravity [N], body"),
    ("F_cavitator", "cavitator force [N], body"),
    ("M_cavitator", "cavitator moment [N m], body"),
    ("F_rudder1", "upper rudder force [N]"),
    ("M_rudder1", "upper rudder moment [N m]"),
    ("F_rudder2", "lower rudder force [N]"),
    ("M_rudder2", "lower rudder moment [N m]"),
    ("F_elevator3", "starboard elevator force [N]"),
    ("M_elevator3", "starboard elevator moment [N m]"),
    ("F_elevator4", "port elevator force [N]"),
    ("M_elevator4", "port elevator moment [N m]"),
    ("F_fins", "sum of the four fin forces [N]"),
    ("M_fins", "sum of the four fin moments [N m]"),
    ("F_planing", "planing force [N]"),
    ("M_planing", "planing moment [N m]"),
    ("F_friction", "friction force of the wetted afterbody [N]"),
    ("thrust", "thrust that holds the speed [N]"),
    ("F_total", "all forces including thrust [N]"),
    ("M_total", "all moments [N m]"),
    ("fin_efficiency", "(n_r1, n_r2, n_e3, n_e4) [-]"),
    ("fin_offset", "(Delta_y, Delta_z) body minus cavity axis at the fins [m]"),
    ("h_p", "planing immersion depth [m]"),
    ("alpha_p", "planing immersion angle [rad], 0 inside the cavity (eq. 9)"),
    ("transom_clearance", "R_cp - R_b - |offset| at the transom [m] (> 0: inside)"),
    ("planing_magnitude", "|F_p| [N]"),
    ("mass", "m(t) [kg]"),
)
_FORCE_INDEX = {n: i for i, (n, _) in enumerate(FORCE_OUTPUTS)}


def model_validity(p: VehicleParams) -> None:
    """Refuse parameters for which the model's formulas do not hold.

    Raises
    ------
    ValueError
        If the body is longer than the cavity (the transom would sit past the
        closure, where eq. 3 has no meaning), if the transom or the fin root
        does not fit inside its section, or if the fin tips do not reach the
        cavity wall in straight flight.
    """
    L_c = cav.cavity_length(p)
    where = file_label(p.source or "<params>")
    if p.L_b >= L_c:
        raise SchemaError(where, "cavity", "sigma", f"gives a cavity of length {L_c:.3f} m, not longer than "
                          f"[vehicle] L_b = {p.L_b} m: the vehicle is not supercavitating")
    if planing_clearance(p) <= 0.0:
        raise SchemaError(where, "vehicle", "R_b", f"{p.R_b} m does not fit in the cavity section at the transom "
                          f"(R = {planing_clearance(p) + p.R_b:.4f} m): the transom planes in straight flight")
    R_cf = fin_radius(p)
    if R_cf <= p.R_b:
        raise SchemaError(where, "vehicle", "R_b", f"{p.R_b} m does not fit in the cavity at the fins ({R_cf:.4f} m)")


@dataclass
class VehicleModel:
    """The symbolic vehicle model and its named functions.

    Attributes
    ----------
    params : VehicleParams
        The nominal (numeric) parameters.
    dynamics, forces, cavity_record, steady_memory, actuators, past_memory : ca.Function
    free_layout : Layout
        Layout of the free parameters (empty for the nominal model). Every
        function above takes ``p_free`` as its last input: a (0,) vector for
        the nominal model (:meth:`p_free_value` gives the one to pass).
    p_free_nominal : np.ndarray
        p_free at the parameter file's values.
    """

    params: VehicleParams
    effects: Effects
    dynamics: ca.Function
    forces: ca.Function
    cavity_record: ca.Function
    steady_memory: ca.Function
    actuators: ca.Function
    past_memory: ca.Function
    free_layout: Layout = EMPTY_FREE
    p_free_nominal: np.ndarray = field(default_factory=lambda: np.zeros(0), compare=False)

    @classmethod
    def from_file(
        cls, path: str | Path | None = None, effects: Effects | None = None, free=()
    ) -> "VehicleModel":
        """Load a parameter file (default ``models/yang2023.toml``) and build."""
        return cls.build(load_params(path), effects, free)

    @classmethod
    def build(cls, p: VehicleParams, effects: Effects | None = None, free=()) -> "VehicleModel":
        """Build the symbolic model once from parameters.

        Parameters
        ----------
        p : VehicleParams
        effects : Effects, optional
        free : sequence of str
            Names of :data:`~supercav_casadi.free_params.FREE_PARAMETERS` to make
            run-time inputs (``p_free``, in this order). Empty: the nominal model.
        """
        effects = effects or Effects()
        model_validity(p)
        layout = free_layout_of(free)
        p_free = layout.sym()
        # symbols in place of the free fields; the fixed ones stay floats (same graph as before)
        ps = symbolic_params(p, layout, ca.vertsplit(p_free))
        x = STATE.sym()
        delta = DEFLECTIONS.sym()
        memory = MEMORY.sym()
        t = ca.SX.sym("t")
        dist = DISTURBANCE.sym()

        def fn(name, ins, outs, in_names, out_names):
            return ca.Function(name, [*ins, p_free], outs, [*in_names, "p_free"], out_names)

        outs = _assemble(x, delta, memory, t, ps, effects)
        xdot = _state_derivative(x, outs, dist, ps)

        dynamics = fn("dynamics", [x, delta, memory, t, dist], [xdot], ["x", "delta", "memory", "t", "dist"], ["xdot"])
        names = [n for n, _ in FORCE_OUTPUTS]
        forces = fn("forces", [x, delta, memory, t], [outs[n] for n in names], ["x", "delta", "memory", "t"], names)
        S, D, R, pos, v_b, om = _parts(x, delta)
        rec = cavity_record(pos, R, v_b, om, D["delta_psi"], D["delta_theta"], ps)
        cavity_record_f = fn("cavity_record", [x, delta], [rec], ["x", "delta"], ["memory"])
        steady = steady_record(pos, R, v_b, om, D["delta_psi"], D["delta_theta"], ps)
        steady_f = fn("steady_memory", [x, delta], [steady], ["x", "delta"], ["memory"])
        lag = ca.SX.sym("lag")
        past = steady_record(pos, R, v_b, om, D["delta_psi"], D["delta_theta"], ps, delay=lag)
        past_f = fn("past_memory", [x, delta, lag], [past], ["x", "delta", "lag"], ["memory"])
        F_act = outs["F_cavitator"] + outs["F_fins"]
        M_act = outs["M_cavitator"] + outs["M_fins"]
        tau = ca.vertcat(F_act[2], M_act[1], F_act[1], M_act[2])
        actuators = fn("actuators", [x, delta], [tau, M_act[0]], ["x", "delta"], ["tau", "roll"])
        return cls(p, effects, dynamics, forces, cavity_record_f, steady_f, actuators, past_f,
                   layout, nominal_p_free(p, layout))

    @property
    def free(self) -> tuple[str, ...]:
        """Names of the free parameters (entries of p_free)."""
        return self.free_layout.names

    def p_free_value(self, p_free=None) -> np.ndarray:
        """p_free to pass as the model functions' last input ((0,) for the nominal model).

        ``None``: nominal; a vector in :attr:`free_layout` order; or a mapping
        ``{name: value}`` of entries changed from nominal. Checked
        (:func:`~supercav_casadi.free_params.check_p_free`).
        """
        if p_free is None:
            return self.p_free_nominal
        if not self.free_layout.size and (isinstance(p_free, dict) or np.size(p_free)):
            # a clearer word than check_p_free's size mismatch for the common mistake
            raise ValueError("this model has no free parameters; build it with free=(...) to pass p_free")
        return check_p_free(self.free_layout, p_free, nominal=self.p_free_nominal)

    def p_free_of(self, **values) -> np.ndarray:
        """p_free with some entries changed from nominal, by name."""
        th = self.p_free_nominal.copy()
        for k, v in values.items():
            th[self.free_layout.index(k)] = real_scalar(f"p_free[{k}]", v, finite=False)  # checked as p_free is
        return th

    def transom_clearance_straight_sway(self, w: float, p_free=None) -> float:
        """Transom clearance [m] in steady straight flight with sway velocity w [m/s].

        Zero deflections, steady cavity memory (:attr:`steady_memory`); free
        parameters at ``p_free`` (default nominal).
        """
        x = STATE.pack(u=self.params.V, w=w)
        d = DEFLECTIONS.pack()
        th = self.p_free_value(p_free)
        f = self.forces(x, d, self.steady_memory(x, d, th), 0.0, th)
        return float(f[_FORCE_INDEX["transom_clearance"]])

    def planing_onset_sway(self, tol: float = 1e-9, p_free=None) -> float:
        """Sway velocity [m/s] at which planing starts in steady straight flight.

        Bisection on :meth:`transom_clearance_straight_sway` (monotone in w
        for w >= 0). The paper cites 1.64 m/s (Section 3.1, ref. [43]).
        """
        lo, hi = 0.0, 0.5 * self.params.V
        if self.transom_clearance_straight_sway(hi, p_free) > 0.0:
            raise ValueError("no planing onset below V/2: the cavity is wider than the model can represent")
        # stop on the absolute tolerance, a relative one (the float spacing near a
        # large onset is above tol) or the iteration bound, whichever comes first
        for _ in range(200):
            if not hi - lo > max(tol, 4.0 * 2.0**-52 * hi):
                break
            mid = 0.5 * (lo + hi)
            if self.transom_clearance_straight_sway(mid, p_free) > 0.0:
                lo = mid
            else:
                hi = mid
        return 0.5 * (lo + hi)

    # --- derived numbers -------------------------------------------------
    def derived(self) -> dict:
        """Derived quantities of the parameter file (SI), as plain floats."""
        p = self.params
        J_xx, J_yy, J_zz = inertia(p)
        x0 = STATE.pack(u=p.V)
        d0 = DEFLECTIONS.pack()
        th = self.p_free_nominal
        mem0 = self.steady_memory(x0, d0, th)
        f = dict(zip(self.forces.name_out(), self.forces(x0, d0, mem0, 0.0, th)))
        return {
            "mass_kg": p.m0,
            "mass_rate_kg_s": p.mdot,
            "Jxx_kgm2": J_xx,
            "Jyy_kgm2": J_yy,
            "Jzz_kgm2": J_zz,
            "speed_m_s": p.V,
            "delay_s": p.tau,
            "drag_coefficient_Cx": cav.drag_coefficient(p),
            "cavity_k": cav.correction_k(p),
            "cavity_max_radius_m": cav.cavity_max_radius(p),
            "cavity_length_m": cav.cavity_length(p),
            "cavity_radius_at_fins_m": fin_radius(p),
            "cavity_radius_at_transom_m": planing_clearance(p) + p.R_b,
            "transom_clearance_straight_m": planing_clearance(p),
            "fin_efficiency_straight": {
                k: float(v) for k, v in zip(("r1", "r2", "e3", "e4"), ca.vertsplit(f["fin_efficiency"]))
            },
            "cavitator_drag_N": float(-f["F_cavitator"][0]),
            "thrust_straight_N": float(f["thrust"]),
            "x_cavitator_m": p.x_c,
            "x_fins_m": p.x_f,
            "x_transom_m": p.x_p,
            "deflection_limits_deg": {
                k: float(v) * 180.0 / 3.141592653589793 for k, v in zip(DEFLECTIONS.names, p.deflection_limits)
            },
        }


def _parts(x, delta):
    """Named entries, rotation, position, body velocity and rates of a state."""
    S = STATE.unpack(x)
    D = DEFLECTIONS.unpack(delta)
    R = rotation_body_to_earth(S["phi"], S["psi"], S["theta"])
    return S, D, R, x[STATE.slice("x_E", "z_E")], x[STATE.slice("u", "w")], x[STATE.slice("p", "r")]


def _assemble(x, delta, memory, t, p: VehicleParams, fx: Effects) -> dict:
    """All forces and diagnostics as CasADi expressions."""
    S, D, R, pos, v_b, om = _parts(x, delta)
    m = mass_at(t, p)

    F_g = gravity_force(R, m, p)
    F_c, M_c = cavitator_force(v_b, om, D["delta_psi"], D["delta_theta"], p)
    d_y, d_z = fin_offsets(v_b, om, D["delta_psi"], D["delta_theta"], p)
    eff = fin_efficiencies(d_y, d_z, p)
    fins = fin_forces(v_b, om, (D["delta_r1"], D["delta_r2"], D["delta_e3"], D["delta_e4"]), eff, p)
    F_fins = fins[0][0] + fins[1][0] + fins[2][0] + fins[3][0]
    M_fins = fins[0][1] + fins[1][1] + fins[2][1] + fins[3][1]

    geom = transom_geometry(pos, R, memory, p)
    V_t = ca.norm_2(v_b + ca.cross(om, ca.DM([p.x_p, 0.0, 0.0])))
    F_p, M_p, F_p_mag = planing_force(R, V_t, geom, p)
    F_f, _ = friction_force(geom["h_p"], geom["alpha_p"], V_t, p)

    F_ext = ca.DM.zeros(3)
    M_tot = ca.DM.zeros(3)
    if fx.gravity:
        F_ext = F_ext + F_g
    if fx.cavitator:
        F_ext, M_tot = F_ext + F_c, M_tot + M_c
    if fx.fins:
        F_ext, M_tot = F_ext + F_fins, M_tot + M_fins
    if fx.planing:
        F_ext, M_tot = F_ext + F_p, M_tot + M_p
    if fx.friction:
        F_ext = F_ext + F_f
    T = thrust_holding_speed(F_ext, v_b, om, m, p) if fx.thrust else ca.SX(0.0)
    F_tot = F_ext + ca.vertcat(T, 0.0, 0.0)
    return {
        "F_gravity": F_g,
        "F_cavitator": F_c,
        "M_cavitator": M_c,
        "F_rudder1": fins[0][0],
        "M_rudder1": fins[0][1],
        "F_rudder2": fins[1][0],
        "M_rudder2": fins[1][1],
        "F_elevator3": fins[2][0],
        "M_elevator3": fins[2][1],
        "F_elevator4": fins[3][0],
        "M_elevator4": fins[3][1],
        "F_fins": F_fins,
        "M_fins": M_fins,
        "F_planing": F_p,
        "M_planing": M_p,
        "F_friction": F_f,
        "thrust": T,
        "F_total": F_tot,
        "M_total": M_tot,
        "fin_efficiency": ca.vertcat(*eff),
        "fin_offset": ca.vertcat(d_y, d_z),
        "h_p": geom["h_p"],
        # eq. (9): zero inside the cavity (the internal angle stays smooth; forces vanish there anyway)
        "alpha_p": ca.if_else(geom["h_p"] > 0, geom["alpha_p"], 0.0),
        "transom_clearance": geom["clearance"],
        "planing_magnitude": F_p_mag,
        "mass": m,
        # internal, not exported
        "_R": R,
        "_v_b": v_b,
        "_om": om,
    }


def _state_derivative(x, outs, dist, p: VehicleParams):
    S = STATE.unpack(x)
    Dd = DISTURBANCE.unpack(dist)
    accel = ca.vertcat(0.0, Dd["D_v"], Dd["D_w"])
    ang = ca.vertcat(Dd["D_p"], Dd["D_q"], Dd["D_r"])
    pos_dot, eul_dot, v_dot, om_dot = rigid_body_rates(RigidBodyInputs(
        outs["_R"], S["phi"], S["theta"], outs["_v_b"], outs["_om"], outs["F_total"], outs["M_total"],
        outs["mass"], accel=accel, ang_accel=ang), p)
    # state order: x_E y_E z_E phi psi theta u v w p q r
    return ca.vertcat(pos_dot, eul_dot, v_dot, om_dot)
