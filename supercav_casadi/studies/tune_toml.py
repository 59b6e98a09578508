"""The tuned scenario file of ``supercav tune``: the starting scenario file with the tuned values
put in, and its provenance as TOML comments at its head (the scenario loader accepts no extra
table; comments keep the file loadable by every command's ``--scenario``).

The file is the start file's text with each tuned key's line rewritten in place (its comment
kept) or, for a key the start file leaves at its default, added under its table's header: every
other line, and so every other gain, stays as it was. A deflection limit is a vehicle parameter,
not a scenario key: a tuned limit is written in the provenance only (with the vehicle file's key
to set).
"""

from __future__ import annotations

import re

from ..free_params import FREE_PARAMETERS

__all__ = ["scenario_key", "tuned_toml"]


def scenario_key(name: str) -> tuple[str, str] | None:
    """``(table, key)`` of a design variable in a scenario file; None for a vehicle parameter (a limit).

    A design variable is named ``<table>_<key>`` (:mod:`supercav_casadi.free_params`); its table is
    ``guidance`` for a guidance setting and the gains table its ``target`` names (``"smc.k_psi"``)
    for a gain, so a table with an underscore (``rbf_robust``) splits right.
    """
    fp = FREE_PARAMETERS[name]
    if fp.where not in ("controller", "guidance"):
        return None
    table = "guidance" if fp.where == "guidance" else fp.target.split(".", 1)[0]
    return table, name[len(table) + 1:]


def _fmt(v: float) -> str:
    return repr(float(v))


def _set(lines: list[str], table: str, key: str, value: str) -> None:
    """Set ``key = value`` in ``[table]`` of the TOML lines (in place)."""
    head = re.compile(r"^\s*\[([^\[\]]+)\]\s*(#.*)?$")
    line_re = re.compile(rf"^(\s*{re.escape(key)}\s*=\s*)([^#]*?)(\s*#.*)?$")
    start = None
    for i, ln in enumerate(lines):
        m = head.match(ln)
        if m:
            if start is not None:
                break
            if m.group(1).strip() == table:
                start = i
            continue
        if start is not None:
            m = line_re.match(ln)
            if m:
                lines[i] = f"{m.group(1)}{value}{m.group(3) or ''}"
                return
    if start is None:
        lines += ["", f"[{table}]", f"{key} = {value}"]
    else:
        lines.insert(start + 1, f"{key} = {value}")


def tuned_toml(start_text: str, tuned: dict[str, float], provenance: list[str]) -> str:
    """The tuned scenario file's text: ``start_text`` with the ``tuned`` values (file units; a
    controller or guidance entry's file unit is its scenario key's) and ``provenance`` (lines)
    as comments at the head."""
    lines = start_text.splitlines()
    limits = []
    for name, v in tuned.items():
        where = scenario_key(name)
        if where is None:
            limits.append(f"{name} = {v:.6g} {FREE_PARAMETERS[name].file_unit} (a vehicle parameter: set it in "
                          "the vehicle file, --model; this file does not carry it)")
            continue
        _set(lines, where[0], where[1], _fmt(v))
    head = ["# Tuned by `supercav tune` (supercav_casadi/studies/tune.py): the start scenario with the", "# tuned values.",
            *(f"# {p}" for p in provenance), *(f"# tuned limit: {t}" for t in limits), "#"]
    return "\n".join(head + lines) + "\n"
