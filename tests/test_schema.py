"""The one schema of the parameter files (``supercav_casadi.schema``) and its one message format.

Every refusal of a vehicle, scenario (with its gains tables), path or uncertainty file is one line
``file: [table] key: why`` (``file: key: why`` for a key of the top-level table, ``file: [table]: why``
for a refused table). Per kind: an unknown key, a missing key (refused where the key is required,
its default taken where it is optional), a wrong type, a NaN and a physically impossible value.
"""

from __future__ import annotations

import math
import re

import pytest

from supercav_casadi.control.gains import PIDGains, RBFGains, SMCGains, gains_table
from supercav_casadi.guidance.path import load_path
from supercav_casadi.params import default_model_path, load_params
from supercav_casadi.schema import (MAX_MAGNITUDE, Key, Schema, SchemaError, Table, check, check_value, file_label,
                                    name_label)
from supercav_casadi.simulation.scenario import Scenario, load_scenario
from supercav_casadi.studies.uncertainty import default_uncertainty_path, load_uncertainty

#: The one format: the file, then ``[table]`` (absent for a top-level key), then the key, then why.
FORMAT = re.compile(r"^(?P<file>.+?): (?:\[(?P<table>[^\]]+)\](?: (?P<key>[^\s:]+))?|(?P<topkey>[A-Za-z0-9_.-]+))"
                    r": (?P<why>.+)$")

VEHICLE = default_model_path().read_text()
UNCERTAINTY = default_uncertainty_path().read_text()
PATH = "start = [0.0, 0.0]\nheading_deg = 0.0\n[[segment]]\ntype = 'line'\nlength = 100.0\n" \
       "[[segment]]\ntype = 'arc'\nradius = 200.0\nangle_deg = 90.0\n"


def _sub(text: str, old: str, new: str) -> str:
    assert old in text, old
    return text.replace(old, new, 1)


def _refusal(load, path) -> SchemaError:
    with pytest.raises(SchemaError) as ei:
        load(path)
    return ei.value


def _assert_format(e: SchemaError, path, table: str, key: str, *fragments: str) -> None:
    """One line, the file first, then the table and the key, parsed back by :data:`FORMAT`."""
    msg = str(e)
    assert "\n" not in msg, msg
    assert (e.file, e.table, e.key) == (str(path), table, key), (msg, e.file, e.table, e.key)
    m = FORMAT.match(msg)
    assert m, msg
    got = (m["file"], m["table"] or "", m["key"] or m["topkey"] or "", m["why"])
    assert got == (str(path), table, key, e.why), (msg, m.groupdict())
    expect = f"{path}: [{table}] {key}: " if table and key else f"{path}: [{table}]: " if table else f"{path}: {key}: "
    assert msg.startswith(expect), (msg, expect)
    for frag in fragments:
        assert frag in e.why, (frag, msg)


