"""One closed-loop control step as CasADi functions.

A step at a fixed control interval dt (1 ms by default):

1. *measure*: the plant state, with noise added to the yaw rate;
2. *guidance* (:mod:`supercav_casadi.guidance.laws`): psi_d, psi_d-dot,
   psi_d-ddot from a yaw-rate command or LOS, and the guidance state's update;
3. *control law* (:mod:`supercav_casadi.control.laws`): tau_d = (F_h, M_h,
   F_L, M_L) and the adaptive state's update (explicit Euler at the control rate);
4. *allocation*: the six deflections (Ipopt from Python, or the SQP inside);
5. *plant* (:mod:`.integrator`): RK4 over dt with the deflections held, the
   disturbances (:mod:`.disturbances`) D_q, D_w added to the q and w
   equations, the cavity memory read from the delay buffer
   (:mod:`.delay_buffer`) at each stage time minus tau;
6. *buffer*: the cavity record of the new state is pushed in front.

Steps 1-3 are the SX function ``pre`` (the whole controller but the
allocation); 5-6 and the log are ``post``. The reference path calls
``pre``, Ipopt and ``post`` from Python; the fast path composes ``pre``, the
generated-able SQP allocator and ``post`` into one ``ca.Function`` (``step``),
maps it over a chunk of steps with ``mapaccum`` and compiles it to C.

The closed-loop state (:attr:`ClosedLoop.layout`, a
:class:`~supercav_casadi.layout.Composite`) has the blocks ``plant`` (the
12-state), ``applied`` (the deflections applied during the last step: the warm
start and regularisation target of the next allocation), ``controller`` (the
controller's adaptive state), ``guidance`` (the guidance law's state: the
commanded yaw rate, or the heading reference filter and the path segment),
``buffer`` (the K+1 cavity records of the delay buffer) and ``alloc`` (three
allocation diagnostics of the last step). Nothing else is remembered between
steps, so a run is a pure function of the initial state, the times and the
noise samples. ``pre`` hands ``post`` the vector ``aux``
(:attr:`ClosedLoop.aux`: the controller's and guidance's next states and the
quantities of the log they computed); the log is :data:`LOG`.
"""

from __future__ import annotations

import casadi as ca
import numpy as np

from ..allocation.problem import AllocationProblem
from ..allocation.sqp_allocator import KKT_TOL, sqp_solve_function
from ..allocation.trim import TurnTrim
from ..control.laws import make_controller
from ..guidance.laws import LOSGuidance, YawRateGuidance
from ..guidance.path import PlanarPath, load_path
from ..layout import DEFLECTIONS, DISTURBANCE, MEMORY, STATE, Composite, Layout
from ..model import VehicleModel
from ..physics.frames import rotation_body_to_earth
from ..physics.rigid_body import gravity_force, inertia, mass_at
from .delay_buffer import DelayBuffer
from .disturbances import disturbance_expr
from .integrator import rk4
from .scenario import RUNTIME, Scenario

__all__ = ["ClosedLoop", "LOG", "ALLOC_DIAG", "disturbance_expr"]


def _layout(name, *entries):
    """Layout from (name, unit, doc) triples."""
    return Layout(name, *(tuple(col) for col in zip(*entries)))


ALLOC_DIAG = _layout("alloc_diag", ("alloc_stationarity", "1", "allocation KKT stationarity"),
                     ("alloc_residual", "1", "max scaled allocation residual"),
                     ("alloc_ok", "1", "allocation converged (1/0)"))
APPLIED = Layout("applied", tuple(f"applied_{n}" for n in DEFLECTIONS.names), DEFLECTIONS.units,
                 tuple(f"applied over the last step: {d}" for d in DEFLECTIONS.doc))
_FORCES = (("F_h", "N"), ("M_h", "N m"), ("F_L", "N"), ("M_L", "N m"))
DESIRED = _layout("desired", *((f"{n}_d", u, f"desired {n}") for n, u in _FORCES))
ESTIMATE = _layout("estimate", ("D_w_hat", "m/s^2", "estimated D_w"), ("D_q_hat", "rad/s^2", "estimated D_q"))
SURFACES = _layout("surfaces", ("S_psi", "rad/s", "yaw sliding surface"), ("e_w", "m/s", "sway error"),
                   ("e_q", "rad/s", "yaw-rate error"))
REFERENCE = _layout("reference", ("psi_d", "rad", "desired yaw"), ("psi_d_dot", "rad/s", "desired yaw rate"),
                    ("cross_track", "m", "guidance cross-track error (LOS)"),
                    ("segment", "1", "path segment index"))

