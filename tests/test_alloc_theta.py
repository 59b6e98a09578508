"""The C allocator with free model parameters p_free.

A model built with free m0, sigma or C_x0 gets the theta variant of the C: the
generated model functions take those entries as a third input, the hand-written SQP
passes them through its workspace (``supercav_alloc_solve_theta``), so one build
serves every sampled vehicle. What is checked:

* the nominal variant of the templates is the text before p_free (no marker, no p_free
  symbol left); the theta variant keeps no marker and its model functions take theta;
* p_free at the nominal values gives the nominal build's deflections and statuses
  (reachable and saturated targets) to 1e-12 rad;
* the physics: m0 does not enter the actuator forces (eq. 58: flow angles, cavity
  and fin immersion, not mass), so it leaves the allocation unchanged bit for bit; a
  larger sigma narrows the cavity at the fins, the fins are more immersed and the same
  target needs smaller fin deflections; a larger C_x0 widens it, the opposite;
* at a changed p_free the C's deflections meet the target with the forces of *that*
  vehicle (and the nominal deflections do not), and agree with Ipopt on the same p_free:
  reachable targets to 2e-6 rad, saturated targets' objectives within 1e-6 (relative);
* one build serves several p_free (compiler runs counted); two Python threads with
  different p_free give the single-thread results; a NaN p_free is an invalid input,
  a wrong shape a ValueError naming p_free;
* the generated folder of a p_free model builds and passes its own C tests (pthreads).
"""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
import threading
from pathlib import Path

import numpy as np
import pytest

CC = shutil.which("gcc") or shutil.which("cc")
pytestmark = pytest.mark.skipif(CC is None, reason="no C compiler (gcc or cc) on PATH: cannot build the C allocator")

from supercav_casadi.allocation.ipopt_allocator import IpoptAllocator  # noqa: E402
from supercav_casadi.allocation.problem import REACH_TOL, AllocationProblem  # noqa: E402
from supercav_casadi.allocation.sqp_allocator import SqpAllocator  # noqa: E402
from supercav_casadi import build as alloc_mod  # noqa: E402
from supercav_casadi.allocation.c_sources import TEMPLATES, select_variant  # noqa: E402
from supercav_casadi.codegen.allocator import random_cases  # noqa: E402
from supercav_casadi.model import VehicleModel  # noqa: E402

sys.path.insert(0, str(Path(__file__).parent))
from test_alloc_embedded import unreachable_sweep  # noqa: E402

STUDY = ("m0", "sigma", "C_x0", "delta_r_max", "dist_amplitude", "noise_q")  # the robustness study's p_free
FINS = slice(2, 6)


@pytest.fixture(scope="module")
def pmodel():
    return VehicleModel.from_file(None, free=STUDY)


@pytest.fixture(scope="module")
def builds(tmp_path_factory):
    return tmp_path_factory.mktemp("alloc_p_free_builds")


@pytest.fixture(scope="module")
def allocs(model, pmodel, builds):
    return {"nominal": SqpAllocator(model, build_dir=builds), "p_free": SqpAllocator(pmodel, build_dir=builds),
            "ipopt": IpoptAllocator(pmodel)}


@pytest.fixture(scope="module")
def cases(pmodel):
    return list(zip(*random_cases(pmodel, 30, seed=5)))


def _forces(model, x, delta, p_free):
    return np.array(model.actuators(x, delta, p_free)[0]).ravel()


# ------------------------------------------------------------------ the two variants of the C
@pytest.mark.parametrize("name", ["supercav_alloc.c", "supercav_alloc.h", "supercav_alloc_casadi.c"])
def test_template_variants(name):
    text = (TEMPLATES / name).read_text()
    assert "/*@theta" in text  # the template has p_free parts (else this test checks nothing)
    nominal, p_free = select_variant(text, False), select_variant(text, True)
    for v in (nominal, p_free):
        assert "@theta" not in v and "@nominal" not in v and "}@theta" not in v
    symbols = ("NTHETA", "THETA_NOMINAL", "ws->p_free", "solve_theta", "p_free_ext", "@THETA")
    assert not [s for s in symbols if s in nominal]
    assert "SUPERCAV_ALLOC_NTHETA" in p_free and len(p_free) > len(nominal)


