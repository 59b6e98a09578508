"""Roll rate over the zero-order hold: :func:`plot_roll_hold`.

The same maneuver with the allocation solved at the sampling instant
(``roll_hold="sample"``) and at the state predicted to the middle of the
control interval (``"mid"``): the roll rate over the whole run and over the
spin-up, with the target band.
"""

from __future__ import annotations

from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np

from ..layout import STATE

__all__ = ["plot_roll_hold"]


def plot_roll_hold(results: dict, out_png, title: str, target_deg_s: float, zoom_s: float = 1.0) -> Path:
    """Write the roll-rate figure of ``results`` (``{label: SimResult}``) to ``out_png``."""
    out = Path(out_png)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig, axes = plt.subplots(2, 1, figsize=(9, 6.5), constrained_layout=True)
    ip = STATE.index("p")
    for k, (label, res) in enumerate(results.items()):
        p = np.degrees(res.x[:, ip])
        lab = f"{label}: peak {np.max(np.abs(p)):.3f} deg/s"
        for ax, sel in ((axes[0], slice(None)), (axes[1], res.t <= zoom_s)):
            ax.plot(res.t[sel], p[sel], lw=1.0, color=f"C{k}", label=lab)
    for ax in axes:
        ax.axhspan(-target_deg_s, target_deg_s, color="0.85", zorder=0, label=f"target |p| <= {target_deg_s:g} deg/s")
        ax.set_ylabel("roll rate p [deg/s]")
        ax.grid(alpha=0.3)
    axes[0].set_title(title)
    axes[0].legend(fontsize=8, loc="upper right")
    axes[1].set_xlabel("t [s]")
    axes[1].set_title(f"first {zoom_s:g} s (spin-up)", fontsize=10)
    fig.savefig(out, dpi=110)
    plt.close(fig)
    return out
