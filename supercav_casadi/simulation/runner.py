"""Run a closed loop: the Ipopt reference path or the compiled fast path.

``simulate(model, scenario, SimOptions(backend="fast"))`` returns a :class:`SimResult`.

* ``backend="ipopt"``: Python steps ``pre``, :class:`IpoptAllocator`, ``post``.
* ``backend="fast"``: the whole step (with the SQP allocator inside) generated as C and
  stepped over chunks by a C loop (:mod:`.step_driver`), compiled with gcc -O3 (``build.CC_FLAGS``)
  and loaded by :mod:`supercav_casadi.build` (per-user cache, or
  ``build_dir``; the library name carries a hash of the generated code, so a
  changed model never reuses an old library).
* ``backend="fast-vm"``: the step mapped over the chunk with ``mapaccum``, evaluated by
  CasADi's virtual machine (no compiler needed; slower).

A loop with free parameters (``ClosedLoop(model, scenario, free=(...))``)
runs any p_free on one compiled library: ``simulate(..., p_free=..., closed_loop=cl,
runner=fr)``; p_free travels in the closed-loop state, so ``FastRunner.run``
takes it in ``xc0 = cl.initial_state(p_free=...)`` (docs/control.md).

A failed allocation never ends a run (the best feasible deflections are used
and the failure is counted). A NaN state stops the run with a message and
keeps everything computed before it.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from pathlib import Path

import casadi as ca
import numpy as np

from ..allocation.ipopt_allocator import IpoptAllocator
from ..allocation.problem import REACH_TOL
from ..layout import DEFLECTIONS, STATE
from ..model import VehicleModel
from . import fpenv, tabular
from .closed_loop import LOG, ClosedLoop
from .estimator_health import health_summary
from .events import (LOSS_OF_CONTROL_RATE_RAD_S, allocation_failed, allocation_saturated, allocation_unmet,
                     loss_of_control_index, run_events)
from .scenario import Scenario
from .sim_options import SimOptions
from .step_driver import DrivenChunk, compile_driven

__all__ = ["SimResult", "Diagnostics", "diagnose", "allocation_failed", "allocation_saturated", "allocation_unmet",
           "loss_of_control_index", "simulate", "SimOptions", "summarize", "FastRunner", "REACH_TOL", "LOSS_OF_CONTROL_RATE_RAD_S"]


@dataclass(frozen=True)
class Diagnostics:
    """What a run's series say about its health, computed once per result.

    Attributes
    ----------
    failed : (N,) bool, per-step failed allocations (:func:`.events.allocation_failed`:
        not converged or non-finite; a saturated best fit is not one)
    loss_index : int or None, index into ``t`` where control was lost
        (:func:`.events.loss_of_control_index`)
    saturated : (N,) bool or None, per-step saturated best fits (:func:`.events.allocation_saturated`)
    """

    failed: np.ndarray
    loss_index: int | None
    saturated: np.ndarray | None = None

    @property
    def n_failed(self) -> int:
        """Number of failed allocation steps."""
        return int(np.sum(self.failed))


def diagnose(x: np.ndarray, log: np.ndarray, stopped: str = "") -> Diagnostics:
    """The :class:`Diagnostics` of a run's states, log and stop reason."""
    failed, saturated = allocation_failed(log), allocation_saturated(log)
    return Diagnostics(failed=failed, loss_index=loss_of_control_index(x, failed | saturated, stopped),
                       saturated=saturated)


@dataclass
class SimResult:
    """Time series and summary of one run.

    Attributes
    ----------
    t : (N+1,) times [s] of the states
    x : (N+1, 12) plant states
    delta : (N+1, 6) deflections applied over the step that ends at t
    adaptive : (N+1, nz) controller adaptive states
    log : (N, len(LOG)) per-step quantities at the step start (LOG layout)
    summary : dict (see :func:`summarize`)
    stopped : str, "" or why the run ended early
    path_xz : (M, 2) reference path sampled every metre (X, Z), or None
    diagnostics : Diagnostics, computed from x, log and stopped when the
        result is made (see :func:`diagnose`)
    """

    t: np.ndarray
    x: np.ndarray
    delta: np.ndarray
    adaptive: np.ndarray
    log: np.ndarray
    summary: dict = field(default_factory=dict)
    stopped: str = ""
    path_xz: np.ndarray | None = None
    diagnostics: Diagnostics | None = field(default=None, repr=False)

    def __post_init__(self):
        if self.diagnostics is None:
            self.diagnostics = diagnose(self.x, self.log, self.stopped)

    def series(self, name: str) -> np.ndarray:
        """A LOG, STATE or DEFLECTIONS column by name."""
        if name in LOG.names:
            return self.log[:, LOG.index(name)]
        if name in DEFLECTIONS.names:
            return self.delta[:, DEFLECTIONS.index(name)]
        return self.x[:, STATE.index(name)]

    # a DataFrame and an xarray Dataset of the series (units from the layouts), a quick plot
    to_pandas, to_xarray, plot = tabular.to_pandas, tabular.to_xarray, tabular.plot


