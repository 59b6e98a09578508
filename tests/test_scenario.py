"""Tests of the scenario file and loader (``supercav_casadi.simulation.scenario``).

The defaults are the gains of Yang, Lu & Xu (2023), Sections 4.1-4.2:
C = k = 10 and eps = 0.01 for the sliding modes; gamma = 0.04, lambda = 80,
rho = 0.008, seven centres {-1, -0.25, -0.1, 0, 0.1, 0.25, 1} of width 0.1 for
the RBF networks; a 1 ms control step. The values the paper leaves open
(boundary layer, PID gains, roll feedback) are the project's assumptions and
only their presence is checked here.
"""

from __future__ import annotations

import dataclasses
import math
import textwrap

import pytest

from supercav_casadi.control.gains import PIDGains, RBFGains, SMCGains
from supercav_casadi.simulation.scenario import Scenario, default_scenario_path, load_scenario


def _file(tmp_path, text, name="sc.toml"):
    f = tmp_path / name
    f.write_text(textwrap.dedent(text))
    return f


# ------------------------------------------------------------------ defaults
def test_default_file_has_the_papers_gains():
    sc = load_scenario()
    s, r = sc.smc, sc.rbf
    for k in ("C_psi", "k_psi", "k_w", "C_theta", "k_theta", "k_v"):
        assert getattr(s, k) == 10.0, k
    for k in ("eps_psi", "eps_w", "eps_theta"):
        assert getattr(s, k) == 0.01, k
    assert s.switching == "sat"  # Section 4.2 replaces sgn by a saturation
    assert s.boundary_layer > 0
    assert r.gamma_q == r.gamma_w == 0.04
    assert r.lambda_q == r.lambda_w == 80.0
    assert r.rho == 0.008
    assert sorted(r.centers) == [-1.0, -0.25, -0.1, 0.0, 0.1, 0.25, 1.0]
    assert len(r.centers) == 7
    assert r.width == 0.1
    assert sc.dt == 0.001
    assert sc.substeps == 1
    assert sc.n_steps == round(sc.duration / 0.001)


def test_default_file_matches_dataclass_defaults():
    """The file and the code agree: no value is set only in one place."""
    sc = load_scenario()
    assert sc.smc == SMCGains()
    assert sc.rbf == RBFGains()
    assert sc.pid == PIDGains()
    plain = Scenario()
    for f in dataclasses.fields(Scenario):
        if f.name != "source":
            assert getattr(sc, f.name) == getattr(plain, f.name), f.name
    assert sc.source == str(default_scenario_path())


def test_default_settings():
    sc = load_scenario()
    assert sc.controller == "rbfnn"
    assert sc.guidance == "yaw_rate"
    assert sc.disturbance == "none"
    assert sc.disturbance_units == "force"
    assert sc.noise_q == 0.0
    assert sc.lookahead == 60.0
    assert sc.roll_feedback is True


# ----------------------------------------------------------------- overrides
def test_overrides_replace_file_values(tmp_path):
    f = _file(tmp_path, """
        [simulation]
        dt = 0.002
        """)
    sc = load_scenario(f, dt=0.0005, controller="smc", yaw_rate=math.radians(25.0), duration=3.0,
                       disturbance="dq1", seed=11)
    assert sc.dt == 0.0005
    assert sc.controller == "smc"
    assert sc.yaw_rate == pytest.approx(math.radians(25.0))
    assert sc.duration == 3.0
    assert sc.n_steps == 6000
    assert sc.disturbance == "dq1"
    assert sc.seed == 11
    assert load_scenario(f).dt == 0.002


def test_with_returns_a_modified_copy():
    sc = load_scenario()
    sc2 = sc.with_(controller="pid", seed=3)
    assert (sc2.controller, sc2.seed) == ("pid", 3)
    assert (sc.controller, sc.seed) == ("rbfnn", 0)
    with pytest.raises(ValueError, match="controller"):
        sc.with_(controller="lqr")


def test_a_partial_file_keeps_the_other_defaults(tmp_path):
    f = _file(tmp_path, """
        [smc]
        C_psi = 5.0
        switching = "sgn"
        [rbf]
        centers = [-1, 0, 1]
        [simulation]
        noise_q_deg_s = 0.25
        disturbance_units = "acceleration"
        substeps = 2
        [guidance]
        lookahead_m = 30.0
        [roll]
        feedback = false
        k_p = 10.0
        """)
    sc = load_scenario(f)
    assert sc.smc.C_psi == 5.0 and sc.smc.switching == "sgn"
    assert sc.smc.k_psi == 10.0 and sc.smc.eps_psi == 0.01
    assert sc.rbf.centers == (-1.0, 0.0, 1.0) and sc.rbf.gamma_q == 0.04
    assert sc.noise_q == pytest.approx(math.radians(0.25))
    assert sc.disturbance_units == "acceleration"
    assert sc.substeps == 2
    assert sc.lookahead == 30.0 and sc.filter_omega == 3.0
    assert sc.roll_feedback is False and sc.roll_kp == 10.0 and sc.roll_kphi == 40000.0
    assert sc.dt == 0.001
    assert sc.source == str(f)


