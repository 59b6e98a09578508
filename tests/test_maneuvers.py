"""The maneuver catalogue (``models/maneuvers.toml``, :mod:`supercav_casadi.simulation.maneuvers`).

Each entry is checked against the definitions it replaced, written out here by hand (the
robustness study's, the roll-hold study's and the generated allocator's recorded cases), so
that the studies' outputs stay what they were; a new entry in a copy of the file is a maneuver
of the CLI and the studies without a code edit.
"""

from __future__ import annotations

import math

import pytest

from supercav_casadi.codegen.allocator import CL_SCENARIOS
from supercav_casadi.guidance.path import load_path
from supercav_casadi.params import data_file
from supercav_casadi.schema import SchemaError
from supercav_casadi.simulation import maneuvers as mv
from supercav_casadi.simulation.scenario import load_scenario
from supercav_casadi.studies import robustness as rb
from supercav_casadi.studies import roll_hold

DEG = math.pi / 180.0


def test_the_package_catalogue_holds_what_every_consumer_names():
    cat = mv.load_maneuvers()
    assert cat.names == ("path", "circle", "disturbed-circle", "circle_20", "disturbed_circle")
    assert rb.MANEUVERS == cat.names  # robustness --maneuver: any entry
    assert all(n in cat for n in CL_SCENARIOS) and all(n in cat for n in roll_hold.MANEUVERS.values())
    # the output keys stay what they were (roll_hold.json, the generated C's case names)
    assert tuple(roll_hold.MANEUVERS) == ("circle20", "disturbed_circle")
    assert CL_SCENARIOS == ("circle_20", "disturbed_circle")
    p = cat["path"]
    assert (p.kind, p.disturbance, p.controller, p.yaw_rate, p.duration) == ("path", "dq1", "rbfnn_robust", None, None)
    assert p.noise_q == pytest.approx(0.25 * DEG, rel=1e-15)  # 0.25 deg/s = 4.3633e-3 rad/s
    assert p.path_file == str(data_file("paths", "section43.toml"))
    c = cat["circle"]
    assert (c.yaw_rate, c.duration, c.disturbance, c.noise_q) == (math.radians(30.0), 20.0, None, None)
    assert (cat["circle_20"].yaw_rate, cat["circle_20"].duration, cat["circle_20"].noise_q) == (math.radians(20.0), 3.0, 0.0)
    assert cat["disturbed-circle"].yaw_rate is None and cat["disturbed-circle"].duration == 30.0


def test_robustness_scenarios_are_the_definitions_they_replaced(model):
    base = load_scenario()
    # path (Section 4.3): LOS along the package's path for its length / V, D_q1, 0.25 deg/s noise
    sc = rb.robustness_scenario(model, base, "path")
    f = str(data_file("paths", "section43.toml"))
    assert sc == base.with_(guidance="los", path_file=f, duration=load_path(f).length / model.params.V,
                            disturbance="dq1", noise_q=math.radians(0.25), controller="rbfnn_robust")
    assert rb.robustness_scenario(model, base, "path", duration=2.0, controller="rbfnn").controller == "rbfnn"
    # circle: 30 deg/s for 20 s, the base's disturbance and noise; the caller's yaw rate and duration win
    noisy = base.with_(disturbance="dq1", noise_q=0.01)
    assert rb.robustness_scenario(model, noisy, "circle") == noisy.with_(
        yaw_rate=math.radians(30.0), duration=20.0, controller="rbfnn_robust")
    sc = rb.robustness_scenario(model, noisy, "circle", yaw_rate_deg=12.0, duration=1.0, controller="smc")
    assert (sc.yaw_rate, sc.duration, sc.controller) == (math.radians(12.0), 1.0, "smc")
    # disturbed-circle: the paper's disturbance when the base has none, the base's own otherwise
    sc = rb.robustness_scenario(model, base, "disturbed-circle", yaw_rate_deg=20.0)
    assert (sc.disturbance, sc.duration, sc.yaw_rate) == ("paper", 30.0, math.radians(20.0))
    assert rb.robustness_scenario(model, noisy, "disturbed-circle", yaw_rate_deg=20.0).disturbance == "dq1"
    with pytest.raises(ValueError, match="--yaw-rate applies to the circle maneuvers, not to 'path'"):
        rb.robustness_scenario(model, base, "path", yaw_rate_deg=10.0)
    with pytest.raises(ValueError, match=r"maneuver must be one of \['path', .*got 'spiral'"):
        rb.robustness_scenario(model, base, "spiral")


