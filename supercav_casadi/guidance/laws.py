"""Guidance laws: the desired heading psi_d and its derivatives, as CasADi expressions.

Like the controllers of :mod:`supercav_casadi.control.laws`, a guidance law is
a small class with an explicit state (``state_layout``, ``initial_state``) and
one method, ``law(x, s, t) -> (out, s_next)``, from the measured plant state,
its state and the time to

* ``out``: a dict of ``psi_d``, ``psi_d_dot``, ``psi_d_ddot`` [rad, rad/s,
  rad/s^2] for the control law, and ``cross_track`` [m] and ``segment`` for
  the log;
* ``s_next``: its state one control step ``dt`` later.

Laws: :class:`YawRateGuidance` (psi_d = Omega t, paper Sections 4.1-4.2) and
:class:`LOSGuidance` (line of sight on a planar path with a second-order
heading reference filter, Section 4.3; see docs/control.md).
"""

from __future__ import annotations

import casadi as ca
import numpy as np

from ..layout import STATE, Layout
from .path import PlanarPath
from .preview import CurvaturePreview

__all__ = ["YawRateGuidance", "LOSGuidance", "wrap_angle"]


def wrap_angle(a):
    """The angle ``a`` wrapped to (-pi, pi]."""
    return ca.atan2(ca.sin(a), ca.cos(a))


class YawRateGuidance:
    """A constant commanded yaw rate: psi_d = Omega t (Sections 4.1-4.2).

    The command Omega is the law's state (constant over the run), so one
    compiled closed loop serves every yaw rate.
    """

    kind = "yaw_rate"
    state_layout = Layout("guidance", ("yaw_rate_cmd",), ("rad/s",), ("commanded yaw rate Omega",))

    def initial_state(self, x0, yaw_rate: float) -> np.ndarray:
        return np.array([float(yaw_rate)])

    def law(self, x, s, t):
        Om = self.state_layout.unpack(s)["yaw_rate_cmd"]
        out = {"psi_d": Om * t, "psi_d_dot": Om + 0.0 * t, "psi_d_ddot": 0.0 * t, "cross_track": 0.0 * t,
               "segment": 0.0 * t}
        return out, s

    @staticmethod
    def reference_path(yaw_rate: float, speed: float) -> PlanarPath:
        """The circle flown at ``yaw_rate`` and ``speed`` (the reference of the cross-track metric)."""
        return PlanarPath.circle(yaw_rate, speed)


class LOSGuidance:
    """Line of sight on a planar path, smoothed by a heading reference filter (Section 4.3).

    The line-of-sight heading ``chi + atan(e / lookahead)`` of the active
    segment drives a critically damped (for ``zeta = 1``) second-order filter
    with the path's curvature feed-forward ``kappa V``; its output psi_r is
    psi_d. The filter advances by semi-implicit Euler at the control step; the
    active segment advances when the vehicle's projection passes its end.

    With a curvature preview (``preview`` = L > 0 m, :mod:`.preview`) the
    path's heading, curvature and curvature rate are those of its curvature
    averaged over [S - L, S + L] at the projection's arc length S, all three
    fed to the filter consistently:
    ``psi_LOS = chi_p + atan(e / lookahead)``, feed-forwards ``kappa_p V`` and
    ``(d kappa_p / dS) V^2``, so that the filter passes the previewed heading
    through unchanged and only smooths the line-of-sight correction. The
    cross-track error e stays the distance to the path itself.

    Parameters
    ----------
    path : PlanarPath
    speed : float, the vehicle speed V [m/s] (curvature feed-forward)
    lookahead : float [m]
    omega, zeta : float, filter natural frequency [rad/s] and damping
    dt : float, control step [s]
    preview : float, the preview distance L [m]; 0: none (the curvature steps at each join)
    preview_on : bool, optional
        Whether the law has the preview (default ``preview > 0``); given when ``preview`` is a
        symbol (a design variable), whose law has the preview of its scenario.

    The settings may be CasADi symbols (design variables: one build for every value).
    """

    kind = "los"
    state_layout = Layout(
        "guidance", ("psi_r", "psi_r_dot", "active_segment"), ("rad", "rad/s", "1"),
        ("heading reference (filter output)", "its rate", "index of the active path segment"))

    def __init__(self, path: PlanarPath, speed: float, lookahead: float, omega: float, zeta: float, dt: float,
                 preview: float = 0.0, preview_on: bool | None = None):
        self.path, self.V = path, speed
        self.lookahead, self.omega, self.zeta, self.dt = lookahead, omega, zeta, dt
        on = preview > 0.0 if preview_on is None else preview_on
        self.preview = CurvaturePreview(path, preview) if on else None

    def initial_state(self, x0, yaw_rate: float = 0.0) -> np.ndarray:
        """The filter at rest on the initial heading, on the first segment."""
        return self.state_layout.pack(psi_r=np.asarray(x0, float)[STATE.index("psi")])

    def reference_path(self, yaw_rate: float, speed: float) -> PlanarPath:
        """The path followed (whatever the yaw rate and speed)."""
        return self.path

    def _select(self, X, Z, seg):
        """Cross-track error, path heading and curvature feed-forward of the active segment, 1 if it
        ends, and the arc length of the projection from the path start."""
        segs = self.path.segments
        e_sel = chi_sel = ff_sel = adv = S_sel = 0.0
        start = 0.0
        for k, sg in enumerate(segs):
            s_k, e_k, chi_k = sg.project(X, Z)
            on = ca.fabs(seg - k) < 0.5
            e_sel = e_sel + on * e_k
            chi_sel = chi_sel + on * chi_k
            ff_sel = ff_sel + on * sg.curvature * self.V
            S_sel = S_sel + on * (start + s_k)
            start += sg.length
            if k < len(segs) - 1:
                adv = adv + on * (s_k >= sg.length)
        return e_sel, chi_sel, ff_sel, adv, S_sel

    def law(self, x, s, t):
        S, G = STATE.unpack(x), self.state_layout.unpack(s)
        psi_r, psi_r_dot, seg = G["psi_r"], G["psi_r_dot"], G["active_segment"]
        e_sel, chi_sel, ff_sel, adv, S_sel = self._select(S["x_E"], S["z_E"], seg)
        w, zt = self.omega, self.zeta
        if self.preview is None:
            psi_los = chi_sel + ca.atan(e_sel / self.lookahead)
            acc = w * w * wrap_angle(psi_los - psi_r) + 2 * zt * w * (ff_sel - psi_r_dot)
        else:
            dchi, dkappa, dkappa_ds = self.preview.terms(S_sel, seg)
            psi_los = chi_sel + dchi + ca.atan(e_sel / self.lookahead)
            acc = (w * w * wrap_angle(psi_los - psi_r) + 2 * zt * w * (ff_sel + dkappa * self.V - psi_r_dot)
                   + dkappa_ds * self.V * self.V)
        out = {"psi_d": psi_r, "psi_d_dot": psi_r_dot, "psi_d_ddot": acc, "cross_track": e_sel, "segment": seg}
        r_dot_next = psi_r_dot + self.dt * acc
        return out, ca.vertcat(psi_r + self.dt * r_dot_next, r_dot_next, seg + adv)
