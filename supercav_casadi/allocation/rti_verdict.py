"""When a real-time-iteration allocation step counts as answered: a verdict from the step's
KKT residuals at physical tolerances, instead of the solver's own KKT tolerance.

The converged allocation stops at ``KKT_TOL`` = 1e-8 (scaled stationarity and roll
violation: 5e-5 N m of roll moment). A real-time step (``rti_iter`` = n >= 1 SQP iterations,
warm started from the last step) stops after n iterations wherever it is, so the C reports
``NOT_CONVERGED`` for nearly every step although the deflections may already deliver the
forces asked for. :func:`rti_answered` judges the returned point by what the vehicle gets
(scaled units of :class:`~.problem.AllocationProblem`: forces over F = 2698 N, moments
over F L_b = 4856 N m, on the shipped vehicle):

* the roll equality (59) within :data:`RTI_ROLL_TOL` of the moment scale, and
* either the four force/moment targets met within ``REACH_TOL`` (the runs' own "target
  met": 0.27 N, 0.49 N m; the fins give what the controller asked, whichever of the
  remaining null-space solutions the regularisation would pick), or the Lagrangian's
  stationarity within :data:`RTI_STAT_TOL` (a saturated best fit that has reached its
  optimum to first order);
* and the status not ``INVALID_INPUT``; a non-finite residual fails as in the converged mode
  (:func:`~supercav_casadi.simulation.events.allocation_failed`).

Measured on the Section 4.3 path (docs/control.md, "Runs per second for tuning"): one or two
iterations leave hundreds to thousands of steps a run whose targets are reachable (the
converged allocation meets them) but missed by more than these tolerances, so this verdict
fails those runs where the converged one passes them; real-time iteration stays an
evaluation of trajectory metrics (:mod:`supercav_casadi.studies.rti_rows`).
"""

from __future__ import annotations

import casadi as ca

from .problem import REACH_TOL

__all__ = ["RTI_ROLL_TOL", "RTI_STAT_TOL", "rti_answered"]

#: |M_x - M_x,d| / M_scale of an answered real-time step: REACH_TOL, the tolerance of the
#: yaw and pitch moments' "target met" (0.49 N m on the shipped vehicle), for the roll moment.
RTI_ROLL_TOL = REACH_TOL
#: Largest scaled Lagrangian stationarity [1/rad] of an answered real-time step whose targets
#: are not met: the gradient 2 w r J of the objective that a force residual r = REACH_TOL
#: (weight w = 1) makes through a fin sensitivity J of one force scale per radian; below it
#: the step that is left changes the force by less than REACH_TOL.
RTI_STAT_TOL = 2.0 * REACH_TOL


def rti_answered(status, stationarity, max_residual, roll_violation):
    """1 where a real-time step is an answer (see the module docstring), else 0.

    Parameters
    ----------
    status : C solver status (0 converged, 1 not converged, 2 clipped, 3 invalid input)
    stationarity : scaled KKT stationarity at the returned point [1/rad]
    max_residual : max_i |tau_i - tau_d,i| / s_i [1]
    roll_violation : |M_x - M_x,d| / M_scale [1]

    Any of them may be CasADi expressions or numbers; NaN compares false (not answered).
    """
    held = ca.logic_and(status != 3, roll_violation <= RTI_ROLL_TOL)
    return ca.logic_and(held, ca.logic_or(max_residual <= REACH_TOL, stationarity <= RTI_STAT_TOL))
