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

The loop is composed of three parts: the sensor (:mod:`.sensor`, step 1),
the flight computer (:mod:`.flight_computer`, steps 2-3 as the SX function
``pre``, and the allocator back-end of step 4,
:mod:`supercav_casadi.allocation.backends`) and the plant (:mod:`.plant`,
steps 5-6 and the log as ``post``); the free parameters they read are
:class:`~.free_values.FreeValues`. The reference path calls
``pre``, Ipopt and ``post`` from Python; the fast path composes ``pre``, the
generated-able SQP allocator and ``post`` into one ``ca.Function`` (``step``),
compiles it to C and steps it over a chunk with a C loop (:mod:`.step_driver`).

The closed-loop state (:attr:`ClosedLoop.layout`, a
:class:`~supercav_casadi.layout.Composite`) has the blocks ``plant`` (the
12-state), ``applied`` (the deflections applied during the last step: the warm
start and regularisation target of the next allocation), ``controller`` (the
controller's adaptive state), ``guidance`` (the guidance law's state: the
commanded yaw rate, or the heading reference filter and the path segment),
``buffer`` (the K+1 cavity records of the delay buffer), ``alloc`` (three
allocation diagnostics of the last step), ``p_free`` (the free parameters of
the vehicle that flies, :mod:`supercav_casadi.free_params`) and ``p_free_ctrl`` (those
the controller assumes); both are constant over a run, carried from step to
step like the commanded yaw rate, and empty for the nominal loop. Nothing else is remembered between
steps, so a run is a pure function of the initial state, the times and the
noise samples.

