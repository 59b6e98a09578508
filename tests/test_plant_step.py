"""The plant step through ``casadi.integrator`` (``supercav_casadi.simulation.plant_step``).

* The fixed-step ``rk`` plugin gives the closed loop's plant step bit for bit
  as the hand-written RK4 (``simulation/integrator.rk4``) with the same
  number of operations: one and two substeps, the disturbance, free
  parameters. (The regression files pin the whole loop too.)
* ``DelayBuffer.read_selected`` is ``read`` for a lag CasADi folds to a
  number and the same interpolation for a symbolic one.
* A variable-step reference is a scenario/CLI option, refused on the
  compiled path in one line.
* The integration error of the fast path (h = 1 ms) against CVODES (abstol
  1e-16, reltol 1e-10 on the increment over a step) is pinned in ``regression/integration_error.json``
  (how it was made: its note), with fourth-order convergence on the smooth
  circle (h halved: the error / 16).
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import casadi as ca
import numpy as np
import pytest

from supercav_casadi.cli import main
from supercav_casadi.layout import DEFLECTIONS, MEMORY
from supercav_casadi.simulation.closed_loop import ClosedLoop
from supercav_casadi.simulation.delay_buffer import DelayBuffer
from supercav_casadi.simulation.integrator import rk4
from supercav_casadi.simulation.plant_step import PlantStep
from supercav_casadi.simulation.runner import FastRunner, SimOptions, simulate
from supercav_casadi.simulation.scenario import Scenario, load_scenario
from supercav_casadi.studies.integration_error import integration_error, position_error

PINNED = json.loads((Path(__file__).parent / "regression" / "integration_error.json").read_text())


@pytest.mark.parametrize("substeps, disturbance, free", [(1, "none", ()), (2, "paper", ()),
                                                         (1, "dq1", ("m0", "dist_amplitude"))])
def test_the_rk_plugin_is_the_hand_written_rk4_bit_for_bit(model, substeps, disturbance, free):
    cl = ClosedLoop(model, load_scenario(substeps=substeps, disturbance=disturbance), free=free or None)
    xc, t, delta = cl.layout.sym(), ca.SX.sym("t"), DEFLECTIONS.sym()
    B = cl.layout.split(xc)
    hand = rk4(lambda x, c: cl.plant_part.rate(x, delta, B, t, c), B["plant"], cl.scenario.dt, substeps)
    step, held = cl.plant_part.step()
    assert step.fn.name() == "plant_rk" and step.compiles
    plugin = step(B["plant"], held.join(delta=delta, buffer=B["buffer"], t=t, p_free=B["p_free"]))
    F_hand, F_plugin = (ca.Function(n, [xc, t, delta], [e]) for n, e in (("hand", hand), ("plugin", plugin)))
    assert F_plugin.n_instructions() == F_hand.n_instructions()
    x0 = cl.initial_state()
    rng = np.random.default_rng(7)
    for _ in range(40):
        xr = x0 * (1 + 1e-2 * rng.standard_normal(x0.shape))
        args = (xr, rng.uniform(0.0, 30.0), 0.05 * rng.standard_normal(6))
        assert np.array_equal(np.array(F_plugin(*args)), np.array(F_hand(*args)))


def test_read_selected_is_read_for_a_folded_lag_and_interpolates_a_symbolic_one():
    buf = DelayBuffer(MEMORY, 3.4, 0.001, unit=("ex_E", "ez_E"))
    R = ca.SX.sym("R", MEMORY.size, buf.K + 1)
    recs = ca.horzsplit(R)
    lag = ca.SX.sym("lag")
    F = ca.Function("F", [R, lag], [buf.read_selected(recs, lag)])
    values = np.random.default_rng(1).standard_normal((MEMORY.size, buf.K + 1))
    for v in (0.0, 1.0, 2.4, 3.4, 2.999999, 3.0):
        # a lag CasADi folds to a number: read's expression, operation for operation
        folded = ca.Function("folded", [R], [buf.read_selected(recs, ca.SX(v))])
        direct = ca.Function("direct", [R], [buf.read(recs, v)])
        assert folded.n_instructions() == direct.n_instructions()
        assert np.array_equal(np.array(folded(values)), np.array(direct(values)))
        # a symbolic lag: the same interpolation
        np.testing.assert_allclose(np.array(F(values, v)), np.array(direct(values)), rtol=1e-15, atol=1e-15)
    # between entries the unit vector is re-normalised, as read does
    e = np.array(F(values, 2.4)).ravel()[MEMORY.slice("ex_E", "ez_E")]
    assert np.linalg.norm(e) == pytest.approx(1.0, abs=1e-15)


def test_the_integrator_is_a_scenario_and_cli_option_refused_on_the_compiled_path(tmp_path, model, capsys):
    with pytest.raises(ValueError, match="integrator must be one of rk, cvodes, idas, got 'euler'"):
        Scenario(integrator="euler")
    f = tmp_path / "sc.toml"
    f.write_text('[simulation]\nintegrator = "idas"\n')
    assert load_scenario(f).integrator == "idas" and load_scenario().integrator == "rk"
    f.write_text('[simulation]\nintegrator = "rk45"\n')
    with pytest.raises(ValueError, match=r"sc.toml: \[simulation\] integrator: must be one of"):
        load_scenario(f)
    cl = ClosedLoop(model, load_scenario(integrator="cvodes", duration=0.01))
    with pytest.raises(ValueError, match="integrator 'cvodes' .* is not compiled: use path='fast-vm'"):
        FastRunner(cl)
    rc = main(["simulate", "circle", "--yaw-rate", "20", "--duration", "0.01", "--integrator", "cvodes",
               "--out", str(tmp_path / "run"), "--no-figures"])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) == 1 and "--integrator cvodes" in err[0] and "--backend fast-vm" in err[0], err
    assert not (tmp_path / "run").exists()
    with pytest.raises(ValueError, match="integrator must be one of"):
        PlantStep(lambda x, p, s: x, 1, 0, 0.001, method="rk45")


def test_cvodes_and_idas_agree_on_a_short_run(model):
    """Two variable-step references of the same step agree to their tolerances (the state's scale is
    V = 75 m/s, so reltol 1e-10 is ~1e-8 m/s in u)."""
    sc = load_scenario(duration=0.05)
    a = simulate(model, sc.with_(integrator="cvodes"), SimOptions(backend="fast-vm"))
    b = simulate(model, sc.with_(integrator="idas"), SimOptions(backend="fast-vm"))
    assert len(a.t) == len(b.t) == 51 and not a.stopped and not b.stopped
    assert np.max(position_error(a, b)) < 1e-9
    assert np.max(np.abs(a.x - b.x)) < 1e-6


@pytest.mark.slow
@pytest.mark.parametrize("case", ["circle20", "disturbed1"])
def test_the_integration_error_of_the_fast_path_is_pinned(model, build_dir, case):
    pin = PINNED["cases"][case]
    s = pin["scenario"]
    sc = load_scenario(yaw_rate=math.radians(s["yaw_rate_deg_s"]), duration=s["duration_s"],
                       disturbance=s["disturbance"])
    r = integration_error(model, sc, build_dir=build_dir)
    one, two = r["rows"][1], r["rows"][2]
    assert not one["stopped"] and not two["stopped"]
    tol = PINNED["rel_tol"]
    assert one["max_position_error_m"] == pytest.approx(pin["max_position_error_m"], rel=tol), one
    assert two["max_position_error_m"] == pytest.approx(pin["max_position_error_m_h_half"], rel=tol), two
    if pin["smooth"]:
        # fourth order: the error falls 16-fold when h is halved (a 3rd- or 5th-order method: 8 or 32)
        assert 12.0 < r["ratio"] < 20.0, r["ratio"]
    else:
        # across the planing contact (a force that switches on with the immersion) the rate is not
        # smooth: still convergent, at most fourth order (measured 13.2)
        assert 4.0 < r["ratio"] < 17.0, r["ratio"]
