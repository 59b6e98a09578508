"""Gains of the controllers, with the paper's values as defaults.

Loaded from the ``[smc]``, ``[rbf]`` and ``[pid]`` tables of a scenario file
(``models/scenarios/*.toml``), declared by :func:`gains_table` (:mod:`~supercav_casadi.schema`):
a key that is absent takes the default, an unknown key or a non-positive gain
is refused in one line naming the file, the table and the key.
"""

from __future__ import annotations

from dataclasses import dataclass, fields

from ..schema import Key, Table

__all__ = ["SMCGains", "RBFGains", "PIDGains", "gains_table", "SMC_TABLE", "RBF_TABLE", "PID_TABLE"]


@dataclass(frozen=True)
class SMCGains:
    """Sliding-mode gains, Sections 3.1-3.2 and 4.1 (C = k = 10, eps = 0.01).

    Attributes
    ----------
    C_psi : yaw sliding-surface slope, eq. (25) [1/s]
    k_psi : yaw reaching-law gain, eq. (28) [1/s]
    eps_psi : yaw switching gain, eq. (28) [rad/s^2]
    k_w : sway gain, eq. (31) [1/s]
    eps_w : sway switching gain [m/s^2]
    C_theta : pitch sliding-surface slope, eq. (33) [1/s]
    k_theta : pitch reaching-law gain [1/s]
    eps_theta : pitch switching gain [rad/s^2]
    k_v : heave gain, eq. (40) [1/s]
    switching : "sat" (Section 4.2, boundary layer) or "sgn" (eq. 28)
    boundary_layer : thickness Delta of sat [same unit as the surface]; the
        paper gives none (assumption: 0.01)
    """

    C_psi: float = 10.0
    k_psi: float = 10.0
    eps_psi: float = 0.01
    k_w: float = 10.0
    eps_w: float = 0.01
    C_theta: float = 10.0
    k_theta: float = 10.0
    eps_theta: float = 0.01
    k_v: float = 10.0
    switching: str = "sat"
    boundary_layer: float = 0.01


@dataclass(frozen=True)
class RBFGains:
    """Adaptive RBF network gains, Sections 3.3 and 4.2.

    Attributes
    ----------
    gamma_q, gamma_w : weight-law constants of eq. (46) (0.04)
    lambda_q, lambda_w : switching-gain-law constants of eq. (49) (80)
    rho : gain of the mass-rate estimate, eq. (53) (0.008)
    centers : the seven centres c_j (the same value in every input dimension)
    width : b_j (0.1)
    derivative_filter_s : time constant [s] of the filter that gives e_q-dot
        for the D_q network (assumption: the paper does not say how it
        differentiates; 0.1 s keeps the noise of a 0.25 deg/s yaw-rate sensor
        at ~0.04 rad/s^2 in e_q-dot, below the network width 0.1)
    """

    gamma_q: float = 0.04
    gamma_w: float = 0.04
    lambda_q: float = 80.0
    lambda_w: float = 80.0
    rho: float = 0.008
    centers: tuple = (-1.0, -0.25, -0.1, 0.0, 0.1, 0.25, 1.0)
    width: float = 0.1
    derivative_filter_s: float = 0.1


@dataclass(frozen=True)
class PIDGains:
    """Classic PID on the yaw rate (the paper's baseline; gains not given).

    ``M_h = J_yy (-K_p e_q - K_i int e_q - K_d e_q-dot)``; ``F_h = -m u q_d``
    (the commanded turn's centripetal force), no sway feedback.

    Attributes
    ----------
    K_p : [1/s]   K_i : [1/s^2]   K_d : [-]
    """

    K_p: float = 10.0
    K_i: float = 20.0
    K_d: float = 0.05


def gains_table(name: str, cls, keys: dict[str, tuple[str, str]], choices: dict | None = None) -> Table:
    """The scenario-file table ``[name]`` of the gains dataclass ``cls``: one key per field, its
    default the field's, its unit and meaning from ``keys`` (``{field: (unit, doc)}``, every field
    once). A number must be > 0, an array a non-empty array of numbers, a string one of
    ``choices[field]``."""
    if set(keys) != {f.name for f in fields(cls)}:
        raise ValueError(f"gains_table {name}: keys {sorted(keys)} are not the fields of {cls.__name__}")
    out = []
    for f in fields(cls):
        unit, doc = keys[f.name]
        if isinstance(f.default, str):
            out.append(Key(f.name, "choice", doc, default=f.default, choices=tuple((choices or {})[f.name])))
        elif isinstance(f.default, tuple):
            out.append(Key(f.name, "numbers", doc, unit=unit, default=f.default))
        else:
            out.append(Key(f.name, "number", doc, unit=unit, default=f.default, gt=0.0))
    return Table(name, tuple(out), f"gains of {cls.__name__} (absent keys take its defaults)")


SMC_TABLE = gains_table("smc", SMCGains, {
    "C_psi": ("1/s", "yaw sliding-surface slope, eq. (25)"), "k_psi": ("1/s", "yaw reaching-law gain, eq. (28)"),
    "eps_psi": ("rad/s^2", "yaw switching gain, eq. (28)"), "k_w": ("1/s", "sway gain, eq. (31)"),
    "eps_w": ("m/s^2", "sway switching gain"), "C_theta": ("1/s", "pitch sliding-surface slope, eq. (33)"),
    "k_theta": ("1/s", "pitch reaching-law gain"), "eps_theta": ("rad/s^2", "pitch switching gain"),
    "k_v": ("1/s", "heave gain, eq. (40)"), "switching": ("", "'sat' (Section 4.2) or 'sgn' (eq. 28)"),
    "boundary_layer": ("", "thickness of sat, in the surface's unit")}, {"switching": ("sat", "sgn")})
RBF_TABLE = gains_table("rbf", RBFGains, {
    "gamma_q": ("", "weight-law constant of eq. (46), D_q"), "gamma_w": ("", "weight-law constant of eq. (46), D_w"),
    "lambda_q": ("", "switching-gain-law constant of eq. (49), D_q"),
    "lambda_w": ("", "switching-gain-law constant of eq. (49), D_w"),
    "rho": ("", "gain of the mass-rate estimate, eq. (53)"), "centers": ("", "the centres c_j"),
    "width": ("", "the width b_j"), "derivative_filter_s": ("s", "time constant of the e_q-dot filter")})
PID_TABLE = gains_table("pid", PIDGains, {
    "K_p": ("1/s", "proportional gain"), "K_i": ("1/s^2", "integral gain"), "K_d": ("1", "derivative gain")})
