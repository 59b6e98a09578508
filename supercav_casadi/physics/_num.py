"""Numeric-or-symbolic elementary functions for the physics modules.

A parameter is a Python float for a fixed vehicle and a CasADi symbol when it
is a run-time input ``theta`` (:mod:`supercav_casadi.free_params`). Derived
quantities such as the cavity length then become expressions of theta. For a
float the ``math`` function is used, exactly as before theta existed, so the
nominal model's numbers do not change by one bit; for a symbol the CasADi one.
"""

from __future__ import annotations

import math

import casadi as ca

__all__ = ["is_symbolic", "sqrt", "log", "atan", "fabs", "sign", "value"]


def is_symbolic(v) -> bool:
    """True for a CasADi SX/MX expression (a run-time parameter)."""
    return isinstance(v, (ca.SX, ca.MX))


def sqrt(v):
    return ca.sqrt(v) if is_symbolic(v) else math.sqrt(v)


def log(v):
    return ca.log(v) if is_symbolic(v) else math.log(v)


def atan(v):
    return ca.atan(v) if is_symbolic(v) else math.atan(v)


def fabs(v):
    return ca.fabs(v) if is_symbolic(v) else abs(v)


def sign(v):
    """Sign with sign(0) = +1 (as ``math.copysign(1, v)`` for v = +0)."""
    return ca.if_else(v >= 0, 1.0, -1.0) if is_symbolic(v) else math.copysign(1.0, v)


def value(v):
    """A float for numbers, the expression itself for symbols."""
    return v if is_symbolic(v) else float(v)
