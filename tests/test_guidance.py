"""Tests of the planar path geometry (``supercav_casadi.guidance.path``) and the guidance laws
(``supercav_casadi.guidance.laws``).

Conventions (module docstring of ``guidance/path.py``, the yaw convention of
the paper's R_y(psi)): a heading chi points along ``(cos chi, -sin chi)`` in
the (X_E, Z_E) plane, chi grows in a turn to port, the starboard normal is
``(sin chi, cos chi)`` and the cross-track error is positive to starboard.
Every expected number below is worked out by hand from that geometry.
"""

from __future__ import annotations

import math
import textwrap

import casadi as ca
import numpy as np
import pytest

from supercav_casadi.guidance.laws import LOSGuidance, YawRateGuidance, wrap_angle
from supercav_casadi.guidance.path import PlanarPath, Segment, load_path
from supercav_casadi.layout import STATE
from supercav_casadi.params import MODELS_DIR

SECTION43 = MODELS_DIR / "paths" / "section43.toml"


def path_of(*specs, start=(0.0, 0.0), heading_deg=0.0):
    return PlanarPath.from_spec(start, math.radians(heading_deg), list(specs))


def proj(seg: Segment, X, Z):
    s, e, chi = seg.project(X, Z)
    return float(s), float(e), float(chi)


# ----------------------------------------------------------------- end points
@pytest.mark.parametrize(
    "heading_deg, end",
    [
        (0.0, (100.0, 0.0)),
        (90.0, (0.0, -100.0)),  # a port heading of 90 deg points to -Z_E (Z_E is starboard)
        (-90.0, (0.0, 100.0)),
        (180.0, (-100.0, 0.0)),
        (30.0, (100.0 * math.cos(math.radians(30)), -100.0 * math.sin(math.radians(30)))),
    ],
)
def test_line_end_point_and_heading(heading_deg, end):
    seg = path_of({"type": "line", "length": 100.0}, heading_deg=heading_deg).segments[0]
    X1, Z1, chi1 = seg.end()
    assert X1 == pytest.approx(end[0], abs=1e-12)
    assert Z1 == pytest.approx(end[1], abs=1e-12)
    assert chi1 == pytest.approx(math.radians(heading_deg), abs=1e-15)
    assert seg.curvature == 0.0 and seg.length == 100.0


def test_port_arc_end_point_heading_and_curvature():
    # radius 150, 90 deg to port from the origin along +X: centre (0, -150), end (150, -150), heading 90 deg
    seg = path_of({"type": "arc", "radius": 150.0, "angle_deg": 90.0}).segments[0]
    X1, Z1, chi1 = seg.end()
    assert (X1, Z1) == pytest.approx((150.0, -150.0), abs=1e-9)
    assert chi1 == pytest.approx(math.pi / 2, abs=1e-15)
    assert seg.curvature == pytest.approx(1.0 / 150.0, rel=1e-15)
    assert seg.length == pytest.approx(150.0 * math.pi / 2, rel=1e-15)


def test_starboard_arc_end_point_heading_and_curvature():
    # radius 100, 90 deg to starboard: centre (0, +100), end (100, 100), heading -90 deg (moving along +Z)
    seg = path_of({"type": "arc", "radius": 100.0, "angle_deg": -90.0}).segments[0]
    X1, Z1, chi1 = seg.end()
    assert (X1, Z1) == pytest.approx((100.0, 100.0), abs=1e-9)
    assert chi1 == pytest.approx(-math.pi / 2, abs=1e-15)
    assert seg.curvature == pytest.approx(-1.0 / 100.0, rel=1e-15)
    assert seg.length == pytest.approx(100.0 * math.pi / 2, rel=1e-15)


def test_half_circle_from_an_offset_start():
    # start (10, 20), heading 0, port half circle of radius 50: centre (10, -30), end (10, -80), heading 180 deg
    seg = path_of({"type": "arc", "radius": 50.0, "angle_deg": 180.0}, start=(10.0, 20.0)).segments[0]
    X1, Z1, chi1 = seg.end()
    assert (X1, Z1) == pytest.approx((10.0, -80.0), abs=1e-9)
    assert chi1 == pytest.approx(math.pi, abs=1e-15)