# -------------------------------------------------------------------- errors
@pytest.mark.parametrize(
    "text, key",
    [
        ("[wind]\nspeed = 3.0\n", "wind"),                         # unknown section
        ("[smc]\nC_pzi = 10.0\n", "C_pzi"),                        # unknown gain
        ("[rbf]\nsigma = 1.0\n", "sigma"),
        ("[simulation]\nstep = 0.001\n", "step"),                  # unknown setting
        ("[guidance]\nlookahead = 60.0\n", "lookahead"),
        ("[roll]\nk_d = 1.0\n", "k_d"),
        ("[smc]\nk_psi = 0.0\n", "k_psi"),                         # non-positive gains
        ("[smc]\neps_w = -0.01\n", "eps_w"),
        ("[rbf]\nlambda_q = 0\n", "lambda_q"),
        ("[rbf]\nrho = -0.008\n", "rho"),
        ("[pid]\nK_i = -1.0\n", "K_i"),
        ("[smc]\nC_theta = 'ten'\n", "C_theta"),                   # not a number
        ("[smc]\nk_w = true\n", "k_w"),
        ("[smc]\nC_psi = nan\n", "C_psi"),
        ("[smc]\nswitching = 'tanh'\n", "switching"),              # bad switching name
        ("[rbf]\ncenters = []\n", "centers"),
        ("[rbf]\ncenters = [0.0, 'a']\n", "centers"),
        ("[simulation]\ndisturbance_units = 'newton'\n", "disturbance_units"),  # bad units
        ("[simulation]\ndt = 0.0\n", "dt"),
        ("[simulation]\ndt = -0.001\n", "dt"),
        ("[simulation]\nsubsteps = 0\n", "substeps"),
        ("[simulation]\nnoise_q_deg_s = -1.0\n", "noise_q"),
        ("[guidance]\nlookahead_m = 0.0\n", "lookahead"),
        ("[guidance]\nfilter_omega = -3.0\n", "filter_omega"),
        ("[guidance]\npreview_m = -5.0\n", "preview"),
        ("[roll]\nfeedback = 'yes'\n", "feedback"),
        ("[roll]\nk_phi = 0.0\n", "k_phi"),
    ],
)
def test_bad_file_raises_value_error_naming_the_key(tmp_path, text, key):
    f = _file(tmp_path, text)
    with pytest.raises(ValueError) as exc:
        load_scenario(f)
    msg = str(exc.value)
    assert msg.startswith(f"{f}: ["), msg  # the one format: file: [table] key: why
    assert f"] {key}" in msg or f"[{key}]" in msg, msg


@pytest.mark.parametrize("text, key", [("[simulation]\ndt = 'fast'\n", "dt"),
                                       ("[guidance]\nlookahead_m = 'far'\n", "lookahead_m")])
def test_non_numeric_setting_names_the_key(tmp_path, text, key):
    with pytest.raises(ValueError) as exc:
        load_scenario(_file(tmp_path, text))
    assert key in str(exc.value)


@pytest.mark.parametrize(
    "kw, key",
    [
        ({"controller": "lqr"}, "controller"),
        ({"guidance": "gps"}, "guidance"),
        ({"disturbance": "wind"}, "disturbance"),
        ({"disturbance_units": "newton"}, "disturbance_units"),
        ({"duration": 0.0}, "duration"),
        ({"duration": float("inf")}, "duration"),
        ({"dt": -1.0}, "dt"),
        ({"noise_q": -0.1}, "noise_q"),
        ({"noise_q": float("nan")}, "noise_q"),
        ({"yaw_rate": float("nan")}, "yaw_rate"),
        ({"substeps": 1.5}, "substeps"),
    ],
)
def test_bad_override_raises_value_error_naming_the_key(kw, key):
    with pytest.raises(ValueError, match=key):
        load_scenario(**kw)


def test_unreadable_files(tmp_path):
    with pytest.raises(ValueError, match="cannot read"):
        load_scenario(tmp_path / "missing.toml")
    with pytest.raises(ValueError, match="cannot read"):
        load_scenario(_file(tmp_path, "[smc\nC_psi = 1\n"))


def test_scenario_validates_directly():
    with pytest.raises(ValueError, match="disturbance"):
        Scenario(disturbance="gust")
    assert Scenario(disturbance="paper").disturbance == "paper"
    assert Scenario(disturbance="dq1").disturbance == "dq1"


# ------------------------------------------------------- loop shape vs run time
def test_every_field_is_run_time_or_loop_shaping():
    """RUNTIME names only real fields, and the loop shape is every other field: a new Scenario
    field shapes the loop unless it is added to RUNTIME (then test_run_time_fields_do_not_change_
    the_compiled_loop in test_loop_blocks.py checks the claim by building both loops)."""
    from supercav_casadi.simulation.scenario import RUNTIME, LoopShape

    names = [f.name for f in dataclasses.fields(Scenario)]
    shape = [f.name for f in dataclasses.fields(LoopShape)]
    assert RUNTIME <= set(names), sorted(RUNTIME - set(names))
    assert not set(shape) & RUNTIME
    assert shape == [n for n in names if n not in RUNTIME]  # same order, nothing dropped
    assert RUNTIME == {"duration", "yaw_rate", "noise_q", "seed", "source"}


def test_loop_shape_is_one_comparison():
    a = Scenario()
    assert a.loop_shape() == a.with_(seed=3, yaw_rate=0.1, noise_q=0.01, duration=2.0, source="x").loop_shape()
    assert hash(a.loop_shape()) == hash(Scenario(seed=5).loop_shape())
    for kw in (dict(controller="smc"), dict(dt=0.002), dict(substeps=2), dict(smc=SMCGains(k_psi=5.0)),
               dict(guidance="los", path_file="p.toml"), dict(disturbance="paper"), dict(roll_feedback=False)):
        b = a.with_(**kw)
        assert a.loop_shape() != b.loop_shape(), kw
        assert set(a.loop_shape().differences(b.loop_shape())) == set(kw), kw
    with pytest.raises(dataclasses.FrozenInstanceError):
        a.loop_shape().dt = 1.0
