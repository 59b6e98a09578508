"""The straight-flight trim of a run's vehicle, solved once per vehicle.

Every run of a study starts in the straight-flight trim (yaw rate 0) of its sampled
vehicle: an Ipopt solve at p_free, 3.5 ms on the quiet 2-core Xeon VM. The solve starts
from zero deflections, so it is a function of p_free alone: a tuning study that flies the
same training vehicles under many candidates solves each once. The key is the exact bytes
of the float64 p_free vector (no rounding: two vehicles that differ in the last bit are
two entries).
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
    exact bytes of ``p_free`` (None: the nominal loop's one trim), the least recently used
    dropped past ``size`` entries. Each call returns a new array."""

    def __init__(self, solve: Callable[[np.ndarray | None], np.ndarray], size: int = TRIM_CACHE_SIZE):
        if not (isinstance(size, int) and size >= 1):
            raise ValueError(f"size must be an integer >= 1, got {size!r}")
        self._solve, self.size = solve, size
        self._kept: OrderedDict[bytes | None, np.ndarray] = OrderedDict()
        self.hits = self.misses = 0

    def clear(self) -> None:
        """Forget every vehicle (a benchmark timing the solve clears it first)."""
        self._kept.clear()

    def __call__(self, p_free) -> np.ndarray:
        key = None if p_free is None else np.ascontiguousarray(p_free, dtype=np.float64).tobytes()
        if key in self._kept:
            self._kept.move_to_end(key)
            self.hits += 1
        else:
            self._kept[key] = np.array(self._solve(p_free), dtype=float)
            self.misses += 1
            if len(self._kept) > self.size:
                self._kept.popitem(last=False)
        return self._kept[key].copy()