def test_segments_chain_end_to_start():
    p = path_of({"type": "line", "length": 40.0}, {"type": "arc", "radius": 30.0, "angle_deg": 45.0},
                {"type": "arc", "radius": 70.0, "angle_deg": -100.0}, {"type": "line", "length": 5.0},
                start=(3.0, -4.0), heading_deg=12.0)
    for a, b in zip(p.segments[:-1], p.segments[1:]):
        X1, Z1, chi1 = a.end()
        assert (b.X0, b.Z0, b.chi0) == pytest.approx((X1, Z1, chi1), abs=1e-12)
    assert p.segments[-1].chi0 == pytest.approx(math.radians(12.0 + 45.0 - 100.0), abs=1e-14)
    assert p.length == pytest.approx(40.0 + 30.0 * math.pi / 4 + 70.0 * math.radians(100.0) + 5.0, rel=1e-15)


def test_section43_path_by_hand():
    p = load_path(SECTION43)
    assert p.length == pytest.approx(1575.0, abs=1e-9)
    kinds = [s.kind for s in p.segments]
    assert kinds == ["line", "arc", "line", "arc", "line"]
    # line 300 -> (300, 0); port 90 deg R 200 -> (500, -200) heading 90;
    # line 250 along -Z -> (500, -450); starboard 120 deg R 200 about (700, -450) -> heading -30 deg
    R = 200.0
    ends = [s.end() for s in p.segments]
    assert ends[0] == pytest.approx((300.0, 0.0, 0.0), abs=1e-9)
    assert ends[1] == pytest.approx((300.0 + R, -R, math.pi / 2), abs=1e-9)
    assert ends[2] == pytest.approx((300.0 + R, -R - 250.0, math.pi / 2), abs=1e-9)
    assert ends[3] == pytest.approx((300.0 + 2.5 * R, -R - 250.0 - R * math.cos(math.radians(30)), -math.pi / 6),
                                    abs=1e-9)
    L5 = p.segments[4].length
    assert L5 == pytest.approx(1575.0 - 300.0 - 250.0 - R * (math.pi / 2 + 2 * math.pi / 3), abs=1e-9)
    assert ends[4][:2] == pytest.approx((ends[3][0] + L5 * math.cos(math.pi / 6),
                                         ends[3][1] + L5 * math.sin(math.pi / 6)), abs=1e-9)
    # the arcs' radius 200 m: 75 m/s over 200 m is 21.5 deg/s, well below the steady maximum
    assert [abs(1.0 / s.curvature) for s in p.segments if s.kind == "arc"] == pytest.approx([R, R])


# ------------------------------------------------------------ cross-track sign
def test_line_projection_sign_and_values():
    seg = path_of({"type": "line", "length": 100.0}).segments[0]
    assert proj(seg, 50.0, 10.0) == pytest.approx((50.0, 10.0, 0.0))   # +Z_E is starboard
    assert proj(seg, 50.0, -10.0) == pytest.approx((50.0, -10.0, 0.0))
    # heading 90 deg (towards -Z): starboard normal (1, 0), i.e. +X is starboard
    seg = path_of({"type": "line", "length": 100.0}, heading_deg=90.0).segments[0]
    assert proj(seg, 7.0, -30.0) == pytest.approx((30.0, 7.0, math.pi / 2))
    assert proj(seg, -7.0, -30.0) == pytest.approx((30.0, -7.0, math.pi / 2))


def test_port_arc_projection_sign():
    # port turn: starboard is outward
    seg = path_of({"type": "arc", "radius": 150.0, "angle_deg": 90.0}).segments[0]
    assert proj(seg, 0.0, 5.0) == pytest.approx((0.0, 5.0, 0.0), abs=1e-12)
    assert proj(seg, 0.0, -5.0) == pytest.approx((0.0, -5.0, 0.0), abs=1e-12)
    # 45 deg along the arc, 3 m outward: centre (0, -150), radius direction (sin 45, cos 45)
    a = math.pi / 4
    for d in (3.0, -3.0):
        X, Z = (150.0 + d) * math.sin(a), -150.0 + (150.0 + d) * math.cos(a)
        assert proj(seg, X, Z) == pytest.approx((150.0 * a, d, a), abs=1e-9)


