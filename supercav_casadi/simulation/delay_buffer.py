"""The delay buffer of cavity records: the past the cavity memory effect reads (paper eqs. 8-12).

The cavity section that reaches the fins and the transom at time t was laid by
the cavitator at t - tau. The closed loop keeps the records (layout
:data:`~supercav_casadi.layout.MEMORY`) of its last K+1 control steps, newest
first (entry j: time t - j dt), and reads them at a lag of tau/dt steps by
linear interpolation between neighbouring entries.
"""

from __future__ import annotations

import math
from typing import Callable

import casadi as ca
import numpy as np

from ..layout import Layout, Records

__all__ = ["DelayBuffer"]


class DelayBuffer:
    """K+1 records of one layout, newest first, read at a lag in control steps.

    Parameters
    ----------
    record : Layout
        Layout of one record.
    max_lag : float
        Largest lag read [control steps]; K = ceil(max_lag) + 1, so that every
        lag in [0, max_lag] has both of its neighbouring entries.
    dt : float
        Control step [s] (the age of entry j is ``j dt``).
    unit : (str, str), optional
        First and last entry of a unit vector in the record (re-normalised
        after interpolation).

    Attributes
    ----------
    K : int
        Index of the oldest entry.
    block : Records
        The buffer as a block of a :class:`~supercav_casadi.layout.Composite`.
    """

    def __init__(self, record: Layout, max_lag: float, dt: float, unit: tuple[str, str] | None = None):
        if not (math.isfinite(max_lag) and max_lag >= 0):
            raise ValueError(f"delay buffer: max_lag must be finite and >= 0, got {max_lag!r}")
        self.record, self.dt = record, dt
        self.K = int(math.ceil(max_lag - 1e-12)) + 1
        self.block = Records(record, self.K + 1)
        self._unit = record.slice(*unit) if unit else None

    def _renormalise(self, m):
        u = self._unit
        if u is None:
            return m
        e = m[u] / ca.norm_2(m[u])
        return ca.vertcat(m[: u.start], e, m[u.stop:])

    def read(self, records, lag):
        """The record at ``lag`` control steps back, interpolated linearly.

        ``records``: the K+1 entries (a list of CasADi columns, as
        :meth:`Composite.split` gives them). ``lag``: a number (a build-time
        constant: on an entry, that entry itself; between two, their linear
        interpolation) or a CasADi scalar (a run-time lag in [0, K]: the same
        interpolation written with hat weights over every entry).
        """
        if isinstance(lag, (int, float)):
            if not 0.0 <= lag <= self.K:
                raise ValueError(f"delay buffer: lag {lag} outside [0, {self.K}]")
            i0 = int(math.floor(lag + 1e-12))
            f = lag - i0
            if f < 1e-12:
                return records[i0]
            return self._renormalise((1.0 - f) * records[i0] + f * records[i0 + 1])
        m = 0
        for j, rec in enumerate(records):
            m = m + ca.fmax(0.0, 1.0 - ca.fabs(lag - j)) * rec
        return self._renormalise(m)

    def read_selected(self, records, lag):
        """:meth:`read` with the entry selection written as CasADi expressions.

        A number goes to :meth:`read`. A CasADi scalar ``lag`` in [0, K - 1]
        (e.g. a function of an integrator's stage time) selects its two
        neighbouring entries with ``if_else`` and interpolates as :meth:`read`
        does for a number, so that where CasADi folds the lag to a constant
        (the fixed-step ``rk`` plugin evaluates the stages at numeric times)
        the expression is that of ``read(records, float(lag))`` operation for
        operation; where the lag stays symbolic (a variable-step integrator) it
        is the same piecewise-linear interpolation in time.
        """
        if isinstance(lag, (int, float)):
            return self.read(records, lag)
        i0 = ca.floor(lag + 1e-12)
        f = lag - i0
        r0 = r1 = 0
        for j, rec in enumerate(records):
            r0 = r0 + ca.if_else(i0 == j, rec, 0.0)
            r1 = r1 + ca.if_else(i0 + 1 == j, rec, 0.0)
        return ca.if_else(f < 1e-12, r0, self._renormalise((1.0 - f) * r0 + f * r1))

    def push(self, records, newest) -> list:
        """The entries one step later: ``newest`` in front, the oldest dropped."""
        return [newest] + list(records[: self.K])

    def fill(self, record_at: Callable) -> np.ndarray:
        """Entries ``(K+1, record size)`` of a motion known in the past: ``record_at(age)``, age = j dt [s]."""
        return np.array([np.array(record_at(j * self.dt), float).ravel() for j in range(self.K + 1)])