# (kind, loader, file text, table, key, fragment of why)
CASES = [
    # the vehicle file
    ("vehicle unknown", load_params, _sub(VEHICLE, "[fins]\n", "[fins]\nS_g = { value = 1.0, unit = \"m^2\" }\n"),
     "fins", "S_g", "unknown key"),
    ("vehicle missing", load_params, _sub(VEHICLE, "L_f = { value = 0.09,", "# L_f = { value = 0.09,"),
     "fins", "L_f", "missing key"),
    ("vehicle type", load_params, _sub(VEHICLE, "sigma = { value = 0.03,", "sigma = { value = \"0.03\","),
     "cavity", "sigma", "must be a number, got '0.03'"),
    ("vehicle nan", load_params, _sub(VEHICLE, "sigma = { value = 0.03,", "sigma = { value = nan,"),
     "cavity", "sigma", "must be finite, got nan"),
    ("vehicle impossible", load_params, _sub(VEHICLE, "sigma = { value = 0.03,", "sigma = { value = 1.5,"),
     "cavity", "sigma", "must lie in (0, 1), got 1.5"),
    ("vehicle unit", load_params, _sub(VEHICLE, 'L_b     = { value = 1.8,     unit = "m"',
                                       'L_b     = { value = 1.8,     unit = "mm"'),
     "vehicle", "L_b", "unit 'mm' is not the expected 'm'"),
    ("vehicle range", load_params, _sub(VEHICLE, "V = { value = 75.0,", "V = { value = 5e8,"),
     "flight", "V", "must lie in the physical range [1, 1500], got 5e+08 (in m/s)"),
    # the scenario file (a missing key takes its default: test_missing_scenario_and_gains_keys_take_defaults)
    ("scenario unknown", load_scenario, "[simulation]\nstep = 0.001\n", "simulation", "step", "unknown key"),
    ("scenario type", load_scenario, "[simulation]\ndt = 'fast'\n", "simulation", "dt", "must be a number"),
    ("scenario integer", load_scenario, "[simulation]\nsubsteps = 2.0\n", "simulation", "substeps",
     "must be an integer, got 2.0"),
    ("scenario nan", load_scenario, "[guidance]\nlookahead_m = nan\n", "guidance", "lookahead_m", "must be finite"),
    ("scenario impossible", load_scenario, "[simulation]\ndt = -0.001\n", "simulation", "dt",
     "must be > 0, got -0.001 (in s)"),
    ("scenario bool", load_scenario, "[roll]\nfeedback = 1\n", "roll", "feedback", "must be true or false, got 1"),
    # the gains tables of a scenario file
    ("gains unknown", load_scenario, "[smc]\nC_pzi = 10.0\n", "smc", "C_pzi", "unknown key; [smc] takes C_psi"),
    ("gains type", load_scenario, "[pid]\nK_p = true\n", "pid", "K_p", "must be a number, got True"),
    ("gains nan", load_scenario, "[rbf]\nwidth = nan\n", "rbf", "width", "must be finite"),
    ("gains impossible", load_scenario, "[rbf_robust]\nleak = -2.0\n", "rbf_robust", "leak",
     "must be > 0, got -2 (in 1/s)"),
    ("gains array", load_scenario, "[rbf]\ncenters = [0.0, 'a']\n", "rbf", "centers", "must be a number, got 'a'"),
    ("gains choice", load_scenario, "[smc]\nswitching = 'tanh'\n", "smc", "switching",
     "must be one of ['sat', 'sgn'], got 'tanh'"),
    # the path file
    ("path unknown", load_path, "colour = 'red'\n" + PATH, "", "colour", "unknown key"),
    ("path segment unknown", load_path, PATH + "colour = 'red'\n", "segment 1", "colour", "unknown key"),
    ("path missing", load_path, PATH + "[[segment]]\ntype = 'arc'\nangle_deg = 10.0\n", "segment 2", "radius",
     "missing key"),
    ("path type", load_path, PATH + "[[segment]]\ntype = 'line'\nlength = '5'\n", "segment 2", "length",
     "must be a number"),
    ("path nan", load_path, PATH.replace("radius = 200.0", "radius = nan"), "segment 1", "radius",
     "must be finite, got nan"),
    ("path impossible", load_path, PATH.replace("length = 100.0", "length = -1.0"), "segment 0", "length",
     "must be > 0, got -1 (in m)"),
    ("path start", load_path, PATH.replace("start = [0.0, 0.0]", "start = [0.0, 0.0, 1.0]"), "", "start",
     "must be 2 numbers, got 3"),
    ("path no segments", load_path, "start = [0.0, 0.0]\n", "", "segment", "must be a non-empty array of tables"),
    # the uncertainty file
    ("uncertainty unknown", load_uncertainty, _sub(UNCERTAINTY, 'unit = "kg"', 'unit = "kg"\nspread = 1.0'),
     "parameters.m0", "spread", "unknown key"),
    ("uncertainty missing", load_uncertainty, _sub(UNCERTAINTY, "high = 24.3\n", ""), "parameters.m0", "high",
     "missing key"),
    ("uncertainty type", load_uncertainty, _sub(UNCERTAINTY, "low = 22.0", "low = '22'"), "parameters.m0", "low",
     "must be a number, got '22'"),
    ("uncertainty nan", load_uncertainty, _sub(UNCERTAINTY, "std = 0.001", "std = nan"), "parameters.sigma", "std",
     "must be finite, got nan"),
    ("uncertainty impossible", load_uncertainty, _sub(UNCERTAINTY, "std = 0.001", "std = -0.001"),
     "parameters.sigma", "std", "must be > 0, got -0.001"),
    ("uncertainty unit", load_uncertainty, _sub(UNCERTAINTY, 'unit = "kg"', 'unit = "g"'), "parameters.m0", "unit",
     "'g' is not the expected 'kg'"),
    ("uncertainty top", load_uncertainty, _sub(UNCERTAINTY, 'name = "yang2023"', 'name = "yang2023"\nfoo = 1'), "",
     "foo", "unknown key"),
    ("criteria nan", load_uncertainty, _sub(UNCERTAINTY, "[criteria.max_cross_track_m]\nvalue = 3.0",
                                            "[criteria.max_cross_track_m]\nvalue = nan"),
     "criteria.max_cross_track_m", "value", "must be finite"),
    ("criteria impossible", load_uncertainty, _sub(UNCERTAINTY, "[criteria.max_cross_track_m]\nvalue = 3.0",
                                                   "[criteria.max_cross_track_m]\nvalue = -3.0"),
     "criteria.max_cross_track_m", "value", "must be > 0, got -3 (in m)"),
]


