"""The envelope's axes are views of the one declaration of each parameter (free_params).

Each axis varies a declared vehicle parameter (its file unit and factor to SI from
FREE_PARAMETERS) or the speed; the vehicle of a point is the parameter file's with that
one value changed, exactly as the envelope built it before the axes were views; an
unknown axis is refused before any point is solved.
"""

import math

import numpy as np
import pytest

from supercav_casadi.free_params import FREE_PARAMETERS
from supercav_casadi.params import load_params
from supercav_casadi.studies import envelope as env
from supercav_casadi.studies.options import RunOptions


@pytest.fixture(scope="module")
def base():
    return load_params()


def test_axes_are_declared_vehicle_parameters():
    assert list(env.ENVELOPE_AXES) == ["fin_limit_deg", "speed_m_s", "sigma"]  # the stored order
    for a in env.ENVELOPE_AXIS.values():
        assert a.parameter == "V" or FREE_PARAMETERS[a.parameter].vehicle
    # the fin axis takes its unit (deg) and factor from the declaration of delta_f_max
    fp = FREE_PARAMETERS[env.ENVELOPE_AXIS["fin_limit_deg"].parameter]
    assert fp.file_unit == "deg" and fp.fields == ("delta_r_max", "delta_e_max")


@pytest.mark.parametrize("axis,value", [("fin_limit_deg", 12.5), ("fin_limit_deg", 35.0),
                                        ("speed_m_s", 65.0), ("sigma", 0.027)])
def test_point_vehicle_is_the_file_with_one_value_changed(base, axis, value):
    p = env._params_for(base, axis, value)
    # the envelope's vehicle before its axes were views, by hand
    old = {"fin_limit_deg": lambda: base.replace(delta_r_max=math.radians(value), delta_e_max=math.radians(value)),
           "speed_m_s": lambda: base.replace(V=value), "sigma": lambda: base.replace(sigma=value)}[axis]()
    assert p == old  # bit for bit (math.radians is x * (pi/180), the declaration's factor)
    changed = {f for f in type(base).__dataclass_fields__ if getattr(p, f) != getattr(base, f)}
    assert changed == {"fin_limit_deg": {"delta_r_max", "delta_e_max"}, "speed_m_s": {"V"},
                       "sigma": {"sigma"}}[axis]


def test_nominal_marks_are_the_base_vehicle(base):
    marks = {a.name: a.nominal(base) for a in env.ENVELOPE_AXIS.values()}
    assert marks["fin_limit_deg"] == pytest.approx(math.degrees(base.delta_r_max), rel=1e-15)
    assert marks["speed_m_s"] == base.V and marks["sigma"] == base.sigma


def test_unknown_axis_refused_before_any_point(base, tmp_path):
    with pytest.raises(ValueError, match="unknown envelope axis 'mass_kg'"):
        env.envelope(base, {"mass_kg": np.array([20.0])}, RunOptions(out=tmp_path / "e"))
    assert not (tmp_path / "e").exists()  # nothing written
