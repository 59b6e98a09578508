"""Design variables: controller gains and guidance settings as run-time inputs of the closed loop.

What is checked:

* at the scenario's values, a loop with every design variable its law reads free runs bit for
  bit the nominal loop (``np.array_equal`` on the state, deflections, adaptive state and every
  logged signal), for each controller kind, on the 20 deg/s turn and on the Section 4.3 path;
* a gain or setting changed through p_free gives the run of a scenario file with that value,
  bit for bit;
* the physics: the yaw surface of plain SMC decays at the reaching-law rate k_psi (eq. 28);
* the bounds file: every design variable bounded with a reason, the scenario's values inside,
  a value outside refused naming the key, a bad file refused in one line;
* a design variable that the loop's laws do not read is refused when the loop is built.

The runs use the CasADi VM (``compiled=False``: a compile takes ~90 s); the compiled loop with
the design variables free is checked against the regression's nominal runs in
tests/test_parametric_loop.py (``test_scale_entries_at_nominal_give_the_nominal_run_bit_for_bit``,
the loop it builds anyway).
"""

from __future__ import annotations

import math
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from supercav_casadi.design_vars import (DESIGN_VARIABLES, check_design, load_design_bounds,
                                         read_design_bounds)
from supercav_casadi.free_params import DESIGN_WHERE, FREE_PARAMETERS
from supercav_casadi.params import load_params
from supercav_casadi.schema import SchemaError
from supercav_casadi.simulation.closed_loop import ClosedLoop
from supercav_casadi.control.registry import LAWS
from supercav_casadi.simulation.design_values import scenario_design_values
from supercav_casadi.simulation.loop_log import LOG
from supercav_casadi.simulation.runner import FastRunner, simulate
from supercav_casadi.simulation.scenario import default_scenario_path, load_scenario

DEG = math.pi / 180.0
PATH = str(Path(default_scenario_path()).parent.parent / "paths" / "section43.toml")
SIGNALS = ("x", "delta", "adaptive", "log")


def _scenario(kind: str, where: str, steps: int):
    if where == "turn":
        return load_scenario(duration=steps * 0.001, yaw_rate=20 * DEG, controller=kind)
    return load_scenario(duration=steps * 0.001, guidance="los", path_file=PATH, disturbance="dq1",
                         noise_q=0.25 * DEG, seed=3, controller=kind)


def _design_free(sc) -> tuple[str, ...]:
    """Every design variable the scenario's laws read."""
    return tuple(n for n, f in FREE_PARAMETERS.items()
                 if (f.where == "controller" and f.target.split(".")[0] in LAWS[sc.controller].tables)
                 or (f.where == "guidance" and sc.guidance == "los"))


def _run(model, sc, free=None, p_free=None):
    cl = ClosedLoop(model, sc, free=free)
    return simulate(model, sc, closed_loop=cl, runner=FastRunner(cl, chunk=500, compiled=False), p_free=p_free)


# =================================================================== bit for bit at the scenario's values
@pytest.mark.parametrize("kind, where", [("rbfnn", "turn"), ("rbfnn_robust", "path"), ("smc", "turn"),
                                         ("pid", "turn"), ("rbfnn", "path")])
def test_design_variables_at_the_scenario_values_give_the_nominal_run_bit_for_bit(model, kind, where):
    """Each gain enters as a symbol where the number was, in the same place of the same products,
    so the VM evaluates the same operations in the same order: no last-bit difference."""
    sc = _scenario(kind, where, 1000 if where == "path" else 500)
    free = _design_free(sc)
    assert len(free) >= 3
    ref, res = _run(model, sc), _run(model, sc, free)
    assert ref.stopped == res.stopped == ""
    for k in SIGNALS:
        assert np.array_equal(getattr(res, k), getattr(ref, k)), k
    assert res.summary["theta"] == scenario_design_values(sc, ClosedLoop(model, sc, free=free).free_layout)


def test_the_nominal_of_a_design_variable_is_the_loop_scenario_value_not_the_default(model):
    sc = _scenario("rbfnn", "turn", 10).with_(smc=replace(load_scenario().smc, k_psi=7.5))
    cl = ClosedLoop(model, sc, free=("smc_k_psi", "smc_C_psi"))
    assert list(cl.p_free_for()) == [7.5, 10.0]
    assert FREE_PARAMETERS["smc_k_psi"].nominal == 10.0  # the default scenario's (no scenario at hand)


# =================================================================== p_free == a scenario file
@pytest.mark.parametrize("table, key, name, value, where", [
    ("smc", "k_psi", "smc_k_psi", 15.0, "turn"),
    ("rbf", "gamma_q", "rbf_gamma_q", 0.02, "turn"),
    ("guidance", "lookahead_m", "guidance_lookahead_m", 40.0, "path"),
    ("rbf_robust", "leak", "rbf_robust_leak", 5.0, "path")])