def test_model_functions_take_the_model_entries_of_theta(model, pmodel):
    pr = AllocationProblem(pmodel)
    assert [pmodel.free_layout.names[i] for i in pr.p_free_model] == ["m0", "sigma", "C_x0"]
    np.testing.assert_array_equal(pr.model_p_free(), [pmodel.params.m0, pmodel.params.sigma, pmodel.params.C_x0])
    for f in pr.model_functions():
        assert f.n_in() == 3 and f.name_in(2) == "p_free" and f.size1_in(2) == 3
    for m in (model, VehicleModel.from_file(None, free=("delta_r_max", "noise_q"))):  # no model entry: as before
        assert AllocationProblem(m).p_free_model == ()
        assert all(f.n_in() == 2 for f in AllocationProblem(m).model_functions())


# ------------------------------------------------------------------ nominal p_free = nominal build
def test_theta_at_nominal_is_the_nominal_allocator(model, pmodel, allocs, cases):
    """Reachable and saturated targets: same statuses, deflections within 1e-12 rad.

    The p_free build evaluates the forces with m0, sigma, C_x0 as run-time inputs instead
    of constants folded by CasADi, so the forces differ by round-off (~1e-16 relative);
    the SQP converges to the same active set and the deflections move by the round-off
    times the conditioning of the regularised problem. Measured: 4.7e-16 rad (50
    reachable cases) -- the tolerance 1e-12 leaves room for other compilers while any
    entry of p_free read wrongly moves the deflections by 1e-3 rad or more (below)."""
    c0, c1 = allocs["nominal"], allocs["p_free"]
    sat = unreachable_sweep(model, c0.problem.scales, n=60, seed=3)
    worst = 0.0
    for x, t, d in [c[:3] for c in cases] + sat:
        r0, r1 = c0.solve(x, t, d), c1.solve(x, t, d, p_free=pmodel.p_free_nominal)
        r2 = c1.solve(x, t, d)  # default p_free: the nominal values, compiled in
        assert r0.status == r1.status == r2.status
        np.testing.assert_array_equal(r1.delta, r2.delta)
        worst = max(worst, float(np.max(np.abs(r1.delta - r0.delta))))
    assert worst <= 1e-12


# ------------------------------------------------------------------ physics of a changed p_free
def test_mass_does_not_enter_the_allocation(pmodel, allocs, cases):
    c1 = allocs["p_free"]
    for x, t, d in [c[:3] for c in cases]:
        a = c1.solve(x, t, d)
        b = c1.solve(x, t, d, p_free=pmodel.p_free_of(m0=24.3))
        np.testing.assert_array_equal(a.delta, b.delta)


@pytest.mark.parametrize("entry, low, high", [("sigma", 0.028, 0.032), ("C_x0", 0.78, 0.86)])
def test_cavity_parameters_change_the_fin_deflections_as_the_immersion_says(pmodel, allocs, cases, entry, low, high):
    """Same targets at two values: sigma up narrows the cavity at the fins (more immersion,
    higher efficiency, smaller fin deflections; measured mean |fin delta| 0.285 -> 0.244 rad
    for sigma 0.028 -> 0.032), C_x0 up widens it (0.257 -> 0.266 rad for 0.78 -> 0.86)."""
    c1 = allocs["p_free"]
    p = pmodel.params
    mean_fin, mean_eff = {}, {}
    i_eff = pmodel.forces.name_out().index("fin_efficiency")
    for v in (low, high):
        th = pmodel.p_free_of(**{entry: v})
        fins, effs = [], []
        for x, t, d in [c[:3] for c in cases]:
            r = c1.solve(x, t, d, p_free=th)
            assert r.status == "converged"
            fins.append(np.linalg.norm(r.delta[FINS]))
            f = pmodel.forces(x, r.delta, pmodel.steady_memory(x, r.delta, th), 0.0, th)
            effs.append(float(np.mean(np.array(f[i_eff]))))
        mean_fin[v], mean_eff[v] = np.mean(fins), np.mean(effs)
    sign = 1.0 if entry == "sigma" else -1.0  # d(immersion)/d(entry)
    assert sign * (mean_eff[high] - mean_eff[low]) > 0.01
    assert sign * (mean_fin[low] - mean_fin[high]) > 0.005
    assert p.sigma == pmodel.p_free_nominal[pmodel.free_layout.index("sigma")]


