"""Saturation episodes bridged across short gaps (simulation/events.py ``bridged``,
``SATURATION_BRIDGE_S`` = 10 ms) and the criterion that judges them (studies/criteria.py).

Hand-built flag series with dt = 1 ms (1 = an unmet step), lengths counted by hand:

* 5 on / 1 off repeated over 0.5 s (83 full periods and 2 steps on: 500 steps, the last on)
  -> raw: 84 episodes of at most 5 ms; bridged: one episode from step 0 to step 499 = 0.500 s.
* 100 on, 20 off, 100 on: the 20 ms gap is at least the bridge -> two episodes of 0.100 s.
* 100 on, 10 off, 100 on: a gap exactly at the bridge (10 steps = 10 ms) ends the episode.
* 100 on, 9 off, 100 on: 9 ms < 10 ms is bridged -> one episode of 0.209 s.
* met steps before the first and after the last unmet step are not gaps; an episode running to
  the run's end ends there.
"""

from __future__ import annotations

import numpy as np
import pytest

from supercav_casadi.simulation import events as ev
from supercav_casadi.simulation.closed_loop import LOG
from supercav_casadi.studies import criteria as cr
from supercav_casadi.studies import uncertainty

DT = 1e-3


def _series(*blocks):
    """A flag series from (value, steps) blocks."""
    return np.concatenate([np.full(n, bool(v)) for v, n in blocks])


def test_the_bridge_is_the_fin_and_loop_time_scale():
    # 1/100 s: the BANDWIDTH bound of models/design/bounds.toml; ten control steps of 1 ms
    assert ev.SATURATION_BRIDGE_S == pytest.approx(0.010)


def test_chattering_5_on_1_off_over_half_a_second_is_one_episode():
    f = np.tile([1, 1, 1, 1, 1, 0], 84)[:500].astype(bool)
    assert f[-1] and f.sum() == 417
    raw = ev.episodes(f, DT)
    assert raw.count == 84 and raw.longest_s == pytest.approx(0.005)
    b = ev.episodes(ev.bridged(f, DT), DT)
    assert (b.count, b.longest_start_s) == (1, 0.0)
    assert b.longest_s == pytest.approx(0.500)


def test_a_gap_at_or_past_the_bridge_ends_the_episode_a_shorter_one_does_not():
    for gap, count, longest in ((20, 2, 0.100), (10, 2, 0.100), (9, 1, 0.209), (1, 1, 0.201)):
        f = _series((1, 100), (0, gap), (1, 100))
        b = ev.episodes(ev.bridged(f, DT), DT)
        assert (b.count, b.longest_s) == (count, pytest.approx(longest)), gap
    # the same gap in seconds at another step: 5 steps of 2 ms = 10 ms, not bridged; 4 (8 ms) bridged
    assert ev.episodes(ev.bridged(_series((1, 50), (0, 5), (1, 50)), 2e-3), 2e-3).count == 2
    assert ev.episodes(ev.bridged(_series((1, 50), (0, 4), (1, 50)), 2e-3), 2e-3).longest_s == pytest.approx(0.208)


def test_met_steps_at_the_ends_are_not_gaps_and_an_episode_ends_with_the_run():
    f = _series((0, 3), (1, 50), (0, 4), (1, 30))  # the run ends saturated
    b = ev.bridged(f, DT)
    assert b[:3].tolist() == [False] * 3 and b[3:].all()
    e = ev.episodes(b, DT)
    assert (e.count, e.longest_s, e.longest_start_s) == (1, pytest.approx(0.084), pytest.approx(0.003))
    g = _series((1, 5), (0, 3))  # met steps after the last unmet one stay met
    assert ev.bridged(g, DT).tolist() == [True] * 5 + [False] * 3
    assert not ev.bridged(np.zeros(7, bool), DT).any() and ev.bridged(np.zeros(0, bool), DT).shape == (0,)
    assert ev.bridged(f, DT, gap_s=0.0).tolist() == f.tolist()  # no bridge: the raw series


def _log(saturated=(), failed=(), n=600):
    log = np.zeros((n, LOG.size))
    log[:, LOG.index("alloc_ok")] = 1.0
    log[list(saturated), LOG.index("alloc_residual")] = 0.2  # > REACH_TOL: a saturated best fit
    log[list(failed), LOG.index("alloc_ok")] = 0.0  # not converged
    return log


