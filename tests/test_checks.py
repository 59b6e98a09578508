"""The shared checker of numeric arguments (supercav_casadi.checks): what a
physicist's script may pass by mistake is refused in one line naming the argument."""

from __future__ import annotations

import math

import numpy as np
import pytest

from supercav_casadi.checks import count, flag, real_array, real_scalar, real_vector

NOT_REAL = [None, True, np.True_, "1.0", b"1", 1 + 0j, np.complex128(1.0), 10**400, object(), {"a": 1.0}]


@pytest.mark.parametrize("bad", NOT_REAL, ids=lambda v: type(v).__name__)
def test_scalar_refuses_what_is_not_a_real(bad):
    with pytest.raises(ValueError, match=r"^roll_d "):
        real_scalar("roll_d", bad)


def test_scalar_accepts_reals_and_one_element_arrays():
    assert real_scalar("t", 3) == 3.0 and real_scalar("t", np.float32(0.5)) == 0.5
    assert real_scalar("t", np.array(2.0)) == 2.0 and real_scalar("t", [2.0]) == 2.0
    assert real_scalar("t", 10**300) == 1e300  # a large int that a double holds
    assert math.isnan(real_scalar("t", math.nan, finite=False))
    for bad in (math.nan, math.inf, -math.inf):
        with pytest.raises(ValueError, match=r"^t = .* must be finite"):
            real_scalar("t", bad)
    with pytest.raises(ValueError, match=r"^t must be one number, got shape \(2,\)"):
        real_scalar("t", np.zeros(2))


@pytest.mark.parametrize("bad", [None, "abc", [1.0, None, 2.0], [1.0, True, 2.0], [1.0, 1j, 2.0],
                                 np.array([1.0, 2.0, 3.0]) + 0j, np.array([True, False, True]),
                                 [1.0, 10**400, 2.0], [1.0, "2", 3.0], [[1.0, 2.0], [3.0]]],
                         ids=["None", "str", "None-item", "bool-item", "complex-item", "complex-array",
                              "bool-array", "overflow-item", "str-item", "ragged"])
def test_vector_refuses_what_is_not_real_numbers(bad):
    with pytest.raises(ValueError, match=r"^x "):
        real_vector("x", bad, 3)


def test_vector_shapes_and_finiteness():
    np.testing.assert_array_equal(real_vector("x", [1, 2, 3], 3), [1.0, 2.0, 3.0])
    assert real_vector("x", np.zeros((3, 1)), 3).shape == (3,)  # a column (CasADi DM) is fine
    with pytest.raises(ValueError, match=r"^x must have shape \(3,\), got shape \(2,\)"):
        real_vector("x", [1.0, 2.0], 3)
    with pytest.raises(ValueError, match=r"^x\[1\] = nan must be finite"):
        real_vector("x", [1.0, math.nan, 2.0], 3)
    with pytest.raises(ValueError, match=r"^x\[v\] = inf must be finite"):
        real_vector("x", [1.0, math.inf, 2.0], 3, labels=("u", "v", "w"))
    assert np.isnan(real_vector("x", [1.0, math.nan, 2.0], 3, finite=False)[1])
    assert real_array("a", [[1, 2], [3, 4]]).shape == (2, 2)


def test_flag_and_count():
    assert flag("rti", True) is True and flag("rti", np.False_) is False
    for bad in ("yes", math.nan, 1, 0, None):
        with pytest.raises(ValueError, match=r"^rti must be True or False"):
            flag("rti", bad)
    assert count("max_iter", 3) == 3 and count("max_iter", np.int64(0)) == 0
    for bad in (True, False, 2.0, -1, "3", None):
        with pytest.raises(ValueError, match=r"^max_iter must be an integer >= 0"):
            count("max_iter", bad)
