"""The control laws of Sections 3.1-3.3 as CasADi expressions.

Every law receives a *context* dict of symbols (measured state, references,
model quantities) and, if adaptive, its own state vector; it returns the
desired generalized forces ``tau_d = (F_h, M_h, F_L, M_L)`` (what the six
actuators must produce, the input of the allocation, eq. 58) and the time
derivative of its state. Forces in N, moments in N m, body frame.

Context keys: ``x`` (measured 12-state), ``m`` [kg], ``mdot`` [kg/s], ``k_m``
(1 for the paper's mass-rate terms), ``J`` (J_xx, J_yy, J_zz), ``G`` (gravity,
body), ``F_p``, ``M_p`` (planing force and moment at the current state),
``psi_d``, ``psi_d_dot``, ``psi_d_ddot`` [rad, rad/s, rad/s^2].

Notes on the paper's equations (see docs/control.md):

* (29)/(51) yaw moment, (31)/(52) sway force, (36) pitch moment, (40) heave
  force, each with the model's non-actuator forces (planing, gravity, the
  rigid-body omega x v and gyroscopic terms) compensated as the paper does;
  the roll-rate terms of omega x v (zero when p = 0) are kept for 6-DOF.
* (40) is used with ``+ m v_d-dot`` (the paper's sign on v_d-dot is a slip;
  v_d = 0 in every study).
* (49) is used as the standard law ``eps-hat-dot = +|S|/lambda`` (the printed
  minus sign makes the gain shrink and go negative).
"""

from __future__ import annotations


import casadi as ca
import numpy as np

from ..layout import STATE, Layout
from .gains import PIDGains, RBFGains, SMCGains
from .registry import CONTROLLERS as _KINDS
from .registry import build_law
from .robust_rbf import RobustRBFEstimator, RobustRBFGains

__all__ = ["switch", "LongitudinalSMC", "LateralSMC", "RBFNetwork", "PaperRBFEstimator", "RBFNNController",
           "SMCController", "PIDController", "CONTROLLERS", "make_controller", "rbfnn_law", "rbfnn_robust_law",
           "smc_law", "pid_law"]


def switch(s, gains: SMCGains):
    """sgn(s) (eq. 28) or the boundary-layer saturation of Section 4.2."""
    if gains.switching == "sgn":
        return ca.sign(s)
    d = gains.boundary_layer
    return ca.fmin(ca.fmax(s / d, -1.0), 1.0)


def _kin(x):
    S = STATE.unpack(x)
    phi, theta = S["phi"], S["theta"]
    q, r = S["q"], S["r"]
    psi_dot = (q * ca.cos(phi) - r * ca.sin(phi)) / ca.cos(theta)
    theta_dot = q * ca.sin(phi) + r * ca.cos(phi)
    return S, psi_dot, theta_dot


class LongitudinalSMC:
    """Pitch (33)-(36) and heave (38)-(40) stabiliser: theta -> 0, v -> 0."""

    def __init__(self, gains: SMCGains):
        self.g = gains

    def law(self, ctx):
        g = self.g
        S, _, theta_dot = _kin(ctx["x"])
        m, J = ctx["m"], ctx["J"]
        e_theta = S["theta"]
        S_theta = theta_dot + g.C_theta * e_theta
        # J_zz r-dot = M_L + M_pz - (omega x J omega)_z
        gyro_z = S["p"] * S["q"] * (J[1] - J[0])
        M_L = J[2] * (-g.k_theta * S_theta - g.eps_theta * switch(S_theta, g) - g.C_theta * theta_dot) \
            - ctx["M_p"][2] + gyro_z
        e_v = S["v"]
        F_L = (-m * g.k_v * e_v - ctx["G"][1] - ctx["F_p"][1] + m * (S["u"] * S["r"] - S["p"] * S["w"])
               + ctx["k_m"] * ctx["mdot"] * S["v"])
        return F_L, M_L, S_theta