def test_a_value_through_p_free_runs_as_a_scenario_file_with_that_value(model, tmp_path, table, key, name, value,
                                                                        where):
    """Bit for bit: the file's number is folded where p_free's is read, the same operations."""
    text = Path(default_scenario_path()).read_text()
    head = f"[{table}]"
    start = text.index(head)
    line = next(ln for ln in text[start:].splitlines() if ln.split("=")[0].strip() == key)
    changed = text[:start] + text[start:].replace(line, f"{key} = {value!r}", 1)
    f = tmp_path / "changed.toml"
    f.write_text(changed)
    kind = "rbfnn_robust" if table == "rbf_robust" else "rbfnn"
    sc = _scenario(kind, where, 400)
    sc_file = load_scenario(f, **{k: getattr(sc, k) for k in ("duration", "yaw_rate", "controller", "guidance",
                                                              "path_file", "disturbance", "noise_q", "seed")})
    assert scenario_design_values(sc_file, ClosedLoop(model, sc_file, free=(name,)).free_layout) == {name: value}
    via_file = _run(model, sc_file)
    via_p_free = _run(model, sc, (name,), {name: value})
    nominal = _run(model, sc)
    for k in SIGNALS:
        assert np.array_equal(getattr(via_p_free, k), getattr(via_file, k)), k
    assert not np.array_equal(via_p_free.x, nominal.x)  # the value reached the law


# =================================================================== physics
def test_a_larger_k_psi_makes_the_yaw_surface_decay_faster_at_the_rate_k_psi(model):
    """Plain SMC (eq. 29) with the controller's model equal to the plant's makes the yaw surface obey
    eq. (28), ``S-dot = -k_psi S - eps_psi sat(S/Delta)``: outside the boundary layer an
    exponential decay at k_psi [1/s] (eps_psi = 0.01 rad/s^2 adds < 2 % at |S| > 5 Delta). A
    5 deg/s turn commanded from straight flight starts at S_psi = -Omega = -0.087 rad/s; the
    slope of ln|S_psi| while |S_psi| > 5 Delta is the decay rate, measured for k_psi = 5, 10, 20:
    5.22, 10.30, 20.51 1/s, k_psi plus eps_psi/|S| (0.1-0.2 1/s) plus the control step's
    k_psi^2 dt/2 (0.2 1/s at 20 1/s)."""
    sc = load_scenario(duration=0.6, yaw_rate=5 * DEG, controller="smc")
    cl = ClosedLoop(model, sc, free=("smc_k_psi",))
    fr = FastRunner(cl, chunk=600, compiled=False)
    rates, settle = {}, {}
    for k in (5.0, 10.0, 20.0):
        res = simulate(model, sc, closed_loop=cl, runner=fr, p_free={"smc_k_psi": k})
        S = res.log[:, LOG.index("S_psi")]
        t = res.t[: len(S)]
        assert abs(S[0] + 5 * DEG) < 1e-9  # psi_d-dot = Omega, psi-dot = 0, e_psi = 0 at t = 0
        out = np.abs(S) > 5 * sc.smc.boundary_layer
        n = np.argmin(out)  # the first step inside 5 Delta
        rates[k] = -np.polyfit(t[5:n], np.log(np.abs(S[5:n])), 1)[0]
        settle[k] = t[n]
    for k, r in rates.items():
        assert r == pytest.approx(k, rel=0.05), (k, rates)
    assert settle[20.0] < settle[10.0] < settle[5.0]


# =================================================================== bounds
def test_every_design_variable_has_bounds_with_a_reason_and_the_scenario_values_inside():
    bounds = read_design_bounds()
    assert set(bounds) == set(DESIGN_VARIABLES)
    sc, p = load_scenario(), load_params()
    si = load_design_bounds()
    for name, b in bounds.items():
        fp = FREE_PARAMETERS[name]
        assert len(b.source) > 40 and b.unit == fp.file_unit, name
        value = getattr(p, fp.fields[0]) if fp.vehicle else scenario_design_values(
            sc.with_(guidance="los", path_file=PATH), _layout(name))[name]
        assert si[name][0] <= value <= si[name][1], (name, value, si[name])
    assert si["delta_r_max"] == pytest.approx((14 * DEG, 30 * DEG), rel=1e-15)  # degrees in the file, SI out


