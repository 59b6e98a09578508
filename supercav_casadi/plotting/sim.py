"""The figure functions of the simulation studies, where the studies import them from.

One module per kind of figure set: :mod:`.run` (one run), :mod:`.sweep`
(yaw-rate sweep and PID baseline), :mod:`.comparison` (two controllers),
:mod:`.montecarlo` (path following with noise); all drawn by
:mod:`.render` from figure specifications.
"""

from .comparison import plot_comparison
from .montecarlo import plot_montecarlo
from .run import plot_run
from .sweep import plot_sweep

__all__ = ["plot_run", "plot_sweep", "plot_comparison", "plot_montecarlo"]
