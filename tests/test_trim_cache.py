"""The straight-flight trim cache (simulation/trim_cache.py): the same deflections as a fresh
solve, one solve per vehicle, keyed on the exact bytes of p_free."""

from __future__ import annotations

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
