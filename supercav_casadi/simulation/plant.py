"""The loop's plant: the vehicle, its disturbances and the cavity's delay buffer, as ``post``.

Over a control step of dt the plant (:mod:`.plant_step`) integrates the model
(RK4 by default) with the deflections held, the disturbances
(:mod:`.disturbances`) D_w [m/s^2] and D_q [rad/s^2] added to the w and q
equations (scaled by p_free's ``dist_amplitude`` when it is free), the cavity
memory read from the delay buffer (:mod:`.delay_buffer`) at each stage time
minus tau; then it pushes the cavity record of the new state in front of the
buffer and writes the step's log row (:data:`~.loop_log.LOG`, the state at the
step start). The plant reads the vehicle's free parameters from the state's
``p_free`` block: the true vehicle, whatever the controller assumes.
"""

from __future__ import annotations

import casadi as ca

from ..layout import DEFLECTIONS, DISTURBANCE, STATE, Composite, Layout
from ..physics.rigid_body import inertia, mass_at
from .disturbances import disturbance_expr
from .loop_log import ALLOC_DIAG, LOG
from .plant_step import PlantStep

__all__ = ["Plant"]


class Plant:
    """The plant part of a closed loop.

    Parameters
    ----------
    model : VehicleModel
    scenario : Scenario
    delay : DelayBuffer
        The K+1 cavity records.
    n_tau : float
        The cavity delay tau/dt in steps.
    free : FreeValues
        The loop's free parameters.
    """

    def __init__(self, model, scenario, delay, n_tau: float, free):
        self.model, self.scenario, self.delay, self.n_tau, self.free = model, scenario, delay, n_tau, free

    def disturbance(self, B, p, t):
        """(D_w, D_q) at time t, scaled by p_free's ``dist_amplitude`` when it is free."""
        sc = self.scenario
        Dw, Dq = disturbance_expr(sc.disturbance, t, sc.disturbance_units, mass_at(t, p), inertia(p)[1])
        a = self.free.entry(B, "dist_amplitude")
        return (Dw, Dq) if a is None else (a * Dw, a * Dq)

    def rate(self, x, delta, B, t, c):
        """The plant's x-dot at time t + c of the step (c the integrator's offset in the step: a
        number the ``rk`` plugin folds in, a symbol for a variable-step one), the cavity memory
        read at lag tau - c, the disturbances added."""
        sc = self.scenario
        mem = self.delay.read_selected(B["buffer"], self.n_tau - c / sc.dt)
        Dw, Dq = self.disturbance(B, self.free.params(B), t + c)
        dist = ca.vertcat(*({"D_w": Dw, "D_q": Dq}.get(n, 0.0) for n in DISTURBANCE.names))
        return self.model.dynamics(x, delta, mem, t + c, dist, self.free.of(B))

    def step(self):
        """The plant's advance over a step (:mod:`.plant_step`) and the layout of its held inputs."""
        sc = self.scenario
        held = Composite("held", delta=DEFLECTIONS, buffer=self.delay.block, p_free=self.free.layout,
                         t=Layout("t", ("t",), ("s",), ("start time of the step",)))

        def rate(x, p, c):
            H = held.split(p)
            return self.rate(x, H["delta"], H, H["t"], c)

        return PlantStep(rate, STATE.size, held.size, sc.dt, sc.substeps, sc.integrator), held

    def log(self, B, A, t, delta, adiag):
        """The log row of a step (the state at its start, the deflections applied over it)."""
        model, x = self.model, B["plant"]
        f0 = model.forces(x=x, delta=delta, memory=self.delay.read(B["buffer"], self.n_tau), t=t, p_free=self.free.of(B))
        tau_a, roll_a = model.actuators(x, delta, self.free.of(B))
        Dw0, Dq0 = self.disturbance(B, self.free.params(B), t)
        return LOG.join(
            desired=A["desired"], achieved=tau_a, roll=roll_a, alloc=adiag,
            planing=ca.vertcat(f0["planing_magnitude"], f0["h_p"], f0["transom_clearance"]),
            fin_efficiency=f0["fin_efficiency"], fin_offset=f0["fin_offset"],
            propulsion=ca.vertcat(f0["thrust"], f0["mass"]), disturbance=ca.vertcat(Dw0, Dq0),
            estimate=A["estimate"], surfaces=A["surfaces"], reference=A["reference"])

    def post(self, layout: Composite, aux: Composite) -> ca.Function:
        """``cl_post(xc, t, delta, aux, alloc_diag) -> (xc_next, log)``: the step of the closed-loop
        state ``layout`` given the deflections and what the controller part handed over (``aux``).
        The blocks the plant does not change (p_free and p_free_ctrl) are carried."""
        step, held = self.step()
        sym = ca.SX if step.compiles else ca.MX  # a variable-step integrator is a call, not SX arithmetic
        xc, t = layout.sym(sym), sym.sym("t")
        delta, a, adiag = DEFLECTIONS.sym(sym), aux.sym(sym), ALLOC_DIAG.sym(sym)
        B, A = layout.split(xc), aux.split(a)
        x_next = step(B["plant"], held.join(delta=delta, buffer=B["buffer"], t=t, p_free=B["p_free"]))
        xc_next = layout.join(
            plant=x_next, applied=delta,
            controller=A["controller"], guidance=A["guidance"],
            buffer=self.delay.push(B["buffer"], self.model.cavity_record(x_next, delta, self.free.of(B))),
            alloc=adiag, p_free=B["p_free"], p_free_ctrl=B["p_free_ctrl"])
        # common subexpressions merged (the sin/cos of the same angles, the force model in the
        # integrator's stages and the log): the same operations on the same operands, so the same bits
        opts = {"cse": True} if sym is ca.SX else {}
        return ca.Function("cl_post", [xc, t, delta, a, adiag], [xc_next, self.log(B, A, t, delta, adiag)],
                           ["xc", "t", "delta", "aux", "alloc_diag"], ["xc_next", "log"], opts)

    def h_p(self, layout: Composite) -> ca.Function:
        """Planing immersion h_p [m] of a closed-loop state (the validity check of a state at a chunk's end)."""
        xc, t = layout.sym(), ca.SX.sym("t")
        B = layout.split(xc)
        h_p = self.model.forces(x=B["plant"], delta=B["applied"], memory=self.delay.read(B["buffer"], self.n_tau),
                                t=t, p_free=self.free.of(B))["h_p"]
        return ca.Function("cl_h_p", [xc, t], [h_p], ["xc", "t"], ["h_p"])