def test_starboard_arc_projection_sign():
    # starboard turn: starboard is inward (towards the centre (0, 100))
    seg = path_of({"type": "arc", "radius": 100.0, "angle_deg": -90.0}).segments[0]
    assert proj(seg, 0.0, 5.0) == pytest.approx((0.0, 5.0, 0.0), abs=1e-12)
    assert proj(seg, 0.0, -5.0) == pytest.approx((0.0, -5.0, 0.0), abs=1e-12)
    a = math.pi / 3  # 60 deg along: the point at radius r is (r sin a, 100 - r cos a)
    for r, e in ((96.0, 4.0), (104.0, -4.0)):
        X, Z = r * math.sin(a), 100.0 - r * math.cos(a)
        assert proj(seg, X, Z) == pytest.approx((100.0 * a, e, -a), abs=1e-9)


def test_long_arc_projection_is_unwrapped():
    # a 270 deg port arc: a point 200 deg along must give s = R * 200 deg, not a wrapped negative angle
    R = 80.0
    seg = path_of({"type": "arc", "radius": R, "angle_deg": 270.0}).segments[0]
    a = math.radians(200.0)
    X, Z = R * math.sin(a), -R + R * math.cos(a)
    s, e, chi = proj(seg, X, Z)
    assert s == pytest.approx(R * a, abs=1e-9)
    assert e == pytest.approx(0.0, abs=1e-9)
    assert chi == pytest.approx(a, abs=1e-12)


def test_projection_works_on_casadi_symbols():
    import casadi as ca

    X, Z = ca.SX.sym("X"), ca.SX.sym("Z")
    for spec in ({"type": "line", "length": 10.0}, {"type": "arc", "radius": 20.0, "angle_deg": -60.0}):
        seg = path_of(spec).segments[0]
        f = ca.Function("p", [X, Z], list(seg.project(X, Z)))
        got = [float(v) for v in f(1.5, 0.7)]
        assert got == pytest.approx(list(proj(seg, 1.5, 0.7)), abs=1e-12)


# ---------------------------------------------------------------- distance_to
def test_distance_is_zero_on_sampled_points():
    p = load_path(SECTION43)
    pts = p.sample(2.5)
    assert len(pts) > 1575 / 2.5
    d = p.distance_to(pts[:, 0], pts[:, 1])
    assert np.max(d) < 1e-9
    c = PlanarPath.circle(math.radians(20.0), 75.0)
    pts = c.sample(5.0)
    assert np.max(c.distance_to(pts[:, 0], pts[:, 1])) < 1e-9


def test_distance_beside_and_beyond_a_line():
    p = path_of({"type": "line", "length": 100.0})
    X = np.array([50.0, 50.0, 110.0, -6.0, 0.0])
    Z = np.array([7.0, -7.0, 5.0, -8.0, 0.0])
    expected = [7.0, 7.0, math.hypot(10.0, 5.0), 10.0, 0.0]
    assert p.distance_to(X, Z) == pytest.approx(expected, abs=1e-12)


def test_distance_beside_and_beyond_an_arc():
    # port arc R = 150 over 90 deg, centre (0, -150), end (150, -150) heading -Z
    p = path_of({"type": "arc", "radius": 150.0, "angle_deg": 90.0})
    a = math.radians(30.0)
    X = [160.0 * math.sin(a), 130.0 * math.sin(a), 150.0, -20.0, 0.0]
    Z = [-150.0 + 160.0 * math.cos(a), -150.0 + 130.0 * math.cos(a), -170.0, 0.0, -150.0]
    # outside by 10, inside by 20, 20 m beyond the end along its tangent, 20 m behind the start, the centre
    expected = [10.0, 20.0, 20.0, 20.0, 150.0]
    assert p.distance_to(X, Z) == pytest.approx(expected, abs=1e-9)
    # beyond the end the full circle would be closer (about 1.33 m): the path stops at its end
    assert math.hypot(150.0, -20.0) - 150.0 < 2.0