def test_the_recorded_and_roll_hold_cases_are_the_definitions_they_replaced(model):
    """codegen's recorded cases were (yaw rate, disturbance, 3 s, noise 0); roll_hold's the same
    at its duration (3 s by default); the disturbed one at the maximum steady yaw rate less 1 deg/s."""
    from supercav_casadi.allocation.trim import default_disturbed_yaw_rate

    base, cat = load_scenario(), mv.load_maneuvers()
    assert cat["circle_20"].scenario(model, base) == base.with_(yaw_rate=math.radians(20.0), duration=3.0,
                                                                 disturbance="none", noise_q=0.0)
    w = default_disturbed_yaw_rate(model)
    assert 30.0 < math.degrees(w) < 40.0  # 34 deg/s for the default vehicle (docs/control.md)
    assert cat["disturbed_circle"].scenario(model, base, duration=1.5) == base.with_(
        yaw_rate=w, duration=1.5, disturbance="paper", noise_q=0.0)


def _catalogue(tmp_path, extra: str):
    """A copy of the package's catalogue with ``extra`` added (a top-level key goes first, as TOML needs)."""
    f = tmp_path / "maneuvers.toml"
    text = mv.default_maneuvers_path().read_text()
    f.write_text(text + "\n" + extra if extra.startswith("[") else extra + text)
    return f


def test_an_entry_added_to_a_copy_is_a_maneuver_of_the_cli_and_the_studies(model, tmp_path, monkeypatch):
    f = _catalogue(tmp_path, '[slow_turn]\nkind = "circle"\ndescription = "a 12 deg/s turn for 0.5 s"\n'
                             'yaw_rate_deg_s = 12.0\nduration = 0.5\ndisturbance = "none"\n')
    assert mv.maneuver_names(f)[-1] == "slow_turn"
    monkeypatch.setattr(mv, "default_maneuvers_path", lambda: f)
    from supercav_casadi.cli.parser import build_parser

    args = build_parser()[0].parse_args(["robustness", "--maneuver", "slow_turn"])
    assert args.maneuver == "slow_turn"
    sc = rb.robustness_scenario(model, load_scenario(), "slow_turn")
    assert (sc.yaw_rate, sc.duration, sc.disturbance, sc.controller) == (12.0 * DEG, 0.5, "none", "rbfnn_robust")


@pytest.mark.parametrize("extra, match", [
    ('[x]\nkind = "circle"\ndescription = "d"\nduration = 1.0\nyaw_rate = 3.0\n', r"\[x\] yaw_rate: unknown key"),
    ('[x]\ndescription = "d"\nduration = 1.0\n', r"\[x\] kind: "),
    ('[x]\nkind = "spiral"\ndescription = "d"\nduration = 1.0\n', r"\[x\] kind: must be one of"),
    ('[x]\nkind = "path"\ndescription = "d"\nyaw_rate_deg_s = 3.0\n', r"\[x\] yaw_rate_deg_s: a path's yaw rate"),
    ('[x]\nkind = "circle"\ndescription = "d"\n', r"\[x\] duration: a circle must give its duration"),
    ('[x]\nkind = "circle"\ndescription = "d"\nduration = 1.0\npath_file = "p.toml"\n', r"\[x\] path_file: only a path"),
    ('[x]\nkind = "circle"\ndescription = "d"\nduration = -1.0\n', r"\[x\] duration: must be > 0"),
    ('[x]\nkind = "circle"\ndescription = "d"\nduration = 1.0\nnoise_q_deg_s = -0.1\n', r"\[x\] noise_q_deg_s: must be >= 0"),
    ('x = 3\n', r"x: must be a table"),
])
def test_a_bad_entry_is_refused_naming_its_key(tmp_path, extra, match):
    with pytest.raises(SchemaError, match=match) as e:
        mv.load_maneuvers(_catalogue(tmp_path, extra))
    assert "\n" not in str(e.value) and str(tmp_path) in str(e.value)


def test_a_bad_disturbance_or_controller_name_is_refused_naming_its_key(model, tmp_path):
    cat = mv.load_maneuvers(_catalogue(tmp_path, '[x]\nkind = "circle"\ndescription = "d"\nduration = 1.0\n'
                                                 'yaw_rate_deg_s = 5.0\ndisturbance = "gale"\n'))
    with pytest.raises(SchemaError, match=r"\[x\] disturbance: must be one of \[.*'paper'.*got 'gale'"):
        cat["x"].scenario(model, load_scenario())