@pytest.mark.parametrize("kind, load, text, table, key, why", CASES, ids=[c[0] for c in CASES])
def test_each_kind_refuses_in_one_line_naming_file_table_and_key(tmp_path, kind, load, text, table, key, why):
    f = tmp_path / "f.toml"
    f.write_text(text)
    _assert_format(_refusal(load, f), f, table, key, why)


def test_the_five_kinds_share_the_format(tmp_path):
    """One refusal of each kind (vehicle, scenario, gains, path, uncertainty) parses with the one
    pattern into the same four parts, and no loader adds its own prefix or suffix."""
    kinds = {c[0].split()[0] for c in CASES} - {"criteria"}
    assert kinds == {"vehicle", "scenario", "gains", "path", "uncertainty"}
    seen = {}
    for kind, load, text, table, key, _ in CASES:
        if kind.split()[0] in seen or kind.startswith("criteria") or not table:
            continue
        f = tmp_path / f"{kind.split()[0]}.toml"
        f.write_text(text)
        e = _refusal(load, f)
        m = FORMAT.match(str(e))
        seen[kind.split()[0]] = (m["file"] == str(f), m["table"] == table, m["key"] == key,
                                 str(e) == f"{f}: [{table}] {key}: {e.why}")
    assert set(seen) == {"vehicle", "scenario", "gains", "path", "uncertainty"}
    assert all(all(v) for v in seen.values()), seen


def test_missing_scenario_and_gains_keys_take_defaults(tmp_path):
    """Every key of a scenario file is optional: an absent one takes the dataclass's default."""
    f = tmp_path / "s.toml"
    f.write_text("[smc]\nk_psi = 5.0\n[simulation]\nnoise_q_deg_s = 0.25\n")
    sc = load_scenario(f)
    assert sc.smc == SMCGains(k_psi=5.0) and sc.rbf == RBFGains() and sc.pid == PIDGains()
    assert sc.noise_q == pytest.approx(math.radians(0.25), rel=1e-15)  # deg/s in the file, rad/s loaded
    assert (sc.dt, sc.lookahead, sc.roll_kphi) == (Scenario().dt, Scenario().lookahead, Scenario().roll_kphi)


