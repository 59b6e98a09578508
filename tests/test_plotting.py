"""Tests of the simulation figures (``supercav_casadi.plotting``).

Short closed-loop runs (1 s, the CasADi VM path: no compiler) feed every
figure function; the tests check that the PNG files are written, are real
images of some size, and that bad input is refused with a clear message.
The renderer is checked on the caller's axes against the series it draws,
and the run diagnostics (allocation failures, loss of control) against
hand-made results.
"""

from __future__ import annotations

import math
from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np
import pytest

from supercav_casadi.guidance.path import distance_to_polyline
from supercav_casadi.layout import STATE
from supercav_casadi.plotting import render, sim
from supercav_casadi.plotting import run as run_figs
from supercav_casadi.plotting import sweep as sweep_figs
from supercav_casadi.plotting.render import DEG, Figure, Panel, Run, Series
from supercav_casadi.simulation import runner
from supercav_casadi.simulation.closed_loop import LOG
from supercav_casadi.simulation.runner import SimResult, SimOptions, simulate
from supercav_casadi.simulation.scenario import load_scenario

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"
MIN_BYTES = 5_000  # a figure with axes, labels and lines is well above this


def _run(model, **kw):
    sc = load_scenario(duration=1.0, **kw)
    return simulate(model, sc, SimOptions(backend="fast-vm"))


@pytest.fixture(scope="module")
def runs(model):
    """The short runs the figures are drawn from (built once)."""
    return {
        "rbfnn": _run(model, yaw_rate=math.radians(20), controller="rbfnn", disturbance="paper"),
        "smc": _run(model, yaw_rate=math.radians(20), controller="smc", disturbance="paper"),
        "smc10": _run(model, yaw_rate=math.radians(10), controller="smc"),
        "pid10": _run(model, yaw_rate=math.radians(10), controller="pid"),
        "pid20": _run(model, yaw_rate=math.radians(20), controller="pid"),
        "los": _run(model, guidance="los", path_file="models/paths/section43.toml",
                    disturbance="dq1", noise_q=math.radians(0.25), seed=1),
    }


def _check_pngs(paths, names, out: Path):
    assert [p.name for p in paths] == [f"{n}.png" for n in names]
    for p in paths:
        assert p.parent == out
        data = p.read_bytes()
        assert data[:8] == PNG_MAGIC, p
        assert len(data) > MIN_BYTES, (p, len(data))


def test_plot_run(runs, model, tmp_path):
    lim = np.degrees(model.params.deflection_limits)
    paths = sim.plot_run(runs["rbfnn"], tmp_path, prefix="r_", limits_deg=lim)
    names = ["trajectory", "positions", "orientations", "angular_velocities", "linear_velocities",
             "deflections", "thrust_mass", "centreline_offsets", "fin_efficiency", "planing",
             "forces_moments", "allocation", "controller"]
    _check_pngs(paths, [f"r_{n}" for n in names], tmp_path)


def test_plot_run_refuses_empty_result(tmp_path):
    empty = SimResult(t=np.zeros(1), x=np.zeros((1, 12)), delta=np.zeros((1, 6)),
                      adaptive=np.zeros((1, 0)), log=np.zeros((0, 34)))
    with pytest.raises(ValueError, match="empty simulation result"):
        sim.plot_run(empty, tmp_path)
    assert not list(tmp_path.glob("*.png"))


def test_plot_run_refuses_bad_limits(runs, tmp_path):
    with pytest.raises(ValueError, match="limits_deg"):
        sim.plot_run(runs["smc10"], tmp_path, limits_deg=[15.0, 15.0])


def test_plot_sweep_with_pid(runs, tmp_path):
    results = {"10 deg/s": runs["smc10"], "20 deg/s": runs["smc"]}
    pid = {"10 deg/s": runs["pid10"], "20 deg/s": runs["pid20"]}
    paths = sim.plot_sweep(results, tmp_path, pid_results=pid)
    names = ["sweep_positions", "sweep_orientations", "sweep_angular_velocities", "sweep_linear_velocities",
             "sweep_cavitator", "sweep_elevators", "sweep_rudders", "sweep_thrust",
             "sweep_centreline_offsets", "sweep_fin_efficiency", "sweep_trajectories",
             "pid_trajectories", "pid_planing_force", "pid_velocities"]
    _check_pngs(paths, names, tmp_path)


