"""The free parameters p_free of a closed loop: where its parts read them, and a run's values.

A loop built with free parameters carries p_free (:mod:`supercav_casadi.free_params`)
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
from ..free_params import FREE_PARAMETERS, check_p_free, nominal_p_free, params_with, symbolic_params

__all__ = ["FreeValues"]


class FreeValues:
    """The free parameters of one loop.

    Attributes
    ----------
    model : VehicleModel
        The loop's model (its ``p_free`` layout is :attr:`layout`).
    layout : Layout
        p_free's entries (empty for the nominal loop).
    nominal : np.ndarray
        p_free at the parameter file's values, the noise level of the loop's scenario,
        disturbance amplitude 1 and the design variables at the scenario's values (``design``).
    """

    _KEEP = 16  # checked vectors remembered (a study hands on a few per run)

    def __init__(self, model: VehicleModel, noise_q: float, design: dict | None = None):
        self.model, self.layout = model, model.free_layout
        self._defaults = dict(design or {})  # the scenario's values of the design variables
        self.nominal = nominal_p_free(model.params, self.layout, {**self._defaults, "noise_q": noise_q})
        self._checked: dict[int, np.ndarray] = {}  # id -> the read-only vector (kept alive: ids stay unique)

    def _remember(self, th: np.ndarray) -> np.ndarray:
        th.flags.writeable = False
        if len(self._checked) >= self._KEEP:
            self._checked.pop(next(iter(self._checked)))
        self._checked[id(th)] = th
        return th

    def checked(self, p_free) -> bool:
        """True for a vector this loop's :meth:`for_run` returned (read-only: unchanged since)."""
        return isinstance(p_free, np.ndarray) and self._checked.get(id(p_free)) is p_free

    # ------------------------------------------------------------------ symbolic reads
    def of(self, B):
        """The state's p_free block: the model functions' last input ((0,) for the nominal loop)."""
        return B["p_free"]

    def params(self, B):
        """The vehicle parameters with the free ones taken from the state's p_free block."""
        return symbolic_params(self.model.params, self.layout, ca.vertsplit(B["p_free"]))

    def entry(self, B, name: str):
        """p_free's entry ``name`` (a symbol), or None when it is not free."""
        return B["p_free"][self.layout.index(name)] if name in self.layout.names else None

    # ------------------------------------------------------------------ a run's values
    def for_run(self, p_free=None, noise_q: float | None = None) -> np.ndarray:
        """p_free of a run, checked (:func:`~supercav_casadi.free_params.check_p_free`, the model's validity).

        ``p_free=None``: the nominal values with the noise level ``noise_q`` (default the
        loop's). A mapping ``{name: value}`` changes those entries from nominal. The nominal
        loop takes no p_free (ValueError if one is given). A p_free for which the model does not
        hold (e.g. a sigma whose cavity is shorter than the body,
        :func:`~supercav_casadi.model.model_validity`) is refused, the entries named.
        """
        lay = self.layout
        if self.checked(p_free):
            return p_free
        if not lay.size:
            if p_free is not None and (isinstance(p_free, dict) or np.size(p_free)):
                raise ValueError("this closed loop has no free parameters; build it with "
                                 "ClosedLoop(model, scenario, free=(...)) to pass p_free")
            return np.zeros(0)
        if p_free is None or isinstance(p_free, dict):
            th = self.nominal.copy() if noise_q is None else nominal_p_free(self.model.params, lay,
                                                                           {**self._defaults, "noise_q": noise_q})
            for k, v in (p_free or {}).items():
                if k not in lay.names:
                    raise ValueError(f"{k!r} is not a free parameter of this loop; free: {list(lay.names)}")
                th[lay.index(k)] = real_scalar(f"p_free[{k}]", v, finite=False)
            p_free = th
        th = check_p_free(lay, p_free)
        vehicle = {n: float(v) for n, v in zip(lay.names, th) if FREE_PARAMETERS[n].vehicle}
        try:
            model_validity(params_with(self.model.params, **vehicle))
        except ValueError as exc:
            raise ValueError(f"p_free {vehicle} is outside the model's validity: {exc}") from None
        return self._remember(np.array(th, dtype=float))

    def controller(self, p_free, known: bool = False) -> np.ndarray:
        """The controller's p_free of a run whose plant has ``p_free`` (checked by :meth:`for_run`).

        Default (model mismatch): the controller was designed for the nominal vehicle of the
        parameter file, so the ``model`` entries (m0, sigma, C_x0) are nominal; the deflection
        limits (``bounds``: known hardware), the scenario entries (the noise level and
        disturbance amplitude, which only the plant and the sensor use) and the design variables
        (the controller's own gains and guidance settings) are the plant's.
        ``known``: the controller knows the vehicle (the same values).
        """
        th = self.for_run(p_free)
        if known:
            return th
        out = th.copy()
        for i, n in enumerate(self.layout.names):
            if FREE_PARAMETERS[n].where == "model":
                out[i] = self.nominal[i]  # the nominal vehicle holds: nothing to check again
        return self._remember(out)
