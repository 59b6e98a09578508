"""Design variables of a closed loop: the gains and guidance settings that are entries of p_free.

A design variable (:data:`~supercav_casadi.free_params.FREE_PARAMETERS` with
``where`` ``"controller"`` or ``"guidance"``) replaces one number of the
loop's :class:`~.scenario.Scenario` (its ``target``, e.g. ``smc.k_psi`` or
``lookahead``). The flight computer builds its control and guidance laws with
the controller's entries of ``p_free_ctrl`` in their place (a design variable
is known to the controller: :meth:`~.free_values.FreeValues.controller` copies
the plant's value); the plant and the allocation ignore them. At the scenario
values the laws compute the same floating-point operations in the same order
as with the numbers, so the run is the nominal loop's bit for bit
(tests/test_design_vars.py).

Which tables a law reads is its registry entry's
(:data:`~supercav_casadi.control.registry.LAWS`): a design variable that the
loop's law or guidance does not read is refused when the loop is built, not
silently ignored.
"""

from __future__ import annotations

from dataclasses import replace

from ..control.registry import build_law, law_entry
from ..free_params import DESIGN_WHERE, FREE_PARAMETERS
from .scenario import Scenario

__all__ = ["GUIDANCE_FIELDS", "design_entries", "scenario_design_values", "check_design_fits", "laws_at",
           "controller_at"]

GUIDANCE_FIELDS = ("lookahead", "filter_omega", "filter_zeta", "preview")
"""The Scenario fields of the LOS guidance that may be design variables."""


def design_entries(layout) -> list:
    """``[(index, FreeParameter)]`` of the design variables of a p_free layout, in its order."""
    return [(i, FREE_PARAMETERS[n]) for i, n in enumerate(layout.names) if FREE_PARAMETERS[n].where in DESIGN_WHERE]


def scenario_design_values(scenario: Scenario, layout) -> dict[str, float]:
    """``{name: value}`` of the layout's design variables in ``scenario`` (their nominal in the loop)."""
    return {fp.name: float(_value(scenario, fp.target)) for _, fp in design_entries(layout)}


def _value(scenario: Scenario, target: str):
    table, _, field = target.rpartition(".")
    return getattr(scenario.gains_of(table) if table else scenario, field)


def check_design_fits(scenario: Scenario, layout) -> None:
    """ValueError naming the entry for a design variable that the scenario's laws do not read: a gain of
    a table its controller kind does not use, a guidance setting of the yaw-rate guidance, or the
    preview distance of a scenario without preview (``preview_m = 0`` builds the law without it)."""
    tables = law_entry(scenario.controller).tables
    for _, fp in design_entries(layout):
        if fp.where == "controller" and fp.target.split(".")[0] not in tables:
            raise ValueError(f"free parameter {fp.name!r}: controller {scenario.controller!r} reads the tables "
                             f"{list(tables)}, not [{fp.target.split('.')[0]}]")
        if fp.where == "guidance" and scenario.guidance != "los":
            raise ValueError(f"free parameter {fp.name!r}: guidance {scenario.guidance!r} has no {fp.target}")
        if fp.target == "preview" and not scenario.preview > 0.0:
            raise ValueError(f"free parameter {fp.name!r}: the scenario's preview_m is 0 (no preview); "
                             "give it a positive value to make the preview distance a design variable")


def laws_at(scenario: Scenario, layout, values) -> tuple[dict, dict]:
    """``(gains, guidance)`` of the scenario with the design variables at ``values`` (p_free_ctrl:
    a symbol's entries or numbers). ``gains``: ``{table: gains}``
    (:func:`~supercav_casadi.control.registry.build_law`); ``guidance``: the LOS settings
    ``{lookahead, filter_omega, filter_zeta, preview}``."""
    gains = scenario.gains()
    guidance = {f: getattr(scenario, f) for f in GUIDANCE_FIELDS}
    for i, fp in design_entries(layout):
        if fp.where == "guidance":
            guidance[fp.target] = values[i]
            continue
        table, field = fp.target.split(".")
        gains[table] = replace(gains[table], **{field: values[i]})
    return gains, guidance


def controller_at(scenario: Scenario, layout, values, default=None):
    """The scenario's control law with the design variables at ``values`` (numbers: e.g. for its
    initial adaptive state, whose switching gains start at eps_psi, eps_w); ``default`` (the loop's
    law) when the layout has none."""
    if default is not None and not design_entries(layout):
        return default
    gains, _ = laws_at(scenario, layout, values)
    return build_law(scenario.controller, gains)
