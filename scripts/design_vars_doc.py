"""Write the design-variable table of docs/control.md from the declarations.

The rows are ``FREE_PARAMETERS``' design variables and deflection limits (name, unit, where they
enter), their value in the default scenario or vehicle file, and their bounds and reason from
``models/design/bounds.toml`` (``supercav_casadi.design_vars``). ``--check``: exit 1 when the
table in docs/control.md differs (tests/test_design_vars.py runs the same comparison).
"""

from __future__ import annotations

import sys
from pathlib import Path

from supercav_casadi.design_vars import DESIGN_VARIABLES, read_design_bounds
from supercav_casadi.free_params import FREE_PARAMETERS, free_layout_of
from supercav_casadi.params import load_params
from supercav_casadi.simulation.design_values import scenario_design_values
from supercav_casadi.simulation.scenario import load_scenario
from supercav_casadi.studies.presets import default_path_file

OUT = Path(__file__).resolve().parent.parent / "docs" / "control.md"
BEGIN = "<!-- design variables: scripts/design_vars_doc.py -->"
END = "<!-- end design variables -->"


def _value(name: str, sc, p) -> float:
    fp = FREE_PARAMETERS[name]
    if fp.vehicle:
        return getattr(p, fp.fields[0]) / fp.to_si
    return scenario_design_values(sc, free_layout_of((name,)))[name]


def render() -> str:
    """The table, between its markers."""
    sc = load_scenario(guidance="los", path_file=default_path_file())
    p, bounds = load_params(), read_design_bounds()
    rows = [BEGIN, "| name | where | unit | default | low | high | reason |",
            "| --- | --- | --- | --- | --- | --- | --- |"]
    for n in DESIGN_VARIABLES:
        b = bounds[n]
        rows.append(f"| `{n}` | {FREE_PARAMETERS[n].where} | {b.unit} | {_value(n, sc, p):g} | {b.low:g} | "
                    f"{b.high:g} | {b.source} |")
    return "\n".join([*rows, END])


def current(text: str) -> str:
    return text[text.index(BEGIN):text.index(END) + len(END)]


def main(argv: list[str]) -> int:
    text, table = OUT.read_text(), render()
    if "--check" in argv:
        same = current(text) == table
        print(f"{OUT}: {'up to date' if same else 'differs from the declarations: run scripts/design_vars_doc.py'}")
        return 0 if same else 1
    OUT.write_text(text.replace(current(text), table))
    print(f"wrote {OUT}")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
