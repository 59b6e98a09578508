"""The curvature preview of the LOS guidance (``supercav_casadi.guidance.preview``).

The preview replaces the path's curvature kappa(S) by its moving average over
[S - L, S + L]: a linear ramp from L before to L after each join, with the
heading chi_p = int kappa_p and the rate d kappa_p / dS fed to the heading
reference filter consistently. The hand values below are worked out at the
join of a 100 m line and a port arc of radius 100 m (kappa = 0.01 1/m) with
L = 20 m: u = (S - 100)/40 + 1/2, kappa_p = 0.01 u, chi_p - chi = 0.01 * 40 * u^2/2
(before the join) or 0.01 * 40 * (1 - u)^2/2 (after), d kappa_p / dS = 0.01/40.
"""

from __future__ import annotations

import math
import shutil

import casadi as ca
import numpy as np
import pytest

from supercav_casadi.guidance.laws import LOSGuidance, wrap_angle
from supercav_casadi.guidance.path import PlanarPath, load_path
from supercav_casadi.guidance.preview import CurvaturePreview
from supercav_casadi.layout import STATE
from supercav_casadi.params import MODELS_DIR

SECTION43 = MODELS_DIR / "paths" / "section43.toml"
V, DT = 75.0, 0.001
needs_cc = pytest.mark.skipif(shutil.which("gcc") is None and shutil.which("cc") is None,
                              reason="the compiled fast path needs gcc or cc on PATH")


def line_arc():
    return PlanarPath.from_spec((0.0, 0.0), 0.0, [{"type": "line", "length": 100.0},
                                                  {"type": "arc", "radius": 100.0, "angle_deg": 90.0}])


def terms_fn(pv: CurvaturePreview) -> ca.Function:
    S, seg = ca.SX.sym("S"), ca.SX.sym("seg")
    return ca.Function("terms", [S, seg], list(pv.terms(S, seg)))


def law_fn(g: LOSGuidance) -> ca.Function:
    x, s, t = STATE.sym(), g.state_layout.sym(), ca.SX.sym("t")
    out, s_next = g.law(x, s, t)
    return ca.Function("law", [x, s, t], [out["psi_d_ddot"], out["cross_track"], s_next])


def at(X, Z):
    return STATE.pack(u=V, x_E=X, z_E=Z)


def arc_point(ang, offset=0.0):
    """The point of the arc (centre (100, -100), R = 100) at angle ang from its start, offset to starboard."""
    r = 100.0 + offset
    return 100.0 + r * math.sin(ang), -100.0 + r * math.cos(ang)


# ---------------------------------------------------------------- the ramp by hand
@pytest.mark.parametrize("S, seg, dchi, dkappa, dkappa_ds", [
    (70.0, 0, 0.0, 0.0, 0.0),            # before the window: nothing
    (80.0, 0, 0.0, 0.0, 0.0),            # its edge, u = 0
    (90.0, 0, 0.0125, 0.0025, 2.5e-4),   # u = 1/4 on the line: 0.4 * (1/4)^2/2
    (100.0, 0, 0.05, 0.005, 2.5e-4),     # the join, line active: kappa L / 4
    (100.0, 1, 0.05, -0.005, 2.5e-4),    # the join, arc active: the same previewed path
    (110.0, 1, 0.0125, -0.0025, 2.5e-4),  # u = 3/4 on the arc: 0.4 * (1/4)^2/2, kappa_p = 0.0075
    (120.0, 1, 0.0, 0.0, 0.0),           # the far edge
    (150.0, 1, 0.0, 0.0, 0.0),           # beyond: the arc itself
])
def test_ramp_values_by_hand_at_a_line_arc_join(S, seg, dchi, dkappa, dkappa_ds):
    got = [float(v) for v in terms_fn(CurvaturePreview(line_arc(), 20.0))(S, seg)]
    assert got == pytest.approx([dchi, dkappa, dkappa_ds], abs=1e-15)


