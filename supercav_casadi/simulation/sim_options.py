"""How one run is executed (not what is simulated): :class:`SimOptions` of ``simulate()``.

What is simulated is the model, the scenario and the free parameters' values;
the options choose the back-end and where and how it builds and reports. No
option changes a number of the run except ``backend="ipopt"`` (the reference
back-end: another allocator, the same physics) and ``x0``.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["SimOptions", "SIM_BACKENDS"]

SIM_BACKENDS = ("fast", "fast-vm", "ipopt")


@dataclass(frozen=True)
class SimOptions:
    """Options of one ``simulate()`` call.

    Attributes
    ----------
    backend : str
        ``"fast"`` (the whole step compiled to C, the default), ``"fast-vm"`` (the same step in
        CasADi's virtual machine: no compiler) or ``"ipopt"`` (the reference: Python steps with
        Ipopt as the allocator; nominal loops only).
    x0 : array_like of 12, optional
        The initial plant state (default straight level flight at the origin, SI units).
    build_dir : path, optional
        Where the compiled step and the C allocator are built (default the per-user cache).
    progress : callable, optional
        ``progress(i, n)`` after each chunk of steps.
    chunk : int
        Steps per compiled call (a chunk longer than the run is cut to it).
    build_progress : callable, optional
        Told of the build's stages (generate, compile).
    """

    backend: str = "fast"
    x0: Any = None
    build_dir: str | Path | None = None
    progress: Callable | None = None
    chunk: int = 1000
    build_progress: Callable | None = None

    def __post_init__(self):
        if self.backend not in SIM_BACKENDS:
            raise ValueError(f"backend must be 'ipopt', 'fast' or 'fast-vm', got {self.backend!r}")
        if not (isinstance(self.chunk, (int, np.integer)) and not isinstance(self.chunk, bool) and self.chunk >= 1):
            raise ValueError(f"chunk must be an integer >= 1, got {self.chunk!r}")
