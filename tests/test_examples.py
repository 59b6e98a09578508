"""The examples run: ``examples/*.py`` as scripts and ``examples/headline.ipynb`` in a Jupyter kernel.

Each runs in a temporary working directory at small sizes (a second or less of simulated time,
two to four runs a study), so what is checked is that the API they use works end to end and
that their printed numbers say what the header promises, not the numbers of the paper (those
are tests/test_regression.py's and the studies'). The compiled loops go to the session's
cache (tests/conftest.py), shared between the examples: the first one compiles each loop.

These are the slowest tests of the API (each builds a few closed loops: 10-30 s on 2 cores).
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

EXAMPLES = Path(__file__).resolve().parent.parent / "examples"

pytestmark = pytest.mark.slow


def _run(script: str, cwd: Path, *args: str) -> str:
    env = dict(os.environ, MPLBACKEND="Agg")
    r = subprocess.run([sys.executable, str(EXAMPLES / script), *args], cwd=cwd, env=env, capture_output=True,
                       text=True, timeout=900)
    assert r.returncode == 0, f"{script} failed ({r.returncode}):\n{r.stdout[-3000:]}\n{r.stderr[-3000:]}"
    return r.stdout


def test_every_example_has_a_header_and_a_test():
    scripts = sorted(p.name for p in EXAMPLES.glob("*.py"))
    assert scripts == ["controller_from_python.py", "robustness_to_pandas.py", "sweep_yaw_rates.py"]
    for name in scripts:
        doc = (EXAMPLES / name).read_text().split('"""')[1]
        assert "Shows:" in doc and f"python examples/{name}" in doc, name


def test_sweep_example(tmp_path):
    out = _run("sweep_yaw_rates.py", tmp_path, "--from", "20", "--to", "36", "--step", "16", "--duration", "1",
               "--backend", "fast-vm",
               "--out", "sweep.csv")
    lines = out.splitlines()
    assert lines[0].startswith("steady-turn limit of the trim: 35.")
    # 20 deg/s is held within 0.5 deg/s after 1 s; 36 deg/s is past the trim limit and cannot be
    assert "20.00 deg/s: held" in out and "36.00 deg/s: NOT held" in out
    rows = (tmp_path / "sweep.csv").read_text().splitlines()
    assert rows[0].startswith("yaw_rate_deg_s,held,") and len(rows) == 3


def test_controller_example_agrees_with_the_fast_path_bit_for_bit(tmp_path):
    out = _run("controller_from_python.py", tmp_path, "--steps", "100", "--out", str(tmp_path / "ctrl"))
    assert "100 steps at 20 deg/s: statuses ['converged']" in out
    assert out.strip().endswith("deflection difference 0 rad")
    assert (tmp_path / "ctrl" / "supercav_controller.c").is_file()


def test_robustness_example_reads_the_study_into_pandas(tmp_path):
    out = _run("robustness_to_pandas.py", tmp_path, "--runs", "2", "--duration", "0.5", "--out", "rb")
    assert "2 runs, complete: True" in out and "units:" in out
    assert (tmp_path / "rb" / "rows.jsonl").is_file()


# ------------------------------------------------------------------ the notebook
SMALL = 'CIRCLE_S, DISTURBED_S = 0.5, 0.5\nMC_RUNS, MC_S = 2, 0.3\nOUT = "runs/headline"\nBACKEND = "fast-vm"'


def test_the_committed_notebook_has_no_outputs():
    nbformat = pytest.importorskip("nbformat")
    nb = nbformat.read(EXAMPLES / "headline.ipynb", as_version=4)
    code = [c for c in nb.cells if c.cell_type == "code"]
    assert code and all(c.outputs == [] and c.execution_count is None for c in code)
    assert [c for c in code if "parameters" in c.metadata.get("tags", [])], "the sizes cell is tagged 'parameters'"


def test_the_notebook_runs_in_a_kernel(tmp_path):
    nbformat = pytest.importorskip("nbformat")
    nbclient = pytest.importorskip("nbclient")
    nb = nbformat.read(EXAMPLES / "headline.ipynb", as_version=4)
    for c in nb.cells:
        if "parameters" in c.metadata.get("tags", []):
            c.source = SMALL
    # the kernel's own (inline) backend: not the Agg that an in-process CLI test put in MPLBACKEND
    env = {k: v for k, v in os.environ.items() if k != "MPLBACKEND"}
    client = nbclient.NotebookClient(nb, timeout=600, kernel_name="python3", resources={"metadata": {"path": tmp_path}})
    client.execute(env=env)
    code = [c for c in nb.cells if c.cell_type == "code"]
    text = "\n".join(o.get("text", "") + str(o.get("data", {}).get("text/plain", "")) for c in code for o in c.outputs)
    assert "steady-turn limit 35." in text and "bound by ['delta_r1', 'delta_r2']" in text
    # the figures reached the notebook: the package left the kernel's inline backend in place
    images = [c for c in code if any("image/png" in o.get("data", {}) for o in c.outputs)]
    assert len(images) >= 2, [c.source[:40] for c in images]
    assert (tmp_path / "runs" / "headline" / "montecarlo" / "rows.jsonl").is_file()


def headline_lines(nb) -> list[str]:
    """The notebook's headline workflow: the code lines (not blank, not comments) of the cells
    from the one that loads the model to the last one that plots."""
    code = [c.source for c in nb.cells if c.cell_type == "code"]
    first = next(i for i, s in enumerate(code) if "sc.load_model(" in s)
    last = max(i for i, s in enumerate(code) if ".plot(" in s)
    return [ln for s in code[first:last + 1] for ln in s.splitlines() if ln.strip() and not ln.strip().startswith("#")]


def test_docs_give_the_notebooks_headline_line_count():
    nbformat = pytest.importorskip("nbformat")
    n = len(headline_lines(nbformat.read(EXAMPLES / "headline.ipynb", as_version=4)))
    doc = (EXAMPLES.parent / "docs" / "api.md").read_text()
    assert f"**{n} code lines**" in doc, n