def test_plot_sweep_without_pid(runs, tmp_path):
    paths = sim.plot_sweep({"20 deg/s": runs["smc"]}, tmp_path)
    assert len(paths) == 11
    assert not any(p.name.startswith("pid_") for p in paths)
    with pytest.raises(ValueError, match="empty"):
        sim.plot_sweep({}, tmp_path)


def test_plot_comparison(runs, tmp_path):
    paths = sim.plot_comparison(runs["rbfnn"], runs["smc"], tmp_path)
    names = ["cmp_linear_velocities", "cmp_angular_velocities", "cmp_disturbance_Dq", "cmp_disturbance_Dw",
             "cmp_cavitator", "cmp_elevators", "cmp_rudders", "cmp_forces", "cmp_torques", "cmp_roll_rate",
             "cmp_centreline", "cmp_fin_efficiency", "cmp_trajectory"]
    _check_pngs(paths, names, tmp_path)


def test_plot_montecarlo(runs, tmp_path):
    first = runs["los"]
    rows = [{"run": i, "max_cross_track_m": 2.0 + 0.1 * i, "rmse_cross_track_m": 1.0 + 0.05 * i}
            for i in range(5)]
    others = [(first.series("x_E") + 0.5, first.series("z_E")), np.c_[first.series("x_E"), first.series("z_E") - 0.5]]
    paths = sim.plot_montecarlo(first, rows, tmp_path, others=others)
    names = ["mc_paths", "mc_errors", "mc_actuators", "mc_fin_efficiency", "mc_velocities",
             "mc_disturbance", "mc_sliding_surface"]
    _check_pngs(paths, names, tmp_path)


def test_montecarlo_figures_name_the_first_run_by_its_stored_id(runs, monkeypatch, tmp_path):
    """The store numbers runs from 0 and the figures draw run 0's series: the legend said "run 1"."""
    from supercav_casadi.plotting import montecarlo as mcp

    first = runs["los"]
    rows = [{"run": i, "max_cross_track_m": 2.0, "rmse_cross_track_m": 1.0} for i in range(3)]
    fig = mcp._paths(first, rows, [], 0)
    labels = [t.get_text() for t in fig.axes[0].get_legend().get_texts()]
    assert any(lab.startswith("run 0") for lab in labels) and not any("run 1" in lab for lab in labels)
    plt.close(fig)
    titles = []
    real = mcp.draw_figure
    monkeypatch.setattr(mcp, "draw_figure", lambda spec, *a, context, **k: titles.append(
        render._fill(spec.title, context)) or real(spec, *a, context=context, **k))
    sim.plot_montecarlo(first, rows, tmp_path, first_id=7)
    assert [t for t in titles if "run" in t] and all("run 7 (Fig." in t for t in titles if "run" in t)


def test_distance_to_polyline():
    path = np.array([[0.0, 0.0], [10.0, 0.0], [10.0, 10.0]])  # (X, Z)
    d = distance_to_polyline([5.0, 12.0, -3.0, np.nan], [2.0, 5.0, -4.0, 0.0], path)
    assert d[:3] == pytest.approx([2.0, 2.0, 5.0])
    assert np.isnan(d[3])


def test_loss_of_control_index(runs):
    res = runs["smc10"]
    assert res.diagnostics.loss_index is None
    # a run whose yaw rate blows up from step 600 on is dated at the blow-up
    x = res.x.copy()
    x[600:, STATE.index("q")] = 50.0
    lost = SimResult(t=res.t, x=x, delta=res.delta, adaptive=res.adaptive, log=res.log, path_xz=res.path_xz)
    assert lost.diagnostics.loss_index == 600


def _made(n=1000, fail=(), nan=(), blowup=None, stopped=""):
    """A result of n steps whose allocation fails at the given steps (NaN residual at ``nan``)."""
    log = np.zeros((n, LOG.size))
    log[:, LOG.index("alloc_ok")] = 1.0
    log[list(fail), LOG.index("alloc_residual")] = 1.0
    log[list(nan), LOG.index("alloc_residual")] = np.nan
    x = np.zeros((n + 1, 12))
    if blowup is not None:
        x[blowup:, STATE.index("r")] = -(runner.LOSS_OF_CONTROL_RATE_RAD_S + 0.1)
    return SimResult(t=np.arange(n + 1) * 1e-3, x=x, delta=np.zeros((n + 1, 6)), adaptive=np.zeros((n + 1, 0)),
                     log=log, stopped=stopped)