def test_the_law_passes_the_previewed_heading_through():
    """On the path, the filter at the previewed heading and rate: psi_d-ddot is the
    curvature-rate feed-forward (d kappa_p / dS) V^2 = 2.5e-4 * 75^2 = 1.40625 rad/s^2,
    with psi_LOS = chi_p and the rate feed-forward kappa_p V (else a term w^2 or 2 zeta w
    times their difference would appear)."""
    g = LOSGuidance(line_arc(), V, 60.0, 3.0, 1.0, DT, preview=20.0)
    f = law_fn(g)
    # on the line at S = 90: chi_p = 0.0125, kappa_p V = 0.0025 * 75
    acc, e, _ = f(at(90.0, 0.0), g.state_layout.pack(psi_r=0.0125, psi_r_dot=0.1875, active_segment=0), 0.0)
    assert float(e) == pytest.approx(0.0, abs=1e-12)
    assert float(acc) == pytest.approx(1.40625, abs=1e-9)
    # on the arc at S = 110 (angle 0.1 rad): chi_p = 0.1 + 0.0125, kappa_p V = 0.0075 * 75
    acc, e, _ = f(at(*arc_point(0.1)), g.state_layout.pack(psi_r=0.1125, psi_r_dot=0.5625, active_segment=1), 0.0)
    assert float(e) == pytest.approx(0.0, abs=1e-9)
    assert float(acc) == pytest.approx(1.40625, abs=1e-7)
    # past the window: the arc's own heading and rate, no acceleration
    acc, _, _ = f(at(*arc_point(0.3)), g.state_layout.pack(psi_r=0.3, psi_r_dot=0.75, active_segment=1), 0.0)
    assert float(acc) == pytest.approx(0.0, abs=1e-9)


@pytest.mark.parametrize("offset", [0.0, 2.0, -3.0])
def test_continuous_across_the_segment_switch(offset):
    """5 cm past the join, the line still active (its end passed, the switch at the next
    step) or the arc active: the same psi_d-ddot to 1e-3 rad/s^2 with the preview; without
    it the step of the feed-forward 2 zeta w kappa V = 4.5 rad/s^2 (the test can fail)."""
    X, Z = arc_point(0.0005, offset)
    x = at(X, Z)
    jumps = {}
    for L in (0.0, 20.0):
        g = LOSGuidance(line_arc(), V, 60.0, 3.0, 1.0, DT, preview=L)
        f = law_fn(g)
        acc = [float(f(x, g.state_layout.pack(psi_r=0.02, psi_r_dot=0.3, active_segment=k), 0.0)[0]) for k in (0, 1)]
        jumps[L] = abs(acc[1] - acc[0])
    assert jumps[20.0] < 1e-3
    assert jumps[0.0] > 4.0


def test_preview_zero_is_the_law_without_preview():
    """preview = 0 builds today's law: compared bit for bit with the law written out here
    (psi_LOS = chi + atan(e / lookahead) of the active segment, feed-forward kappa V)."""
    path = load_path(SECTION43)
    g = LOSGuidance(path, V, 60.0, 3.0, 1.0, DT, preview=0.0)
    assert g.preview is None
    x, s, t = STATE.sym(), g.state_layout.sym(), ca.SX.sym("t")
    S, G = STATE.unpack(x), g.state_layout.unpack(s)
    e_sel = chi_sel = ff_sel = adv = 0.0
    for k, sg in enumerate(path.segments):
        s_k, e_k, chi_k = sg.project(S["x_E"], S["z_E"])
        on = ca.fabs(G["active_segment"] - k) < 0.5
        e_sel, chi_sel, ff_sel = e_sel + on * e_k, chi_sel + on * chi_k, ff_sel + on * sg.curvature * V
        if k < len(path.segments) - 1:
            adv = adv + on * (s_k >= sg.length)
    acc = 9.0 * wrap_angle(chi_sel + ca.atan(e_sel / 60.0) - G["psi_r"]) + 6.0 * (ff_sel - G["psi_r_dot"])
    rdn = G["psi_r_dot"] + DT * acc
    ref = ca.Function("ref", [x, s, t], [acc, e_sel, ca.vertcat(G["psi_r"] + DT * rdn, rdn, G["active_segment"] + adv)])
    new = law_fn(g)
    rng = np.random.default_rng(1)
    pts = path.sample(25.0)
    for k in range(60):
        X, Z = pts[k % len(pts)] + rng.normal(0.0, 3.0, 2)
        sv = g.state_layout.pack(psi_r=rng.normal(0, 2), psi_r_dot=rng.normal(0, 0.3), active_segment=k % 5)
        for a, b in zip(new(at(X, Z), sv, 0.0), ref(at(X, Z), sv, 0.0)):
            assert np.array_equal(np.array(a), np.array(b))


# ---------------------------------------------------------------- any path of lines and arcs
def brute_force(path, L, S):
    """kappa averaged over [S - L, S + L] by quadrature of the step function (the last segment continued)."""
    bounds = np.cumsum([sg.length for sg in path.segments])
    kap = np.array([sg.curvature for sg in path.segments])
    sig = np.linspace(S - L, S + L, 40001)
    k = kap[np.minimum(np.searchsorted(bounds, sig, side="right"), len(kap) - 1)]
    return np.trapezoid(k, sig) / (2 * L) if hasattr(np, "trapezoid") else np.trapz(k, sig) / (2 * L)


