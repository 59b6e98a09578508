"""The columns of each study's rows (``rows.jsonl``), declared once: name, SI unit, description.

A study's row is made in its module (:mod:`.montecarlo`, :mod:`.robustness`,
:mod:`.sweep`, :mod:`.envelope`) mostly from a run's summary
(:func:`~supercav_casadi.simulation.runner.summarize`, with the events of
:mod:`~supercav_casadi.simulation.events` and the estimator health of
:mod:`~supercav_casadi.simulation.estimator_health`); this table says what each
key means, so that :mod:`.reader` and ``supercav export`` can write its unit
beside it. Units are SI except where the key names degrees (``_deg``,
``_deg_s``), as the summary computes them; ``"1"`` is dimensionless (also a
count or a flag), ``""`` a text column.

The robustness study's sampled parameters (``params.<name>``) take the unit
of their distribution in the uncertainty file, which the manifest keeps
(``config.uncertainty.distributions``): that file is their declaration. The
stores of ``supercav tune`` (:data:`ROBUSTNESS_ROWS`: training, held-out
validation and actuator bisection) hold robustness rows; their other
``params.<name>`` columns (a candidate's design variables, the limit a
bisection step flies, the sampled values of a store whose manifest keeps only
the uncertainty file's hash) are free parameters of the closed loop, each with
the unit of its study files (:data:`~supercav_casadi.free_params.FREE_PARAMETERS`).

:func:`columns` gives the table of a study; :func:`undeclared` the keys of
rows that it lacks (a test runs it over real studies, so a new row key
without a unit fails the suite instead of exporting a blank).
"""

from __future__ import annotations

from dataclasses import dataclass

from .registry import entry, resolve

__all__ = ["Column", "SUMMARY_COLUMNS", "STUDY_COLUMNS", "ROBUSTNESS_ROWS", "TUNE_STORES", "PARAMS_PREFIX", "columns", "undeclared"]

PARAMS_PREFIX = "params."


@dataclass(frozen=True)
class Column:
    """One row column.

    Attributes
    ----------
    name : str, the key in the row
    unit : str, SI unit ("1": dimensionless, a count or a flag; "": text)
    doc : str, one-line description
    """

    name: str
    unit: str
    doc: str


def _table(*entries) -> dict[str, Column]:
    return {n: Column(n, u, d) for n, u, d in entries}


#: The summary of one closed-loop run (``runner.summarize``, ``events.EVENT_KEYS``, ``estimator_health``).
SUMMARY_COLUMNS = _table(
    ("controller", "", "control law of the run (rbfnn, rbfnn_robust, smc, pid)"),
    ("guidance", "", "guidance law (yaw_rate: psi_d = Omega t; los: line of sight along the path)"),
    ("yaw_rate_command_deg_s", "deg/s", "commanded yaw rate Omega (yaw_rate guidance; null for los)"),
    ("disturbance", "", "disturbance of the run (none, paper, dq1)"),
    ("disturbance_units", "", "how the printed disturbance numbers are read (force or acceleration)"),
    ("noise_q_deg_s", "deg/s", "standard deviation of the white noise on the measured yaw rate"),
    ("seed", "1", "seed of the run's noise"),
    ("max_cross_track_m", "m", "largest distance of the CG track from the reference path"),
    ("rmse_cross_track_m", "m", "root mean square of that distance over the run"),
    ("final_yaw_rate_deg_s", "deg/s", "yaw rate q at the end of the run"),
    ("max_abs_roll_rate_deg_s", "deg/s", "largest |roll rate p|"),
    ("max_abs_pitch_deg", "deg", "largest |pitch angle theta|"),
    ("max_abs_sway_m_s", "m/s", "largest |sway velocity w|"),
    ("planing_time_fraction", "1", "fraction of the steps with planing immersion h_p > 0"),
    ("planing_time_s", "s", "time spent planing"),
    ("planing_episodes", "1", "number of planing episodes"),
    ("max_planing_force_N", "N", "largest planing force magnitude"),
    ("max_planing_force_t_s", "s", "time of the largest planing force (null: no planing)"),
    ("saturated_steps", "1", "steps whose allocation hit a deflection bound and missed its target"),
    ("saturation_episodes", "1", "number of saturation episodes"),
    ("longest_saturation_s", "s", "longest saturation episode"),
    ("saturation_time_s", "s", "time spent saturated"),
    ("longest_bridged_saturation_s", "s", "longest saturation episode with gaps under 10 ms bridged "
     "(simulation.events.SATURATION_BRIDGE_S); absent in rows made before it"),
    ("allocation_failures", "1", "steps whose allocation did not converge"),
    ("loss_of_control_s", "s", "time from which a body rate stays beyond the loss-of-control rate (null: none)"),
    ("allocation_steps", "1", "allocation calls of the run (control steps)"),
    ("max_allocation_residual", "1", "largest scaled allocation residual over the converged steps"),
    ("sim_time_s", "s", "simulated time reached (less than the duration when the run stopped)"),
    ("wall_time_s", "s", "wall time of the run on its worker (not reproducible)"),
    ("stopped", "", "why the run stopped early (empty: it ran its duration)"),
    ("estimator_collapses", "1", "collapses of the disturbance estimates D_q-hat and D_w-hat together"),
    ("estimator_collapses_q", "1", "collapses of D_q-hat"),
    ("estimator_collapses_w", "1", "collapses of D_w-hat"),
    ("first_collapse_s", "s", "time of the first collapse (null: none)"),
    ("max_yaw_rate_overshoot_deg_s", "deg/s", "largest yaw-rate overshoot over the arcs (null: none measured)"),
    ("yaw_rate_overshoot_arc1_deg_s", "deg/s", "yaw-rate overshoot entering arc 1 (null: not reached)"),
    ("yaw_rate_overshoot_arc2_deg_s", "deg/s", "yaw-rate overshoot entering arc 2 (null: not reached)"),
)