def test_diagnostics_of_a_made_result():
    """Failures: not converged or a NaN residual; a residual above REACH_TOL with the KKT conditions met is
    a saturated best fit. The loss is dated at the first unmet step after which most steps up to the
    blow-up are unmet (steps 400-599 here), not at an isolated one (100)."""
    res = _made(fail=[100, *range(400, 600)], nan=[700], blowup=600)
    d = res.diagnostics
    # a converged step above REACH_TOL is a saturated best fit, not a failure; a NaN residual is one
    assert d.n_failed == 1 and d.failed[700] and not d.failed[100] and not d.failed[99]
    assert int(d.saturated.sum()) == 201 and d.saturated[100] and not d.saturated[700]
    assert d.loss_index == 400  # dated on the unmet steps (saturated or failed)
    # a residual just below REACH_TOL is met; alloc_ok = 0 is a failure whatever the residual
    log = res.log.copy()
    log[100, LOG.index("alloc_residual")] = 0.9 * runner.REACH_TOL
    log[50, LOG.index("alloc_ok")] = 0.0
    assert runner.allocation_failed(log)[[50, 100]].tolist() == [True, False]
    # no blow-up: in control however many steps fail; stopped early: lost at the last state or the failures
    assert _made(fail=range(400, 600)).diagnostics.loss_index is None
    assert _made(stopped="stopped at t = 1 s").diagnostics.loss_index == 1000
    assert _made(fail=range(900, 1000), stopped="x").diagnostics.loss_index == 900


def test_figures_use_the_stored_diagnostics(runs, tmp_path, monkeypatch):
    """The figures read the loss and the failures from SimResult.diagnostics, never recompute them."""
    res = _made(fail=range(400, 600), blowup=600)
    res.summary.update(controller="smc")

    def boom(*a, **k):
        raise AssertionError("recomputed")

    monkeypatch.setattr(runner, "loss_of_control_index", boom)
    monkeypatch.setattr(runner, "allocation_failed", boom)
    monkeypatch.setattr(runner, "diagnose", boom)
    paths = sim.plot_run(res, tmp_path)
    assert len(paths) == 13
    # a stored loss (here made up for a healthy run) is what the renderer draws
    healthy = runs["smc10"]
    fake = SimResult(t=healthy.t, x=healthy.x, delta=healthy.delta, adaptive=healthy.adaptive, log=healthy.log,
                     diagnostics=runner.Diagnostics(failed=np.zeros(len(healthy.log), bool), loss_index=300))
    fig, ax = plt.subplots()
    try:
        line, mark, _ = render.draw_panel(ax, Panel("u", (Series("u"),)), [Run("r", fake)])
        assert len(line.get_xdata()) == 301 and mark.get_xdata()[0] == fake.t[300]
        assert line.get_label() == "r (lost at t = 0.30 s)"
    finally:
        plt.close(fig)


def test_deviation_from_a_circle_of_several_turns():
    """Points on the reference circle are at ~0 distance everywhere, also where the
    loop closes (the figures draw and measure one loop of the 3-turn reference)."""
    from supercav_casadi.guidance.path import PlanarPath

    path = PlanarPath.circle(math.radians(34.0), 75.0)
    R = 75.0 / math.radians(34.0)
    ang = np.linspace(0.0, 4 * math.pi, 2001)
    x = np.zeros((len(ang), 12))
    x[:, 0], x[:, 2] = R * np.sin(ang), -R * (1.0 - np.cos(ang))  # port turn: centre at Z = -R
    res = SimResult(t=np.arange(len(ang)) * 0.01, x=x, delta=np.zeros((len(ang), 6)),
                    adaptive=np.zeros((len(ang), 0)), log=np.zeros((len(ang) - 1, 34)), path_xz=path.sample(1.0))
    _, dev = render.series_data(res, Series("path_deviation"))
    assert np.max(dev) < 0.01
    assert np.max(dev) == pytest.approx(np.max(path.distance_to(x[:, 0], x[:, 2])), abs=0.01)