@pytest.mark.parametrize("values", [dict(sigma=0.032), dict(C_x0=0.78), dict(m0=22.0, sigma=0.0285, C_x0=0.86,
                                                                          delta_r_max=np.radians(21.0))])
def test_changed_theta_meets_the_target_of_that_vehicle_and_agrees_with_ipopt(model, pmodel, allocs, cases, values):
    c0, c1, ip = allocs["nominal"], allocs["p_free"], allocs["ipopt"]
    th = pmodel.p_free_of(**values)
    pr = c1.problem
    moved, nominal_miss = 0.0, 0.0
    for x, t, d in [c[:3] for c in cases]:
        r, ri, rn = c1.solve(x, t, d, p_free=th), ip.solve(x, t, d, p_free=th), c0.solve(x, t, d)
        if ri.status != "converged":  # the smaller rudder limit may put a target out of reach
            assert r.status == ri.status
            continue
        assert r.status == "converged"
        # the forces of the vehicle at p_free meet the target; the nominal vehicle's answer does not
        assert np.max(np.abs(_forces(pmodel, x, r.delta, th) - t) / pr.scales) <= REACH_TOL
        nominal_miss = max(nominal_miss, float(np.max(np.abs(_forces(pmodel, x, rn.delta, th) - t) / pr.scales)))
        moved = max(moved, float(np.max(np.abs(r.delta - rn.delta))))
        assert np.max(np.abs(r.delta - ri.delta)) <= 2e-6  # Ipopt's own tolerance (measured 1.2e-6)
        assert r.objective <= ri.objective + 1e-12
    assert moved > 1e-3 and nominal_miss > 100 * REACH_TOL


@pytest.mark.parametrize("values", [dict(sigma=0.032, C_x0=0.80), dict(m0=22.5, sigma=0.0285, C_x0=0.85)])
def test_saturated_targets_at_theta_match_ipopt(model, pmodel, allocs, values):
    """60 targets 2x-1000x beyond reach at a changed vehicle: every C answer within 1e-6
    (relative) of Ipopt's objective on the same p_free, status unreachable (the
    saturation comparison of test_alloc_embedded, at p_free)."""
    c1, ip = allocs["p_free"], allocs["ipopt"]
    th = pmodel.p_free_of(**values)
    gaps = []
    for x, t, d in unreachable_sweep(model, c1.problem.scales, n=60, seed=4):
        r, ri = c1.solve(x, t, d, p_free=th), ip.solve(x, t, d, p_free=th)
        assert ri.status == "unreachable" and r.status == "unreachable"
        gaps.append((r.objective - ri.objective) / abs(ri.objective))
    assert max(gaps) <= 1e-6, max(gaps)


# ------------------------------------------------------------------ one build, threads, bad p_free
def test_one_build_serves_every_theta(pmodel, tmp_path, monkeypatch, cases):
    runs = []
    real = subprocess.run

    def counted(cmd, *a, **k):
        runs.append(cmd)
        return real(cmd, *a, **k)

    monkeypatch.setattr(alloc_mod.subprocess, "run", counted)
    a = SqpAllocator(pmodel, build_dir=tmp_path)
    n_build = len(runs)
    assert n_build == 4  # three objects and the link: one build
    x, t, d = cases[0][:3]
    outs = [a.solve(x, t, d, p_free=pmodel.p_free_of(sigma=s, C_x0=c)).delta for s in (0.029, 0.03, 0.031)
            for c in (0.8, 0.84)]
    b = SqpAllocator(pmodel, build_dir=tmp_path)  # the same model again: the cached build
    assert len(runs) == n_build and len(list(tmp_path.glob("alloc-*"))) == 1
    assert b._c.library == a._c.library
    assert len({o.tobytes() for o in outs}) == 6  # every p_free reached the C
    if shutil.which("nm"):  # p_free lives in the caller's workspace: still no writable data in the objects
        nm = real(["nm", "supercav_alloc.o", "supercav_alloc_gen.o", "supercav_alloc_casadi.o"], cwd=a._c.folder,
                  capture_output=True, text=True).stdout
        kinds = {ln.split()[-2] for ln in nm.splitlines() if len(ln.split()) == 3}
        assert kinds and kinds <= {"T", "t", "R", "r"}, kinds