def test_unknown_tables_and_a_table_that_is_not_one(tmp_path):
    f = tmp_path / "s.toml"
    f.write_text("[wind]\nspeed = 3.0\n")
    _assert_format(_refusal(load_scenario, f), f, "wind", "", "unknown table; a scenario file has smc, rbf")
    f.write_text("simulation = 3\n")
    _assert_format(_refusal(load_scenario, f), f, "simulation", "", "must be a table, got 3")
    f.write_text(PATH + "[colour]\nx = 1\n")
    _assert_format(_refusal(load_path, f), f, "colour", "", "unknown table; a path file has description, start")
    f.write_text(PATH + "[description]\nx = 1\n")  # a top-level key given as a table: the wrong type
    _assert_format(_refusal(load_path, f), f, "", "description", "must be a string, got {'x': 1}")


def test_bad_toml_and_bad_bytes_are_one_line_naming_the_file(tmp_path):
    f = tmp_path / "s.toml"
    for raw, why in ((b"[smc\nC_psi = 1\n", "cannot read scenario file: not valid TOML"),
                     (b"\xff\xfe[smc]\n", "cannot read scenario file: not UTF-8")):
        f.write_bytes(raw)
        e = _refusal(load_scenario, f)
        assert str(e).startswith(f"{f}: {why}") and "\n" not in str(e), str(e)


# ------------------------------------------------------------------ the mechanism by hand
def test_values_by_hand_conversion_and_bounds():
    deg = Key("lim", "number", "a limit", unit="deg", si=math.pi / 180, gt=0.0, lt=90.0, range=(0.1, 89.9))
    assert check_value(deg, 45, "f", "t") == pytest.approx(math.pi / 4, rel=1e-15)
    assert check_value(deg, 89.9, "f", "t") == pytest.approx(math.radians(89.9), rel=1e-15)  # the range is closed
    with pytest.raises(SchemaError, match=r"^f: \[t\] lim: must lie in \(0, 90\), got 90 \(in deg\)$"):
        check_value(deg, 90.0, "f", "t")
    with pytest.raises(SchemaError, match=r"^f: \[t\] lim: must lie in the physical range \[0.1, 89.9\], got 0.05"):
        check_value(deg, 0.05, "f", "t")
    frac = Key("x", "number", "a station", gt=-1.0, lt=1.0)
    assert frac.bounds_text() == "(-1, 1)" and Key("e", "number", "", gt=0.0, le=2.0).bounds_text() == "(0, 2]"
    assert Key("m", "number", "", le=0.0).bounds_text() == "<= 0" and Key("n", "number", "").bounds_text() == ""
    assert check_value(Key("m", "number", "", le=0.0), 0, "f", "t") == 0.0 and \
        type(check_value(Key("m", "number", "", le=0.0), 0, "f", "t")) is float


@pytest.mark.parametrize("v, why", [
    (True, "must be a number, got True"),          # a bool is not 1
    ("1", "must be a number, got '1'"),
    ([1.0], "must be a number, got [1.0]"),
    (math.inf, "must be finite, got inf"),
    (-math.nan, "must be finite, got nan"),
    (10**400, "must be a number that fits a double, got an integer too large for one"),
    (2 * MAX_MAGNITUDE, "is physically impossible (|value| > 1e+12), got 2e+12"),
])
def test_what_a_number_is_not(v, why):
    with pytest.raises(SchemaError) as ei:
        check_value(Key("k", "number", "a number"), v, "f.toml", "t")
    assert ei.value.why == why and str(ei.value) == f"f.toml: [t] k: {why}"