def test_series_naming_an_unknown_quantity_is_refused():
    with pytest.raises(ValueError, match="no series named 'yaw_rte'"):
        Series("yaw_rte")
    with pytest.raises(ValueError, match=r"minus: no series named 'D_qq'"):
        Series("D_q_hat", minus="D_qq")
    Series("delta_r1"), Series("path_deviation"), Series("psi_d_dot")  # STATE/LOG/DEFLECTIONS/derived all known


def test_renderer_draws_on_the_callers_axes(runs):
    """draw_figure uses the given axes and returns, per panel, artists whose data are the series scaled."""
    res = runs["rbfnn"]
    assert len(res.t) < render.MAX_POINTS  # not decimated: the drawn data are the samples
    spec = next(f for f in run_figs.FIGURES if f.name == "orientations")
    fig, axs = plt.subplots(3, 1)
    try:
        drawn = render.draw_figure(spec, [Run(None, res, {"color": "C0"})], axes=axs)
        assert drawn.figure is fig and drawn.axes == list(axs)
        cmd, psi = drawn.artists[1]
        assert cmd.axes is axs[1] and psi.axes is axs[1]
        np.testing.assert_allclose(psi.get_ydata(), DEG * res.series("psi"))
        np.testing.assert_allclose(psi.get_xdata(), res.t)
        np.testing.assert_allclose(cmd.get_ydata(), DEG * res.series("psi_d"))
        np.testing.assert_allclose(cmd.get_xdata(), res.t[:-1])  # log quantities at the step starts
        assert psi.get_label() == r"$\psi$" and cmd.get_linestyle() == "--"
        assert axs[0].get_title() == "{head}: orientations"  # no context: the field stays
        # an error series: estimate - true, scaled; an overlay labels each run
        panel = Panel("err", (Series("D_q_hat", 2.0, minus="D_q"),))
        _, ax = plt.subplots()
        (line,) = render.draw_panel(ax, panel, [Run("a run", res)])
        np.testing.assert_allclose(line.get_ydata(), 2.0 * (res.series("D_q_hat") - res.series("D_q")))
        assert line.get_label() == "a run"
        with pytest.raises(ValueError, match="3 panels need as many axes, got 2"):
            render.draw_figure(spec, [Run(None, res)], axes=axs[:2])
    finally:
        plt.close("all")


def test_renderer_marks_a_lost_run(runs):
    """A lost run is drawn up to the loss (x), then faded; the y-range is clipped to the healthy data."""
    res = runs["smc10"]
    x = res.x.copy()
    x[600:, STATE.index("q")] = 50.0  # 2865 deg/s from step 600 on, the allocation failing from step 500
    log = res.log.copy()
    log[500:, LOG.index("alloc_ok")] = 0.0
    lost = SimResult(t=res.t, x=x, delta=res.delta, adaptive=res.adaptive, log=log, path_xz=res.path_xz)
    assert lost.diagnostics.loss_index == 500
    fig, ax = plt.subplots()
    try:
        line, mark, tail = render.draw_panel(ax, Panel("q", (Series("q", DEG),)), [Run("lost", lost)], tail_s=0.2)
        np.testing.assert_allclose(line.get_ydata(), DEG * x[:501, STATE.index("q")])
        assert mark.get_marker() == "x" and mark.get_xdata()[0] == lost.t[500]
        assert tail.get_alpha() == 0.35 and tail.get_xdata()[-1] == pytest.approx(lost.t[500] + 0.2, abs=1.5e-3)
        assert line.get_label() == "lost (lost at t = 0.50 s)"
        assert ax.get_ylim()[1] < 0.5 * DEG * 50.0  # clipped: the healthy part stays readable
    finally:
        plt.close(fig)


def test_save_all_writes_the_declared_files(runs, tmp_path):
    runs_ = [Run(lab, runs[k], {"color": f"C{i}"}) for i, (lab, k) in enumerate((("10", "smc10"), ("20", "smc")))]
    specs = sweep_figs.FIGURES[:3] + (Figure("one_panel", "t", (Panel("x", (Series("x_E"),)),)),)
    before = set(plt.get_fignums())
    paths = render.save_all(((s.name, render.draw_figure(s, runs_).figure) for s in specs), tmp_path, prefix="p_")
    _check_pngs(paths, [f"p_{s.name}" for s in specs], tmp_path)
    assert set(plt.get_fignums()) == before  # every figure closed