def _noise(scenario: Scenario, n: int, standard: bool = False) -> np.ndarray:
    """The noise input of a run: samples of N(0, noise_q^2) from the seed, or with
    ``standard`` the standard-normal samples of the same stream (a loop whose
    noise level is free scales them; ``normal(0, s)`` is ``s * standard_normal``
    bit for bit, so both give the same measured yaw rate)."""
    rng = np.random.default_rng(scenario.seed)
    if scenario.noise_q == 0.0:
        return np.zeros(n)
    return rng.standard_normal(n) if standard else rng.normal(0.0, scenario.noise_q, n)


# The model's range of validity: past it (a transom buried deeper than its own
# radius, the body tumbling) the formulas of Section 2 mean nothing, so a run
# that gets there is stopped and says so rather than integrating nonsense.
VALIDITY = {"max_abs_rate_rad_s": 10.0, "max_abs_vw_m_s": 15.0, "max_abs_theta_rad": 1.2, "max_h_p_over_R_b": 1.0}

# Loss of control: events.LOSS_OF_CONTROL_RATE_RAD_S (imported above, one definition).


def _first_invalid(cl, X: np.ndarray, L: np.ndarray, h_p_last: float = 0.0):
    """First row of the closed-loop states X (after each step) outside the model's validity.

    ``L`` is the log of the same steps (row k: the state before X[k]), so the
    planing immersion of X[k] is L[k+1]; that of the last row is ``h_p_last``.
    """
    x = X[:, : STATE.size]
    R_b = cl.model.params.R_b
    checks = [
        (np.any(~np.isfinite(X), axis=1), "the state became NaN/inf"),
        (np.max(np.abs(x[:, STATE.slice("p", "r")]), axis=1) > VALIDITY["max_abs_rate_rad_s"],
         f"a body rate exceeded {VALIDITY['max_abs_rate_rad_s']} rad/s"),
        (np.max(np.abs(x[:, STATE.slice("v", "w")]), axis=1) > VALIDITY["max_abs_vw_m_s"],
         f"the heave or sway velocity exceeded {VALIDITY['max_abs_vw_m_s']} m/s"),
        (np.abs(x[:, STATE.index("theta")]) > VALIDITY["max_abs_theta_rad"],
         f"|pitch| exceeded {VALIDITY['max_abs_theta_rad']} rad"),
    ]
    hp = np.r_[L[1:, LOG.index("h_p")], h_p_last] if len(L) == len(X) else np.full(len(X), h_p_last)
    checks.append((hp > VALIDITY["max_h_p_over_R_b"] * R_b,
                   "the transom was immersed deeper than the body radius (planing model out of range)"))
    first, why = None, ""
    for mask, reason in checks:
        if mask.any():
            i = int(np.argmax(mask))
            if first is None or i < first:
                first, why = i, reason
    return first, why


def _raise_if_interrupt(exc: RuntimeError) -> None:
    """CasADi's virtual machine reports Ctrl-C as a RuntimeError: turn it back into the interrupt it is."""
    if "KeyboardInterrupt" in str(exc):
        raise KeyboardInterrupt from None


