"""The loop's flight computer: guidance, control law and allocation, as ``pre`` and the allocator.

From the measured state (:mod:`.sensor`) the guidance law
(:mod:`supercav_casadi.guidance.laws`) gives psi_d and its two rates and its
state's update; the control law (:mod:`supercav_casadi.control.laws`) gives
tau_d = (F_h [N], M_h [N m], F_L [N], M_L [N m]) and its adaptive state's rate
(explicit Euler at the control rate); the allocation's parameter vector P
(:meth:`AllocationProblem.split`) collects the state the allocation is solved
at, tau_d, the last deflections, the roll target and, with free parameters,
p_free. ``pre`` is that SX function; the allocator back-end
(:mod:`supercav_casadi.allocation.backends`) turns P into the deflections.

The parts are held to the contracts of :mod:`supercav_casadi.control.contracts`
(checked when ``pre`` is built). The controller's model reads the free
parameters the controller assumes, the state's ``p_free_ctrl`` block (equal to
the plant's ``p_free`` unless the run is one of model mismatch); its design
variables (:mod:`.design_values`) are the gains and guidance settings the laws
are built with.
"""

from __future__ import annotations

import casadi as ca

from ..control.contracts import GUIDANCE_OUTPUTS, LAW_DIAG, check_outputs
from ..control.registry import build_law
from ..guidance.laws import LOSGuidance, YawRateGuidance
from ..guidance.path import load_path
from ..layout import DISTURBANCE, STATE, Composite
from ..physics.frames import rotation_body_to_earth
from ..physics.rigid_body import gravity_force, inertia, mass_at
from .design_values import design_entries, laws_at
from .loop_log import ESTIMATE, REFERENCE, SURFACES
from .scenario import Scenario

__all__ = ["FlightComputer", "make_guidance", "ROLL_HOLDS"]

ROLL_HOLDS = ("mid", "sample")


def make_guidance(scenario: Scenario, speed: float, settings: dict | None = None):
    """The guidance law of a scenario (``yaw_rate`` or ``los``); ``speed`` [m/s] the vehicle's;
    ``settings``: the LOS settings (lookahead, filter_omega, filter_zeta, preview; numbers or
    symbols), default the scenario's."""
    if scenario.guidance == "los":
        if not scenario.path_file:
            raise ValueError("guidance 'los' needs a path file")
        s = settings or {"lookahead": scenario.lookahead, "filter_omega": scenario.filter_omega,
                         "filter_zeta": scenario.filter_zeta, "preview": scenario.preview}
        return LOSGuidance(load_path(scenario.path_file), speed, s["lookahead"], s["filter_omega"],
                           s["filter_zeta"], scenario.dt, s["preview"], preview_on=scenario.preview > 0.0)
    return YawRateGuidance()