@pytest.mark.parametrize("specs, L", [
    (None, 50.0),  # the Section 4.3 path: windows apart
    ([{"type": "line", "length": 30.0}, {"type": "arc", "radius": 100.0, "angle_deg": 30.0},
      {"type": "arc", "radius": 60.0, "angle_deg": -40.0}, {"type": "line", "length": 15.0},
      {"type": "arc", "radius": 80.0, "angle_deg": 50.0}], 25.0),  # short segments: windows overlap
])
def test_moving_average_of_any_path(specs, L):
    path = load_path(SECTION43) if specs is None else PlanarPath.from_spec((0.0, 0.0), 0.0, specs)
    pv = CurvaturePreview(path, L)
    f = terms_fn(pv)
    starts = np.concatenate([[0.0], np.cumsum([sg.length for sg in path.segments])[:-1]])
    S = np.linspace(-10.0, path.length + 10.0, 1201)
    seg = np.clip(np.searchsorted(starts, S, side="right") - 1, 0, len(starts) - 1)
    kap_seg = np.array([path.segments[k].curvature for k in seg])
    chi_seg = np.array([path.segments[k].chi0 + path.segments[k].curvature * (s - starts[k]) for k, s in zip(seg, S)])
    out = np.array([[float(v) for v in f(s, k)] for s, k in zip(S, seg)])
    kappa_p, chi_p = kap_seg + out[:, 1], chi_seg + out[:, 0]
    # kappa_p is the moving average of kappa
    want = np.array([brute_force(path, L, s) for s in S])
    assert np.max(np.abs(kappa_p - want)) < 1e-6
    # chi_p is its integral (trapezoid on the grid, error h^2/12 max|kappa_p'|) and continuous
    h = S[1] - S[0]
    integ = chi_p[0] + np.concatenate([[0.0], np.cumsum(0.5 * (kappa_p[1:] + kappa_p[:-1]) * h)])
    assert np.max(np.abs(chi_p - integ)) < 1e-4  # the kinks of kappa_p at the window edges: ~h^2 |dkappa_j|/(16 L) each
    # the curvature rate is the derivative of kappa_p (central differences, away from the window edges)
    d = np.gradient(kappa_p, h)
    edges = np.concatenate([starts[1:] - L, starts[1:] + L])
    away = np.min(np.abs(S[:, None] - edges[None, :]), axis=1) > 2 * h
    assert np.max(np.abs(d[away] - out[away, 2])) < 1e-9
    # the float helper gives the same heading bump chi_p - chi
    assert np.max(np.abs(pv.heading_offset(S) - out[:, 0])) < 1e-12


def test_bad_preview_is_refused():
    with pytest.raises(ValueError, match="preview"):
        CurvaturePreview(line_arc(), 0.0)
    from supercav_casadi.simulation.scenario import load_scenario

    with pytest.raises(ValueError, match="preview"):
        load_scenario().with_(preview=-1.0)


# ---------------------------------------------------------------- closed loop
def _path_run(model, build_dir, preview, duration=6.0):
    from supercav_casadi.simulation.runner import SimOptions, simulate
    from supercav_casadi.simulation.scenario import load_scenario
    from supercav_casadi.studies.presets import montecarlo_scenario

    sc = montecarlo_scenario(load_scenario(), model.params.V, noise_deg_s=0.0, duration=duration)
    sc = sc.with_(disturbance="none", preview=preview)
    return simulate(model, sc, SimOptions(build_dir=build_dir)).summary


@needs_cc
def test_preview_lowers_the_cross_track_of_a_noiseless_path_run(model, build_dir):
    """The first 6 s of the Section 4.3 path (line, then the port arc from t = 4.0 s),
    no disturbance, no noise, compiled fast path: the cross-track peak 1 s after the arc
    entry (measured 2.06 m without preview: the feed-forward steps, the filter lags) falls
    with the scenario's preview (measured 0.08 m: what is left is the geometric offset of
    the ramp, about kappa L^2 / 6 = 0.08 m, corrected by the LOS term)."""
    from supercav_casadi.simulation.scenario import load_scenario

    L = load_scenario().preview
    assert L > 0.0
    without, with_ = _path_run(model, build_dir, 0.0), _path_run(model, build_dir, L)
    assert without["stopped"] == with_["stopped"] == ""
    assert without["max_cross_track_m"] > 1.5
    assert with_["max_cross_track_m"] < 0.25 * without["max_cross_track_m"]
    assert with_["rmse_cross_track_m"] < 0.5 * without["rmse_cross_track_m"]