def test_distance_starboard_arc_and_nearest_segment():
    p = path_of({"type": "line", "length": 100.0}, {"type": "arc", "radius": 100.0, "angle_deg": -90.0})
    # the arc turns to starboard about (100, 100) and ends at (200, 100)
    a = math.radians(45.0)
    X = [100.0 + 90.0 * math.sin(a), 200.0, 50.0]
    Z = [100.0 - 90.0 * math.cos(a), 130.0, -3.0]
    # 10 m inside the arc; 30 m beyond the arc end along +Z; 3 m beside the line
    assert p.distance_to(X, Z) == pytest.approx([10.0, 30.0, 3.0], abs=1e-9)


def test_full_circle_distance():
    c = PlanarPath.circle(math.radians(-15.0), 75.0)  # starboard circle, centre (0, +R)
    R = 75.0 / math.radians(15.0)
    X = np.array([0.0, R + 2.0, -R - 4.0])
    Z = np.array([R, R, R])
    assert c.distance_to(X, Z) == pytest.approx([R, 2.0, 4.0], abs=1e-9)
    assert c.length == pytest.approx(3 * 2 * math.pi * R)


def test_straight_circle_for_zero_yaw_rate():
    c = PlanarPath.circle(0.0, 75.0)
    assert [s.kind for s in c.segments] == ["line"]
    assert c.distance_to([10.0], [-3.0]) == pytest.approx([3.0])


# ---------------------------------------------------------------- load errors
def _write(tmp_path, text, name="p.toml"):
    f = tmp_path / name
    f.write_text(textwrap.dedent(text))
    return f


GOOD = """\
start = [1.0, 2.0]
heading_deg = 10.0
[[segment]]
type = "line"
length = 5.0
[[segment]]
type = "arc"
radius = 20.0
angle_deg = -30.0
"""


def test_load_path_reads_a_file(tmp_path):
    p = load_path(_write(tmp_path, GOOD))
    assert p.name == "p"
    assert (p.segments[0].X0, p.segments[0].Z0) == (1.0, 2.0)
    assert p.segments[0].chi0 == pytest.approx(math.radians(10.0))
    assert p.length == pytest.approx(5.0 + 20.0 * math.radians(30.0))


@pytest.mark.parametrize(
    "text, match",
    [
        ("colour = 'red'\n" + GOOD, "colour"),
        (GOOD + "[[segment]]\ntype = 'spiral'\nlength = 3.0\n", "spiral"),
        (GOOD + "[[segment]]\ntype = 'line'\nlength = 0.0\n", "length"),
        (GOOD + "[[segment]]\ntype = 'line'\nlength = -1.0\n", "length"),
        (GOOD + "[[segment]]\ntype = 'arc'\nradius = 0.0\nangle_deg = 10.0\n", "radius"),
        (GOOD + "[[segment]]\ntype = 'arc'\nradius = -5.0\nangle_deg = 10.0\n", "radius"),
        (GOOD + "[[segment]]\ntype = 'arc'\nradius = 5.0\nangle_deg = 0.0\n", "angle_deg"),
        (GOOD + "[[segment]]\ntype = 'arc'\nangle_deg = 10.0\n", "radius"),
        ("start = [0.0, 0.0]\n", "segment"),
        ("start = [0.0, 0.0\n", "cannot read"),
    ],
)
def test_load_path_errors(tmp_path, text, match):
    with pytest.raises(ValueError, match=match):
        load_path(_write(tmp_path, text))


def test_load_path_refuses_unknown_segment_key(tmp_path):
    with pytest.raises(ValueError, match="colour"):
        load_path(_write(tmp_path, GOOD + "colour = 'red'\n"))


def test_load_path_missing_file(tmp_path):
    with pytest.raises(ValueError, match="cannot read"):
        load_path(tmp_path / "nope.toml")


def test_empty_path_refused():
    with pytest.raises(ValueError):
        PlanarPath([])


