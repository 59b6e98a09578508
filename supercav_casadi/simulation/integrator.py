"""Fixed-step integration of the plant over one control step: the classical Runge-Kutta method.

The stages are written as in the textbook (Hairer, Norsett & Wanner, Solving
ODEs I, Table 1.2, "the" Runge-Kutta method)::

    k1 = f(x,             t)
    k2 = f(x + h/2 k1,    t + h/2)
    k3 = f(x + h/2 k2,    t + h/2)
    k4 = f(x + h k3,      t + h)
    x+ = x + h/6 (k1 + 2 k2 + 2 k3 + k4)

``f`` may be any callable on CasADi symbols or numbers; the time arguments are
passed as given (the closed loop passes the offset within its control step as
a Python float, so that its delay-buffer lags stay build-time constants).
"""

from __future__ import annotations

from typing import Callable

__all__ = ["rk4_step", "rk4"]


def rk4_step(f: Callable, x, t, h):
    """One classical RK4 step of ``x' = f(x, t)`` from ``t`` to ``t + h``."""
    k1 = f(x, t)
    k2 = f(x + (h / 2) * k1, t + h / 2)
    k3 = f(x + (h / 2) * k2, t + h / 2)
    k4 = f(x + h * k3, t + h)
    return x + (h / 6) * (k1 + 2 * k2 + 2 * k3 + k4)


def rk4(f: Callable, x, t_span: float, n: int):
    """``n`` RK4 steps of ``h = t_span / n`` from time offset 0 (step k starts at ``k h``)."""
    h = t_span / n
    for k in range(n):
        x = rk4_step(f, x, k * h, h)
    return x
