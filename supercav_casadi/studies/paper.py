"""What Yang, Lu & Xu (2023) report in Section 4: the reference values our
studies are set beside (one place; the CLI and the report read them here)."""

from __future__ import annotations

__all__ = ["PAPER"]

PAPER = {
    "max_yaw_rate_deg_s": "stable < 40, no allocation > 42",
    "disturbed_max_deviation_rbfnn_m": 1.4310,
    "disturbed_max_deviation_smc_m": 10.9948,
    "montecarlo_mean_max_cross_track_m": 2.1938,
    "montecarlo_mean_rmse_cross_track_m": 1.0635,
    "planing_onset_sway_m_s": 1.64,
}