class FastRunner:
    """The compiled (or VM) chunk function of one closed loop."""

    def __init__(self, cl: ClosedLoop, chunk: int = 1000, compiled: bool = True,
                 build_dir: str | Path | None = None, progress=None):
        if compiled and cl.scenario.integrator != "rk":
            raise ValueError(f"integrator {cl.scenario.integrator!r} (a variable-step reference) is not compiled: "
                             "use path='fast-vm' or 'ipopt'")
        self.cl, self.chunk = cl, chunk
        self.step = cl.step_function(build_dir)
        acc = self.step.mapaccum(f"cl_acc{chunk}", chunk)
        # return the end state and only the rows worth keeping (not the delay buffer):
        # converting the full state history to numpy would cost more than computing it
        xc0 = ca.MX.sym("xc0", cl.layout.size)
        U = ca.MX.sym("U", 2, chunk)
        Xf, L = acc(xc0, U)
        keep = [int(i) for i in cl.keep_rows]
        fn = ca.Function(f"cl_chunk{chunk}", [xc0, U], [Xf[:, chunk - 1], Xf[keep, :], L],
                         ["xc0", "U"], ["xc_end", "X", "log"])
        self.fn = fn  # the VM path; the compiled path calls the library directly (no ca.external load)
        self.compiled = bool(compiled)
        if compiled:
            sources, checks = cl.alloc_sources(build_dir)
            # the step and a C loop over it, not the mapaccum chunk (step_driver: the same numbers, no history);
            # the chunk is an argument of the loop, not in its name: runs of any length share one library
            self.library = compile_driven(self.step, "cl_loop", build_dir, progress=progress, label="the closed loop",
                                          extra_sources=sources, checks=checks)
            self._direct = DrivenChunk(self.library, cl.layout.size, keep, LOG.size, chunk)

    def _steps(self, xc, times, noise):
        """Step by step (after a chunk failed to evaluate): (X kept rows, LOG, reason or "", last full state)."""
        Xs, Ls = [], []
        keep = self.cl.keep_rows
        for t, nz in zip(times, noise):
            try:
                xn, log = self.step(xc, ca.DM([t, nz]))
            except RuntimeError as exc:
                _raise_if_interrupt(exc)
                return (np.array(Xs).reshape(-1, len(keep)), np.array(Ls).reshape(-1, LOG.size),
                        f"the step failed to evaluate ({str(exc).splitlines()[0][:120]}); the state was probably NaN/inf",
                        xc)
            xn = np.array(xn).ravel()
            if not np.all(np.isfinite(xn)):
                return (np.array(Xs).reshape(-1, len(keep)), np.array(Ls).reshape(-1, LOG.size),
                        "the state became NaN/inf", xc)
            Xs.append(xn[keep])
            Ls.append(np.array(log).ravel())
            xc = ca.DM(xn)
        return np.array(Xs).reshape(-1, len(keep)), np.array(Ls).reshape(-1, LOG.size), "", xc

    def run(self, xc0, times, noise, progress=None):
        """Advance from xc0 over len(times) steps. Returns (X (N, n), LOG (N, nlog), stopped)."""
        fpenv.reset()  # the default rounding and denormal modes, whatever ran before (docs/control.md)
        n = len(times)
        Xs, Ls = [], []
        xc = ca.DM(xc0)
        stopped = ""
        for k0 in range(0, n, self.chunk):
            m = min(self.chunk, n - k0)
            U = np.zeros((2, self.chunk))
            U[0, :m] = times[k0:k0 + m]
            U[1, :m] = noise[k0:k0 + m]
            if m < self.chunk:  # pad with the last time; the padded steps are discarded
                U[0, m:] = times[k0 + m - 1] if m else 0.0
            try:
                if self.compiled:
                    # the compiled chunk called directly on numpy buffers (no DM conversions:
                    # they cost more than the steps' own arithmetic)
                    xc_end, X, L = self._direct(np.asarray(xc, float).ravel(), U, m)
                else:
                    xc_end, X, L = self.fn(xc, ca.DM(U))
                    X, L = X.full(), L.full()
            except RuntimeError as exc:
                _raise_if_interrupt(exc)
                # the VM raises where compiled code would return NaN: redo the chunk step by step
                X, L, stopped, xc = self._steps(xc, times[k0:k0 + m], noise[k0:k0 + m])
                Xs.append(X)
                Ls.append(L)
                if stopped:
                    stopped = f"stopped at t = {times[k0 + len(X)] + self.cl.scenario.dt:.4f} s: {stopped}"
                    break
                continue
            X = X.T[:m]
            L = L.T[:m]
            hp_last = float(self.cl.h_p_fn(xc_end, times[k0 + m - 1] + self.cl.scenario.dt)) if m == self.chunk else 0.0
            bad, why = _first_invalid(self.cl, X, L, hp_last)
            if bad is not None:
                Xs.append(X[:bad])
                Ls.append(L[:bad])
                stopped = f"stopped at t = {times[k0 + bad] + self.cl.scenario.dt:.4f} s: {why}"
                break
            Xs.append(X)
            Ls.append(L)
            xc = xc_end
            if progress:
                progress(k0 + m, n)
        X = np.vstack(Xs) if Xs else np.zeros((0, len(self.cl.keep_rows)))
        L = np.vstack(Ls) if Ls else np.zeros((0, LOG.size))
        return X, L, stopped