LOG = Composite(
    "log",
    desired=DESIRED,
    achieved=_layout("achieved", *((n, u, f"achieved {n}") for n, u in _FORCES)),
    roll=_layout("roll", ("roll_moment", "N m", "actuator roll moment")),
    alloc=ALLOC_DIAG,
    planing=_layout("planing", ("planing_force", "N", "planing force magnitude"),
                    ("h_p", "m", "planing immersion"), ("transom_clearance", "m", "transom clearance")),
    fin_efficiency=_layout("fin_efficiency", *((f"n_{f}", "1", f"efficiency {f}") for f in ("r1", "r2", "e3", "e4"))),
    fin_offset=_layout("fin_offset", ("Delta_y", "m", "centre-line offset y at fins"),
                       ("Delta_z", "m", "centre-line offset z at fins")),
    propulsion=_layout("propulsion", ("thrust", "N", "thrust"), ("mass", "kg", "mass")),
    disturbance=_layout("disturbance", ("D_w", "m/s^2", "true D_w"), ("D_q", "rad/s^2", "true D_q")),
    estimate=ESTIMATE,
    surfaces=SURFACES,
    reference=REFERENCE,
)
"""Per-step quantities at the step start (``SimResult.log``), in blocks."""


def make_guidance(scenario: Scenario, speed: float):
    """The guidance law of a scenario (``yaw_rate`` or ``los``)."""
    if scenario.guidance == "los":
        if not scenario.path_file:
            raise ValueError("guidance 'los' needs a path file")
        return LOSGuidance(load_path(scenario.path_file), speed, scenario.lookahead, scenario.filter_omega,
                           scenario.filter_zeta, scenario.dt)
    return YawRateGuidance()