class LateralSMC:
    """Yaw (25)-(29)/(51) and sway (31)/(52) sliding-mode laws."""

    def __init__(self, gains: SMCGains):
        self.g = gains

    def law(self, ctx, eps_psi, eps_w, mdot_est, D_q=0.0, D_w=0.0):
        """Returns (F_h, M_h, S_psi, e_w, e_q)."""
        g = self.g
        S, psi_dot, _ = _kin(ctx["x"])
        m, J = ctx["m"], ctx["J"]
        theta = S["theta"]
        e_psi_dot = psi_dot - ctx["psi_d_dot"]
        e_psi = ca.atan2(ca.sin(S["psi"] - ctx["psi_d"]), ca.cos(S["psi"] - ctx["psi_d"]))
        S_psi = e_psi_dot + g.C_psi * e_psi
        gyro_y = S["r"] * S["p"] * (J[0] - J[2])
        M_h = (J[1] * ca.cos(theta) * (ctx["psi_d_ddot"] - g.C_psi * e_psi_dot - eps_psi * switch(S_psi, g)
                                      - g.k_psi * S_psi - S["q"] * S["r"] * ca.sin(theta) / ca.cos(theta) ** 2)
               - ctx["M_p"][1] - J[1] * D_q + gyro_y)
        e_w = S["w"]
        F_h = (ctx["k_m"] * mdot_est * S["w"] - ctx["F_p"][2] - ctx["G"][2] - m * (S["u"] * S["q"] - S["p"] * S["v"])
               - m * g.k_w * e_w - m * eps_w * switch(e_w, g) - m * D_w)
        e_q = S["q"] - ctx["psi_d_dot"] * ca.cos(theta)
        return F_h, M_h, S_psi, e_w, e_q


class RBFNetwork:
    """Gaussian RBF network ``D-hat = W^T zeta(x)``, eqs. (44)-(45)."""

    def __init__(self, centers, width: float, dim: int):
        self.c = np.asarray(centers, float)
        self.b = width if isinstance(width, (ca.SX, ca.MX)) else float(width)  # a symbol: a design variable
        self.dim = dim
        self.n = len(self.c)

    def zeta(self, xin):
        """Hidden-layer outputs (n x 1) for an input of length ``dim``."""
        out = []
        for cj in self.c:
            d2 = 0
            for i in range(self.dim):
                d2 = d2 + (xin[i] - cj) ** 2
            out.append(ca.exp(-d2 / (2.0 * self.b**2)))
        return ca.vertcat(*out)


class PaperRBFEstimator:
    """The paper's D_q and D_w networks, eqs. (44)-(46), for :class:`RBFNNController` (kind ``rbfnn``).

    Seven Gaussians of the scenario's centres and width on the raw inputs
    ``[e_q, e_q-dot]`` (D-hat_q) and ``[e_w]`` (D-hat_w), unnormalised, adapted
    by eq. (46). Its part of the adaptive state: W_q, then W_w.
    """

    kind = "rbfnn"

    def __init__(self, rbf: RBFGains):
        self.rbf = rbf
        self.net_q = RBFNetwork(rbf.centers, rbf.width, 2)
        self.net_w = RBFNetwork(rbf.centers, rbf.width, 1)
        self.nq = self.nw = len(rbf.centers)
        self.derivative_filter_s = rbf.derivative_filter_s

    def estimate(self, W_q, W_w, e_q, e_q_dot, w):
        """``(D-hat_q, D-hat_w, basis)`` at the raw errors; ``basis`` is what :meth:`rates` needs."""
        zq = self.net_q.zeta([e_q, e_q_dot])
        zw = self.net_w.zeta([w])
        return ca.dot(W_q, zq), ca.dot(W_w, zw), (zq, zw)

    def rates(self, W_q, W_w, basis, S_psi, e_w, cth):
        """``(W_q-dot, W_w-dot)`` of eq. (46)."""
        zq, zw = basis
        rb = self.rbf
        return S_psi * zq / (rb.gamma_q * cth), e_w * zw / rb.gamma_w


class _Base:
    kind = "base"
    state_layout = Layout("z", (), (), ())

    def initial_state(self) -> np.ndarray:
        return np.zeros(self.state_layout.size)