# ------------------------------------------------------------ guidance laws
def _law(g, x, s, t):
    """Evaluate ``g.law`` numerically through a CasADi function (as the closed loop does)."""
    xs, ss, ts = ca.SX.sym("x", STATE.size), ca.SX.sym("s", g.state_layout.size), ca.SX.sym("t")
    out, s_next = g.law(xs, ss, ts)
    keys = ("psi_d", "psi_d_dot", "psi_d_ddot", "cross_track", "segment")
    f = ca.Function("g", [xs, ss, ts], [ca.vertcat(*(out[k] for k in keys)), s_next])
    o, sn = f(x, s, t)
    return dict(zip(keys, np.array(o).ravel())), np.array(sn).ravel()


def test_wrap_angle():
    assert float(wrap_angle(1.5 * math.pi)) == pytest.approx(-0.5 * math.pi)
    assert float(wrap_angle(-3.0)) == pytest.approx(-3.0)
    assert float(wrap_angle(2 * math.pi + 0.1)) == pytest.approx(0.1)


def test_yaw_rate_guidance_is_omega_t_and_keeps_its_command():
    g = YawRateGuidance()
    assert g.state_layout.names == ("yaw_rate_cmd",)
    np.testing.assert_array_equal(g.initial_state(np.zeros(12), 0.2), [0.2])
    out, s_next = _law(g, np.zeros(12), [0.2], 3.0)
    assert out == pytest.approx({"psi_d": 0.6, "psi_d_dot": 0.2, "psi_d_ddot": 0.0, "cross_track": 0.0,
                                 "segment": 0.0}, abs=1e-15)
    assert s_next.tolist() == [0.2]
    assert g.reference_path(0.2, 75.0).segments[0].curvature == pytest.approx(0.2 / 75.0)


LOS = dict(speed=75.0, lookahead=60.0, omega=3.0, zeta=1.0, dt=0.001)


def test_los_guidance_by_hand_on_a_line():
    """10 m to starboard of a line heading 0: the LOS heading is atan(10/60) to port, the filter
    accelerates towards it, and its state advances by semi-implicit Euler."""
    g = LOSGuidance(path_of({"type": "line", "length": 1000.0}), **LOS)
    x = STATE.pack(x_E=100.0, z_E=10.0, u=75.0)
    assert g.initial_state(STATE.pack(psi=0.3)).tolist() == [0.3, 0.0, 0.0]
    out, s_next = _law(g, x, [0.05, 0.01, 0.0], 1.0)
    acc = 9.0 * (math.atan(10.0 / 60.0) - 0.05) + 2 * 1.0 * 3.0 * (0.0 - 0.01)
    assert acc > 0  # towards port, back to the line
    assert out == pytest.approx({"psi_d": 0.05, "psi_d_dot": 0.01, "psi_d_ddot": acc, "cross_track": 10.0,
                                 "segment": 0.0}, rel=1e-14, abs=1e-15)
    r_dot = 0.01 + 0.001 * acc
    assert s_next == pytest.approx([0.05 + 0.001 * r_dot, r_dot, 0.0], rel=1e-15)


def test_los_guidance_advances_the_segment_and_feeds_the_curvature_forward():
    g = LOSGuidance(path_of({"type": "line", "length": 100.0}, {"type": "arc", "radius": 150.0, "angle_deg": 90.0}),
                    **LOS)
    x = STATE.pack(x_E=101.0, z_E=0.0, u=75.0)
    _, s_next = _law(g, x, [0.0, 0.0, 0.0], 0.0)
    assert s_next[2] == 1.0  # past the line's end: on to the arc
    _, s_next = _law(g, STATE.pack(x_E=99.0, u=75.0), [0.0, 0.0, 0.0], 0.0)
    assert s_next[2] == 0.0
    # on the arc (its start, on the path): only the feed-forward kappa V = 75/150 drives the filter
    out, s_next = _law(g, STATE.pack(x_E=100.0, u=75.0), [0.0, 0.0, 1.0], 0.0)
    assert out["cross_track"] == pytest.approx(0.0, abs=1e-12)
    assert out["psi_d_ddot"] == pytest.approx(2 * 1.0 * 3.0 * 75.0 / 150.0, rel=1e-12)
    assert s_next[2] == 1.0  # the last segment never advances
    assert g.reference_path(0.3, 75.0) is g.path