class ClosedLoop:
    """The closed loop of one vehicle and scenario, built once.

    Attributes
    ----------
    model, scenario
    ctrl : the controller (:mod:`supercav_casadi.control.laws`)
    guidance : the guidance law (:mod:`supercav_casadi.guidance.laws`)
    delay : DelayBuffer (K+1 cavity records)
    layout : Composite of the closed-loop state
    kept : Composite of the rows kept per step (``layout`` without the buffer)
    aux : Composite of what ``pre`` hands ``post``
    pre, post : ca.Function (SX)
    path : PlanarPath (the reference path of the run)
    n_tau : float, tau/dt; K : int, buffer length - 1
    """

    def __init__(self, model: VehicleModel, scenario: Scenario, sqp_max_iter: int = 20):
        """Build ``pre`` and ``post`` (the commanded yaw rate and the noise are
        run-time inputs: a compiled loop is reused across yaw rates and seeds)."""
        self.model, self.scenario = model, scenario
        p, sc = model.params, scenario
        self.ctrl = make_controller(sc.controller, sc.smc, sc.rbf, sc.pid)
        self.guidance = make_guidance(sc, p.V)
        self.problem = AllocationProblem(model)
        self.sqp_max_iter = sqp_max_iter
        self.n_tau = p.tau / sc.dt
        if self.n_tau < 1.0:
            raise ValueError(f"the control step dt = {sc.dt} s exceeds the cavity delay tau = {p.tau:.6g} s; "
                             "the delay buffer needs dt <= tau")
        self.delay = DelayBuffer(MEMORY, self.n_tau, sc.dt, unit=("ex_E", "ez_E"))
        self.K = self.delay.K
        self.path = self.guidance.reference_path(sc.yaw_rate, p.V)
        zl, gl = self.ctrl.state_layout, self.guidance.state_layout
        self.layout = Composite("xc", plant=STATE, applied=APPLIED, controller=zl, guidance=gl,
                                buffer=self.delay.block, alloc=ALLOC_DIAG)
        self.kept = self.layout.select("plant", "applied", "controller", "guidance", "alloc", name="xc_kept")
        self.aux = Composite("aux", controller=zl, guidance=gl, desired=DESIRED, estimate=ESTIMATE,
                             surfaces=SURFACES, reference=REFERENCE)
        self.nz = zl.size
        self.pre, self.post, self.h_p_fn = self._pre(), self._post(), self._h_p()

    def _h_p(self) -> ca.Function:
        """Planing immersion of a closed-loop state (the validity check of a state at a chunk's end)."""
        xc, t = self.layout.sym(), ca.SX.sym("t")
        B = self.layout.split(xc)
        h_p = self.model.forces(x=B["plant"], delta=B["applied"], memory=self.delay.read(B["buffer"], self.n_tau),
                                t=t)["h_p"]
        return ca.Function("cl_h_p", [xc, t], [h_p], ["xc", "t"], ["h_p"])

    # ------------------------------------------------------------------ pre: measure, guide, control
    @staticmethod
    def _measured(x, noise):
        """The plant state with the noise added to the yaw-rate measurement."""
        iq = STATE.index("q")
        return ca.vertcat(x[:iq], x[iq] + noise, x[iq + 1:])

    def _context(self, xm, B, t, g):
        """The control law's context (see :mod:`supercav_casadi.control.laws`)."""
        model, p = self.model, self.model.params
        S = STATE.unpack(xm)
        m = mass_at(t, p)
        R = rotation_body_to_earth(S["phi"], S["psi"], S["theta"])
        fm = model.forces(x=xm, delta=B["applied"], memory=self.delay.read(B["buffer"], self.n_tau), t=t)
        return {
            "x": xm, "m": m, "mdot": p.mdot, "k_m": 1.0 if p.mass_rate_terms == "paper" else 0.0,
            "J": inertia(p), "G": gravity_force(R, m, p),
            "F_p": fm["F_planing"] if model.effects.planing else ca.DM.zeros(3),
            "M_p": fm["M_planing"] if model.effects.planing else ca.DM.zeros(3),
            "psi_d": g["psi_d"], "psi_d_dot": g["psi_d_dot"], "psi_d_ddot": g["psi_d_ddot"],
        }

    def _roll_target(self, xm, t):
        """The roll moment the allocation must produce: eq. (59) alone (0) leaves roll
        neutrally stable, so by default a roll-damping moment (see docs/control.md)."""
        sc, S = self.scenario, STATE.unpack(xm)
        if not sc.roll_feedback:
            return 0.0 * t
        return -inertia(self.model.params)[0] * (sc.roll_kp * S["p"] + sc.roll_kphi * S["phi"])

    def _pre(self) -> ca.Function:
        xc, t, noise = self.layout.sym(), ca.SX.sym("t"), ca.SX.sym("noise")
        B = self.layout.split(xc)
        xm = self._measured(B["plant"], noise)
        g, guidance_next = self.guidance.law(xm, B["guidance"], t)
        tau_d, zdot, diag = self.ctrl.law(self._context(xm, B, t, g), B["controller"])
        # the allocation's parameter vector (AllocationProblem.split)
        P = ca.vertcat(xm, tau_d, B["applied"], self._roll_target(xm, t))
        aux = self.aux.join(
            controller=B["controller"] + self.scenario.dt * zdot,  # explicit Euler at the control rate
            guidance=guidance_next, desired=tau_d,
            estimate=ca.vertcat(*(diag[k] for k in ESTIMATE.names)),
            surfaces=ca.vertcat(*(diag[k] for k in SURFACES.names)),
            reference=ca.vertcat(*(g[k] for k in REFERENCE.names)))
        return ca.Function("cl_pre", [xc, t, noise], [P, aux], ["xc", "t", "noise"], ["P", "aux"])

    # ------------------------------------------------------------------ post: plant, buffer, log
    def _plant_rate(self, x, delta, buf, t, c):
        """The plant's x-dot at time t + c of the step (c a build-time constant), the
        cavity memory read at lag tau - c, the disturbances added."""
        sc, p = self.scenario, self.model.params
        mem = self.delay.read(buf, self.n_tau - c / sc.dt)
        Dw, Dq = disturbance_expr(sc.disturbance, t + c, sc.disturbance_units, mass_at(t + c, p), inertia(p)[1])
        dist = ca.vertcat(*({"D_w": Dw, "D_q": Dq}.get(n, 0.0) for n in DISTURBANCE.names))
        return self.model.dynamics(x, delta, mem, t + c, dist)

    def _log(self, B, A, t, delta, adiag):
        """The log row of a step (the state at its start, the deflections applied over it)."""
        model, sc, p = self.model, self.scenario, self.model.params
        x = B["plant"]
        f0 = model.forces(x=x, delta=delta, memory=self.delay.read(B["buffer"], self.n_tau), t=t)
        tau_a, roll_a = model.actuators(x, delta)
        Dw0, Dq0 = disturbance_expr(sc.disturbance, t, sc.disturbance_units, mass_at(t, p), inertia(p)[1])
        return LOG.join(
            desired=A["desired"], achieved=tau_a, roll=roll_a, alloc=adiag,
            planing=ca.vertcat(f0["planing_magnitude"], f0["h_p"], f0["transom_clearance"]),
            fin_efficiency=f0["fin_efficiency"], fin_offset=f0["fin_offset"],
            propulsion=ca.vertcat(f0["thrust"], f0["mass"]), disturbance=ca.vertcat(Dw0, Dq0),
            estimate=A["estimate"], surfaces=A["surfaces"], reference=A["reference"])

    def _post(self) -> ca.Function:
        sc = self.scenario
        xc, t = self.layout.sym(), ca.SX.sym("t")
        delta, aux, adiag = DEFLECTIONS.sym(), self.aux.sym(), ALLOC_DIAG.sym()
        B, A = self.layout.split(xc), self.aux.split(aux)
        x_next = rk4(lambda x, c: self._plant_rate(x, delta, B["buffer"], t, c), B["plant"], sc.dt, sc.substeps)
        xc_next = self.layout.join(
            plant=x_next, applied=delta,
            controller=A["controller"], guidance=A["guidance"],
            buffer=self.delay.push(B["buffer"], self.model.cavity_record(x_next, delta)),
            alloc=adiag)
        return ca.Function("cl_post", [xc, t, delta, aux, adiag], [xc_next, self._log(B, A, t, delta, adiag)],
                           ["xc", "t", "delta", "aux", "alloc_diag"], ["xc_next", "log"])

    # ------------------------------------------------------------------ fast path
    def step_function(self) -> ca.Function:
        """``cl_step(xc, u) -> (xc_next, log)`` with ``u = [t, noise]``: one
        whole step with the SQP allocator inside (a single ca.Function)."""
        pr = self.problem
        solve = sqp_solve_function(pr, self.sqp_max_iter)
        kkt = pr.kkt_function()
        xc = self.layout.sym(ca.MX)
        u = ca.MX.sym("u", 2)
        P, aux = self.pre(xc, u[0], u[1])
        dprev = self.layout.split(xc)["applied"]
        d, lam_g, lam_x, _ = solve(dprev, P)
        stat, rollv, _ = kkt(d, lam_g, lam_x, P)
        _, resid, _ = pr.residuals(d, P)
        rmax = ca.mmax(ca.fabs(resid) / ca.DM(pr.scales))
        ok = (stat < KKT_TOL) * (rollv < KKT_TOL)
        xc_next, log = self.post(xc, u[0], d, aux, ca.vertcat(stat, rmax, ok))
        return ca.Function("cl_step", [xc, u], [xc_next, log], ["xc", "u"], ["xc_next", "log"])

    # ------------------------------------------------------------------ runs
    def check_fits(self, scenario: Scenario) -> None:
        """ValueError unless ``scenario`` runs on this loop (equal :class:`~.scenario.LoopShape`: it
        may differ only in the run-time fields :data:`~.scenario.RUNTIME`)."""
        here, there = self.scenario.loop_shape(), scenario.loop_shape()
        if here != there:
            raise ValueError(f"the closed loop was built for another scenario (differs in {here.differences(there)}; "
                             f"only {sorted(RUNTIME)} may differ between runs of one loop)")

    def path_for(self, scenario: Scenario) -> PlanarPath:
        """The reference path of a run of ``scenario`` on this loop (the circle
        depends on the run's yaw rate)."""
        if scenario.yaw_rate != self.scenario.yaw_rate:
            return self.guidance.reference_path(scenario.yaw_rate, self.model.params.V)
        return self.path

    def initial_state(self, x0=None, delta0=None, yaw_rate=None) -> np.ndarray:
        """Closed-loop state at t = 0: straight level flight at the origin unless
        ``x0`` is given; deflections of the straight-flight trim unless given;
        the delay buffer filled with the records of the steady motion of x0."""
        p = self.model.params
        x0 = np.asarray(STATE.pack(u=p.V) if x0 is None else x0, float)
        delta0 = np.asarray(TurnTrim(self.model).solve(0.0).delta if delta0 is None else delta0, float)
        return self.layout.join(
            plant=x0, applied=delta0, controller=self.ctrl.initial_state(),
            guidance=self.guidance.initial_state(x0, self.scenario.yaw_rate if yaw_rate is None else yaw_rate),
            buffer=self.delay.fill(lambda age: self.model.past_memory(x0, delta0, age)),
            alloc=ALLOC_DIAG.pack(alloc_ok=1.0))

    # ------------------------------------------------------------------ views
    @property
    def keep_rows(self) -> np.ndarray:
        """Closed-loop state rows worth keeping per step (:attr:`kept`: all but the delay buffer)."""
        return self.layout.rows(*self.kept.block_names)

    def plant(self, X: np.ndarray) -> np.ndarray:
        """Plant states (N, 12) from kept rows (N, kept.size)."""
        return self.kept.split(X)["plant"]

    def deflections(self, X: np.ndarray) -> np.ndarray:
        """Applied deflections (N, 6) from kept rows."""
        return self.kept.split(X)["applied"]

    def adaptive(self, X: np.ndarray) -> np.ndarray:
        """Controller adaptive states (N, nz) from kept rows."""
        return self.kept.split(X)["controller"]

    def buffer(self, xc: np.ndarray) -> np.ndarray:
        """Delay-buffer records (K+1, 9) of one closed-loop state (entry j: t - j dt)."""
        return self.layout.split(np.asarray(xc))["buffer"]

    def memory_now(self, xc: np.ndarray) -> np.ndarray:
        """The record the buffer returns for t - tau."""
        return np.array(self.delay.read([ca.DM(r) for r in self.buffer(xc)], self.n_tau)).ravel()
