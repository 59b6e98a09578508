"""Curvature preview of a planar path: its curvature averaged over a window of arc length.

A path of lines and arcs has a curvature kappa(S) that steps at each segment
join (S: arc length from the path start [m]). No vehicle can follow such a
path exactly: its yaw rate V kappa would have to step, with an infinite yaw
acceleration. The preview replaces kappa by its moving average over the
window [S - L, S + L] (L the preview distance, ``[guidance] preview_m``):

    kappa_p(S) = 1/(2L) int_{S-L}^{S+L} kappa(sigma) dsigma
               = kappa_0 + sum_j dkappa_j ramp(u_j),   u_j = (S - S_j)/(2L) + 1/2,

with S_j the arc length at join j, ``dkappa_j`` the step of the curvature
there and ``ramp(u) = clip(u, 0, 1)``: a linear ramp from L before to L after
each join (a clothoid transition), superposed where windows overlap, so any
path of lines and arcs is covered. Its heading chi_p(S) = chi(0) + int_0^S
kappa_p is the moving average of the path heading; it differs from the
heading chi(S) only within L of a join, by

    chi_p - chi = sum_j dkappa_j 2L B(u_j),   B(u) = u^2/2 (u <= 1/2), (1 - u)^2/2 (u >= 1/2),

zero outside the window, dkappa_j L / 4 at the join (continuous, with a
continuous first derivative kappa_p - kappa away from the join). On a segment
farther than L from every join the preview changes nothing: chi_p = chi,
kappa_p = kappa, d kappa_p / dS = 0.

The guidance (:class:`~supercav_casadi.guidance.laws.LOSGuidance`) evaluates
the preview at the arc length of the vehicle's projection on its active
segment and adds the differences to that segment's heading and curvature: the
sums below subtract each step ``dkappa_j`` already taken by the active
segment (index ``seg >= j``), so the previewed heading and curvature are the
same functions of S whichever of the two segments at a join is active.
"""

from __future__ import annotations

import casadi as ca
import numpy as np

from .path import PlanarPath

__all__ = ["CurvaturePreview"]


class CurvaturePreview:
    """The moving average of a path's curvature over ``[S - L, S + L]``.

    Parameters
    ----------
    path : PlanarPath
    half_width : float
        The preview distance L [m], > 0 (or a CasADi symbol: a design variable).

    Attributes
    ----------
    starts : ndarray, arc length at the start of each segment [m]
    joins : ndarray, arc length S_j of each join j = 1 .. n-1 [m]
    steps : ndarray, the curvature step kappa_j - kappa_{j-1} at each join [1/m]
    """

    def __init__(self, path: PlanarPath, half_width: float):
        symbolic = isinstance(half_width, (ca.SX, ca.MX))
        if not symbolic and not half_width > 0:
            raise ValueError(f"preview half-width must be > 0 m, got {half_width!r}")
        self.L = half_width if symbolic else float(half_width)
        lengths = np.array([sg.length for sg in path.segments])
        kappa = np.array([sg.curvature for sg in path.segments])
        self.starts = np.concatenate([[0.0], np.cumsum(lengths)[:-1]])
        self.joins = self.starts[1:]
        self.steps = np.diff(kappa)

    def _u(self, S, j):
        return (S - self.joins[j]) / (2.0 * self.L) + 0.5

    def terms(self, S, seg):
        """Differences of the previewed path from the active segment at arc length S.

        Parameters
        ----------
        S : arc length of the vehicle's projection from the path start [m]
            (the active segment's start plus its along-track distance)
        seg : index of the active segment (a float, as in the guidance state)

        Returns
        -------
        dchi : chi_p(S) minus the active segment's heading at S [rad]
        dkappa : kappa_p(S) minus the active segment's curvature [1/m]
        dkappa_ds : d kappa_p / dS [1/m^2] (a step at each window edge)
        """
        dchi = dkappa = dkappa_ds = 0.0 * S
        two_L = 2.0 * self.L
        for j, dk in enumerate(self.steps):
            if dk == 0.0:
                continue  # a join of two equal curvatures previews nothing
            u = self._u(S, j)
            r = ca.fmin(ca.fmax(u, 0.0), 1.0)
            integral = two_L * (0.5 * r * r + ca.fmax(u - 1.0, 0.0))  # int of ramp over S up to S
            taken = seg > j + 0.5  # the active segment already includes this step
            dchi = dchi + dk * (integral - taken * (S - self.joins[j]))
            dkappa = dkappa + dk * (r - taken)
            dkappa_ds = dkappa_ds + dk * (u > 0.0) * (u < 1.0) / two_L
        return dchi, dkappa, dkappa_ds

    def heading_offset(self, S) -> np.ndarray:
        """chi_p(S) - chi(S) on floats (the path's own heading at S): the preview's
        bump ``sum_j dkappa_j 2L B(u_j)`` (for tests and figures)."""
        S = np.asarray(S, float)
        out = np.zeros_like(S)
        for j, dk in enumerate(self.steps):
            u = (S - self.joins[j]) / (2.0 * self.L) + 0.5
            b = np.where(u <= 0.5, 0.5 * u * u, 0.5 * (1.0 - u) ** 2)
            out = out + dk * 2.0 * self.L * np.where((u > 0.0) & (u < 1.0), b, 0.0)
        return out
