"""The straight-flight trim of a run's vehicle, solved once per vehicle.

Every run of a study starts in the straight-flight trim (yaw rate 0) of its sampled
vehicle: an Ipopt solve at p_free, 3.5 ms on the quiet 2-core Xeon VM. The solve starts
from zero deflections, so it is a function of the entries of p_free its NLP reads alone
(:attr:`~supercav_casadi.allocation.trim.TurnTrim.p_free_read`: the vehicle's parameters and
the deflection limits, found from the NLP's expressions; never a controller gain, a guidance
setting, the disturbance amplitude or the noise). The key is the exact bytes of those entries
(float64, no rounding: two vehicles that differ in the last bit are two entries), so a tuning
study whose candidates differ only in their gains solves each training vehicle once.
"""

from __future__ import annotations

from collections import OrderedDict
from typing import Callable

import numpy as np

__all__ = ["TRIM_CACHE_SIZE", "TrimCache"]

#: Vehicles remembered per closed loop (48 bytes of deflections each, and the key).
TRIM_CACHE_SIZE = 4096


class TrimCache:
    """``cache(p_free) -> delta (6,) [rad]``: ``solve(p_free)``'s deflections, remembered by the
    exact bytes of the entries of ``p_free`` the solve reads (None: the nominal loop's one trim),
    the least recently used dropped past ``size`` entries. Each call returns a new array.

    ``reads``: a callable giving the indices of p_free that ``solve`` depends on, asked once, at
    the first p_free (so that the trim's NLP is built only when a trim is needed); None: every entry.
    """

    def __init__(self, solve: Callable[[np.ndarray | None], np.ndarray], size: int = TRIM_CACHE_SIZE,
                 reads: Callable[[], tuple[int, ...]] | None = None):
        if not (isinstance(size, int) and size >= 1):
            raise ValueError(f"size must be an integer >= 1, got {size!r}")
        self._solve, self.size, self._reads = solve, size, reads
        self._index: np.ndarray | None = None
        self._kept: OrderedDict[bytes | None, np.ndarray] = OrderedDict()
        self.hits = self.misses = 0

    def key(self, p_free) -> bytes | None:
        """The bytes a p_free is remembered by: those of the entries the solve reads."""
        if p_free is None:
            return None
        th = np.ascontiguousarray(p_free, dtype=np.float64).ravel()
        if self._reads is None:
            return th.tobytes()
        if self._index is None:
            self._index = np.asarray(self._reads(), dtype=np.intp)
        return th[self._index].tobytes()

    def clear(self) -> None:
        """Forget every vehicle (a benchmark timing the solve clears it first)."""
        self._kept.clear()

    def __call__(self, p_free) -> np.ndarray:
        key = self.key(p_free)
        if key in self._kept:
            self._kept.move_to_end(key)
            self.hits += 1
        else:
            self._kept[key] = np.array(self._solve(p_free), dtype=float)
            self.misses += 1
            if len(self._kept) > self.size:
                self._kept.popitem(last=False)
        return self._kept[key].copy()