def test_the_design_variable_table_of_docs_control_is_made_from_the_declarations():
    """docs/control.md's table is what scripts/design_vars_doc.py makes of FREE_PARAMETERS and the
    bounds file (regenerate it with that script after changing either)."""
    import importlib.util

    script = Path(__file__).resolve().parent.parent / "scripts" / "design_vars_doc.py"
    spec = importlib.util.spec_from_file_location("design_vars_doc", script)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    table = mod.render()
    assert mod.current(mod.OUT.read_text()) == table
    assert "| `smc_k_psi` | controller | 1/s | 10 | 0.5 | 100 |" in table
    assert "| `delta_r_max` | bounds | deg | 25 | 14 | 30 |" in table


def _layout(name):
    from supercav_casadi.free_params import free_layout_of

    return free_layout_of((name,))


def test_a_value_outside_the_bounds_is_refused_naming_the_key():
    b = load_design_bounds()
    check_design({"smc_k_psi": 100.0, "delta_r_max": 20 * DEG}, b)
    with pytest.raises(ValueError, match=r"smc_k_psi = 150 1/s is outside its bounds \[0.5, 100\]"):
        check_design({"smc_k_psi": 150.0}, b)
    with pytest.raises(ValueError, match=r"delta_r_max = 40 deg is outside its bounds \[14, 30\]"):
        check_design({"delta_r_max": 40 * DEG}, b)
    with pytest.raises(ValueError, match="'rbf_width' has no bounds"):
        check_design({"rbf_width": 0.1}, {"smc_k_psi": (0.5, 100.0)})


@pytest.mark.parametrize("text, match", [
    ('[smc_k_psx]\nlow = 1.0\nhigh = 2.0\nunit = "1/s"\nsource = "x"\n', r"\[smc_k_psx\]: not a design variable"),
    ('[smc_k_psi]\nlow = 1.0\nhigh = 2.0\nunit = "1/s"\nsource = "x"\nlo = 3\n', r"\[smc_k_psi\] lo: unknown key"),
    ('[smc_k_psi]\nlow = 1.0\nhigh = 2.0\nunit = "Hz"\nsource = "x"\n', r"\[smc_k_psi\] unit: 'Hz' is not"),
    ('[smc_k_psi]\nlow = 3.0\nhigh = 2.0\nunit = "1/s"\nsource = "x"\n', r"\[smc_k_psi\] low: must be below"),
    ('[smc_k_psi]\nlow = 0.0\nhigh = 2.0\nunit = "1/s"\nsource = "x"\n', r"\[smc_k_psi\] low"),
    ('[smc_k_psi]\nlow = 1.0\nhigh = 2.0\nunit = "1/s"\n', r"\[smc_k_psi\] source: missing key"),
    ('[delta_r_max]\nlow = 10.0\nhigh = 95.0\nunit = "deg"\nsource = "x"\n', r"\[delta_r_max\] high"),
])
def test_a_bad_bounds_file_is_refused_in_one_line(tmp_path, text, match):
    f = tmp_path / "b.toml"
    f.write_text(text)
    with pytest.raises(SchemaError, match=match) as exc:
        load_design_bounds(f)
    assert "\n" not in str(exc.value)


# =================================================================== what the laws do not read
@pytest.mark.parametrize("kw, free, match", [
    ({"controller": "smc"}, ("rbf_gamma_q",), r"'rbf_gamma_q': controller 'smc' reads the tables \['smc'\]"),
    ({"controller": "rbfnn"}, ("rbf_robust_leak",), r"not \[rbf_robust\]"),
    ({}, ("guidance_lookahead_m",), "guidance 'yaw_rate' has no lookahead"),
    ({"guidance": "los", "path_file": PATH, "preview": 0.0}, ("guidance_preview_m",), "preview_m is 0")])
def test_a_design_variable_the_laws_do_not_read_is_refused(model, kw, free, match):
    with pytest.raises(ValueError, match=match):
        ClosedLoop(model, load_scenario(duration=0.01, **kw), free=free)


def test_a_non_positive_design_value_is_refused_naming_the_entry(model):
    cl = ClosedLoop(model, load_scenario(duration=0.01), free=("smc_k_psi",))
    with pytest.raises(ValueError, match=r"p_free\[smc_k_psi\] = 0.0 must be > 0"):
        cl.p_free_for({"smc_k_psi": 0.0})


def test_design_names_are_bare_toml_keys_and_name_their_scenario_field():
    """``<table>_<file key>``: no dots (a TOML key and a row column ``p_free.<name>`` as they are),
    one entry per Scenario field, the nominal the default scenario's value."""
    sc = load_scenario(guidance="los", path_file=PATH)
    targets = []
    for n, f in FREE_PARAMETERS.items():
        if f.where not in DESIGN_WHERE:
            continue
        assert n.replace("_", "").isalnum() and "." not in n, n
        targets.append(f.target)
        assert scenario_design_values(sc, _layout(n)) == {n: f.nominal}, n
    assert len(set(targets)) == len(targets)
