"""One closed-loop control step as CasADi functions.

A step at a fixed control interval dt (1 ms by default):

1. *measure*: the plant state, with noise added to the yaw rate;
2. *guidance* (:mod:`supercav_casadi.guidance.laws`): psi_d, psi_d-dot,
   psi_d-ddot from a yaw-rate command or LOS, and the guidance state's update;
3. *control law* (:mod:`supercav_casadi.control.laws`): tau_d = (F_h, M_h,
   F_L, M_L) and the adaptive state's update (explicit Euler at the control rate);
4. *allocation*: the six deflections (Ipopt from Python, or the SQP inside);
5. *plant* (:mod:`.plant_step`): RK4 over dt with the deflections held, the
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
``buffer`` (the K+1 cavity records of the delay buffer), ``alloc`` (three
allocation diagnostics of the last step) and, for a loop with free parameters,
``theta`` (:mod:`supercav_casadi.theta`: constant over a run, carried from
step to step like the commanded yaw rate). Nothing else is remembered between
steps, so a run is a pure function of the initial state, the times and the
noise samples.

Free parameters (``ClosedLoop(model, scenario, free=("m0", "delta_r_max"))``,
or a model built with ``free=``): theta is read from the state by ``pre``
(the controller's model: mass, inertia, gravity, planing; the allocation's
parameter vector P ends with theta, so its bounds are the run-time limits),
by the SQP (``lbx/ubx = problem.bounds(P)``) and by ``post`` (the plant, the
disturbance scaled by ``dist_amplitude``); ``noise_q`` free makes the noise
input a standard-normal sample that ``pre`` scales by theta's level. The
initial state (straight-flight trim, steady buffer fill) is computed at
theta. The nominal loop (no free parameters) has no theta block and builds
exactly the expressions it built before. ``pre`` hands ``post`` the vector ``aux``
(:attr:`ClosedLoop.aux`: the controller's and guidance's next states and the
quantities of the log they computed); the log is :data:`LOG`.
"""

from __future__ import annotations

import casadi as ca
import numpy as np

