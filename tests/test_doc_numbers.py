"""The sizes and counts the docs quote about the compiled code are the script's.

docs/numbers.json is written by scripts/doc_numbers.py from builds (sizes, stack depth,
workspaces), from the package (the controller's state) and from runs (the absurd set's
statuses, the libm probe). Here: every number's text is in the doc it names (a doc
edited without the script, or the script rerun without the doc, fails), and the numbers
that need no cross compiler are recomputed (the controller's state for every controller
and guidance law, the absurd set's statuses). The M7 sizes are compared with a fresh
build in tests/test_m7_builds.py, the qemu entries' cause in tests/test_qemu_bits.py.
"""

from __future__ import annotations

import json
import shutil
import subprocess
from pathlib import Path

import pytest

from supercav_casadi.codegen.controller import controller_layout
from supercav_casadi.simulation.closed_loop import ClosedLoop
from supercav_casadi.simulation.scenario import load_scenario
from supercav_casadi.studies.presets import CONTROLLERS, montecarlo_scenario

ROOT = Path(__file__).resolve().parent.parent
NUMBERS = json.loads((ROOT / "docs" / "numbers.json").read_text())


def test_the_json_names_its_machine_and_script():
    assert "scripts/doc_numbers.py" in NUMBERS["note"]
    m = NUMBERS["machine"]
    assert m["cpu"] and m["cores"] and m["arm-none-eabi-gcc"]


@pytest.mark.parametrize("key", sorted(k for k, v in NUMBERS["values"].items() if v["what"] and v["doc"]))
def test_every_number_is_in_its_doc(key):
    v = NUMBERS["values"][key]
    if key == "m7_ctrl_stack_external":  # a list of names, not a number the doc types
        return
    text = (ROOT / v["doc"]).read_text()
    assert v["text"] in text, f"{v['doc']} does not quote {key} = {v['text']} ({v['what']}): edit the doc or rerun " \
                              f"scripts/doc_numbers.py"


@pytest.mark.parametrize("kind", CONTROLLERS)
def test_controller_state_counts(model, kind):
    for guidance in ("yaw_rate", "los"):
        sc = load_scenario(yaw_rate=0.3, controller=kind)
        if guidance == "los":
            sc = montecarlo_scenario(sc, model.params.V, controller=kind)
        cl = ClosedLoop(model, sc)
        Z = controller_layout(cl)
        assert Z.size == NUMBERS["values"][f"z_{kind}_{guidance}"]["value"]
        assert Z.block_size("controller") == NUMBERS["values"][f"z_{kind}_{guidance}_adaptive"]["value"]
        assert cl.delay.K + 1 == NUMBERS["values"]["z_records"]["value"]
        assert Z.block_size("buffer") == (cl.delay.K + 1) * NUMBERS["values"]["z_record_size"]["value"]


@pytest.mark.skipif(shutil.which("gcc") is None, reason="no gcc on PATH")
def test_absurd_set_statuses(model, tmp_path):
    """The absurd set uses the first 10 reference cases; 10 cases give the same ones as the 200 the script used."""
    from supercav_casadi.codegen.allocator import AllocatorTuning, generate_allocator

    out = generate_allocator(model, tmp_path / "a", n_cases=10, tuning=AllocatorTuning(cl_stride=None))
    r = subprocess.run(["make", "-s", "test_alloc"], cwd=out, capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stdout + r.stderr
    rep = json.loads(subprocess.run(["./test_alloc", "1"], cwd=out, capture_output=True, text=True,
                                    timeout=600).stdout.strip().splitlines()[-1])
    got = {k: rep["absurd_statuses"][k] for k in ("converged", "not_converged", "clipped", "invalid_input")}
    want = {k: NUMBERS["values"][f"absurd_{k}"]["value"] for k in got}
    assert rep["absurd"]["n"] == NUMBERS["values"]["absurd_n"]["value"] and got == want