Free parameters (``ClosedLoop(model, scenario, free=("m0", "delta_r_max"))``,
or a model built with ``free=``): ``p_free_ctrl`` is read by ``pre`` (the
controller's model: mass, inertia, gravity, planing; the allocation's
parameter vector P ends with it, so its bounds are the run-time limits) and by
the SQP (``lbx/ubx = problem.bounds(P)``); ``p_free`` by the sensor
(``noise_q`` free makes the noise input a standard-normal sample scaled by its
level) and by ``post`` (the plant, the disturbance scaled by
``dist_amplitude``). Model mismatch is a run whose two vectors differ
(:meth:`ClosedLoop.controller_p_free`); a run without passes the same values,
the default. The initial state (straight-flight trim, steady buffer fill) is
computed at the plant's p_free. The nominal loop's two blocks are empty, so it
builds exactly the expressions it built before. ``pre`` hands ``post`` the vector ``aux``
(:attr:`ClosedLoop.aux`: the controller's and guidance's next states and the
quantities of the log they computed); the log is :data:`LOG`.
"""

from __future__ import annotations

import casadi as ca
import numpy as np

from ..allocation.backends import make_backend
from ..allocation.problem import AllocationProblem
from ..allocation.trim import TurnTrim
from ..control.registry import build_law
from ..guidance.path import PlanarPath
from ..layout import MEMORY, STATE, Composite, Layout
from ..model import VehicleModel
from .delay_buffer import DelayBuffer
from .design_values import check_design_fits, controller_at, scenario_design_values
from .disturbances import disturbance_expr
from .flight_computer import FlightComputer, make_guidance
from .free_values import FreeValues
from .loop_log import ALLOC_DIAG, APPLIED, DESIRED, ESTIMATE, LOG, REFERENCE, SURFACES
from .plant import Plant
from .scenario import RUNTIME, Scenario
from .sensor import Sensor
from .trim_cache import TrimCache

__all__ = ["ClosedLoop", "LOG", "ALLOC_DIAG", "APPLIED", "disturbance_expr", "make_guidance"]


class ClosedLoop:
    """The closed loop of one vehicle and scenario, built once.

    Attributes
    ----------
    model, scenario
    ctrl : the control law (:mod:`supercav_casadi.control.laws`)
    guidance : the guidance law (:mod:`supercav_casadi.guidance.laws`)
    sensor : Sensor; computer : FlightComputer; plant_part : Plant; backend : the allocator back-end
    free_values : FreeValues (the free parameters' reads and a run's values)
    delay : DelayBuffer (K+1 cavity records)
    layout : Composite of the closed-loop state
    kept : Composite of the rows kept per step (``layout`` without the buffer)
    aux : Composite of what ``pre`` hands ``post``
    pre, post : ca.Function (SX)
    path : PlanarPath (the reference path of the run)
    n_tau : float, tau/dt; K : int, buffer length - 1
    free_layout : Layout of the free parameters (empty for the nominal loop)
    p_free_nominal : np.ndarray, p_free at the parameter file's values (noise level
        of ``scenario``, disturbance amplitude 1)
    """

    def __init__(self, model: VehicleModel, scenario: Scenario, sqp_max_iter: int = 20, free=None,
                 allocator: str | None = None, rti_iter: int = 0, roll_hold: str = "mid"):
        """Build ``pre`` and ``post`` (the commanded yaw rate, the noise and the free
        parameters p_free are run-time inputs: a compiled loop is reused across yaw
        rates, seeds and p_free).

        ``free``: names of :data:`~supercav_casadi.free_params.FREE_PARAMETERS` (default:
        those of ``model``); when they differ from ``model.free`` the model is
        rebuilt from its (nominal) parameters with ``free``.

        ``allocator``: the fast path's allocation back-end
        (:mod:`supercav_casadi.allocation.backends`): ``"c"`` (the default), the
        bounded C solver compiled into the loop (``rti_iter`` = 0 converged, n >= 1
        real-time iteration with n SQP iterations a step), or ``"sqpmethod"``,
        CasADi's sqpmethod graph (``sqp_max_iter``); it converges on fewer
        saturated targets (docs/allocation.md).

        ``roll_hold``: the state the allocation is solved at. ``"mid"`` (default):
        the measured state predicted to the middle of the control interval (one
        Euler half step of the model with the deflections of the last step), so
        that the roll equality (and the force fit) hold on average over the
        zero-order hold, not only at its start; in a steady
        state the prediction is the state itself, so eq. (59) holds unchanged.
        ``"sample"``: the measured state at the sampling instant.
        """
        if free is not None:
            free = (free,) if isinstance(free, str) else tuple(free)
            if free != model.free:
                model = VehicleModel.build(model.params, model.effects, free)
        self.model, self.scenario = model, scenario
        self.free_layout = model.free_layout
        check_design_fits(scenario, self.free_layout)
        self.free_values = FreeValues(model, scenario.noise_q, scenario_design_values(scenario, self.free_layout))
        self.p_free_nominal = self.free_values.nominal
        self._trim = None
        self.straight_trim = TrimCache(lambda th: self.trim.solve(0.0, p_free=th).delta,  # once per vehicle
                                       reads=lambda: self.trim.p_free_read)
        p, sc = model.params, scenario
        self.ctrl = build_law(sc.controller, sc.gains())
        self.guidance = make_guidance(sc, p.V)
        self.problem = AllocationProblem(model)
        self.sqp_max_iter = sqp_max_iter
        self.backend = make_backend("c" if allocator is None else allocator, self.problem, rti_iter, sqp_max_iter)
        self.allocator, self.rti_iter = self.backend.name, int(rti_iter)
        self._c_backend = None  # the C solver's builds, also for a sqpmethod loop (c_solver)
        self.n_tau = p.tau / sc.dt
        if self.n_tau < 1.0:
            raise ValueError(f"the control step dt = {sc.dt} s exceeds the cavity delay tau = {p.tau:.6g} s; "
                             "the delay buffer needs dt <= tau")
        self.delay = DelayBuffer(MEMORY, self.n_tau, sc.dt, unit=("ex_E", "ez_E"))
        self.K = self.delay.K
        self.sensor = Sensor(self.free_values)
        self.plant_part = Plant(model, sc, self.delay, self.n_tau, self.free_values)
        self.computer = FlightComputer(model, sc, self.ctrl, self.guidance, self.sensor, self.plant_part, roll_hold)
        self.roll_hold = roll_hold
        self.path = self.guidance.reference_path(sc.yaw_rate, p.V)
        self.layout = self._state_layout()
        self.kept = self.layout.select("plant", "applied", "controller", "guidance", "alloc", name="xc_kept")
        zl, gl = self.ctrl.state_layout, self.guidance.state_layout
        self.aux = Composite("aux", controller=zl, guidance=gl, desired=DESIRED, estimate=ESTIMATE,
                             surfaces=SURFACES, reference=REFERENCE)
        self.nz = zl.size
        self.pre = self.computer.pre(self.layout, self.aux)
        self.post = self.plant_part.post(self.layout, self.aux)
        self.h_p_fn = self.plant_part.h_p(self.layout)

    def _state_layout(self) -> Composite:
        blocks = dict(plant=STATE, applied=APPLIED, controller=self.ctrl.state_layout,
                      guidance=self.guidance.state_layout, buffer=self.delay.block, alloc=ALLOC_DIAG,
                      p_free=self.free_layout)
        blocks["p_free_ctrl"] = Layout("p_free_ctrl", tuple(f"{n}_ctrl" for n in self.free_layout.names),
                                      self.free_layout.units, tuple(f"controller's {d}" for d in self.free_layout.doc))
        return Composite("xc", **blocks)

    # ------------------------------------------------------------------ free parameters
    def p_free_for(self, p_free=None, scenario: Scenario | None = None) -> np.ndarray:
        """p_free of a run, checked (:meth:`FreeValues.for_run <.free_values.FreeValues.for_run>`).

        ``p_free=None``: the nominal values, with the noise level of ``scenario``
        (default the loop's). A mapping ``{name: value}`` changes those entries
        from nominal. The nominal loop takes no p_free (ValueError if one is given).
        """
        return self.free_values.for_run(p_free, None if scenario is None else scenario.noise_q)

    def controller_p_free(self, p_free, known: bool = False) -> np.ndarray:
        """The controller's p_free (``p_free_ctrl``) of a run whose plant has ``p_free``
        (:meth:`FreeValues.controller <.free_values.FreeValues.controller>`): by default
        the nominal vehicle with the plant's deflection limits, noise and disturbance;
        ``known``: p_free itself."""
        return self.free_values.controller(p_free, known)

    @property
    def noise_scaled(self) -> bool:
        """True when the noise input is a standard-normal sample scaled by p_free's ``noise_q``."""
        return self.sensor.scaled

    @property
    def trim(self) -> TurnTrim:
        """The trim NLPs of the loop's model (built on first use)."""
        if self._trim is None:
            self._trim = TurnTrim(self.model)
        return self._trim

    # ------------------------------------------------------------------ fast path
    def c_solver(self, build_dir=None):
        """The C solver of this loop's allocation problem, built once into ``build_dir``
        (``--build-dir``; default the cache's ``allocator/``:
        :func:`~supercav_casadi.allocation.c_solver.compiled_allocator`)."""
        if self._c_backend is None:
            self._c_backend = self.backend if self.allocator == "c" else make_backend("c", self.problem)
        return self._c_backend.solver(build_dir)

    def alloc_sources(self, build_dir=None):
        """``(sources, checks)``: the C files the compiled step is linked with (name -> bytes) and
        their compile checks (:func:`~supercav_casadi.build.compile_library`); empty for sqpmethod."""
        return self.backend.sources(build_dir)

    def step_function(self, build_dir=None) -> ca.Function:
        """``cl_step(xc, u) -> (xc_next, log)`` with ``u = [t, noise]``: one
        whole step with the allocator inside (a single ca.Function); ``build_dir``:
        where the C solver it calls is built (:meth:`c_solver`)."""
        xc = self.layout.sym(ca.MX)
        u = ca.MX.sym("u", 2)
        P, aux = self.pre(xc, u[0], u[1])
        d, _, adiag = self.backend.allocate(P, self.layout.split(xc)["applied"], build_dir)
        xc_next, log = self.post(xc, u[0], d, aux, adiag)
        return ca.Function("cl_step", [xc, u], [xc_next, log], ["xc", "u"], ["xc_next", "log"])

    def allocate_c(self, P, build_dir=None):
        """``(delta, status, alloc_diag)`` of the C solver for the allocation parameters P (MX),
        as the loop's step (and the generated controller) computes them. With free model
        parameters the C's p_free is their entries of P's p_free (``supercav_alloc_solve_ext``)."""
        if self.allocator != "c":
            raise ValueError("allocate_c needs a loop built with allocator='c'")
        return self.backend.allocate(P, None, build_dir)

    def controller_graph(self, x_meas, t, blocks: dict, build_dir=None):
        """The controller alone, as the generated controller runs it: ``(delta, status, next)``.

        ``x_meas`` (12, MX) the measured state, ``t`` [s]; ``blocks`` the controller's
        memory by closed-loop block name (``applied``, ``controller``, ``guidance``,
        ``buffer``); ``next`` the ``controller`` and ``guidance`` blocks of the next step.
        No sensor noise (the measurement is given) and the C allocator (:meth:`allocate_c`).
        """
        xc = self.layout.join(plant=x_meas, applied=blocks["applied"], controller=blocks["controller"],
                              guidance=blocks["guidance"], buffer=blocks["buffer"],
                              alloc=ca.MX.zeros(self.layout.block_size("alloc")),
                              p_free=ca.MX(self.free_layout.size, 1), p_free_ctrl=ca.MX(self.free_layout.size, 1))
        P, aux = self.pre(xc, t, 0.0)
        d, status, _ = self.allocate_c(P, build_dir)
        A = self.aux.split(aux)
        return d, status, {"controller": A["controller"], "guidance": A["guidance"]}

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

    def initial_state(self, x0=None, delta0=None, yaw_rate=None, p_free=None, p_free_ctrl=None) -> np.ndarray:
        """Closed-loop state at t = 0: straight level flight at the origin unless
        ``x0`` is given; deflections of the straight-flight trim unless given;
        the delay buffer filled with the records of the steady motion of x0.

        ``p_free`` (a loop with free parameters; vector or ``{name: value}``, see
        :meth:`p_free_for`; default nominal): the trim and the buffer's records
        are those of the vehicle at p_free (the mass and the limits change the
        trim, sigma and C_x0 the cavity), and p_free is stored in the state.

        ``p_free_ctrl`` (vector or mapping of the same names): the free parameters
        the controller assumes, default p_free itself (no model mismatch; for the
        nominal vehicle with the plant's limits pass :meth:`controller_p_free` of
        p_free). The plant starts in the straight-flight trim of the true vehicle.
        """
        p = self.model.params
        th = self.p_free_for(p_free)
        th_ctrl = th if p_free_ctrl is None else self.p_free_for(p_free_ctrl)
        x0 = np.asarray(STATE.pack(u=p.V) if x0 is None else x0, float)
        if delta0 is None:
            delta0 = self.straight_trim(th)
        delta0 = np.asarray(delta0, float)
        return self.layout.join(
            plant=x0, applied=delta0, controller=controller_at(self.scenario, self.free_layout, th_ctrl,
                                                               self.ctrl).initial_state(),
            guidance=self.guidance.initial_state(x0, self.scenario.yaw_rate if yaw_rate is None else yaw_rate),
            buffer=self.delay.fill(lambda age: self.model.past_memory(x0, delta0, age, th)),
            alloc=ALLOC_DIAG.pack(alloc_ok=1.0), p_free=th, p_free_ctrl=th_ctrl)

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