def test_two_python_threads_with_different_theta(pmodel, allocs, cases):
    c = allocs["p_free"]._c
    pr = allocs["p_free"].problem
    p_free_list = [pr.model_p_free(pmodel.p_free_of(sigma=0.0285, C_x0=0.85)), pr.model_p_free(pmodel.p_free_of(sigma=0.0315))]
    n = 2000

    def run(th, out):
        for k in range(n):
            x, t, d = cases[k % len(cases)][:3]
            s, delta, info = c.solve_raw(x, t, d, p_free=th)
            out.append((s, delta.tobytes(), info.iterations))

    ref = [[], []]
    for th, o in zip(p_free_list, ref):
        run(th, o)
    got = [[], []]
    ts = [threading.Thread(target=run, args=(th, o)) for th, o in zip(p_free_list, got)]
    for t in ts:
        t.start()
    for t in ts:
        t.join()
    assert got == ref and ref[0] != ref[1]


def test_bad_theta(pmodel, allocs, cases):
    c = allocs["p_free"]._c
    x, t, d = cases[0][:3]
    for bad in ([np.nan, 0.03, 0.83], [23.0, np.inf, 0.83]):
        s, delta, info = c.solve_raw(x, t, d, p_free=bad)
        assert s == 3 and info.flags & 1 and np.all(np.abs(delta) <= c.ubx)
    for bad in ([23.0, 0.03], np.zeros(4), "abc"):
        with pytest.raises(ValueError, match="p_free"):
            c.solve_raw(x, t, d, p_free=bad)
    with pytest.raises(ValueError, match="p_free"):
        allocs["nominal"]._c.solve_raw(x, t, d, p_free=[23.0, 0.03, 0.83])
    with pytest.raises(ValueError, match="sigma"):
        allocs["p_free"].solve(x, t, d, p_free=pmodel.p_free_of(sigma=-0.1))


def test_generated_theta_folder_passes_its_c_tests(pmodel, tmp_path):
    """The theta variant through the generated Makefile: strict warnings, its reference
    cases (nominal p_free, through the nominal entry points) and the two-pthread test."""
    from supercav_casadi.codegen.allocator import build_allocator, generate_allocator

    out = generate_allocator(pmodel, tmp_path / "gen", n_cases=20, cl_stride=None)
    build_allocator(out)
    assert "supercav_alloc_solve_theta" in (out / "supercav_alloc.h").read_text()
    r = subprocess.run(["make", "-s", "threads"], cwd=out, capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stdout + r.stderr
    assert json.loads(r.stdout.strip().splitlines()[-1]) == {"calls_per_thread": 10000, "differ_reachable": 0,
                                                             "differ_unreachable": 0}


def test_theta_as_a_mapping(pmodel, allocs, cases):
    """p_free={name: value} changes those entries from nominal, in every allocator; an entry
    that is not a real number, or a name that is not a free parameter, is refused by name."""
    x, t, d = cases[0][:3]
    for name in ("p_free", "ipopt"):
        a = allocs[name]
        r_map = a.solve(x, t, d, p_free={"sigma": 0.031, "m0": 24.0})
        r_vec = a.solve(x, t, d, p_free=pmodel.p_free_of(sigma=0.031, m0=24.0))
        assert r_map.status == r_vec.status and np.array_equal(r_map.delta, r_vec.delta)
        for bad, match in (({"sigma": None}, r"p_free\[sigma\]"), ({"sigma": 0.03 + 0j}, r"p_free\[sigma\]"),
                           ({"sigma": True}, r"p_free\[sigma\]"), ({"sigma": 10**400}, r"p_free\[sigma\]"),
                           ({"sigma": "0.03"}, r"p_free\[sigma\]"), ({"sigma": float("nan")}, "sigma"),
                           ({"bogus": 1.0}, "bogus"), ([0.03 + 0j] * 6, "p_free"), ([None] * 6, "p_free")):
            with pytest.raises(ValueError, match=match):
                a.solve(x, t, d, p_free=bad)
    with pytest.raises(ValueError, match=r"p_free\[sigma\]"):
        pmodel.p_free_of(sigma=1j)
