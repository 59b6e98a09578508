"""The control-law registry (control/registry.py): the kinds, their tables and builds, read by the
scenario, the closed loop, the reader, the legends and the CLI.

The worked law of docs/extending.md (tests/test_docs_examples.py) shows that a new kind is its
module, its entry and its table; here: the built-in entries build what ``make_controller`` builds,
the registry imports no law, and a scenario without a registered law's own table serialises as
before the registry (the manifests' and run configs' bytes; compared once with main's by hand:
identical for the default, pid and Section 4.3 scenarios).
"""

from __future__ import annotations

import json
import subprocess
import sys
from dataclasses import fields

import pytest

from supercav_casadi.control import registry
from supercav_casadi.control.gains import PIDGains, RBFGains, SMCGains
from supercav_casadi.control.robust_rbf import RobustRBFGains


def test_the_kinds_are_a_live_view_of_the_registry(monkeypatch):
    from supercav_casadi.studies import presets

    assert tuple(registry.CONTROLLERS) == ("rbfnn", "rbfnn_robust", "smc", "pid") == tuple(presets.CONTROLLERS)
    monkeypatch.setitem(registry.LAWS, "other", registry.LawEntry("other", "Other", ("smc",), "x:y"))
    assert "other" in presets.CONTROLLERS and len(presets.CONTROLLERS) == 5


def test_the_gains_tables_keep_the_scenario_file_order_and_build_each_kind():
    from supercav_casadi.simulation.scenario import SCHEMA, load_scenario

    assert list(registry.gains_entries()) == ["smc", "rbf", "rbf_robust", "pid"]
    assert [t.name for t in SCHEMA.tables][:4] == ["smc", "rbf", "rbf_robust", "pid"]
    gains = load_scenario().gains()
    assert gains == {"smc": SMCGains(), "rbf": RBFGains(), "rbf_robust": RobustRBFGains(), "pid": PIDGains()}
    sizes = {k: registry.build_law(k, gains).state_layout.size for k in registry.LAWS}
    assert sizes == {"rbfnn": 18, "rbfnn_robust": 34, "smc": 0, "pid": 2}  # 7+7 / 25+5 weights and 4; PID's 2
    assert {k: registry.build_law(k, gains).kind for k in registry.LAWS} == {k: k for k in registry.LAWS}


def test_a_bad_kind_or_missing_table_is_named():
    with pytest.raises(ValueError, match="controller must be one of rbfnn, rbfnn_robust, smc, pid, got 'lqr'"):
        registry.law_entry("lqr")
    with pytest.raises(ValueError, match=r"'pid' reads the gains tables \['pid', 'smc'\]; missing \['pid'\]"):
        registry.build_law("pid", {"smc": SMCGains()})
    with pytest.raises(ValueError, match="'nowhere:thing' names nothing"):
        registry.resolve("nowhere:thing")


def test_the_registry_imports_no_law_and_no_casadi():
    code = ("import sys, supercav_casadi.control.registry, supercav_casadi.studies.presets; "
            "print('casadi' in sys.modules, 'supercav_casadi.control.laws' in sys.modules)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.split() == ["False", "False"]


def test_a_scenario_serialises_without_law_gains_while_it_is_empty():
    from supercav_casadi.simulation.scenario import Scenario
    from supercav_casadi.studies.runfolder import jsonable

    d = jsonable(Scenario())
    assert list(d) == [f.name for f in fields(Scenario) if f.name != "law_gains"]
    assert d["smc"] == {f.name: getattr(SMCGains(), f.name) for f in fields(SMCGains)}
    extra = jsonable(Scenario(law_gains=(("yaw_p", SMCGains()),)))
    assert json.loads(json.dumps(extra))["law_gains"][0][0] == "yaw_p"
