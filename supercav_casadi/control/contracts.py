"""What the closed loop requires of a control law, a guidance law and an allocator back-end.

The closed loop (:mod:`supercav_casadi.simulation.closed_loop`) composes the
three; each is a small class, and these :class:`typing.Protocol` s say what it
must offer. A new law, guidance or back-end satisfies its protocol and adds its
name to the factory that builds it (``make_controller``, ``make_guidance``,
``make_backend``); nothing in the loop changes.

The dictionaries the parts exchange are contracts too, their keys declared
here: :data:`LAW_CONTEXT` (what the loop gives a law), :data:`LAW_DIAG` (what
a law must return beside ``tau_d``: the loop logs them and the allocation
predicts its state with the estimates) and :data:`GUIDANCE_OUTPUTS` (what a
guidance law must return). The loop checks both outputs when it builds its
step and names a missing key.

This module is on the control floor: it imports nothing above it, so the
simulation may import it and control never imports simulation.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any, Protocol, runtime_checkable

import numpy as np

from ..layout import Layout

__all__ = ["LAW_CONTEXT", "LAW_DIAG", "GUIDANCE_OUTPUTS", "ControlLaw", "GuidanceLaw", "AllocatorBackend",
           "check_outputs"]

LAW_CONTEXT = ("x", "m", "mdot", "k_m", "J", "G", "F_p", "M_p", "psi_d", "psi_d_dot", "psi_d_ddot")
"""Keys of the context a law receives: the measured 12-state ``x``, mass ``m`` [kg], ``mdot`` [kg/s],
``k_m`` (1 for the paper's mass-rate terms, else 0), ``J`` = (J_xx, J_yy, J_zz) [kg m^2], gravity ``G``
[N, body], planing force ``F_p`` [N] and moment ``M_p`` [N m] (body), and the guidance references
``psi_d`` [rad], ``psi_d_dot`` [rad/s], ``psi_d_ddot`` [rad/s^2]."""

LAW_DIAG = ("D_w_hat", "D_q_hat", "S_psi", "e_w", "e_q")
"""Keys a law's diagnostics must hold: the disturbance estimates D_w-hat [m/s^2] and D_q-hat [rad/s^2]
(0 for a law without an estimator; the allocation's half-step prediction uses them), the yaw sliding
surface S_psi [rad/s] (eq. 27), the sway error e_w [m/s] and the yaw-rate error e_q [rad/s]."""

GUIDANCE_OUTPUTS = ("psi_d", "psi_d_dot", "psi_d_ddot", "cross_track", "segment")
"""Keys a guidance law must return: the desired yaw [rad] and its two rates [rad/s, rad/s^2], the
cross-track error [m] (0 without a path) and the active path segment (0 without a path)."""


@runtime_checkable
class ControlLaw(Protocol):
    """A control law (paper Section 3): the desired generalized forces and its adaptive state's rate.

    Attributes
    ----------
    kind : str
        The scenario's ``controller`` name of the law.
    state_layout : Layout
        The adaptive state z (empty for a static law); the closed-loop state carries it.
    """

    kind: str
    state_layout: Layout

    def initial_state(self) -> np.ndarray:
        """z at t = 0."""

    def law(self, ctx: Mapping[str, Any], z) -> tuple[Any, Any, Mapping[str, Any]]:
        """``(tau_d, zdot, diag)``: tau_d = (F_h [N], M_h [N m], F_L [N], M_L [N m]) in the body frame,
        the rate of z (the loop integrates it with explicit Euler at the control rate) and the
        diagnostics, which hold at least :data:`LAW_DIAG`. ``ctx`` holds :data:`LAW_CONTEXT`."""


@runtime_checkable
class GuidanceLaw(Protocol):
    """A guidance law: the heading reference from the measured state and the law's own state.

    Attributes
    ----------
    kind : str
        The scenario's ``guidance`` name (``"yaw_rate"``: the state is the commanded yaw rate,
        which the generated controller takes as its command input).
    state_layout : Layout
        The guidance state, carried by the closed-loop state.
    """

    kind: str
    state_layout: Layout

    def initial_state(self, x0, yaw_rate: float) -> np.ndarray:
        """The guidance state at t = 0 for the plant state ``x0`` and the commanded yaw rate [rad/s]."""

    def law(self, x, s, t) -> tuple[Mapping[str, Any], Any]:
        """``(outputs, s_next)``: :data:`GUIDANCE_OUTPUTS` at time t [s] and the state of the next step."""

    def reference_path(self, yaw_rate: float, speed: float):
        """The :class:`~supercav_casadi.guidance.path.PlanarPath` the run is measured against."""


@runtime_checkable
class AllocatorBackend(Protocol):
    """How the loop's step solves the allocation NLP (eqs. 58-59) for the six deflections.

    Attributes
    ----------
    name : str
        ``"c"`` or ``"sqpmethod"`` (``ClosedLoop(allocator=...)``).
    """

    name: str

    def sources(self, build_dir=None) -> tuple[dict, dict]:
        """``(sources, checks)``: C files the compiled step links with and their compile checks."""

    def allocate(self, P, applied, build_dir=None) -> tuple[Any, Any, Any]:
        """``(delta [rad] (6), status, alloc_diag)`` for the allocation parameters P (MX), warm-started
        at the ``applied`` deflections; alloc_diag = (stationarity, max scaled residual, ok 1/0);
        status 0 converged, 1 not, 2 clipped, 3 invalid input."""


def check_outputs(what: str, out: Mapping[str, Any], required: tuple[str, ...]) -> None:
    """ValueError naming the keys of ``required`` missing from ``out`` (a law's or guidance's output)."""
    missing = [k for k in required if k not in out]
    if missing:
        raise ValueError(f"{what} must return {list(required)}; missing {missing}")
