"""The package never selects a matplotlib backend: a notebook's stays in place.

In a fresh interpreter with a non-Agg backend chosen first (the Jupyter inline backend when
it is installed, else the SVG one), importing the plotting package and running a study that
draws figures (the envelope over two fin limits: one figure) must leave ``matplotlib.get_backend()`` as it was, write the figures and leave
no figure open (an inline backend would otherwise show every one of them under the cell).
"""

from __future__ import annotations

import importlib.util
import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

BACKENDS = ["svg"] + (["module://matplotlib_inline.backend_inline"]
                      if importlib.util.find_spec("matplotlib_inline") else [])

PROBE = r"""
import json, sys
import matplotlib
matplotlib.use(sys.argv[1])
before = matplotlib.get_backend()
import matplotlib.pyplot as plt
import numpy as np
import supercav_casadi as sc
import supercav_casadi.plotting, supercav_casadi.plotting.sim, supercav_casadi.plotting.roll_hold
import supercav_casadi.studies.roll_hold
after_import = matplotlib.get_backend()
model = sc.load_model()
study = sc.envelope_study(model.params, sc.RunOptions(out=sys.argv[2]), axes={"fin_limit_deg": [20.0, 25.0]})
from supercav_casadi.layout import DEFLECTIONS, STATE
from supercav_casadi.plotting.roll_hold import plot_roll_hold
from supercav_casadi.simulation.closed_loop import LOG
from supercav_casadi.simulation.runner import SimResult
t = np.arange(3) * 1e-3
res = SimResult(t=t, x=np.zeros((3, STATE.size)), delta=np.zeros((3, DEFLECTIONS.size)), adaptive=np.zeros((3, 0)),
                log=np.zeros((2, LOG.size)))
plot_roll_hold({"mid": res}, sys.argv[2] + "/roll.png", "roll", 0.1)
print(json.dumps({"before": before, "after_import": after_import, "after": matplotlib.get_backend(),
                  "open": plt.get_fignums(), "figures": study["figures"]}))
"""


@pytest.mark.parametrize("backend", BACKENDS)
def test_plotting_and_a_study_with_figures_keep_the_backend(backend, tmp_path):
    env = {k: v for k, v in os.environ.items() if k != "MPLBACKEND"}
    r = subprocess.run([sys.executable, "-c", PROBE, backend, str(tmp_path)], capture_output=True, text=True,
                       env=env, timeout=600)
    assert r.returncode == 0, r.stderr[-3000:]
    got = json.loads(r.stdout.strip().splitlines()[-1])
    assert got["before"] == backend
    assert got["after_import"] == got["after"] == backend
    assert got["open"] == [] and len(got["figures"]) == 1
    assert {p.name for p in tmp_path.glob("*.png")} >= {"roll.png", Path(got["figures"][0]).name}  # written


def test_no_module_of_the_package_selects_a_backend():
    """Outside the CLI nothing calls ``matplotlib.use`` (nor sets ``MPLBACKEND``)."""
    import supercav_casadi

    root = Path(supercav_casadi.__file__).parent
    bad = [str(f.relative_to(root)) for f in root.rglob("*.py")
           if f.parent.name != "cli" and ("matplotlib.use(" in f.read_text() or "MPLBACKEND" in f.read_text())]
    assert not bad, bad


def test_the_cli_selects_agg_unless_the_user_chose(monkeypatch):
    from supercav_casadi.cli import main

    monkeypatch.delenv("MPLBACKEND", raising=False)
    assert main(["--version"]) == 0
    assert os.environ["MPLBACKEND"] == "Agg"
    monkeypatch.setenv("MPLBACKEND", "svg")
    assert main(["--version"]) == 0
    assert os.environ["MPLBACKEND"] == "svg"
