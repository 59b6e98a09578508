"""The loop's sensor: the plant state as the controller measures it.

The yaw rate q [rad/s] carries additive white noise, one sample a control step
(``Scenario.noise_q`` its standard deviation; the samples are the run's input
``noise``, drawn from ``Scenario.seed``). With ``noise_q`` a free parameter the
input is a standard-normal sample and the sensor scales it by p_free's level,
so one compiled loop runs every noise level. The other eleven states are
measured exactly.
"""

from __future__ import annotations

import casadi as ca

from ..layout import STATE

__all__ = ["Sensor"]


class Sensor:
    """Yaw-rate noise on the measured state.

    Parameters
    ----------
    free : FreeValues
        The loop's free parameters (their ``noise_q`` entry, when free, is the noise level).
    """

    def __init__(self, free):
        self.free = free

    @property
    def scaled(self) -> bool:
        """True when the noise input is a standard-normal sample scaled by p_free's ``noise_q``."""
        return "noise_q" in self.free.layout.names

    def measure(self, x, noise, B):
        """The measured state of the plant state ``x`` for the noise input ``noise`` (state blocks ``B``)."""
        level = self.free.entry(B, "noise_q")
        return self.measured(x, noise if level is None else level * noise)

    @staticmethod
    def measured(x, noise):
        """The plant state with ``noise`` [rad/s] added to the yaw-rate measurement."""
        iq = STATE.index("q")
        return ca.vertcat(x[:iq], x[iq] + noise, x[iq + 1:])