def test_integers_bools_strings_choices_and_arrays():
    n = Key("n", "integer", "a count", ge=1)
    assert check_value(n, 3, "f", "") == 3
    for bad, why in ((2.0, "must be an integer, got 2.0"), (True, "must be an integer, got True"),
                     (0, "must be >= 1, got 0")):
        with pytest.raises(SchemaError) as ei:
            check_value(n, bad, "f", "")
        assert str(ei.value) == f"f: n: {why}"  # a top-level key: no table
    with pytest.raises(SchemaError, match="must be a string, got 3"):
        check_value(Key("s", "string", ""), 3, "f", "")
    with pytest.raises(SchemaError, match=r"must not be empty \(why\)"):
        check_value(Key("s", "string", "why", nonempty=True), "  ", "f", "")
    assert check_value(Key("a", "numbers", "", length=2), [1, 2.5], "f", "") == (1.0, 2.5)
    with pytest.raises(SchemaError, match="must be a non-empty array of numbers, got \\[\\]"):
        check_value(Key("a", "numbers", ""), [], "f", "")
    with pytest.raises(ValueError, match="type must be one of"):
        Key("k", "float", "")
    with pytest.raises(ValueError, match="a choice needs its choices"):
        Key("k", "choice", "")


def test_check_defaults_required_and_sub_tables():
    s = Schema("test file", (Table("", (Key("name", "string", "its name"),)),
                             Table("a", (Key("x", "number", "", default=1.5), Key("y", "number", "", unit="deg",
                                                                                  si=math.pi / 180, default=0.0))),
                             Table("b.c", (Key("z", "bool", "", default=False),))))
    assert check(s, {"name": "n", "b": {"c": {"z": True}}}, "f") == \
        {"": {"name": "n"}, "a": {"x": 1.5, "y": 0.0}, "b.c": {"z": True}}
    assert check(s, {"name": "n", "a": {"y": 180}}, "f")["a"]["y"] == pytest.approx(math.pi, rel=1e-15)
    with pytest.raises(SchemaError, match=r"^f: name: missing key \(its name\)$"):
        check(s, {}, "f")
    with pytest.raises(SchemaError, match=r"^f: \[b.d\]: unknown table; \[b\] has c$"):
        check(s, {"name": "n", "b": {"d": {}}}, "f")
    with pytest.raises(SchemaError, match=r"^f: the top level must be a table$"):
        check(s, [1], "f")


def test_names_and_files_stay_on_one_line():
    assert name_label("sigma") == "sigma" and name_label("parameters.m0") == "parameters.m0"
    assert name_label("segment 3") == "segment 3"
    assert name_label("a b") == '"a b"' and name_label("x]\ny") == '"x]\\ny"'
    assert file_label("models/x.toml") == "models/x.toml" and file_label("a\nb.toml") == "'a\\nb.toml'"
    e = SchemaError("f", "we]ird", "k\n", "why")
    assert str(e) == 'f: ["we]ird"] "k\\n": why' and "\n" not in str(e)


def test_a_gains_table_declares_every_field_once():
    with pytest.raises(ValueError, match="are not the fields of PIDGains"):
        gains_table("pid", PIDGains, {"K_p": ("1/s", "proportional gain")})
    t = gains_table("pid", PIDGains, {"K_p": ("1/s", "p"), "K_i": ("1/s^2", "i"), "K_d": ("1", "d")})
    assert [(k.name, k.default, k.unit, k.gt) for k in t.keys] == [
        ("K_p", 10.0, "1/s", 0.0), ("K_i", 20.0, "1/s^2", 0.0), ("K_d", 0.05, "1", 0.0)]


def test_the_parameter_files_reference_is_made_from_the_declarations():
    """docs/parameter_files.md is what scripts/parameter_files_doc.py makes of the declarations
    (regenerate it with that script after changing a table or a key)."""
    import importlib.util
    from pathlib import Path

    script = Path(__file__).resolve().parent.parent / "scripts" / "parameter_files_doc.py"
    spec = importlib.util.spec_from_file_location("parameter_files_doc", script)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    assert mod.OUT.read_text() == mod.render()
    assert "| `sigma` | number | 1 | (0, 1) | [0.0001, 0.5] | required |" in mod.render()
    assert "| `noise_q_deg_s` | number | deg/s | >= 0 |  | 0 |" in mod.render()