class RBFNNController(_Base):
    """RBFNN adaptive sliding mode (Sections 3.3 and 4.2) with a disturbance estimator.

    The yaw and sway laws (51), (52) with D-hat_q, D-hat_w from the estimator,
    the switching-gain laws (49), the mass-rate estimate (53) and the
    longitudinal stabiliser (36), (40). ``estimator``: the paper's networks
    (:class:`PaperRBFEstimator`, the default; kind ``rbfnn``) or
    :class:`~.robust_rbf.RobustRBFEstimator` (kind ``rbfnn_robust``); the
    controller's kind is the estimator's. Adaptive state: the estimator's
    weights W_q and W_w, eps_psi-hat [rad/s^2], eps_w-hat [m/s^2] (49), tau-hat
    [kg/s] (53), and the filter state [rad/s] that differentiates e_q (time
    constant: the estimator's ``derivative_filter_s``).
    """

    def __init__(self, smc: SMCGains, rbf: RBFGains, estimator=None):
        self.smc, self.rbf = smc, rbf
        self.est = estimator if estimator is not None else PaperRBFEstimator(rbf)
        self.kind = self.est.kind
        self.lat = LateralSMC(smc)
        self.lon = LongitudinalSMC(smc)
        nq, nw = self.est.nq, self.est.nw
        names = (tuple(f"W_q{j}" for j in range(nq)) + tuple(f"W_w{j}" for j in range(nw))
                 + ("eps_psi_hat", "eps_w_hat", "tau_hat", "e_q_filt"))
        units = ("rad/s^2",) * nq + ("m/s^2",) * nw + ("rad/s^2", "m/s^2", "kg/s", "rad/s")
        self.state_layout = Layout("z", names, units, ("adaptive state",) * len(names))

    def initial_state(self) -> np.ndarray:
        z = np.zeros(self.state_layout.size)
        z[self.state_layout.index("eps_psi_hat")] = self.smc.eps_psi
        z[self.state_layout.index("eps_w_hat")] = self.smc.eps_w
        return z

    def law(self, ctx, z):
        L, est, rb = self.state_layout, self.est, self.rbf
        nq, nw = est.nq, est.nw
        W_q, W_w = z[0:nq], z[nq:nq + nw]
        eps_psi, eps_w = z[L.index("eps_psi_hat")], z[L.index("eps_w_hat")]
        tau_hat, e_q_f = z[L.index("tau_hat")], z[L.index("e_q_filt")]
        S = STATE.unpack(ctx["x"])
        cth = ca.cos(S["theta"])
        e_q = S["q"] - ctx["psi_d_dot"] * cth
        e_q_dot = (e_q - e_q_f) / est.derivative_filter_s
        D_q, D_w, basis = est.estimate(W_q, W_w, e_q, e_q_dot, S["w"])
        F_h, M_h, S_psi, e_w, _ = self.lat.law(ctx, eps_psi, eps_w, tau_hat, D_q, D_w)
        F_L, M_L, S_theta = self.lon.law(ctx)
        Wq_dot, Ww_dot = est.rates(W_q, W_w, basis, S_psi, e_w, cth)
        zdot = ca.vertcat(
            Wq_dot, Ww_dot,
            ca.fabs(S_psi) / rb.lambda_q,
            ca.fabs(e_w) / rb.lambda_w,
            -S["w"] * e_w / (rb.rho * ctx["m"]),
            e_q_dot,
        )
        diag = {"S_psi": S_psi, "S_theta": S_theta, "e_w": e_w, "e_q": e_q, "D_q_hat": D_q, "D_w_hat": D_w}
        return ca.vertcat(F_h, M_h, F_L, M_L), zdot, diag


