"""The free parameters theta of a closed loop: where its parts read them, and a run's values.

A loop built with free parameters carries theta (:mod:`supercav_casadi.theta`)
as a block of its state, constant over a run. :class:`FreeValues` is what the
parts share about it: the symbolic reads of the state's block (the model call's
extra argument, the vehicle parameters with the free ones replaced, one entry
by name) and the numeric values of a run, checked once at the boundary
(:meth:`FreeValues.for_run`): the vector it returns is read-only and known to it,
so handing it on (to ``simulate``, ``initial_state``, ``controller``) does not
check it again.
"""

from __future__ import annotations

import casadi as ca
import numpy as np

from ..checks import real_scalar
from ..model import VehicleModel, model_validity
from ..theta import FREE_PARAMETERS, check_theta, nominal_theta, params_with, symbolic_params

__all__ = ["FreeValues"]


class FreeValues:
    """The free parameters of one loop.

    Attributes
    ----------
    model : VehicleModel
        The loop's model (its ``theta`` layout is :attr:`layout`).
    layout : Layout
        theta's entries (empty for the nominal loop).
    nominal : np.ndarray
        theta at the parameter file's values, the noise level of the loop's scenario and
        disturbance amplitude 1.
    """

    _KEEP = 16  # checked vectors remembered (a study hands on a few per run)

    def __init__(self, model: VehicleModel, noise_q: float):
        self.model, self.layout = model, model.theta
        self.nominal = nominal_theta(model.params, self.layout, {"noise_q": noise_q})
        self._checked: dict[int, np.ndarray] = {}  # id -> the read-only vector (kept alive: ids stay unique)

    def _remember(self, th: np.ndarray) -> np.ndarray:
        th.flags.writeable = False
        if len(self._checked) >= self._KEEP:
            self._checked.pop(next(iter(self._checked)))
        self._checked[id(th)] = th
        return th

    def checked(self, theta) -> bool:
        """True for a vector this loop's :meth:`for_run` returned (read-only: unchanged since)."""
        return isinstance(theta, np.ndarray) and self._checked.get(id(theta)) is theta

    # ------------------------------------------------------------------ symbolic reads
    def args(self, B) -> tuple:
        """``(theta,)`` to append to a model call, ``()`` for the nominal loop."""
        return (B["theta"],) if self.layout.size else ()

    def kw(self, B) -> dict:
        """``{"theta": theta}`` for a model call by keyword, ``{}`` for the nominal loop."""
        return {"theta": B["theta"]} if self.layout.size else {}

    def params(self, B):
        """The vehicle parameters with the free ones taken from the state's theta block."""
        p = self.model.params
        return symbolic_params(p, self.layout, ca.vertsplit(B["theta"])) if self.layout.size else p

    def entry(self, B, name: str):
        """theta's entry ``name`` (a symbol), or None when it is not free."""
        return B["theta"][self.layout.index(name)] if name in self.layout.names else None

    # ------------------------------------------------------------------ a run's values
    def for_run(self, theta=None, noise_q: float | None = None) -> np.ndarray:
        """theta of a run, checked (:func:`~supercav_casadi.theta.check_theta`, the model's validity).

        ``theta=None``: the nominal values with the noise level ``noise_q`` (default the
        loop's). A mapping ``{name: value}`` changes those entries from nominal. The nominal
        loop takes no theta (ValueError if one is given). A theta for which the model does not
        hold (e.g. a sigma whose cavity is shorter than the body,
        :func:`~supercav_casadi.model.model_validity`) is refused, the entries named.
        """
        lay = self.layout
        if self.checked(theta):
            return theta
        if not lay.size:
            if theta is not None and (isinstance(theta, dict) or np.size(theta)):
                raise ValueError("this closed loop has no free parameters; build it with "
                                 "ClosedLoop(model, scenario, free=(...)) to pass theta")
            return np.zeros(0)
        if theta is None or isinstance(theta, dict):
            th = self.nominal.copy() if noise_q is None else nominal_theta(self.model.params, lay,
                                                                           {"noise_q": noise_q})
            for k, v in (theta or {}).items():
                if k not in lay.names:
                    raise ValueError(f"{k!r} is not a free parameter of this loop; free: {list(lay.names)}")
                th[lay.index(k)] = real_scalar(f"theta[{k}]", v, finite=False)
            theta = th
        th = check_theta(lay, theta)
        vehicle = {n: float(v) for n, v in zip(lay.names, th) if FREE_PARAMETERS[n].where != "scenario"}
        try:
            model_validity(params_with(self.model.params, **vehicle))
        except ValueError as exc:
            raise ValueError(f"theta {vehicle} is outside the model's validity: {exc}") from None
        return self._remember(np.array(th, dtype=float))

    def controller(self, theta, known: bool = False) -> np.ndarray:
        """The controller's theta of a run whose plant has ``theta`` (checked by :meth:`for_run`).

        Default (model mismatch): the controller was designed for the nominal vehicle of the
        parameter file, so the ``model`` entries (m0, sigma, C_x0) are nominal; the deflection
        limits (``bounds``: known hardware) and the scenario entries (the noise level and
        disturbance amplitude, which only the plant and the sensor use) are the plant's.
        ``known``: the controller knows the vehicle (the same values).
        """
        th = self.for_run(theta)
        if known:
            return th
        out = th.copy()
        for i, n in enumerate(self.layout.names):
            if FREE_PARAMETERS[n].where == "model":
                out[i] = self.nominal[i]  # the nominal vehicle holds: nothing to check again
        return self._remember(out)