def _run_ipopt(cl: ClosedLoop, xc0, times, noise, progress=None):
    alloc = IpoptAllocator(cl.model)
    scales = alloc.problem.scales
    xc = np.asarray(xc0, float)
    Xs, Ls = [], []
    stopped = ""
    n = len(times)
    for k, (t, nz) in enumerate(zip(times, noise)):
        P, aux = cl.pre(xc, t, nz)
        P = np.array(P).ravel()
        x, tau_d, delta_prev, roll_d = alloc.problem.split(P)
        r = alloc.solve(x, tau_d, delta_prev, roll_d=roll_d)
        solver_ok = r.status in ("converged", "unreachable")
        diag = [0.0 if solver_ok else 1.0,
                float(np.max(np.abs(r.residual) / scales)) if np.all(np.isfinite(r.residual)) else float("nan"),
                1.0 if solver_ok else 0.0]
        xn, log = cl.post(xc, t, r.delta, aux, diag)
        xn = np.array(xn).ravel()
        hp = float(cl.h_p_fn(xn, t + cl.scenario.dt)) if np.all(np.isfinite(xn)) else 0.0
        bad, why = _first_invalid(cl, xn[None, :], np.zeros((0, LOG.size)), hp)
        if bad is not None:
            stopped = f"stopped at t = {t + cl.scenario.dt:.4f} s: {why}"
            break
        Ls.append(np.array(log).ravel())
        Xs.append(xn)
        xc = xn
        if progress and (k + 1) % 200 == 0:
            progress(k + 1, n)
    X = np.array(Xs)[:, cl.keep_rows] if Xs else np.zeros((0, len(cl.keep_rows)))
    return X, np.array(Ls), stopped


def summarize(cl: ClosedLoop, res: SimResult, wall: float, scenario: Scenario | None = None) -> dict:
    """Summary numbers of a run (SI; angles in degrees where the key says so).

    ``scenario`` is the one that was run (the closed loop may be shared by
    runs that differ in seed or yaw rate); default ``cl.scenario``.
    """
    sc = scenario or cl.scenario
    x = res.x
    X, Z = x[:, STATE.index("x_E")], x[:, STATE.index("z_E")]
    ct = cl.path_for(sc).distance_to(X, Z, extend_end=True)  # flown past the end: still its cross-track
    L = res.log
    lg = lambda k: L[:, LOG.index(k)] if len(L) else np.zeros(0)  # noqa: E731
    resid = lg("alloc_residual")
    finite_resid = resid[np.isfinite(resid)]
    q = x[:, STATE.index("q")]
    return {
        "controller": sc.controller,
        "guidance": sc.guidance,
        "yaw_rate_command_deg_s": math.degrees(sc.yaw_rate) if sc.guidance == "yaw_rate" else None,
        "disturbance": sc.disturbance,
        "disturbance_units": sc.disturbance_units,
        "noise_q_deg_s": math.degrees(sc.noise_q),
        "seed": sc.seed,
        "max_cross_track_m": float(np.max(ct)) if len(ct) else float("nan"),
        "rmse_cross_track_m": float(np.sqrt(np.mean(ct**2))) if len(ct) else float("nan"),
        "final_yaw_rate_deg_s": float(math.degrees(q[-1])) if len(q) else float("nan"),
        "max_abs_roll_rate_deg_s": float(np.degrees(np.max(np.abs(x[:, STATE.index("p")])))) if len(x) else float("nan"),
        "max_abs_pitch_deg": float(np.degrees(np.max(np.abs(x[:, STATE.index("theta")])))) if len(x) else float("nan"),
        "max_abs_sway_m_s": float(np.max(np.abs(x[:, STATE.index("w")]))) if len(x) else float("nan"),
        "planing_time_fraction": float(np.mean(lg("h_p") > 0.0)) if len(L) else float("nan"),
        **run_events(res.t, x, L, res.stopped, res.diagnostics.loss_index),  # events.EVENT_KEYS
        "allocation_steps": int(len(L)),
        "max_allocation_residual": float(np.max(finite_resid)) if len(finite_resid) else float("nan"),
        "sim_time_s": float(res.t[-1]) if len(res.t) else 0.0,
        "wall_time_s": float(wall),
        "stopped": res.stopped,
    } | health_summary(res.t[: len(L)], q[: len(L)], {k: lg(k) for k in ("D_q_hat", "D_q", "D_w_hat", "D_w", "segment",
                       "psi_d_dot")}, sc.guidance, cl.path_for(sc), cl.model.params.V, sc.yaw_rate)


