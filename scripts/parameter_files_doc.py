"""Write docs/parameter_files.md, the reference of every parameter file's keys, from the declarations.

Usage: ``python scripts/parameter_files_doc.py [--check]`` (``--check``: exit 1 if the file on disk
differs; ``tests/test_schema.py`` runs the check, so the reference cannot drift from the code).
"""

from __future__ import annotations

import sys
from pathlib import Path

from supercav_casadi import params
from supercav_casadi.guidance import path
from supercav_casadi.schema import markdown
from supercav_casadi.simulation import maneuvers, scenario
from supercav_casadi.studies import criteria, uncertainty

OUT = Path(__file__).resolve().parent.parent / "docs" / "parameter_files.md"

INTRO = """# Parameter files

<!-- written by scripts/parameter_files_doc.py from the declarations; do not edit by hand -->

Every parameter file is TOML, read through one schema (`supercav_casadi/schema.py`): each table
and key is declared once, with its type, unit, bounds, physical range, default and meaning (the
tables below are made from those declarations). A file is refused, before anything is built or
run, in one line naming the file, the table and the key:

    models/x.toml: [cavity] sigma: must lie in (0, 1), got 1.5
    models/x.toml: [vehicle] L_b: must lie in the physical range [0.05, 100], got 200 (in m)
    models/p.toml: start: must be 2 numbers, got 3
    models/s.toml: [wind]: unknown table; a scenario file has smc, rbf, ...

Refused: an unknown table or key, a missing required key, a value of the wrong type (a bool is not
a number, 2.0 is not an integer), NaN or infinity, a magnitude above 1e12, a value outside its
bounds (what is impossible) or its physical range (what the vehicle and its water can have), and,
where an entry carries its unit, another unit than the declared one. A file that is not a small
regular UTF-8 file (`supercav_casadi/inputs.py`) or not valid TOML is refused naming the file.
Bounds and ranges are in the file's unit; loaded values are SI (degrees become radians).
"""


def _uncertainty() -> str:
    rows = ["## Uncertainty file (`models/uncertainty/*.toml`)", "",
            markdown(uncertainty.SCHEMA.tables, "x").split("\n", 2)[2],
            "`[parameters.<name>]`: one table per free parameter, the keys of its distribution "
            "(`uniform`: low, high; `normal`: mean, std (> 0), low, high; `triangular`: low, mode, high; "
            "a mode or mean within [low, high], low < high), its `unit` and its `source` (not empty).", "",
            "| parameter | unit | physical range of low and high |", "| --- | --- | --- |"]
    rows += [f"| `{n}` | {uncertainty.FILE_UNITS[n][0]} | [{r[0]:g}, {r[1]:g}] |" if r else
             f"| `{n}` | {uncertainty.FILE_UNITS[n][0]} | > 0 (a design variable: `models/design/bounds.toml`) |"
             for n, r in uncertainty.RANGES.items()]
    rows += ["", markdown(criteria.CRITERIA_TABLES.values(), "x").split("\n", 2)[2]]
    return "\n".join(rows)


def render() -> str:
    parts = [INTRO,
             markdown(params.SCHEMA.tables, "Vehicle file (`models/*.toml`)"),
             markdown(scenario.SCHEMA.tables, "Scenario file (`models/scenarios/*.toml`), gains included"),
             markdown(path.SCHEMA.tables, "Path file (`models/paths/*.toml`)"),
             markdown(path.SEGMENT_TABLES.values(), "Path segments (`[[segment]]`, named `segment i` from 0)"),
             _uncertainty(),
             markdown((maneuvers.MANEUVER_TABLE,), "Maneuver catalogue (`models/maneuvers.toml`)")]
    return "\n".join(p.rstrip("\n") + "\n" for p in parts)


def main(argv: list[str]) -> int:
    text = render()
    if "--check" in argv:
        same = OUT.exists() and OUT.read_text() == text
        print(f"{OUT}: {'up to date' if same else 'differs from the declarations: run scripts/parameter_files_doc.py'}")
        return 0 if same else 1
    OUT.write_text(text)
    print(f"wrote {OUT}")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