from ..allocation.c_solver import compiled_allocator
from ..allocation.c_sources import LIBRARY_CHECKS
from ..allocation.problem import KKT_TOL, AllocationProblem
from ..allocation.sqp_allocator import sqp_solve_function
from ..allocation.trim import TurnTrim
from ..control.laws import make_controller
from ..guidance.laws import LOSGuidance, YawRateGuidance
from ..guidance.path import PlanarPath, load_path
from ..layout import DEFLECTIONS, DISTURBANCE, MEMORY, STATE, Composite, Layout
from ..model import VehicleModel, model_validity
from ..physics.frames import rotation_body_to_earth
from ..physics.rigid_body import gravity_force, inertia, mass_at
from ..checks import real_scalar
from ..theta import FREE_PARAMETERS, check_theta, nominal_theta, params_with, symbolic_params
from .delay_buffer import DelayBuffer
from .disturbances import disturbance_expr
from .plant_step import PlantStep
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
                           scenario.filter_zeta, scenario.dt, scenario.preview)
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
    theta : Layout of the free parameters (empty for the nominal loop)
    theta_nominal : np.ndarray, theta at the parameter file's values (noise level
        of ``scenario``, disturbance amplitude 1)
    """

    def __init__(self, model: VehicleModel, scenario: Scenario, sqp_max_iter: int = 20, free=None,
                 allocator: str | None = None, rti_iter: int = 0, roll_hold: str = "mid",
                 mismatch: bool = False):
        """Build ``pre`` and ``post`` (the commanded yaw rate, the noise and the free
        parameters theta are run-time inputs: a compiled loop is reused across yaw
        rates, seeds and theta).

        ``free``: names of :data:`~supercav_casadi.theta.FREE_PARAMETERS` (default:
        those of ``model``); when they differ from ``model.free`` the model is
        rebuilt from its (nominal) parameters with ``free``.

        ``allocator``: the fast path's allocation solver. ``"c"`` (the default
        where possible): the bounded C solver of :mod:`supercav_casadi.allocation.c_solver`
        (the same as ``SqpAllocator``/``GeneratedAllocator`` and the generated
        C), called through ``casadi.external`` and compiled into the loop;
        ``rti_iter`` = 0 its converged mode, n >= 1 its real-time-iteration
        mode with n SQP iterations per step; free deflection limits are its
        run-time bounds and free *model* parameters (m0, sigma, C_x0) its
        run-time ``theta`` (``supercav_alloc_theta_ext``), so one build serves
        every sample. ``"sqpmethod"``: CasADi's sqpmethod graph
        (:func:`sqp_solve_function`, ``sqp_max_iter``); it converges on fewer saturated targets (docs/allocation.md).

        ``roll_hold``: the state the allocation is solved at. ``"mid"`` (default):
        the measured state predicted to the middle of the control interval (one
        Euler half step of the model with the deflections of the last step), so
        that the roll equality (and the force fit) hold on average over the
        zero-order hold, not only at its start; in a steady
        state the prediction is the state itself, so eq. (59) holds unchanged.
        ``"sample"``: the measured state at the sampling instant.

        ``mismatch`` (a loop with free parameters): the controller and the
        allocation read a second block ``theta_ctrl`` (the vehicle the
        controller was designed for) while the plant reads ``theta`` (the
        vehicle that flies); see :meth:`controller_theta` for its default.
        """
        if free is not None:
            free = (free,) if isinstance(free, str) else tuple(free)
            if free != model.free:
                model = VehicleModel.build(model.params, model.effects, free)
        self.model, self.scenario = model, scenario
        self.theta = model.theta
        if mismatch and not self.theta.size:
            raise ValueError("mismatch=True needs free parameters: ClosedLoop(model, scenario, free=(...), mismatch=True)")
        self.mismatch = bool(mismatch)
        self.theta_nominal = nominal_theta(model.params, self.theta, {"noise_q": scenario.noise_q})
        self._trim = None
        p, sc = model.params, scenario
        self.ctrl = make_controller(sc.controller, sc.smc, sc.rbf, sc.pid, sc.rbf_robust)
        self.guidance = make_guidance(sc, p.V)
        self.problem = AllocationProblem(model)
        self.sqp_max_iter = sqp_max_iter
        allocator = "c" if allocator is None else allocator
        if allocator not in ("c", "sqpmethod"):
            raise ValueError(f"allocator must be 'c' or 'sqpmethod', got {allocator!r}")
        if not (isinstance(rti_iter, (int, np.integer)) and rti_iter >= 0):
            raise ValueError(f"rti_iter must be an integer >= 0, got {rti_iter!r}")
        if rti_iter and allocator != "c":
            raise ValueError("rti_iter needs allocator='c'")
        self.allocator, self.rti_iter = allocator, int(rti_iter)
        if roll_hold not in ("mid", "sample"):
            raise ValueError(f"roll_hold must be 'mid' or 'sample', got {roll_hold!r}")
        self.roll_hold = roll_hold
        self._c_alloc = {}  # the C solver per build folder
        self.n_tau = p.tau / sc.dt
        if self.n_tau < 1.0:
            raise ValueError(f"the control step dt = {sc.dt} s exceeds the cavity delay tau = {p.tau:.6g} s; "
                             "the delay buffer needs dt <= tau")
        self.delay = DelayBuffer(MEMORY, self.n_tau, sc.dt, unit=("ex_E", "ez_E"))
        self.K = self.delay.K
        self.path = self.guidance.reference_path(sc.yaw_rate, p.V)
        zl, gl = self.ctrl.state_layout, self.guidance.state_layout
        blocks = dict(plant=STATE, applied=APPLIED, controller=zl, guidance=gl, buffer=self.delay.block,
                      alloc=ALLOC_DIAG)
        if self.theta.size:
            blocks["theta"] = self.theta
        if self.mismatch:
            blocks["theta_ctrl"] = Layout("theta_ctrl", tuple(f"{n}_ctrl" for n in self.theta.names),
                                          self.theta.units, tuple(f"controller's {d}" for d in self.theta.doc))
        self.layout = Composite("xc", **blocks)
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
                                t=t, **self._theta_kw(B))["h_p"]
        return ca.Function("cl_h_p", [xc, t], [h_p], ["xc", "t"], ["h_p"])

    # ------------------------------------------------------------------ free parameters
    def _theta_args(self, B) -> tuple:
        """``(theta,)`` to append to a model call, ``()`` for the nominal loop."""
        return (B["theta"],) if self.theta.size else ()

    def _theta_kw(self, B) -> dict:
        return {"theta": B["theta"]} if self.theta.size else {}

    def _params(self, B):
        """The vehicle parameters with the free ones taken from the state's theta block."""
        p = self.model.params
        return symbolic_params(p, self.theta, ca.vertsplit(B["theta"])) if self.theta.size else p

    def _theta_entry(self, B, name):
        """theta's entry ``name`` (a symbol), or None when it is not free."""
        return B["theta"][self.theta.index(name)] if name in self.theta.names else None

    def _disturbance(self, B, p, t):
        """(D_w, D_q) at time t, scaled by theta's ``dist_amplitude`` when it is free."""
        sc = self.scenario
        Dw, Dq = disturbance_expr(sc.disturbance, t, sc.disturbance_units, mass_at(t, p), inertia(p)[1])
        a = self._theta_entry(B, "dist_amplitude")
        return (Dw, Dq) if a is None else (a * Dw, a * Dq)

    def theta_for(self, theta=None, scenario: Scenario | None = None) -> np.ndarray:
        """theta of a run, checked (:func:`~supercav_casadi.theta.check_theta`).

        ``theta=None``: the nominal values, with the noise level of ``scenario``
        (default the loop's). A mapping ``{name: value}`` changes those entries
        from nominal. The nominal loop takes no theta (ValueError if one is given).
        A theta for which the model does not hold (e.g. a sigma whose cavity is
        shorter than the body, :func:`~supercav_casadi.model.model_validity`) is
        refused, the entries named.
        """
        if not self.theta.size:
            if theta is not None and (isinstance(theta, dict) or np.size(theta)):
                raise ValueError("this closed loop has no free parameters; build it with "
                                 "ClosedLoop(model, scenario, free=(...)) to pass theta")
            return np.zeros(0)
        sc = scenario or self.scenario
        if theta is None or isinstance(theta, dict):
            th = nominal_theta(self.model.params, self.theta, {"noise_q": sc.noise_q})
            for k, v in (theta or {}).items():
                if k not in self.theta.names:
                    raise ValueError(f"{k!r} is not a free parameter of this loop; free: {list(self.theta.names)}")
                th[self.theta.index(k)] = real_scalar(f"theta[{k}]", v, finite=False)
            theta = th
        th = check_theta(self.theta, theta)
        vehicle = {n: float(v) for n, v in zip(self.theta.names, th) if FREE_PARAMETERS[n].where != "scenario"}
        try:
            model_validity(params_with(self.model.params, **vehicle))
        except ValueError as exc:
            raise ValueError(f"theta {vehicle} is outside the model's validity: {exc}") from None
        return th

    @property
    def noise_scaled(self) -> bool:
        """True when the noise input is a standard-normal sample scaled by theta's ``noise_q``."""
        return "noise_q" in self.theta.names

    @property
    def trim(self) -> TurnTrim:
        """The trim NLPs of the loop's model (built on first use)."""
        if self._trim is None:
            self._trim = TurnTrim(self.model)
        return self._trim

    # ------------------------------------------------------------------ pre: measure, guide, control
    @staticmethod
    def _measured(x, noise):
        """The plant state with the noise added to the yaw-rate measurement."""
        iq = STATE.index("q")
        return ca.vertcat(x[:iq], x[iq] + noise, x[iq + 1:])

    def _context(self, xm, B, t, g):
        """The control law's context (see :mod:`supercav_casadi.control.laws`)."""
        model, p = self.model, self._params(B)
        S = STATE.unpack(xm)
        m = mass_at(t, p)
        R = rotation_body_to_earth(S["phi"], S["psi"], S["theta"])
        fm = model.forces(x=xm, delta=B["applied"], memory=self.delay.read(B["buffer"], self.n_tau), t=t,
                          **self._theta_kw(B))
        return {
            "x": xm, "m": m, "mdot": p.mdot, "k_m": 1.0 if p.mass_rate_terms == "paper" else 0.0,
            "J": inertia(p), "G": gravity_force(R, m, p),
            "F_p": fm["F_planing"] if model.effects.planing else ca.DM.zeros(3),
            "M_p": fm["M_planing"] if model.effects.planing else ca.DM.zeros(3),
            "psi_d": g["psi_d"], "psi_d_dot": g["psi_d_dot"], "psi_d_ddot": g["psi_d_ddot"],
        }

    def _roll_target(self, xm, t, p):
        """The roll moment the allocation must produce: eq. (59) alone (0) leaves roll
        neutrally stable, so by default a roll-damping moment (see docs/control.md)."""
        sc, S = self.scenario, STATE.unpack(xm)
        if not sc.roll_feedback:
            return 0.0 * t
        return -inertia(p)[0] * (sc.roll_kp * S["p"] + sc.roll_kphi * S["phi"])

    def _allocation_state(self, xm, B, t, diag):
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
        xdot = self.model.dynamics(xm, B["applied"], mem, t + h, dist, *self._theta_args(B))
        return xm + h * xdot

    def _pre(self) -> ca.Function:
        xc, t, noise = self.layout.sym(), ca.SX.sym("t"), ca.SX.sym("noise")
        B = self.layout.split(xc)
        level = self._theta_entry(B, "noise_q")  # noise free: the input is a standard-normal sample
        xm = self._measured(B["plant"], noise if level is None else level * noise)
        g, guidance_next = self.guidance.law(xm, B["guidance"], t)
        # model mismatch: the controller's model and the allocation see the design vehicle
        # theta_ctrl; the noise level above and the plant (post) see the true theta
        Bc = dict(B, theta=B["theta_ctrl"]) if self.mismatch else B
        tau_d, zdot, diag = self.ctrl.law(self._context(xm, Bc, t, g), B["controller"])
        # the allocation's parameter vector (AllocationProblem.split; theta last when free)
        xa = self._allocation_state(xm, Bc, t, diag)  # predicted by the controller's own model
        P = ca.vertcat(xa, tau_d, B["applied"], self._roll_target(xa, t, self._params(Bc)), *self._theta_args(Bc))
        aux = self.aux.join(
            controller=B["controller"] + self.scenario.dt * zdot,  # explicit Euler at the control rate
            guidance=guidance_next, desired=tau_d,
            estimate=ca.vertcat(*(diag[k] for k in ESTIMATE.names)),
            surfaces=ca.vertcat(*(diag[k] for k in SURFACES.names)),
            reference=ca.vertcat(*(g[k] for k in REFERENCE.names)))
        return ca.Function("cl_pre", [xc, t, noise], [P, aux], ["xc", "t", "noise"], ["P", "aux"])

    # ------------------------------------------------------------------ post: plant, buffer, log
    def _plant_rate(self, x, delta, B, t, c):
        """The plant's x-dot at time t + c of the step (c the integrator's offset in the step: a
        number the ``rk`` plugin folds in, a symbol for a variable-step one), the cavity memory
        read at lag tau - c, the disturbances added."""
        sc = self.scenario
        mem = self.delay.read_selected(B["buffer"], self.n_tau - c / sc.dt)
        Dw, Dq = self._disturbance(B, self._params(B), t + c)
        dist = ca.vertcat(*({"D_w": Dw, "D_q": Dq}.get(n, 0.0) for n in DISTURBANCE.names))
        return self.model.dynamics(x, delta, mem, t + c, dist, *self._theta_args(B))

    def _log(self, B, A, t, delta, adiag):
        """The log row of a step (the state at its start, the deflections applied over it)."""
        model = self.model
        x = B["plant"]
        f0 = model.forces(x=x, delta=delta, memory=self.delay.read(B["buffer"], self.n_tau), t=t,
                          **self._theta_kw(B))
        tau_a, roll_a = model.actuators(x, delta, *self._theta_args(B))
        Dw0, Dq0 = self._disturbance(B, self._params(B), t)
        return LOG.join(
            desired=A["desired"], achieved=tau_a, roll=roll_a, alloc=adiag,
            planing=ca.vertcat(f0["planing_magnitude"], f0["h_p"], f0["transom_clearance"]),
            fin_efficiency=f0["fin_efficiency"], fin_offset=f0["fin_offset"],
            propulsion=ca.vertcat(f0["thrust"], f0["mass"]), disturbance=ca.vertcat(Dw0, Dq0),
            estimate=A["estimate"], surfaces=A["surfaces"], reference=A["reference"])

    def _plant_step(self):
        """The plant's advance over a step (:mod:`.plant_step`) and the layout of its held inputs."""
        sc = self.scenario
        blocks = dict(delta=DEFLECTIONS, buffer=self.delay.block)
        if self.theta.size:
            blocks["theta"] = self.theta
        held = Composite("held", **blocks, t=Layout("t", ("t",), ("s",), ("start time of the step",)))

        def rate(x, p, c):
            H = held.split(p)
            return self._plant_rate(x, H["delta"], H, H["t"], c)

        return PlantStep(rate, STATE.size, held.size, sc.dt, sc.substeps, sc.integrator), held

    def _post(self) -> ca.Function:
        step, held = self._plant_step()
        sym = ca.SX if step.compiles else ca.MX  # a variable-step integrator is a call, not SX arithmetic
        xc, t = self.layout.sym(sym), sym.sym("t")
        delta, aux, adiag = DEFLECTIONS.sym(sym), self.aux.sym(sym), ALLOC_DIAG.sym(sym)
        B, A = self.layout.split(xc), self.aux.split(aux)
        x_next = step(B["plant"], held.join(delta=delta, buffer=B["buffer"], t=t, **self._theta_kw(B)))
        carried = {"theta": B["theta"]} if self.theta.size else {}
        if self.mismatch:
            carried["theta_ctrl"] = B["theta_ctrl"]
        xc_next = self.layout.join(
            plant=x_next, applied=delta,
            controller=A["controller"], guidance=A["guidance"],
            buffer=self.delay.push(B["buffer"], self.model.cavity_record(x_next, delta, *self._theta_args(B))),
            alloc=adiag, **carried)
        return ca.Function("cl_post", [xc, t, delta, aux, adiag], [xc_next, self._log(B, A, t, delta, adiag)],
                           ["xc", "t", "delta", "aux", "alloc_diag"], ["xc_next", "log"])

    # ------------------------------------------------------------------ fast path
    def c_solver(self, build_dir=None):
        """The C solver of this loop's allocation problem, built once into ``build_dir``
        (``--build-dir``; default the cache's ``allocator/``:
        :func:`~supercav_casadi.allocation.c_solver.compiled_allocator`)."""
        key = None if build_dir is None else str(build_dir)
        if key not in self._c_alloc:
            self._c_alloc[key] = compiled_allocator(self.problem, build_dir=build_dir)
        return self._c_alloc[key]

    def alloc_sources(self, build_dir=None):
        """``(sources, checks)``: the C files the compiled step is linked with (name -> bytes) and
        their compile checks (:func:`~supercav_casadi.build.compile_library`); empty for sqpmethod."""
        if self.allocator != "c":
            return {}, {}
        return self.c_solver(build_dir).sources, LIBRARY_CHECKS

    def step_function(self, build_dir=None) -> ca.Function:
        """``cl_step(xc, u) -> (xc_next, log)`` with ``u = [t, noise]``: one
        whole step with the allocator inside (a single ca.Function); ``build_dir``:
        where the C solver it calls is built (:meth:`c_solver`)."""
        if self.allocator == "c":
            return self._step_c(build_dir)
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

    def _step_c(self, build_dir=None) -> ca.Function:
        """The step with the C solver (``supercav_alloc_opt_ext``: run-time limits from
        P, converged or real-time mode). ``alloc_ok``: status converged or clipped
        (KKT conditions met); ``alloc_stationarity``: the C's KKT stationarity."""
        xc = self.layout.sym(ca.MX)
        u = ca.MX.sym("u", 2)
        P, aux = self.pre(xc, u[0], u[1])
        d, status, adiag = self.allocate_c(P, build_dir)
        xc_next, log = self.post(xc, u[0], d, aux, adiag)
        return ca.Function("cl_step", [xc, u], [xc_next, log], ["xc", "u"], ["xc_next", "log"])

    def allocate_c(self, P, build_dir=None):
        """``(delta, status, alloc_diag)`` of the C solver for the allocation parameters P (MX),
        as the loop's step (and the generated controller) computes them. With free model
        parameters the C's theta is their entries of P's theta (``supercav_alloc_theta_ext``)."""
        pr = self.problem
        x, tau_d, dprev, roll_d = pr.split(P)
        _, ub = pr.bounds(P)
        args = [x, tau_d, dprev, roll_d, ub, float(self.rti_iter)]
        if pr.theta_model:
            args.append(ca.vertcat(*(P[AllocationProblem.n_p + i] for i in pr.theta_model)))
        name = "supercav_alloc_theta_ext" if pr.theta_model else "supercav_alloc_opt_ext"
        ext = ca.external(name, str(self.c_solver(build_dir).library))
        d, status, _, stat = ext(*args)
        _, resid, _ = pr.residuals(d, P)
        rmax = ca.mmax(ca.fabs(resid) / ca.DM(pr.scales))
        ok = (status == 0) + (status == 2)
        stat = ca.if_else(stat <= 1e300, stat, 1e300)  # finite in the state (inf before any QP, NaN if invalid)
        return d, status, ca.vertcat(stat, rmax, ok)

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

    def controller_theta(self, theta, known: bool = False) -> np.ndarray:
        """The controller's theta (``theta_ctrl``) of a run whose plant has ``theta``.

        Default (model mismatch): the controller was designed for the nominal
        vehicle of the parameter file, so the ``model`` entries (m0, sigma,
        C_x0) are nominal; the deflection limits (``bounds``: known hardware)
        and the scenario entries (the noise level and disturbance amplitude,
        which only the plant and the sensor use) are the plant's. ``known``:
        the controller knows the vehicle (theta_ctrl = theta).
        """
        th = self.theta_for(theta)
        if known:
            return th.copy()
        out = th.copy()
        for i, n in enumerate(self.theta.names):
            if FREE_PARAMETERS[n].where == "model":
                out[i] = self.theta_nominal[i]
        return out

    def initial_state(self, x0=None, delta0=None, yaw_rate=None, theta=None, theta_ctrl=None) -> np.ndarray:
        """Closed-loop state at t = 0: straight level flight at the origin unless
        ``x0`` is given; deflections of the straight-flight trim unless given;
        the delay buffer filled with the records of the steady motion of x0.

        ``theta`` (a loop with free parameters; vector or ``{name: value}``, see
        :meth:`theta_for`; default nominal): the trim and the buffer's records
        are those of the vehicle at theta (the mass and the limits change the
        trim, sigma and C_x0 the cavity), and theta is stored in the state.

        ``theta_ctrl`` (a loop built with ``mismatch=True``; vector or mapping
        of plant-layout names): the controller's vehicle, default
        :meth:`controller_theta` of theta (nominal vehicle, the plant's limits).
        The plant starts in the straight-flight trim of the true vehicle.
        """
        p = self.model.params
        th = self.theta_for(theta)
        targs = (th,) if self.theta.size else ()
        x0 = np.asarray(STATE.pack(u=p.V) if x0 is None else x0, float)
        if delta0 is None:
            delta0 = self.trim.solve(0.0, theta=th if self.theta.size else None).delta
        delta0 = np.asarray(delta0, float)
        carried = {"theta": th} if self.theta.size else {}
        if self.mismatch:
            carried["theta_ctrl"] = self.controller_theta(th) if theta_ctrl is None else self.theta_for(theta_ctrl)
        elif theta_ctrl is not None:
            raise ValueError("theta_ctrl needs a loop built with mismatch=True")
        return self.layout.join(
            plant=x0, applied=delta0, controller=self.ctrl.initial_state(),
            guidance=self.guidance.initial_state(x0, self.scenario.yaw_rate if yaw_rate is None else yaw_rate),
            buffer=self.delay.fill(lambda age: self.model.past_memory(x0, delta0, age, *targs)),
            alloc=ALLOC_DIAG.pack(alloc_ok=1.0), **carried)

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
