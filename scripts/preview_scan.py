"""Cross-track of the Section 4.3 path against the curvature preview distance (docs/control.md).

Two measurements per preview distance L, both without disturbance and noise:

* ``kinematic``: the LOS guidance law of the package (``LOSGuidance``) with a
  vehicle whose heading is the filter's output psi_r exactly and whose speed
  is V (the guidance's own error, no vehicle dynamics);
* ``closed loop`` (``--closed-loop``): the compiled fast path of the default
  vehicle and scenario, the default controller.

Usage: ``python scripts/preview_scan.py 0 5 10 20 50 [--closed-loop] [--no-rate-ff]``.
``--no-rate-ff`` drops the curvature-rate feed-forward (d kappa_p / dS) V^2 of
the kinematic runs (the inconsistent variant the docs compare with).
"""

from __future__ import annotations

import math
import sys

import casadi as ca
import numpy as np

from supercav_casadi.guidance.laws import LOSGuidance
from supercav_casadi.guidance.path import load_path
from supercav_casadi.layout import STATE
from supercav_casadi.studies.presets import default_path_file

V, DT = 75.0, 0.001


def kinematic(L: float, rate_ff: bool = True, duration: float = 21.0) -> np.ndarray:
    """Distances to the path [m] of the kinematic vehicle, one per step."""
    path = load_path(default_path_file())
    g = LOSGuidance(path, V, 60.0, 3.0, 1.0, DT, preview=L)
    if g.preview is not None and not rate_ff:
        terms = g.preview.terms
        g.preview.terms = lambda S, seg: (lambda a: (a[0], a[1], 0.0 * a[2]))(terms(S, seg))
    x, s, t = STATE.sym(), g.state_layout.sym(), ca.SX.sym("t")
    _, s_next = g.law(x, s, t)
    f = ca.Function("f", [x, s, t], [s_next])
    xv = STATE.pack(u=V)
    sv = np.array(g.initial_state(xv), float).ravel()
    n = int(round(duration / DT))
    XZ = np.zeros((n, 2))
    X = Z = 0.0
    for k in range(n):
        xv[STATE.index("x_E")], xv[STATE.index("z_E")], xv[STATE.index("psi")] = X, Z, sv[0]
        psi = sv[0]
        sv = np.array(f(xv, sv, k * DT)).ravel()
        X, Z = X + DT * V * math.cos(psi), Z - DT * V * math.sin(psi)
        XZ[k] = X, Z
    return path.distance_to(XZ[:, 0], XZ[:, 1], extend_end=True)


def closed_loop(L: float) -> dict:
    from supercav_casadi.model import VehicleModel
    from supercav_casadi.simulation.runner import simulate
    from supercav_casadi.simulation.scenario import load_scenario
    from supercav_casadi.studies.presets import montecarlo_scenario

    model = VehicleModel.from_file()
    sc = montecarlo_scenario(load_scenario(), model.params.V, noise_deg_s=0.0).with_(disturbance="none", preview=L)
    return simulate(model, sc).summary


def main(argv) -> None:
    Ls = [float(a) for a in argv if not a.startswith("--")]
    for L in Ls:
        d = kinematic(L, rate_ff="--no-rate-ff" not in argv)
        line = f"L = {L:5.1f} m: kinematic max {d.max():.3f} m, RMSE {np.sqrt(np.mean(d ** 2)):.3f} m"
        if "--closed-loop" in argv:
            s = closed_loop(L)
            line += f"; closed loop max {s['max_cross_track_m']:.3f} m, RMSE {s['rmse_cross_track_m']:.3f} m"
        print(line, flush=True)


if __name__ == "__main__":
    main(sys.argv[1:])
