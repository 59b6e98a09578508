"""The top-level API (``import supercav_casadi as sc``): lazy, complete, and its two wrappers.

``import supercav_casadi`` must stay cheap (a CLI's ``--help``, a notebook's first cell): it
may not load CasADi, numpy, matplotlib, pandas or xarray; each name of ``__all__`` is the
package's own object, loaded on first use.
"""

from __future__ import annotations

import importlib.util
import json
import math
import subprocess
import sys

import numpy as np
import pytest

import supercav_casadi as sc
from supercav_casadi.allocation.trim import TurnTrim

HEAVY = ("casadi", "numpy", "matplotlib", "pandas", "xarray")


def test_import_loads_no_heavy_module():
    code = ("import sys, json, supercav_casadi as sc; "
            f"print(json.dumps([m for m in {HEAVY!r} if m in sys.modules]))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert json.loads(out) == []


def test_every_exported_name_is_the_package_object():
    assert ("read_study" in sc.__all__) == (importlib.util.find_spec("supercav_casadi.studies.reader") is not None)
    for name in sc.__all__:
        obj = getattr(sc, name)
        module = sc._LAZY.get(name)
        if module:
            assert obj is getattr(importlib.import_module(f"supercav_casadi.{module}"), name), name
    assert set(sc.__all__) <= set(dir(sc))
    assert sc.simulate.__module__ == "supercav_casadi.simulation.runner"


def test_read_study_comes_from_the_study_reader():
    reader = pytest.importorskip("supercav_casadi.studies.reader")
    assert sc.read_study is reader.read_study


def test_an_unknown_name_is_an_attribute_error():
    with pytest.raises(AttributeError, match="no attribute 'simulat'"):
        sc.simulat  # noqa: B018
    assert not hasattr(sc, "simulat")


def test_trim_in_deg_s_is_the_turn_trim_in_rad_s(model):
    got = sc.trim(model, 20.0)
    want = TurnTrim(model).solve(math.radians(20.0))
    assert got.feasible and want.feasible
    assert got.yaw_rate == pytest.approx(math.radians(20.0), rel=1e-12)
    np.testing.assert_allclose(got.delta, want.delta, rtol=1e-9, atol=1e-12)
    # a port turn (q > 0 about Y_b up) needs the rudders deflected one way, a starboard turn the other
    mirror = sc.trim(model, -20.0)
    i = sc.DEFLECTIONS.index("delta_r1")
    assert np.sign(mirror.delta[i]) == -np.sign(got.delta[i]) != 0


@pytest.mark.parametrize("bad", [float("nan"), "20", True, None])
def test_trim_refuses_a_yaw_rate_that_is_not_a_number(model, bad):
    with pytest.raises(ValueError, match="yaw_rate_deg_s must be a finite number"):
        sc.trim(model, bad)


def test_load_model_names_a_missing_file(tmp_path):
    with pytest.raises((ValueError, FileNotFoundError)) as exc:
        sc.load_model(tmp_path / "nope.toml")
    assert "nope.toml" in str(exc.value) and "\n" not in str(exc.value)
