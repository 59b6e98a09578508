"""The verdict of a real-time-iteration allocation step (allocation/rti_verdict.py): hand cases
at and beside each tolerance, and what the tolerances are in newtons and newton metres on the
shipped vehicle."""

from __future__ import annotations

import math

import pytest

from supercav_casadi.allocation.problem import REACH_TOL, AllocationProblem
from supercav_casadi.allocation.rti_verdict import RTI_ROLL_TOL, RTI_STAT_TOL, rti_answered

NOT_CONVERGED, CLIPPED, INVALID = 1, 2, 3


def _v(*args) -> float:
    return float(rti_answered(*args))


def test_a_met_target_is_an_answer_whatever_the_stationarity():
    # the fins deliver what was asked: the null-space optimum of the regularisation is not physics
    assert _v(NOT_CONVERGED, 1.0, REACH_TOL, 0.0) == 1.0
    assert _v(NOT_CONVERGED, 1.0, REACH_TOL * 1.01, 0.0) == 0.0


def test_a_missed_target_is_an_answer_only_at_a_stationary_point():
    assert _v(CLIPPED, RTI_STAT_TOL, 0.05, 0.0) == 1.0  # a saturated best fit at its optimum
    assert _v(NOT_CONVERGED, RTI_STAT_TOL * 1.01, 0.05, 0.0) == 0.0  # stopped on the way
    assert _v(CLIPPED, RTI_STAT_TOL * 1.01, 0.05, 0.0) == 0.0  # the status alone does not decide


def test_the_roll_equality_and_a_valid_input_are_required():
    assert _v(NOT_CONVERGED, 0.0, 0.0, RTI_ROLL_TOL) == 1.0
    assert _v(NOT_CONVERGED, 0.0, 0.0, RTI_ROLL_TOL * 1.01) == 0.0
    assert _v(INVALID, 0.0, 0.0, 0.0) == 0.0
    assert _v(NOT_CONVERGED, math.nan, math.nan, 0.0) == 0.0  # NaN is never an answer
    assert _v(NOT_CONVERGED, 0.0, 0.0, math.nan) == 0.0


def test_the_tolerances_in_physical_units(model):
    """REACH_TOL of the force and moment scales: 0.27 N and 0.49 N m (F = 1/2 rho S_n C_x V^2
    = 2698 N, F L_b = 4856 N m on models/yang2023.toml); the roll tolerance is the moment's."""
    pr = AllocationProblem(model)
    assert pr.force_scale * REACH_TOL == pytest.approx(0.2698, abs=5e-4)
    assert pr.moment_scale * RTI_ROLL_TOL == pytest.approx(0.4856, abs=5e-4)
    # the stationarity a force residual of REACH_TOL makes through one force scale per radian
    assert RTI_STAT_TOL == pytest.approx(2 * 1.0 * REACH_TOL * 1.0)