_RUN = _table(("run", "1", "run id: sample i of the study, noise seed = the study's seed + i"))

_ROBUSTNESS = _RUN | _table(
    ("seed", "1", "seed of the run's noise"),
    ("error", "", "why the run could not be made (empty: it ran)"),
    ("passed", "1", "the run met every pass/fail criterion of the uncertainty file (true/false)"),
    ("reasons", "", "the criteria it failed, a JSON list of strings"),
) | {k: SUMMARY_COLUMNS[k] for k in (
    "max_cross_track_m", "rmse_cross_track_m", "max_abs_roll_rate_deg_s", "max_abs_sway_m_s",
    "planing_time_fraction", "max_planing_force_N", "allocation_failures", "max_allocation_residual",
    "final_yaw_rate_deg_s", "saturated_steps", "saturation_episodes", "longest_saturation_s",
    "saturation_time_s", "longest_bridged_saturation_s", "estimator_collapses", "sim_time_s", "stopped",
    "wall_time_s")}

_SWEEP = _table(
    ("yaw_rate_deg_s", "deg/s", "commanded yaw rate of the case"),
    ("error", "", "why the case could not be made (absent: it ran)"),
    ("attempts", "1", "how many times the failed case was tried"),
    ("error_repeated", "1", "the last two attempts failed with the same message: not retried (true/false)"),
) | SUMMARY_COLUMNS

_ENVELOPE = _table(
    ("axis", "", "the parameter varied (fin_limit_deg, speed_m_s, sigma), the others at the vehicle's values"),
    ("value", "axis", "its value, in the unit its axis name says: deg (fin_limit_deg), m/s (speed_m_s), "
                      "1 (sigma)"),
    ("max_yaw_rate_deg_s", "deg/s", "largest steady yaw rate with a trim within the bounds and without planing"),
    ("turn_radius_m", "m", "radius of that turn, V / yaw rate"),
    ("binding", "", "the constraints active at the maximum, ';'-separated"),
    ("status", "", "solver status of the maximum-yaw-rate NLP"),
)

#: The stores of ``supercav tune``: training, held-out validation, actuator bisection.
TUNE_STORES = ("tune", "tune-validation", "tune-actuator")
#: The studies whose rows are robustness rows: the robustness study and the stores of ``supercav tune``.
ROBUSTNESS_ROWS = ("robustness", *TUNE_STORES)

#: Every stored study's row columns by study name (the ``study`` of its manifest).
STUDY_COLUMNS: dict[str, dict[str, Column]] = {
    "montecarlo": _RUN | SUMMARY_COLUMNS,
    **{name: _ROBUSTNESS for name in ROBUSTNESS_ROWS},
    "sweep": _SWEEP,
    "envelope": _ENVELOPE,
}


def columns(study: str, manifest: dict | None = None) -> dict[str, Column]:
    """The declared row columns of ``study``; ``manifest``: the study's, for the robustness study's
    sampled parameters (``params.<name>``, unit and source from the uncertainty file's distributions);
    a tune store's other ``params.<name>`` are free parameters, in their study-file unit."""
    out = _declared(study)
    if study in TUNE_STORES:
        out |= _free_parameter_columns()
    cfg = (manifest or {}).get("config", {})
    for d in cfg.get("uncertainty", {}).get("distributions", []) if study in ROBUSTNESS_ROWS else []:
        name = PARAMS_PREFIX + d["name"]
        out[name] = Column(name, str(d.get("unit", "")), f"sampled {d['name']} ({d.get('kind', '')} "
                           f"{d.get('low')} .. {d.get('high')}): {d.get('source', '')}".strip())
    return out


def _free_parameter_columns() -> dict[str, Column]:
    """``params.<name>`` of every free parameter of the closed loop: its study-file unit and meaning."""
    # deferred: free_params builds CasADi symbols; reading a study of another kind needs no CasADi
    from ..free_params import FREE_PARAMETERS

    return {PARAMS_PREFIX + n: Column(PARAMS_PREFIX + n, f.file_unit, f"{f.doc} (the run's value, a free "
                                      f"parameter of its closed loop)") for n, f in FREE_PARAMETERS.items()}


def _declared(study: str) -> dict[str, Column]:
    """The columns of ``study``: its registry entry's ``columns``, else its table here."""
    cols = entry(study).columns
    if isinstance(cols, str):
        cols = resolve(cols)
    if cols is not None:
        return dict(cols) if isinstance(cols, dict) else {c.name: c for c in cols}
    try:
        return dict(STUDY_COLUMNS[study])
    except KeyError:
        raise ValueError(f"study {study!r}: no row columns are declared for it (studies with a table of "
                         f"runs: {', '.join(STUDY_COLUMNS)}, and any whose registry entry names its "
                         f"columns)") from None


def undeclared(study: str, rows, manifest: dict | None = None) -> list[str]:
    """The keys of ``rows`` (dicts) that :func:`columns` does not declare, in order of first use."""
    have = columns(study, manifest)
    out = []
    for r in rows:
        out += [k for k in r if k not in have and k not in out]
    return out
