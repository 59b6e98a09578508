"""An RBFNN disturbance estimator that cannot collapse (controller kind ``rbfnn_robust``).

The paper's network (:class:`~.laws.RBFNNController`, eqs. 44-46) feeds the
raw ``[e_q, e_q-dot]`` [rad/s, rad/s^2] to seven Gaussians of width 0.1 placed
on the diagonal of [-1, 1]^2. On the Section 4.3 path the filtered e_q-dot
moves by more than the width within a few steps, every basis output falls to
~0, and ``D-hat = W^T zeta`` with it, although the weights still hold the
disturbance (docs/control.md, "Estimator collapse"). This estimator keeps the
structure of eqs. (44)-(46) (a Gaussian network adapted by the sliding
surface, the same sliding-mode laws around it) and changes four things, each
of the first four removes one route to a collapse, the fifth a windup:

1. *Inputs scaled to their operating ranges and clipped*: ``x_i = sat(e_i /
   s_i)`` with ``s_i`` the range an input spans in flight, so the input stays
   inside the hull of the centres whatever the noise does.
2. *Centres on a grid* covering [-1, 1] in each input (tensor product, the
   width a spacing wide): every input has a field nearby, off the diagonal too.
3. *Normalised basis* ``zeta-bar_j = zeta_j / sum_k zeta_k``: D-hat is a convex
   combination of the weights, so moving the input cannot take it to 0; it
   moves only between the weights of neighbouring fields.
4. *Consensus leakage and projection* of the weights,

   ``W-dot_j = zeta-bar_j S / (gamma cos p_free) - sigma (W_j - D-hat)``,

   each held at ``|W_j| <= W_max`` (the component pushing outward is dropped).
5. *Adaptation only inside the operating range*: the first term is multiplied
   by ``g = exp(-|x_raw - sat(x_raw)|^2 / 2b^2)``, 1 while the scaled input is
   inside the centres' hull and ~0 far outside it. A saturated spin-up (e_q
   of tens of deg/s, sway of metres per second) is no disturbance to learn;
   the paper's network does not learn there either (no field reaches it), but
   loses its estimate, while this one keeps it (D-hat is still the convex
   combination of the weights) and resumes when the input is back.
   At a fixed input ``sum_j zeta-bar_j (W_j - D-hat) = 0``, so the leakage
   does not change D-hat (no bias, unlike sigma-modification towards 0); it
   pulls the weights of the fields not visited towards the estimate, so their
   spread (the most a jump of the input can change D-hat by) stays small, and
   the projection bounds every weight.

Units: D-hat_q [rad/s^2], D-hat_w [m/s^2] (as the paper's network: the
accelerations the laws (51), (52) subtract, multiplied by J_yy and m).
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass

import casadi as ca
import numpy as np

from .gains import gains_table

__all__ = ["RobustRBFGains", "ROBUST_TABLE", "NormalizedRBF", "RobustRBFEstimator", "project"]


@dataclass(frozen=True)
class RobustRBFGains:
    """Gains of the ``rbfnn_robust`` estimator (scenario table ``[rbf_robust]``; ours, not the paper's).

    Attributes
    ----------
    e_q_scale : e_q [rad/s] mapped to 1 (0.1 rad/s = 5.7 deg/s: the largest
        yaw-rate errors on the Section 4.3 path are ~2-5 deg/s)
    e_q_dot_scale : e_q-dot [rad/s^2] mapped to 1 (1 rad/s^2: the filtered
        derivative spans ~+-0.5 rad/s^2 on the path, its noise ~0.04)
    e_w_scale : e_w = w [m/s] mapped to 1 (0.05 m/s; the sway stays within
        0.012 m/s on the path and 0.002 m/s in the disturbed circle after its
        spin-up, whose 2 m/s of saturated sway the gate keeps out of the weights)
    centers : centre positions in each scaled input; the grid is their tensor
        product (25 fields for D_q, 5 for D_w by default)
    width : Gaussian width b in scaled units (0.5, one spacing: neighbouring
        fields overlap at exp(-1/2) = 0.61)
    gamma_q, gamma_w : weight-law constants of eq. (46) on the normalised basis.
        At a fixed input the estimate obeys ``D-hat-dot = |zeta-bar|^2 S / gamma``
        and the surface ``S-dot = -k S + (D - D-hat)`` (k = k_psi, k_w of
        ``[smc]``, 10 1/s), so the estimation error has the dynamics
        ``s^2 + k s + g`` with ``g = |zeta-bar(0)|^2 / gamma`` at the operating
        point (the input 0). gamma is set so that ``g = k^2`` (the estimate as
        fast as the surface it learns from, damping 1/2): it tracks a disturbance
        varying at omega with an error of about ``k omega / g = omega / k`` of its
        amplitude (3 % for the 0.3 rad/s of Section 4.2, 2 % for the 0.2 rad/s of
        D_q1). With the default grid ``|zeta-bar_q(0)|^2 = 0.08255`` and
        ``|zeta-bar_w(0)|^2 = 0.2873``: gamma_q = 0.000825, gamma_w = 0.00287
        (the paper's network has g = 32 for D_q, an error of 9 %)
    leak : consensus leakage sigma [1/s]: the weights relax to D-hat with
        time constant 1/sigma
    weight_bound_q : projection bound W_max of the D_q weights [rad/s^2]
        (20: the largest D_q of the studies is 3.5 rad/s^2, 14.2 in the
        acceleration reading of the disturbance units)
    weight_bound_w : projection bound of the D_w weights [m/s^2] (10: the
        largest D_w is 0.26 m/s^2, 6 in the acceleration reading)
    derivative_filter_s : time constant [s] of the filter that gives e_q-dot
        (as the paper's network: 0.1 s)
    """

    e_q_scale: float = 0.1
    e_q_dot_scale: float = 1.0
    e_w_scale: float = 0.05
    centers: tuple = (-1.0, -0.5, 0.0, 0.5, 1.0)
    width: float = 0.5
    gamma_q: float = 0.000825
    gamma_w: float = 0.00287
    leak: float = 2.0
    weight_bound_q: float = 20.0
    weight_bound_w: float = 10.0
    derivative_filter_s: float = 0.1


ROBUST_TABLE = gains_table("rbf_robust", RobustRBFGains, {
    "e_q_scale": ("rad/s", "e_q mapped to 1"), "e_q_dot_scale": ("rad/s^2", "e_q-dot mapped to 1"),
    "e_w_scale": ("m/s", "e_w = w mapped to 1"), "centers": ("", "centres in each scaled input"),
    "width": ("", "Gaussian width in scaled units"), "gamma_q": ("", "weight-law constant of eq. (46), D_q"),
    "gamma_w": ("", "weight-law constant of eq. (46), D_w"), "leak": ("1/s", "consensus leakage"),
    "weight_bound_q": ("rad/s^2", "projection bound of the D_q weights"),
    "weight_bound_w": ("m/s^2", "projection bound of the D_w weights"),
    "derivative_filter_s": ("s", "time constant of the e_q-dot filter")})
"""The scenario table ``[rbf_robust]`` (:func:`~supercav_casadi.control.gains.gains_table`)."""


class NormalizedRBF:
    """Normalised Gaussian network on a grid of centres: ``D-hat = W^T zeta-bar(x)``.

    ``zeta-bar_j = exp(-|x - c_j|^2 / 2b^2) / sum_k exp(-|x - c_k|^2 / 2b^2)``
    for an input ``x`` already scaled and clipped to the hull of the centres
    (so the sum is at least 1 at a centre and never below exp(-h^2/4b^2)^dim,
    h the largest spacing: no division by a small number).
    """

    def __init__(self, centers, width: float, dim: int):
        self.grid = np.array(list(itertools.product(np.asarray(centers, float), repeat=dim)))
        self.b = width if isinstance(width, (ca.SX, ca.MX)) else float(width)  # a symbol: a design variable
        self.dim = dim
        self.n = len(self.grid)
        self.lo, self.hi = float(np.min(centers)), float(np.max(centers))

    def scaled(self, raw, scales):
        """The input clipped to the hull of the centres after dividing by its scales."""
        return [ca.fmin(ca.fmax(r / s, self.lo), self.hi) for r, s in zip(raw, scales)]

    def gate(self, raw, scales):
        """``exp(-|x - sat(x)|^2 / 2b^2)`` of the scaled input x: 1 inside the centres' hull,
        -> 0 outside it (the adaptation gate of the module docstring, item 5)."""
        d2 = 0
        for r, s in zip(raw, scales):
            x = r / s
            d2 = d2 + (x - ca.fmin(ca.fmax(x, self.lo), self.hi)) ** 2
        return ca.exp(-d2 / (2.0 * self.b**2))

    def zeta(self, xin):
        """Normalised hidden-layer outputs (n x 1), summing to 1."""
        g = []
        for c in self.grid:
            d2 = 0
            for i in range(self.dim):
                d2 = d2 + (xin[i] - c[i]) ** 2
            g.append(ca.exp(-d2 / (2.0 * self.b**2)))
        g = ca.vertcat(*g)
        return g / ca.sum1(g)


def project(W, Wdot, bound: float):
    """Weight projection: drop the outward part of W-dot for a weight at ``|W| >= bound``."""
    out = ca.logic_and(ca.fabs(W) >= bound, W * Wdot > 0)
    return ca.if_else(out, 0.0, Wdot)


class RobustRBFEstimator:
    """The estimator of this module, for :class:`~.laws.RBFNNController` (kind ``rbfnn_robust``).

    The sliding-mode laws (51), (52), (36), (40), the switching-gain laws (49)
    and the mass-rate estimate (53) around it are the controller's (the
    paper's); only the networks D-hat_q (input ``[e_q, e_q-dot]``) and D-hat_w
    (input ``[e_w]``) differ from the paper's. Its part of the adaptive state:
    W_q (grid of the two inputs), then W_w.
    """

    kind = "rbfnn_robust"

    def __init__(self, gains: RobustRBFGains):
        self.g = gains
        self.net_q = NormalizedRBF(gains.centers, gains.width, 2)
        self.net_w = NormalizedRBF(gains.centers, gains.width, 1)
        self.nq, self.nw = self.net_q.n, self.net_w.n
        self.derivative_filter_s = gains.derivative_filter_s

    def basis(self, e_q, e_q_dot, e_w):
        """``(zeta-bar_q, zeta-bar_w)`` of the raw errors (works on numbers and symbols)."""
        g = self.g
        xq = self.net_q.scaled([e_q, e_q_dot], [g.e_q_scale, g.e_q_dot_scale])
        xw = self.net_w.scaled([e_w], [g.e_w_scale])
        return self.net_q.zeta(xq), self.net_w.zeta(xw)

    def gates(self, e_q, e_q_dot, e_w):
        """The adaptation gates ``(g_q, g_w)`` of the raw errors (1 inside the operating range)."""
        g = self.g
        return (self.net_q.gate([e_q, e_q_dot], [g.e_q_scale, g.e_q_dot_scale]),
                self.net_w.gate([e_w], [g.e_w_scale]))

    def weight_rates(self, W, zeta, surface, gamma, bound, gate=1.0):
        """W-dot of one network: eq. (46) on the normalised basis (times the gate), consensus
        leakage, projection."""
        D = ca.dot(W, zeta)
        raw = gate * surface * zeta / gamma - self.g.leak * (W - D)
        return project(W, raw, bound), D

    def estimate(self, W_q, W_w, e_q, e_q_dot, w):
        """``(D-hat_q, D-hat_w, basis)`` at the raw errors; ``basis`` is what :meth:`rates` needs."""
        zq, zw = self.basis(e_q, e_q_dot, w)
        return ca.dot(W_q, zq), ca.dot(W_w, zw), (zq, zw, e_q, e_q_dot, w)

    def rates(self, W_q, W_w, basis, S_psi, e_w, cth):
        """``(W_q-dot, W_w-dot)``: :meth:`weight_rates` of each network with its gate."""
        g = self.g
        zq, zw, e_q, e_q_dot, w = basis
        gq, gw = self.gates(e_q, e_q_dot, w)
        Wq_dot, _ = self.weight_rates(W_q, zq, S_psi / cth, g.gamma_q, g.weight_bound_q, gq)
        Ww_dot, _ = self.weight_rates(W_w, zw, e_w, g.gamma_w, g.weight_bound_w, gw)
        return Wq_dot, Ww_dot
