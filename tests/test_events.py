"""The events of a run (simulation/events.py), one definition for summaries, reports and figures.

Synthetic LOG arrays built with the LOG layout by name; hand values:

* allocation, per step: alloc_ok = 1 and residual 0 -> met; alloc_ok = 1 and residual 0.05
  (> REACH_TOL = 1e-4) -> saturated best fit; alloc_ok = 0 (NOT_CONVERGED / INVALID_INPUT) ->
  failed whatever the residual; residual NaN or inf -> failed.
* episodes of f = 0 1 1 0 0 1 1 1 1 0 1 with dt = 1 ms: runs at steps 1-2, 5-8, 10: 3 episodes,
  the longest 4 ms starting at 5 ms, 7 ms in all.
"""

from __future__ import annotations

import numpy as np
import pytest

from supercav_casadi.layout import STATE
from supercav_casadi.plotting import tracks
from supercav_casadi.plotting.render import lost_label
from supercav_casadi.simulation import events as ev
from supercav_casadi.simulation import runner
from supercav_casadi.simulation.closed_loop import LOG
from supercav_casadi.simulation.runner import SimResult
from supercav_casadi.studies.reproduce import events_table

OK, RES = LOG.index("alloc_ok"), LOG.index("alloc_residual")


def _log(rows):
    """A LOG array of (alloc_ok, alloc_residual) per step, every other column 0."""
    log = np.zeros((len(rows), LOG.size))
    for k, (ok, r) in enumerate(rows):
        log[k, OK], log[k, RES] = ok, r
    return log


def test_a_saturated_best_fit_is_not_a_failure_a_non_converged_or_non_finite_step_is():
    log = _log([(1.0, 0.0), (1.0, 0.05), (0.0, 0.0), (0.0, 0.05), (1.0, np.nan), (1.0, np.inf),
                (1.0, 0.9 * ev.REACH_TOL), (1.0, 1.1 * ev.REACH_TOL)])
    assert ev.allocation_failed(log).tolist() == [False, False, True, True, True, True, False, False]
    assert ev.allocation_saturated(log).tolist() == [False, True, False, False, False, False, False, True]
    assert ev.allocation_unmet(log).tolist() == [False, True, True, True, True, True, False, True]
    # the old names still import from the runner, and are these
    assert runner.allocation_failed is ev.allocation_failed
    assert runner.loss_of_control_index is ev.loss_of_control_index
    assert ev.allocation_failed(np.zeros((0, LOG.size))).shape == (0,)


def test_episodes_counted_by_hand():
    f = [0, 1, 1, 0, 0, 1, 1, 1, 1, 0, 1]
    e = ev.episodes(f, 1e-3)
    assert e.count == 3
    assert e.longest_s == pytest.approx(4e-3) and e.longest_start_s == pytest.approx(5e-3)
    assert e.total_s == pytest.approx(7e-3)
    assert ev.episodes([0, 0, 0], 1e-3) == ev.Episodes(0, 0.0, 0.0, None)
    assert ev.episodes([1, 1], 0.5).longest_s == 1.0  # one episode over the whole series


def _made(n=1000, saturated=(), failed=(), blowup=None, planing=()):
    """A result of n 1-ms steps: saturated best fits, failed steps (not converged), a yaw-rate blow-up."""
    log = np.zeros((n, LOG.size))
    log[:, OK] = 1.0
    log[list(saturated), RES] = 0.2
    log[list(failed), OK] = 0.0
    log[list(planing), LOG.index("h_p")] = 1e-3
    log[list(planing), LOG.index("planing_force")] = np.linspace(100.0, 215.0, len(planing))
    x = np.zeros((n + 1, 12))
    if blowup is not None:
        x[blowup:, STATE.index("q")] = ev.LOSS_OF_CONTROL_RATE_RAD_S + 0.5
    res = SimResult(t=np.arange(n + 1) * 1e-3, x=x, delta=np.zeros((n + 1, 6)), adaptive=np.zeros((n + 1, 0)),
                    log=log)
    res.summary = {"controller": "pid", "yaw_rate_command_deg_s": 30.0, "stopped": ""} | ev.run_events(
        res.t, res.x, res.log, res.stopped, res.diagnostics.loss_index)
    return res


def test_run_events_count_saturation_failures_and_planing():
    s = _made(saturated=[*range(100, 150), *range(300, 310)], failed=[149, 150, 700], planing=range(400, 420)).summary
    # unmet steps 100-150 (a failure at 150 does not end the saturation), 300-309, 700
    assert (s["saturation_episodes"], s["saturated_steps"], s["allocation_failures"]) == (3, 59, 3)
    assert s["longest_saturation_s"] == pytest.approx(0.051) and s["saturation_time_s"] == pytest.approx(0.062)
    assert s["planing_time_s"] == pytest.approx(0.020) and s["planing_episodes"] == 1
    assert s["max_planing_force_N"] == pytest.approx(215.0) and s["max_planing_force_t_s"] == pytest.approx(0.419)
    assert s["loss_of_control_s"] is None
    text = ev.events_text(s)
    assert "planing 20 ms in 1 episode(s), peak 215 N at 0.419 s" in text
    assert "3 saturation episode(s) (59 saturated steps), longest 51 ms, total 62 ms" in text
    assert "3 failed allocation(s)" in text and "lost" not in text
    assert "estimator collapse" not in text
    assert "2 estimator collapse(s)" in ev.events_text(s | {"estimator_collapses": 2})


def test_one_loss_time_in_the_summary_the_report_and_the_figure():
    """The loss is dated once (events.loss_of_control_index on the unmet steps): the summary's
    loss_of_control_s, the report's text and the figure's x marker and legend are that time."""
    import matplotlib.pyplot as plt

    res = _made(saturated=range(220, 320), blowup=320)
    k = res.diagnostics.loss_index
    assert k == 220  # the start of the saturation the vehicle never came back from, not the blow-up
    t_loss = res.summary["loss_of_control_s"]
    assert t_loss == ev.loss_time(res.t, k) == pytest.approx(0.220)
    assert f"lost at {t_loss:.3f} s" in ev.events_text(res.summary)
    row = {"controller": "pid", "yaw_rate_deg_s": 30.0} | res.summary
    table = events_table([row], {}, {})
    assert table[0][0] == "Events, sweep PID 30 deg/s" and f"lost at {t_loss:.3f} s" in table[0][2]
    assert lost_label(res, "PID 30 deg/s") == f"PID 30 deg/s (lost at t = {t_loss:.2f} s)"
    fig, ax = plt.subplots()
    try:
        res.x[:, STATE.index("x_E")] = np.arange(len(res.t)) * 0.075  # 75 m/s straight ahead
        arts = tracks.draw_track(ax, tracks.Extents(), res, label="PID")
        marker = [a for a in arts if a.get_marker() == "x"][0]
        assert marker.get_ydata()[0] == pytest.approx(75.0 * t_loss)  # X_E at the loss time
    finally:
        plt.close(fig)


def test_events_over_runs():
    runs = [_made(saturated=range(10, 60)).summary, _made(planing=range(5)).summary,
            _made(saturated=range(200, 300), blowup=300).summary]
    e = ev.events_over_runs(runs)
    assert (e["runs"], e["planing_runs"], e["saturation_episodes"], e["lost_runs"]) == (3, 1, 2, 1)
    assert e["longest_saturation_s"] == pytest.approx(0.1) and e["estimator_collapses"] is None
    assert ev.events_over_runs_text(e).startswith("1 of 3 runs plane (peak 215 N); 2 saturation episode(s), longest 100 ms")
