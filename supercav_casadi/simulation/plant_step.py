"""The plant's advance over one control step through ``casadi.integrator``.

Over a control step [t, t + dt] the plant ``x' = f(x, t; p)`` (paper eqs.
13-26 with the cavity memory of eqs. 8-12) sees held inputs ``p``: the six
deflections of the zero-order hold, the delay buffer's records (the memory at
a stage time s is read from them at lag tau - s), the free parameters and the
step's start time t. They enter the integrator as its parameters ``p``; the
integrator's own time is the offset ``s`` in the step [s].

Methods (``Scenario.integrator``):

``"rk"`` (default, the fast path)
    CasADi's fixed-step ``rk`` plugin, the classical 4th-order Runge-Kutta
    method, ``substeps`` steps of h = dt/substeps. It is built with
    ``simplify=True`` (its stage times are numbers), so it evaluates on SX and
    the closed loop stays one SX graph that generates C. Its operations are
    those of :func:`~supercav_casadi.simulation.integrator.rk4` (the stage
    times k h + {0, h/2, h/2, h}, the update x + h/6 (k1 + 2 k2 + 2 k3 + k4)):
    the runs are bit-identical to that hand-written RK4
    (tests/test_plant_step.py).
``"cvodes"``, ``"idas"``
    SUNDIALS' variable-step BDF (CVODES) or DAE (IDAS) solver over the whole
    step with tight tolerances (:data:`REFERENCE_TOLERANCES`) on the increment
    ``x - x(t)`` (so that the tolerance of a position is not 1e-10 of the
    distance flown): the reference
    the fixed-step error is measured against (docs/control.md). Not
    compiled: the loop's ``post`` becomes an MX function and runs in CasADi's
    virtual machine (``SimOptions(backend="fast-vm")`` or ``"ipopt"``).

Only the integration differs between the methods: the deflections, the
records and the linear interpolation between records (the model's own
discretisation of the memory) are the same.
"""

from __future__ import annotations

from typing import Callable

import casadi as ca

__all__ = ["INTEGRATORS", "REFERENCE_TOLERANCES", "PlantStep"]

INTEGRATORS = ("rk", "cvodes", "idas")
"""The plant integrators a scenario may name (``[simulation] integrator``, ``--integrator``)."""

REFERENCE_TOLERANCES = {"abstol": 1e-16, "reltol": 1e-10}
"""Tolerances of the variable-step reference on the increment over a control step
(absolute in the states' SI units). The absolute one is that small because it is spent
every control step: at 1e-12 the reference's horizontal position drifted 6e-10 m in 1 s of
the 20 deg/s circle, as much as the RK4 error it is to measure; at 1e-16 (and at reltol
1e-10 or 1e-12 alike) the RK4 errors at h = 1, 0.5, 0.25 ms fall 16-fold a halving."""


class PlantStep:
    """``x(t + dt)`` from ``x(t)`` and the held inputs ``p``, by one of :data:`INTEGRATORS`.

    Parameters
    ----------
    rate : callable
        ``rate(x, p, s) -> x'``: the plant's rate at offset ``s`` [s] into the
        step (CasADi SX in, SX out).
    nx, n_p : int
        Sizes of the state and of the held inputs.
    dt : float
        Control step [s].
    substeps : int
        Fixed steps per control step (``"rk"`` only; the variable-step methods
        choose their own).
    method : str
        One of :data:`INTEGRATORS`.
    """

    def __init__(self, rate: Callable, nx: int, n_p: int, dt: float, substeps: int = 1, method: str = "rk"):
        if method not in INTEGRATORS:
            raise ValueError(f"integrator must be one of {', '.join(INTEGRATORS)}, got {method!r}")
        self.method, self.dt, self.substeps = method, dt, int(substeps)
        x, s = ca.SX.sym("x", nx), ca.SX.sym("s")
        if method == "rk":
            # the held inputs and, last, the start offset of the fixed step within the control step
            p = ca.SX.sym("p", n_p + 1)
            dae = {"x": x, "p": p, "t": s, "ode": rate(x, p[:n_p], p[n_p] + s)}
            self.h = dt / self.substeps
            opts = {"number_of_finite_elements": 1, "simplify": True}
            self.fn = ca.integrator("plant_rk", "rk", dae, 0.0, self.h, opts)
        else:
            # the increment over the step, x = x0 + xi: its relative tolerance is then one of the
            # increment (a position of 375 m at reltol 1e-10 would allow 4e-8 m an internal step)
            p = ca.SX.sym("p", n_p + nx)
            x0 = p[n_p:]
            dae = {"x": x, "p": p, "t": s, "ode": rate(x0 + x, p[:n_p], s)}
            self.h = dt
            opts = dict(REFERENCE_TOLERANCES, max_num_steps=100000)
            self.fn = ca.integrator(f"plant_{method}", method, dae, 0.0, dt, opts)

    @property
    def compiles(self) -> bool:
        """True when the step is plain arithmetic (SX) that generates C."""
        return self.method == "rk"

    def __call__(self, x0, p):
        """The state one control step later (SX for ``"rk"``, MX otherwise)."""
        if self.method != "rk":
            return x0 + self.fn(x0=ca.DM.zeros(x0.shape), p=ca.vertcat(p, x0))["xf"]
        x = x0
        for k in range(self.substeps):
            # the offset k h as the hand-written RK4 computes it (a number the stages fold in)
            x = self.fn(x0=x, p=ca.vertcat(p, k * self.h))["xf"]
        return x