def simulate(model: VehicleModel, scenario: Scenario, options: SimOptions | None = None,
             closed_loop: ClosedLoop | None = None, runner: FastRunner | None = None, p_free=None, free=None,
             p_free_ctrl=None) -> SimResult:
    """Simulate one scenario; ``options`` (:class:`~.sim_options.SimOptions`): the back-end
    (see the module docstring), x0, the build folder, progress, chunk.

    ``p_free``: the free parameters of the run (a vector in the loop's p_free
    layout or ``{name: value}``; default nominal) on a loop with free
    parameters: ``closed_loop`` (and ``runner``) built with ``free=(...)``, or
    ``free`` here to build one. p_free's ``noise_q``, when free, overrides the
    scenario's noise level (the summary reports the level that was run).
    ``p_free_ctrl``: the free parameters the controller assumes (default p_free: no model
    mismatch; :meth:`ClosedLoop.controller_p_free` gives the nominal vehicle's).
    """
    opt = SimOptions() if options is None else options
    if not isinstance(opt, SimOptions):
        raise TypeError(f"options must be a SimOptions, got {type(opt).__name__}")
    fpenv.reset()  # before the trim: the whole run in the default floating-point modes
    cl = closed_loop or ClosedLoop(model, scenario, free=free)
    if closed_loop is not None:
        closed_loop.check_fits(scenario)
    th = cl.p_free_for(p_free, scenario)
    if cl.noise_scaled:
        scenario = scenario.with_(noise_q=float(th[cl.free_layout.index("noise_q")]))
    if cl.free_layout.size and opt.backend == "ipopt":
        raise ValueError("backend='ipopt' does not take free parameters (its allocator uses the nominal model); "
                         "use backend='fast' or 'fast-vm'")
    n = scenario.n_steps
    times = np.arange(n) * scenario.dt
    noise = _noise(scenario, n, standard=True) if cl.noise_scaled else _noise(scenario, n)
    xc0 = cl.initial_state(opt.x0, yaw_rate=scenario.yaw_rate, p_free=th, p_free_ctrl=p_free_ctrl)
    t0 = time.perf_counter()
    if opt.backend == "ipopt":
        X, L, stopped = _run_ipopt(cl, xc0, times, noise, opt.progress)
    else:
        fr = runner or FastRunner(cl, chunk=min(opt.chunk, n), compiled=(opt.backend == "fast"),
                                 build_dir=opt.build_dir, progress=opt.build_progress)
        X, L, stopped = fr.run(xc0, times, noise, opt.progress)
    wall = time.perf_counter() - t0
    Xall = np.vstack([xc0[None, cl.keep_rows], X])
    res = SimResult(
        t=np.arange(len(Xall)) * scenario.dt,
        x=cl.plant(Xall), delta=cl.deflections(Xall), adaptive=cl.adaptive(Xall), log=L[: len(X)],
        stopped=stopped, path_xz=cl.path_for(scenario).sample(1.0),
    )
    res.summary = summarize(cl, res, wall, scenario)
    if cl.free_layout.size:
        res.summary["theta"] = dict(zip(cl.free_layout.names, map(float, th)))
    return res