class SMCController(_Base):
    """Plain sliding mode (29), (31), (36), (40): no disturbance estimate,
    fixed switching gains, the nominal mass rate."""

    kind = "smc"

    def __init__(self, smc: SMCGains):
        self.smc = smc
        self.lat = LateralSMC(smc)
        self.lon = LongitudinalSMC(smc)

    def law(self, ctx, z):
        F_h, M_h, S_psi, e_w, e_q = self.lat.law(ctx, self.smc.eps_psi, self.smc.eps_w, ctx["mdot"])
        F_L, M_L, S_theta = self.lon.law(ctx)
        diag = {"S_psi": S_psi, "S_theta": S_theta, "e_w": e_w, "e_q": e_q, "D_q_hat": 0.0, "D_w_hat": 0.0}
        return ca.vertcat(F_h, M_h, F_L, M_L), ca.DM.zeros(0, 1), diag


class PIDController(_Base):
    """Classic PID on the yaw rate q -> q_d. The lateral force is the
    centripetal force of the commanded turn, ``F_h = -m u q_d``, with no sway
    feedback and no planing compensation; the longitudinal stabiliser is the
    sliding-mode one (36), (40)."""

    kind = "pid"

    def __init__(self, pid: PIDGains, smc: SMCGains, filter_s: float = 0.01):
        self.pid, self.smc = pid, smc
        self.lon = LongitudinalSMC(smc)
        self.filter_s = filter_s
        self.state_layout = Layout("z", ("int_e_q", "e_q_filt"), ("rad", "rad/s"), ("integral of e_q", "filter"))

    def law(self, ctx, z):
        S = STATE.unpack(ctx["x"])
        J = ctx["J"]
        e_q = S["q"] - ctx["psi_d_dot"] * ca.cos(S["theta"])
        e_q_dot = (e_q - z[1]) / self.filter_s
        g = self.pid
        M_h = J[1] * (-g.K_p * e_q - g.K_i * z[0] - g.K_d * e_q_dot)
        F_L, M_L, S_theta = self.lon.law(ctx)
        e_psi = S["psi"] - ctx["psi_d"]
        diag = {"S_psi": e_q, "S_theta": S_theta, "e_w": S["w"], "e_q": e_q, "D_q_hat": 0.0, "D_w_hat": 0.0,
                "e_psi": e_psi}
        # lateral force: the centripetal force of the commanded turn, no sway feedback
        F_h = -ctx["m"] * S["u"] * ctx["psi_d_dot"] * ca.cos(S["theta"])
        return ca.vertcat(F_h, M_h, F_L, M_L), ca.vertcat(e_q, e_q_dot), diag


CONTROLLERS = _KINDS
"""Controller kinds (a live view of :data:`~.registry.LAWS`): the paper's RBFNN-SMC, the same law
with the estimator of :mod:`.robust_rbf`, plain SMC and the PID baseline."""


def rbfnn_law(smc: SMCGains, rbf: RBFGains) -> RBFNNController:
    """Kind ``rbfnn`` (:data:`~.registry.LAWS`): the RBFNN-SMC with the paper's networks."""
    return RBFNNController(smc, rbf, PaperRBFEstimator(rbf))


def rbfnn_robust_law(smc: SMCGains, rbf: RBFGains, robust: RobustRBFGains) -> RBFNNController:
    """Kind ``rbfnn_robust``: the RBFNN-SMC with the estimator of :mod:`.robust_rbf` (the
    switching-gain and mass-rate laws read ``[rbf]``)."""
    return RBFNNController(smc, rbf, RobustRBFEstimator(robust))


def smc_law(smc: SMCGains) -> SMCController:
    """Kind ``smc``: plain sliding mode."""
    return SMCController(smc)


def pid_law(pid: PIDGains, smc: SMCGains) -> PIDController:
    """Kind ``pid``: the PID baseline with the sliding-mode longitudinal stabiliser."""
    return PIDController(pid, smc)


def make_controller(kind: str, smc: SMCGains, rbf: RBFGains, pid: PIDGains, robust=None):
    """The controller of a built-in kind from the four gains tables (``robust``: the
    :class:`~.robust_rbf.RobustRBFGains` of ``rbfnn_robust``, default its defaults);
    :func:`~.registry.build_law` builds any registered kind from ``{table: gains}``."""
    return build_law(kind, {"smc": smc, "rbf": rbf, "pid": pid, "rbf_robust": robust or RobustRBFGains()})
