"""The closed loop's parts keep their contracts (control/contracts.py) and SimOptions refuses bad options."""

import math

import casadi as ca
import pytest

from supercav_casadi.allocation.backends import make_backend
from supercav_casadi.allocation.problem import AllocationProblem
from supercav_casadi.control.contracts import (GUIDANCE_OUTPUTS, LAW_DIAG, AllocatorBackend, ControlLaw,
                                               GuidanceLaw)
from supercav_casadi.control.laws import CONTROLLERS, make_controller
from supercav_casadi.layout import STATE
from supercav_casadi.params import MODELS_DIR
from supercav_casadi.simulation import closed_loop as closed_loop_mod
from supercav_casadi.simulation.closed_loop import ClosedLoop
from supercav_casadi.simulation.flight_computer import make_guidance
from supercav_casadi.simulation.loop_log import ESTIMATE, SURFACES
from supercav_casadi.simulation.runner import SimOptions, simulate
from supercav_casadi.simulation.scenario import load_scenario

# a level turn 1 deg/s short of a 20 deg/s command, round numbers (as docs/extending.md's example)
M, J, V = 100.0, (0.5, 40.0, 40.0), 75.0
CTX = {"x": STATE.pack(u=V, q=math.radians(19.0)), "m": M, "mdot": -0.4, "k_m": 1.0, "J": J,
       "G": ca.DM([0.0, -M * 9.81, 0.0]), "F_p": ca.DM.zeros(3), "M_p": ca.DM.zeros(3),
       "psi_d": 0.0, "psi_d_dot": math.radians(20.0), "psi_d_ddot": 0.0}


@pytest.mark.parametrize("kind", CONTROLLERS)
def test_every_law_keeps_the_law_contract(kind):
    sc = load_scenario(controller=kind)
    law = make_controller(kind, sc.smc, sc.rbf, sc.pid, sc.rbf_robust)
    assert isinstance(law, ControlLaw) and law.kind == kind
    tau_d, zdot, diag = law.law(CTX, ca.DM(law.initial_state()))
    assert tau_d.shape == (4, 1) and zdot.shape[0] == law.state_layout.size
    assert set(LAW_DIAG) <= set(diag)
    # e_q = q - psi_d_dot cos(theta): the turn 1 deg/s short is e_q = -1 deg/s for every law
    assert float(diag["e_q"]) == pytest.approx(math.radians(-1.0), rel=1e-12)


def test_the_log_blocks_are_the_law_diagnostics():
    assert set(ESTIMATE.names) | set(SURFACES.names) == set(LAW_DIAG)


@pytest.mark.parametrize("guidance", ["yaw_rate", "los"])
def test_every_guidance_keeps_the_guidance_contract(guidance):
    sc = load_scenario(guidance=guidance, path_file=MODELS_DIR / "paths" / "section43.toml" if guidance == "los" else None)
    g = make_guidance(sc, V)
    assert isinstance(g, GuidanceLaw)
    x0 = STATE.pack(u=V)
    out, _ = g.law(ca.DM(x0), ca.DM(g.initial_state(x0, 0.2)), 0.5)
    assert set(GUIDANCE_OUTPUTS) <= set(out)


@pytest.mark.parametrize("name", ["c", "sqpmethod"])
def test_both_allocator_backends_keep_the_backend_contract(model, name):
    backend = make_backend(name, AllocationProblem(model))
    assert isinstance(backend, AllocatorBackend) and backend.name == name


@pytest.mark.parametrize("kw, match", [({"name": "ipopt"}, "allocator must be"),
                                       ({"rti_iter": -1}, "rti_iter must be"),
                                       ({"name": "sqpmethod", "rti_iter": 2}, "rti_iter needs")])
def test_a_bad_backend_is_refused_by_name(model, kw, match):
    with pytest.raises(ValueError, match=match):
        make_backend(**{"name": "c", "problem": AllocationProblem(model)} | kw)


def test_a_law_without_a_required_diagnostic_is_named_when_the_loop_is_built(model, monkeypatch):
    from supercav_casadi.control.registry import build_law as real

    class Forgetful:
        def __init__(self, law):
            self.inner, self.kind, self.state_layout = law, law.kind, law.state_layout

        def initial_state(self):
            return self.inner.initial_state()

        def law(self, ctx, z):
            tau_d, zdot, diag = self.inner.law(ctx, z)
            return tau_d, zdot, {k: v for k, v in diag.items() if k != "D_q_hat"}

    monkeypatch.setattr(closed_loop_mod, "build_law", lambda *a: Forgetful(real(*a)))
    with pytest.raises(ValueError, match=r"control law 'rbfnn'.*missing \['D_q_hat'\]"):
        ClosedLoop(model, load_scenario(controller="rbfnn"))


@pytest.mark.parametrize("kw, match", [({"backend": "turbo"}, "backend must be"), ({"chunk": 0}, "chunk must be"),
                                       ({"chunk": 2.5}, "chunk must be"), ({"chunk": True}, "chunk must be")])
def test_bad_sim_options_are_refused_by_name(kw, match):
    with pytest.raises(ValueError, match=match):
        SimOptions(**kw)


def test_simulate_takes_options_only_as_a_sim_options(model):
    with pytest.raises(TypeError, match="options must be a SimOptions"):
        simulate(model, load_scenario(duration=0.01), {"backend": "fast-vm"})


def test_a_free_parameter_vector_is_checked_once_at_the_boundary(model, monkeypatch):
    """One run hands its vector to controller_p_free, initial_state and simulate: the model's validity is
    checked once, when p_free_for makes the vector; a changed copy is checked again (and refused)."""
    from supercav_casadi.simulation import free_values

    calls = []
    real = free_values.model_validity
    monkeypatch.setattr(free_values, "model_validity", lambda p: calls.append(p) or real(p))
    cl = ClosedLoop(model, load_scenario(controller="smc"), free=("sigma", "delta_r_max"))
    th = cl.p_free_for({"sigma": 0.031})
    assert len(calls) == 1
    cl.initial_state(p_free=th, p_free_ctrl=cl.controller_p_free(th))
    assert cl.p_free_for(th) is th and len(calls) == 1
    with pytest.raises(ValueError, match="read-only"):
        th[0] = 0.04
    bad = th.copy()
    bad[cl.free_layout.index("sigma")] = 0.04  # a cavity shorter than the body
    with pytest.raises(ValueError, match="outside the model's validity|outside the physical range"):
        cl.p_free_for(bad)