class FlightComputer:
    """The controller part of a closed loop.

    Parameters
    ----------
    model, scenario
    law : ControlLaw
    guidance : GuidanceLaw
    sensor : Sensor
    plant : Plant
        For its delay buffer and lag (the controller reads the cavity memory as the plant does).
    roll_hold : str
        ``"mid"`` or ``"sample"`` (see :class:`~.closed_loop.ClosedLoop`).
    """

    def __init__(self, model, scenario, law, guidance, sensor, plant, roll_hold: str = "mid"):
        if roll_hold not in ROLL_HOLDS:
            raise ValueError(f"roll_hold must be 'mid' or 'sample', got {roll_hold!r}")
        self.model, self.scenario, self.law, self.guidance = model, scenario, law, guidance
        self.sensor, self.plant, self.roll_hold = sensor, plant, roll_hold
        self.free, self.delay, self.n_tau = plant.free, plant.delay, plant.n_tau

    def laws(self, Bc):
        """``(law, guidance)`` with the design variables read from the controller's p_free (``Bc``'s
        ``p_free`` block); the loop's own laws when none is free."""
        if not design_entries(self.free.layout):
            return self.law, self.guidance
        gains, settings = laws_at(self.scenario, self.free.layout, Bc["p_free"])
        return (build_law(self.scenario.controller, gains),
                make_guidance(self.scenario, self.model.params.V, settings))

    def context(self, xm, B, t, g):
        """The control law's context (:data:`~supercav_casadi.control.contracts.LAW_CONTEXT`)."""
        model, p = self.model, self.free.params(B)
        S = STATE.unpack(xm)
        m = mass_at(t, p)
        R = rotation_body_to_earth(S["phi"], S["psi"], S["theta"])
        fm = model.forces(x=xm, delta=B["applied"], memory=self.delay.read(B["buffer"], self.n_tau), t=t,
                          p_free=self.free.of(B))
        return {
            "x": xm, "m": m, "mdot": p.mdot, "k_m": 1.0 if p.mass_rate_terms == "paper" else 0.0,
            "J": inertia(p), "G": gravity_force(R, m, p),
            "F_p": fm["F_planing"] if model.effects.planing else ca.DM.zeros(3),
            "M_p": fm["M_planing"] if model.effects.planing else ca.DM.zeros(3),
            "psi_d": g["psi_d"], "psi_d_dot": g["psi_d_dot"], "psi_d_ddot": g["psi_d_ddot"],
        }

    def roll_target(self, xm, t, p):
        """The roll moment [N m] the allocation must produce: eq. (59) alone (0) leaves roll
        neutrally stable, so by default a roll-damping moment (see docs/control.md)."""
        sc, S = self.scenario, STATE.unpack(xm)
        if not sc.roll_feedback:
            return 0.0 * t
        return -inertia(p)[0] * (sc.roll_kp * S["p"] + sc.roll_kphi * S["phi"])

    def allocation_state(self, xm, B, t, diag):
        """The state the allocation is solved at (``roll_hold``): the measured one, or
        predicted half a control step ahead by the controller's own model: the
        deflections of the last step, the cavity memory at the half step's lag,
        and as disturbance the control law's estimates (RBFNN: D_w_hat, D_q_hat;
        0 for the laws without)."""
        if self.roll_hold == "sample":
            return xm
        h = 0.5 * self.scenario.dt
        mem = self.delay.read(B["buffer"], self.n_tau - 0.5)
        est = {"D_w": diag["D_w_hat"], "D_q": diag["D_q_hat"]}
        dist = ca.vertcat(*(est.get(n, 0.0) for n in DISTURBANCE.names))
        xdot = self.model.dynamics(xm, B["applied"], mem, t + h, dist, self.free.of(B))
        return xm + h * xdot

    def pre(self, layout: Composite, aux: Composite) -> ca.Function:
        """``cl_pre(xc, t, noise) -> (P, aux)``: measure, guide, control; P the allocation's
        parameters, ``aux`` the controller's and guidance's next states and their log rows."""
        xc, t, noise = layout.sym(), ca.SX.sym("t"), ca.SX.sym("noise")
        B = layout.split(xc)
        xm = self.sensor.measure(B["plant"], noise, B)
        # the controller's model and the allocation see the vehicle the controller assumes
        # (p_free_ctrl); the sensor and the plant (post) see the true p_free
        Bc = dict(B, p_free=B["p_free_ctrl"])
        law, guidance = self.laws(Bc)
        g, guidance_next = guidance.law(xm, B["guidance"], t)
        check_outputs(f"guidance {guidance.kind!r}", g, GUIDANCE_OUTPUTS)
        tau_d, zdot, diag = law.law(self.context(xm, Bc, t, g), B["controller"])
        check_outputs(f"control law {law.kind!r}", diag, LAW_DIAG)
        xa = self.allocation_state(xm, Bc, t, diag)  # predicted by the controller's own model
        P = ca.vertcat(xa, tau_d, B["applied"], self.roll_target(xa, t, self.free.params(Bc)), self.free.of(Bc))
        a = aux.join(
            controller=B["controller"] + self.scenario.dt * zdot,
            guidance=guidance_next, desired=tau_d,
            estimate=ca.vertcat(*(diag[k] for k in ESTIMATE.names)),
            surfaces=ca.vertcat(*(diag[k] for k in SURFACES.names)),
            reference=ca.vertcat(*(g[k] for k in REFERENCE.names)))
        # common subexpressions merged, as in cl_post: the same bits, fewer operations
        return ca.Function("cl_pre", [xc, t, noise], [P, a], ["xc", "t", "noise"], ["P", "aux"], {"cse": True})