def test_a_failed_step_inside_a_chattering_saturation_is_part_of_the_episode():
    # saturated 4 ms on / 2 ms off over steps 0-299; step 302 failed (after a 2 ms gap); then met
    sat = [k for k in range(300) if k % 6 < 4]
    log = _log(saturated=sat, failed=[302])
    t = np.arange(len(log) + 1) * DT
    s = ev.run_events(t, np.zeros((len(t), 12)), log)
    assert s["saturation_episodes"] == 51 and s["longest_saturation_s"] == pytest.approx(0.004)
    # bridged: from step 0 to the failed step 302 (its gap 298-301 is 4 ms, bridged): 303 steps
    assert s["longest_bridged_saturation_s"] == pytest.approx(0.303)
    assert "longest bridged across gaps under 10 ms 303 ms" in ev.events_text(s)
    assert "bridged" not in ev.events_text(ev.run_events(t, np.zeros((len(t), 12)), _log(range(100, 120))))


def _row(**kw):
    base = {"run": 0, "seed": 0, "params": {}, "stopped": "", "error": "", "max_cross_track_m": 0.4,
            "planing_time_fraction": 0.0, "allocation_failures": 0}
    return base | kw


# the loophole's row: sample 95 at a 16.5 deg rudder with re-tuned gains (docs/tuning.md): 456 episodes
# of at most 6 ms, 0.678 s saturated; its bridged episode as measured when re-run (docs/tuning.md)
CHATTER = dict(saturated_steps=678, saturation_episodes=456, longest_saturation_s=0.006, saturation_time_s=0.678)


def test_the_chattering_row_fails_and_a_row_without_the_bridged_key_is_judged_by_the_old_rule():
    c = uncertainty.load_uncertainty().criteria
    assert c.max_saturation_episode_s == 0.25
    chatter = _row(**CHATTER, longest_bridged_saturation_s=0.453)
    assert cr.evaluate(chatter, c) == (False, ["saturation_episode"])
    short = _row(**CHATTER, longest_bridged_saturation_s=0.25)  # at the limit: holds
    assert cr.evaluate(short, c) == (True, [])
    legacy = _row(**CHATTER)  # made before the bridge: the raw 6 ms longest run, which passes
    assert cr.evaluate(legacy, c) == (True, [])
    # and the raw run still fails a legacy row whose own episode was long
    assert cr.evaluate(_row(**CHATTER | {"longest_saturation_s": 0.35}), c) == (False, ["saturation_episode"])
    v = cr.verdict([chatter, short, legacy, _row(error="refused", saturated_steps=0)], c)
    assert (v["passed"], v["old_rule_rows"], v["failure_reasons"]) == (2, 1, {"error": 1, "saturation_episode": 1})
    text = "\n".join(cr.verdict_lines("study", v))
    assert "1 row(s) made before saturation gaps were bridged" in text
    assert "old rule" in cr.report_markdown({"runs": 4, **v})
    assert cr.verdict([legacy], cr.STRICT)["old_rule_rows"] == 0  # the strict criteria judge no episode
    assert "old rule" not in "\n".join(cr.verdict_lines("study", cr.verdict([chatter], c)))


def test_a_store_made_before_the_bridge_is_refused_on_resume_naming_the_bridge(tmp_path):
    """Its rows carry no bridged episode and their pass flags are the old rule's: resuming it would
    mix two rules in one study, so its manifest differs in one named field."""
    from supercav_casadi.model import VehicleModel
    from supercav_casadi.simulation.scenario import load_scenario
    from supercav_casadi.studies import runfolder as rf
    from supercav_casadi.studies.engine import study_config

    new = study_config(VehicleModel.from_file(), load_scenario())
    assert new["saturation_bridge_s"] == ev.SATURATION_BRIDGE_S
    old = {k: v for k, v in new.items() if k != "saturation_bridge_s"}
    rf.write_json(tmp_path / "manifest.json", rf.manifest("robustness", old))
    with pytest.raises(rf.ManifestMismatch) as exc:
        rf.prepare_study_folder(tmp_path, rf.manifest("robustness", new), fresh=False)
    msg = str(exc.value)
    assert "saturation_bridge_s null there, 0.01 here" in msg and "\n" not in msg


def test_a_tune_store_made_before_the_bridge_says_its_pass_flags_are_the_old_rules():
    from types import SimpleNamespace

    from supercav_casadi.cli.options_tune import tune_text
    from supercav_casadi.studies.tune_report import _old_rule_rows

    st = SimpleNamespace(rows={0: {"error": "", "longest_saturation_s": 0.006},
                               1: {"error": "", "longest_saturation_s": 0.0, "longest_bridged_saturation_s": 0.0},
                               2: {"error": "refused"}})
    assert _old_rule_rows(st) == 1
    r = {"study": "tune-actuator", "variable": "delta_r_max", "unit": "deg", "success_required": 0.95,
         "runs_per_step": 1, "verdict": "bracketed", "bracket": [16.0, 17.0], "steps": [], "old_rule_rows": 1}
    assert "1 row(s) made before saturation gaps were bridged: their pass flags are the old rule's" in tune_text(r, "X")
    assert "bridged" not in tune_text(r | {"old_rule_rows": 0}, "X")
