"""The straight-flight trim cache (simulation/trim_cache.py): the same deflections as a fresh
solve, one solve per vehicle, keyed on the exact bytes of the entries of p_free the trim reads
(the vehicle and the deflection limits, not the gains)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from supercav_casadi.simulation.closed_loop import ClosedLoop
from supercav_casadi.simulation.scenario import load_scenario
from supercav_casadi.simulation.trim_cache import TrimCache


def test_a_cached_trim_is_the_solve_and_is_solved_once_per_vehicle(model):
    cl = ClosedLoop(model, load_scenario(duration=0.01), free=("m0", "sigma"))
    light, heavy = cl.p_free_for({"m0": 25.0}), cl.p_free_for({"m0": 32.0})
    a = cl.initial_state(p_free=light)
    assert (cl.straight_trim.misses, cl.straight_trim.hits) == (1, 0)
    b = cl.initial_state(p_free=light)
    assert (cl.straight_trim.misses, cl.straight_trim.hits) == (1, 1)
    assert np.array_equal(a, b)
    # the cached deflections are those of a fresh Ipopt solve, bit for bit
    fresh = cl.trim.solve(0.0, p_free=light).delta
    assert np.array_equal(cl.layout.split(a)["applied"], fresh)
    # another vehicle, another trim: the heavier one needs more lift, so other deflections
    c = cl.initial_state(p_free=heavy)
    assert cl.straight_trim.misses == 2
    assert not np.array_equal(cl.layout.split(c)["applied"], fresh)


def test_the_key_is_exact_and_the_oldest_entry_goes_first():
    calls = []
    cache = TrimCache(lambda th: calls.append(th.copy()) or th * 2.0, size=2)
    x = np.array([1.0, 2.0])
    cache(x)
    cache(np.nextafter(x, 3.0))  # one ulp away: another vehicle
    assert len(calls) == 2
    out = cache(x)
    out[:] = 0.0  # a caller's change never reaches the cache
    assert np.array_equal(cache(x), [2.0, 4.0]) and len(calls) == 2
    cache(np.array([5.0, 5.0]))  # the third entry pushes out the least recently used (the ulp one)
    cache(np.nextafter(x, 3.0))
    assert len(calls) == 4


@pytest.mark.parametrize("size", [0, -1, 1.5, None])
def test_a_bad_size_is_refused(size):
    with pytest.raises(ValueError, match="size must be"):
        TrimCache(lambda th: th, size=size)


@pytest.fixture(scope="module")
def gain_loop(model):
    """A loop whose free parameters are a vehicle's (m0), a limit's (delta_r_max) and two gains' (k_psi, C_psi)."""
    return ClosedLoop(model, load_scenario(duration=0.01), free=("m0", "delta_r_max", "smc_k_psi", "smc_C_psi"))


def test_the_trim_reads_the_vehicle_and_the_limits_never_a_gain(gain_loop):
    """The trim NLP's expressions depend on m0 and the rudder limit (a bound, and the scale of
    its objective), not on a controller gain."""
    names = gain_loop.free_layout.names
    assert [names[i] for i in gain_loop.trim.p_free_read] == ["m0", "delta_r_max"]


def test_p_free_differing_only_in_a_gain_share_the_trim_and_a_vehicle_or_limit_does_not(gain_loop):
    """(a) two candidates' p_free that differ only in gains hit one entry; (b) another m0 or another
    rudder limit misses; (c) the initial state from the cache is the uncached one bit for bit."""
    cl = gain_loop
    cl.straight_trim.clear()
    h0, m0 = cl.straight_trim.hits, cl.straight_trim.misses
    base = {"m0": 25.0, "delta_r_max": math.radians(18.0)}  # SI (p_free_for)
    a = cl.initial_state(p_free=cl.p_free_for(base | {"smc_k_psi": 10.0, "smc_C_psi": 10.0}))
    th_b = cl.p_free_for(base | {"smc_k_psi": 36.0, "smc_C_psi": 15.0})
    b = cl.initial_state(p_free=th_b)
    assert (cl.straight_trim.misses - m0, cl.straight_trim.hits - h0) == (1, 1)
    # (c) the hit's deflections are a fresh solve's for that p_free, bit for bit; the gains reach the state
    fresh = cl.trim.solve(0.0, p_free=th_b).delta
    assert np.array_equal(cl.layout.split(b)["applied"], fresh)
    assert np.array_equal(b, cl.initial_state(p_free=th_b, delta0=fresh))  # the whole state: the run's start
    assert np.array_equal(cl.layout.split(a)["applied"], cl.layout.split(b)["applied"])
    assert not np.array_equal(cl.layout.split(a)["p_free"], cl.layout.split(b)["p_free"])
    # (b) another vehicle, another limit: two more solves
    cl.initial_state(p_free=cl.p_free_for(base | {"m0": 30.0}))
    cl.initial_state(p_free=cl.p_free_for(base | {"delta_r_max": math.radians(16.0)}))
    assert cl.straight_trim.misses - m0 == 3


def test_the_key_is_the_read_entries_asked_once():
    """A cache told which entries the solve reads keys on those alone, asking once."""
    asked = []
    cache = TrimCache(lambda th: th[:2] * 2.0, reads=lambda: asked.append(1) or (0, 2))
    cache(np.array([1.0, 7.0, 3.0]))
    cache(np.array([1.0, 8.0, 3.0]))  # entry 1 is not read: a hit
    cache(np.array([1.0, 8.0, np.nextafter(3.0, 4.0)]))  # entry 2 one ulp away: a miss
    assert (cache.hits, cache.misses, len(asked)) == (1, 2, 1)
