"""Tests of the parameter loader ``supercav_casadi.params``.

Malformed files are built by editing the parsed default file
(``models/yang2023.toml``) and writing it back with the small TOML writer
below (every entry an inline table ``{ value = ..., unit = "...", source = "..." }``).
"""

from __future__ import annotations

import copy
import dataclasses
import datetime as dt
import json
import math
import re
import tomllib

import numpy as np
import pytest

from supercav_casadi.params import VehicleParams, default_model_path, load_params

# ---------------------------------------------------------------------------
# A small TOML writer (inline tables), enough for the model files and for the
# garbage the fuzz test puts in them.
# ---------------------------------------------------------------------------

_BARE_KEY = re.compile(r"^[A-Za-z0-9_-]+$")


def _toml_str(s: str) -> str:
    out = ['"']
    for ch in s:
        o = ord(ch)
        if ch == '"':
            out.append('\\"')
        elif ch == "\\":
            out.append("\\\\")
        elif o < 0x20 or o == 0x7F:
            out.append(f"\\u{o:04X}")
        else:
            out.append(ch)
    out.append('"')
    return "".join(out)


def _toml_key(k: str) -> str:
    return k if _BARE_KEY.match(k) else _toml_str(k)


def toml_value(v) -> str:
    """One TOML value (inline form)."""
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        if math.isnan(v):
            return "nan"
        if math.isinf(v):
            return "inf" if v > 0 else "-inf"
        return repr(v)
    if isinstance(v, str):
        return _toml_str(v)
    if isinstance(v, (dt.datetime, dt.date, dt.time)):
        return v.isoformat()
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(toml_value(x) for x in v) + "]"
    if isinstance(v, dict):
        if not v:
            return "{}"
        return "{ " + ", ".join(f"{_toml_key(k)} = {toml_value(x)}" for k, x in v.items()) + " }"
    raise TypeError(f"cannot write {type(v).__name__} as TOML")


def dumps_toml(data: dict) -> str:
    """Top-level scalars first, then one ``[section]`` per table."""
    lines = []
    for k, v in data.items():
        if not isinstance(v, dict):
            lines.append(f"{_toml_key(k)} = {toml_value(v)}")
    for k, v in data.items():
        if isinstance(v, dict):
            lines.append("")
            lines.append(f"[{_toml_key(k)}]")
            for kk, vv in v.items():
                lines.append(f"{_toml_key(kk)} = {toml_value(vv)}")
    return "\n".join(lines) + "\n"


def write_model(path, data: dict):
    path.write_text(dumps_toml(data), encoding="utf-8")
    return path


# ---------------------------------------------------------------------------
# Fixtures and helpers
# ---------------------------------------------------------------------------

DEFAULT_TEXT = default_model_path().read_text(encoding="utf-8")
DEFAULT_DATA = tomllib.loads(DEFAULT_TEXT)
ALL_KEYS = [f"{sec}.{key}" for sec, entries in DEFAULT_DATA.items() for key in entries]
ALL_PAIRS = [(sec, key) for sec, entries in DEFAULT_DATA.items() for key in entries]
ANGLE_KEYS = ["limits.delta_psi_max", "limits.delta_theta_max", "limits.delta_r_max", "limits.delta_e_max"]


@pytest.fixture
def data():
    """A fresh deep copy of the parsed default file."""
    return copy.deepcopy(DEFAULT_DATA)


def _split(dotted: str):
    sec, key = dotted.split(".", 1)
    return sec, key


def set_value(d: dict, dotted: str, value):
    sec, key = _split(dotted)
    d[sec][key]["value"] = value


def label(name: str) -> str:
    """A table or key as a message shows it: bare if TOML writes it bare, else a TOML basic string."""
    return name if re.fullmatch(r"[A-Za-z0-9_.-]+", name) else json.dumps(name)


def where(dotted: str) -> str:
    """``"vehicle.L_b"`` as the one message format names it, ``"[vehicle] L_b:"`` (``"[sec]"`` alone)."""
    sec, _, key = dotted.partition(".")
    return f"[{label(sec)}] {label(key)}:" if key else f"[{label(sec)}]"


def assert_refused(path, key: str | None, *fragments: str) -> str:
    """load_params(path) raises ValueError, on one line, naming the file first and then ``key``
    (``"table.key"``, named ``[table] key:``)."""
    with pytest.raises(ValueError) as ei:
        load_params(path)
    msg = str(ei.value)
    assert "\n" not in msg, msg
    assert str(path) in msg, f"file path not in message: {msg!r}"
    if key is not None:  # a refused entry: the one format, file first
        assert msg.startswith(f"{path}: "), f"file path not first in message: {msg!r}"
    rest = msg.replace(str(path), "")  # the tmp dir name must not satisfy the key check
    if key is not None:
        named = where(key) if "." in key else f"[{key}]"
        if key == "version":  # a top-level key: no table
            named = "version:"
        assert named in rest, f"key {named!r} not named in message: {msg!r}"
    for frag in fragments:
        assert frag in rest, f"{frag!r} not in message: {msg!r}"
    return msg


# ---------------------------------------------------------------------------
# The writer itself (the refusal tests rely on it)
# ---------------------------------------------------------------------------


def test_writer_round_trips_the_default_file(tmp_path):
    text = dumps_toml(DEFAULT_DATA)
    assert tomllib.loads(text) == DEFAULT_DATA
    p = write_model(tmp_path / "copy.toml", DEFAULT_DATA)
    assert load_params(p) == dataclasses.replace(load_params(), source=str(p))


def test_writer_escapes_awkward_strings_and_keys():
    d = {"a b": {"k.\"q\"": {"value": 'x"\\\n\t\x00\x7fé', "unit": "", "when": dt.date(2023, 8, 19)}}}
    assert tomllib.loads(dumps_toml(d)) == d


# ---------------------------------------------------------------------------
# The default file
# ---------------------------------------------------------------------------


def test_default_file_loads_with_table1_values():
    p = load_params()
    assert isinstance(p, VehicleParams)
    assert p.source == str(default_model_path())
    # Table 1 and Section 2.4 of the paper
    assert p.m0 == 23.1545
    assert p.mdot == -0.1
    assert p.L_b == 1.8
    assert p.R_b == 0.0508
    assert p.rho_b == 2040.0
    assert p.R_n == 0.0191
    assert p.S_n == 0.0011
    assert p.S_f == 0.0011
    assert p.L_f == 0.09
    assert p.c == 0.0122
    assert p.s == 1.0
    assert p.rho == 1020.0
    assert p.C_x0 == 0.83
    assert p.sigma == 0.03
    assert p.eta == 0.85
    assert p.nu_k == 1e-6
    assert p.mass_rate_terms == "paper"
    assert p.axis_shift == "independence"
    for f in dataclasses.fields(p):
        v = getattr(p, f.name)
        if f.name not in ("mass_rate_terms", "axis_shift", "source"):
            assert type(v) is float, f"{f.name} is {type(v).__name__}, not float"


def test_explicit_path_and_default_agree():
    assert load_params(default_model_path()) == load_params()
    assert load_params(str(default_model_path())) == load_params()


def test_angles_are_converted_to_radians():
    p = load_params()
    assert p.delta_r_max == pytest.approx(math.radians(25.0), rel=1e-15)
    assert p.delta_e_max == pytest.approx(math.radians(25.0), rel=1e-15)
    assert p.delta_psi_max == pytest.approx(math.radians(15.0), rel=1e-15)
    assert p.delta_theta_max == pytest.approx(math.radians(15.0), rel=1e-15)
    r, e, c = math.radians(25.0), math.radians(25.0), math.radians(15.0)
    assert p.deflection_limits == pytest.approx((c, c, r, r, e, e), rel=1e-15)


def test_derived_stations_and_delay_by_hand():
    p = load_params()
    L_b, V = 1.8, 75.0
    assert p.x_c == pytest.approx(17.0 / 28.0 * L_b, rel=1e-12)  # eq. (22): x_c = 17/28 L_b
    assert p.x_f == pytest.approx(-L_b / 7.0, rel=1e-12)  # eq. (19): x_f = -L_b/7
    assert p.x_p == pytest.approx(-11.0 / 28.0 * L_b, rel=1e-12)  # eq. (14): r_p = -11/28 L_b
    assert p.tau == pytest.approx(L_b / V, rel=1e-12)  # Section 2.5.1: tau = L_b/V
    # fins 1.35 m behind the nose (cavitator), Section 2.1
    assert p.x_c - p.x_f == pytest.approx(1.35, rel=1e-12)
    # the transom is L_b behind the cavitator
    assert p.x_c - p.x_p == pytest.approx(L_b, rel=1e-12)


def test_angle_just_below_90_deg_and_textbook_option_accepted(tmp_path, data):
    set_value(data, "limits.delta_r_max", 89.9)
    set_value(data, "options.mass_rate_terms", "textbook")
    p = load_params(write_model(tmp_path / "m.toml", data))
    assert p.delta_r_max == pytest.approx(math.radians(89.9), rel=1e-15)
    assert p.mass_rate_terms == "textbook"


def test_integer_values_accepted_as_floats(tmp_path, data):
    set_value(data, "environment.rho", 1020)
    set_value(data, "limits.delta_e_max", 20)
    p = load_params(write_model(tmp_path / "m.toml", data))
    assert type(p.rho) is float and p.rho == 1020.0
    assert p.delta_e_max == pytest.approx(math.radians(20.0), rel=1e-15)


def test_source_field_is_optional(tmp_path, data):
    del data["vehicle"]["L_b"]["source"]
    assert load_params(write_model(tmp_path / "m.toml", data)).L_b == 1.8


def test_mass_within_half_percent_is_accepted(tmp_path, data):
    m_geom = 7.0 / 9.0 * 2040.0 * math.pi * 0.0508**2 * 1.8
    set_value(data, "vehicle.m0", m_geom * 1.004)
    assert load_params(write_model(tmp_path / "ok.toml", data)).m0 == pytest.approx(m_geom * 1.004)
    set_value(data, "vehicle.m0", m_geom * 1.006)
    assert_refused(write_model(tmp_path / "bad.toml", data), "vehicle.m0")


# ---------------------------------------------------------------------------
# Specific refusals
# ---------------------------------------------------------------------------


@pytest.mark.parametrize("section", ["vehicle", "cavity", "limits", "options"])
def test_unknown_key(tmp_path, data, section):
    data[section]["bogus_key"] = {"value": 1.0, "unit": "1", "source": "x"}
    assert_refused(write_model(tmp_path / "m.toml", data), f"{section}.bogus_key", "unknown")


def test_unknown_key_is_case_sensitive(tmp_path, data):
    data["vehicle"]["l_b"] = data["vehicle"].pop("L_b")
    assert_refused(write_model(tmp_path / "m.toml", data), "vehicle.l_b")


def test_unknown_section(tmp_path, data):
    data["propulsion"] = {"thrust": {"value": 1.0, "unit": "N", "source": "x"}}
    assert_refused(write_model(tmp_path / "m.toml", data), "propulsion", "unknown")


def test_unknown_top_level_scalar(tmp_path, data):
    data["version"] = 2
    assert_refused(write_model(tmp_path / "m.toml", data), "version")


def test_section_that_is_not_a_table(tmp_path):
    text = DEFAULT_TEXT.replace("[flight]", "[[flight]]")
    p = tmp_path / "m.toml"
    p.write_text(text, encoding="utf-8")
    assert_refused(p, "flight")


@pytest.mark.parametrize("dotted", ALL_KEYS)
def test_missing_key(tmp_path, data, dotted):
    sec, key = _split(dotted)
    del data[sec][key]
    assert_refused(write_model(tmp_path / "m.toml", data), dotted, "missing")


def test_every_spec_key_is_in_the_default_file():
    # guards the parametrization above: the default file has all 27 entries (cavity.axis_shift the 27th)
    assert len(ALL_KEYS) == 27
    assert len({f.name for f in dataclasses.fields(VehicleParams)} - {"source"}) == 27


@pytest.mark.parametrize("section", list(DEFAULT_DATA))
def test_missing_section(tmp_path, data, section):
    first = next(iter(data[section]))
    del data[section]
    assert_refused(write_model(tmp_path / "m.toml", data), f"{section}.{first}", "missing")


@pytest.mark.parametrize(
    "dotted, unit",
    [
        ("vehicle.L_b", "mm"),
        ("vehicle.L_b", "M"),
        ("vehicle.L_b", " m"),
        ("environment.rho", "g/cm^3"),
        ("vehicle.m0", "g"),
        ("flight.V", "km/h"),
        ("limits.delta_r_max", "rad"),
        ("cavity.sigma", "%"),
        ("cavity.sigma", ""),
        ("options.mass_rate_terms", "1"),
    ],
)
def test_wrong_unit(tmp_path, data, dotted, unit):
    sec, key = _split(dotted)
    data[sec][key]["unit"] = unit
    assert_refused(write_model(tmp_path / "m.toml", data), dotted, "unit")


def test_unit_not_a_string(tmp_path, data):
    data["vehicle"]["R_b"]["unit"] = 1
    assert_refused(write_model(tmp_path / "m.toml", data), "vehicle.R_b", "unit")


@pytest.mark.parametrize("field", ["value", "unit"])
def test_entry_missing_a_field(tmp_path, data, field):
    del data["fins"]["L_f"][field]
    assert_refused(write_model(tmp_path / "m.toml", data), "fins.L_f", field)


def test_source_not_a_string(tmp_path, data):
    data["fins"]["c"]["source"] = 3
    assert_refused(write_model(tmp_path / "m.toml", data), "fins.c", "source")


@pytest.mark.parametrize(
    "dotted, value",
    [
        ("vehicle.L_b", 0.0),
        ("vehicle.L_b", -1.8),
        ("vehicle.R_b", -1.0),
        ("vehicle.R_b", 0),
        ("vehicle.m0", 0.0),
        ("vehicle.rho_b", -2040.0),
        ("environment.rho", 0.0),
        ("environment.nu_k", -1e-6),
        ("environment.g", 0.0),
        ("cavitator.S_n", 0.0),
        ("cavitator.R_n", -0.0191),
        ("fins.S_f", -0.0011),
        ("flight.V", 0.0),
    ],
)
def test_non_positive(tmp_path, data, dotted, value):
    set_value(data, dotted, value)
    assert_refused(write_model(tmp_path / "m.toml", data), dotted, "> 0")


def test_positive_mass_rate_refused(tmp_path, data):
    set_value(data, "vehicle.mdot", 0.1)
    assert_refused(write_model(tmp_path / "m.toml", data), "vehicle.mdot")


@pytest.mark.parametrize("sigma", [0.0, 1.0, 1.5, -0.03])
def test_sigma_outside_unit_interval(tmp_path, data, sigma):
    set_value(data, "cavity.sigma", sigma)
    assert_refused(write_model(tmp_path / "m.toml", data), "cavity.sigma", "(0, 1)")


@pytest.mark.parametrize("eta", [0.0, -0.85, 2.01])
def test_eta_outside_range(tmp_path, data, eta):
    set_value(data, "cavity.eta", eta)
    assert_refused(write_model(tmp_path / "m.toml", data), "cavity.eta")


@pytest.mark.parametrize(
    "dotted, value",
    [
        ("vehicle.L_b", "1.8"),
        ("cavity.sigma", "0.03"),
        ("environment.rho", [1020.0]),
        ("flight.V", {"v": 75.0}),
        ("vehicle.m0", dt.date(2023, 8, 19)),
        ("options.mass_rate_terms", 1.0),
    ],
)
def test_non_numeric_value(tmp_path, data, dotted, value):
    set_value(data, dotted, value)
    assert_refused(write_model(tmp_path / "m.toml", data), dotted)


@pytest.mark.parametrize(
    "dotted, value",
    # fins.s = true would equal 1.0 if bool slipped through as int
    [("fins.s", True), ("cavity.sigma", False), ("vehicle.L_b", True), ("limits.delta_e_max", True)],
)
def test_bool_value(tmp_path, data, dotted, value):
    set_value(data, dotted, value)
    assert_refused(write_model(tmp_path / "m.toml", data), dotted, "number")


@pytest.mark.parametrize(
    "dotted, value",
    [
        ("cavity.sigma", math.nan),
        ("vehicle.L_b", math.inf),
        ("vehicle.mdot", -math.inf),  # would pass "<= 0"
        ("vehicle.x_c_frac", math.nan),
        ("flight.V", math.inf),
        ("limits.delta_psi_max", math.nan),
        ("environment.g", -math.nan),
    ],
)
def test_nan_and_inf(tmp_path, data, dotted, value):
    set_value(data, dotted, value)
    path = write_model(tmp_path / "m.toml", data)
    assert re.search(r"= (-|\+)?(nan|inf)", path.read_text())  # really TOML's nan/inf
    assert_refused(path, dotted, "finite")


@pytest.mark.parametrize("dotted", ["vehicle.L_b", "cavity.sigma", "options.mass_rate_terms"])
def test_bare_value_instead_of_inline_table(tmp_path, data, dotted):
    sec, key = _split(dotted)
    data[sec][key] = data[sec][key]["value"]
    assert_refused(write_model(tmp_path / "m.toml", data), dotted, "inline table")


def test_entry_with_extra_field(tmp_path, data):
    data["vehicle"]["L_b"]["tolerance"] = 0.01
    assert_refused(write_model(tmp_path / "m.toml", data), "vehicle.L_b", "tolerance")


@pytest.mark.parametrize(
    "dotted, value",
    [("vehicle.m0", 25.0), ("vehicle.m0", 20.0), ("vehicle.rho_b", 2100.0), ("vehicle.L_b", 1.9)],
)
def test_mass_inconsistent_with_geometry(tmp_path, data, dotted, value):
    set_value(data, dotted, value)
    assert_refused(write_model(tmp_path / "m.toml", data), "vehicle.m0", "7/9")


@pytest.mark.parametrize("dotted", ANGLE_KEYS)
@pytest.mark.parametrize("deg", [0.0, -5.0, 90.0, 120.0])
def test_limit_outside_0_90_deg(tmp_path, data, dotted, deg):
    set_value(data, dotted, deg)
    assert_refused(write_model(tmp_path / "m.toml", data), dotted, "(0, 90)")


@pytest.mark.parametrize("value", ["foo", "Paper", "", "paper "])
def test_mass_rate_terms_choice(tmp_path, data, value):
    set_value(data, "options.mass_rate_terms", value)
    assert_refused(write_model(tmp_path / "m.toml", data), "options.mass_rate_terms")


@pytest.mark.parametrize("value", ["printed", "Literal", "", "literal ", 1.0])
def test_axis_shift_choice(tmp_path, data, value):
    set_value(data, "cavity.axis_shift", value)
    assert_refused(write_model(tmp_path / "m.toml", data), "cavity.axis_shift")


def test_axis_shift_literal_accepted(tmp_path, data):
    set_value(data, "cavity.axis_shift", "literal")
    assert load_params(write_model(tmp_path / "m.toml", data)).axis_shift == "literal"


@pytest.mark.parametrize(
    "dotted, value",
    [
        ("cavitator.R_n", 0.06),  # cavitator wider than the body
        ("vehicle.x_c_frac", -0.1),  # cavitator behind the CG
        ("vehicle.x_f_frac", 0.1),  # fins ahead of the CG
        ("vehicle.x_p_frac", -0.5),  # x_c - x_p != 1
        ("vehicle.mdot", -5.0),  # burns the mass in < 10 s
        ("vehicle.x_c_frac", 1.0),  # not a station on the body
    ],
)
def test_cross_field_refusals(tmp_path, data, dotted, value):
    set_value(data, dotted, value)
    assert_refused(write_model(tmp_path / "m.toml", data), dotted)


@pytest.mark.parametrize(
    "text",
    [
        "[vehicle\nm0 = 1\n",
        DEFAULT_TEXT.replace("value = 1.8,", "value = 1.8"),
        DEFAULT_TEXT + "\n[vehicle]\n",  # duplicate table
        DEFAULT_TEXT.replace("[flight]", "[flight]\nV = { value = 75.0, unit = \"m/s\" }"),  # duplicate key
        DEFAULT_TEXT[: len(DEFAULT_TEXT) // 2],
        "\x00",
    ],
    ids=["header", "missing-comma", "dup-table", "dup-key", "truncated", "nul"],
)
def test_invalid_toml(tmp_path, text):
    p = tmp_path / "m.toml"
    p.write_text(text, encoding="utf-8")
    assert_refused(p, None, "TOML")


def test_empty_file(tmp_path):
    p = tmp_path / "empty.toml"
    p.write_text("", encoding="utf-8")
    assert_refused(p, "vehicle.m0", "missing")


def test_missing_file(tmp_path):
    assert_refused(tmp_path / "does_not_exist.toml", None)


def test_directory_instead_of_file(tmp_path):
    d = tmp_path / "adir.toml"
    d.mkdir()
    assert_refused(d, None)


@pytest.mark.parametrize(
    "raw",
    [
        DEFAULT_TEXT.replace("Table 1", "Tabl\u00e9 1").encode("latin-1"),
        DEFAULT_TEXT.encode("utf-16"),
        b"\xff\xfe\xfa" + DEFAULT_TEXT.encode("utf-8"),
    ],
    ids=["latin-1", "utf-16", "bad-bytes"],
)
def test_non_utf8_file(tmp_path, raw):
    p = tmp_path / "m.toml"
    p.write_bytes(raw)
    assert_refused(p, None)


# ---------------------------------------------------------------------------
# Inputs that once let a non-ValueError exception escape load_params.
# ---------------------------------------------------------------------------


def test_integer_beyond_float_range_is_refused(tmp_path):
    p = tmp_path / "m.toml"
    p.write_text(DEFAULT_TEXT.replace("value = 1.8,", "value = 1" + "0" * 400 + ","), encoding="utf-8")
    assert_refused(p, "vehicle.L_b")


def test_huge_finite_radius_is_refused(tmp_path, data):
    set_value(data, "vehicle.R_b", 1e200)
    assert_refused(write_model(tmp_path / "m.toml", data), "vehicle.R_b")


def test_deeply_nested_array_is_refused(tmp_path):
    p = tmp_path / "m.toml"
    p.write_text(DEFAULT_TEXT.replace("value = 1.8,", "value = " + "[" * 5000 + ","), encoding="utf-8")
    assert_refused(p, None)


# ---------------------------------------------------------------------------
# The dataclass
# ---------------------------------------------------------------------------


def test_params_are_frozen():
    p = load_params()
    with pytest.raises(dataclasses.FrozenInstanceError):
        p.sigma = 0.05
    with pytest.raises(dataclasses.FrozenInstanceError):
        p.L_b = 2.0
    assert p.sigma == 0.03 and p.L_b == 1.8


def test_replace_returns_a_changed_copy():
    p = load_params()
    q = p.replace(sigma=0.05, mass_rate_terms="textbook")
    assert q.sigma == 0.05 and q.mass_rate_terms == "textbook"
    assert p.sigma == 0.03 and p.mass_rate_terms == "paper"
    assert q.source == p.source and q.L_b == p.L_b


def test_replace_refuses_unknown_field():
    with pytest.raises(ValueError, match="x_q"):
        load_params().replace(x_q=1.0)


@pytest.mark.parametrize(
    "changes, key",
    [
        (dict(m0=30.0), "vehicle.m0"),
        (dict(R_n=0.06), "cavitator.R_n"),
        (dict(mass_rate_terms="foo"), "options.mass_rate_terms"),
        (dict(x_p_frac=-0.5), "vehicle.x_p_frac"),
    ],
)
def test_replace_revalidates_cross_field_checks(changes, key):
    with pytest.raises(ValueError, match=re.escape(where(key))):
        load_params().replace(**changes)


@pytest.mark.parametrize(
    "changes",
    [
        dict(sigma=2.0),
        dict(sigma=0.0),
        dict(V=0.0),
        dict(eta=5.0),
        dict(delta_r_max=math.radians(120.0)),
        dict(L_b=math.nan),
        dict(m0="heavy"),  # raises TypeError today
    ],
    ids=["sigma=2", "sigma=0", "V=0", "eta=5", "delta_r_max=120deg", "L_b=nan", "m0=str"],
)
def test_replace_revalidates_entries(changes):
    with pytest.raises(ValueError):
        load_params().replace(**changes)


# ---------------------------------------------------------------------------
# Fuzz: random mutations of the default file. load_params must either
# succeed (with a params object satisfying the documented constraints) or
# raise ValueError naming the file; key-targeted mutations must name a key.
# Deterministic (seeded numpy generator), no wall-clock dependence.
#
# The value pools include integers beyond the float range and huge finite
# floats (they once escaped as OverflowError).
# ---------------------------------------------------------------------------

_UNIT_POOL = ["m", "mm", "cm", "kg", "g", "kg/s", "kg/m^3", "g/cm^3", "m^2", "m^2/s", "m/s", "m/s^2",
              "deg", "rad", "1", "", " ", "M", "m ", "%", "N", "\u00b0", "m\u00b2", "\x00"]
_HUGE_POOL = [1e30, -1e30, 1e150, -1e150, 1e300, -1e300, 10**400, -(10**400), 2**63 - 1, -(2**63), 1e-300, 5e-324, -0.0]
_RAW_ALPHABET = [chr(c) for c in range(0x20, 0x7F)] + ["\t", "\n", "\x00", "\u00e9", "\u2603", "\U0001F600"]


def _rand_str(rng, lo=0, hi=12) -> str:
    n = int(rng.integers(lo, hi + 1))
    return "".join(_RAW_ALPHABET[i] for i in rng.integers(0, len(_RAW_ALPHABET), n))


def _rand_key(rng, taken) -> str:
    while True:
        k = _rand_str(rng, 1, 10)
        if k not in taken:
            return k


def _rand_number(rng, original):
    pick = int(rng.integers(0, 8))
    if pick == 0:
        return float(rng.uniform(-10.0, 10.0))
    if pick == 1:
        return int(rng.integers(-1000, 1000))
    if pick == 2:
        return _HUGE_POOL[int(rng.integers(0, len(_HUGE_POOL)))]
    if pick == 3:
        return 0.0
    if pick == 4 and isinstance(original, (int, float)):
        return float(original) * float(rng.choice([-1.0, 0.5, 0.999, 1.001, 2.0, 10.0]))
    if pick == 5 and isinstance(original, (int, float)):
        return float(original)  # harmless
    if pick == 6:
        return float(-rng.exponential(1.0))
    return float(rng.lognormal(0.0, 3.0))


def _rand_garbage(rng):
    """A value of the wrong type for a numeric entry (or nan/inf)."""
    pick = int(rng.integers(0, 9))
    return [
        lambda: _rand_str(rng),
        lambda: bool(rng.integers(0, 2)),
        lambda: [float(x) for x in rng.normal(size=int(rng.integers(0, 3)))],
        lambda: {"value": 1.0},
        lambda: dt.date(2023, 8, 19),
        lambda: dt.datetime(2023, 8, 19, 12, 0, 0),
        lambda: math.nan,
        lambda: math.inf,
        lambda: -math.inf,
    ][pick]()


ANY_KEY = "<any>"  # a refusal must name some key of the file
BYTE_KINDS = (9, 10)


def _mutate(rng, d: dict, holder: dict, kinds=range(11)):
    """Apply one random mutation in place.

    Returns ``(description, expect)``; ``expect`` is None (no naming
    requirement: byte-level damage), ANY_KEY, or the set of keys of which the
    refusal must name one (then the file must be refused). Byte-level
    mutations leave the damaged file in ``holder['raw']``.
    """
    kinds = list(kinds)
    kind = kinds[int(rng.integers(0, len(kinds)))]
    sections = list(d)
    sec = sections[int(rng.integers(0, len(sections)))] if sections else None
    keys = list(d[sec]) if sec is not None else []
    if kind in (0, 2, 3, 4, 6, 7, 8) and not keys:
        kind = 5
    key = keys[int(rng.integers(0, len(keys)))] if keys else None
    dotted = f"{sec}.{key}"
    entry = d[sec][key] if key is not None else None
    if kind in (2, 3, 4, 7) and not isinstance(entry, dict):
        kind = 0

    if kind == 0:  # delete a key
        del d[sec][key]
        return f"delete {dotted}", {(sec, key)}
    if kind == 1:  # add a random key to a section
        new = _rand_key(rng, set(keys))
        d[sec][new] = {"value": float(rng.normal()), "unit": "1", "source": "fuzz"}
        return f"add {sec}.{new!r}", {(sec, new)}
    if kind == 2:  # change the unit string
        old = entry.get("unit")
        new = _UNIT_POOL[int(rng.integers(0, len(_UNIT_POOL)))] if rng.random() < 0.7 else _rand_str(rng)
        entry["unit"] = new
        return f"unit of {dotted}: {old!r} -> {new!r}", ({(sec, key)} if new != old else ANY_KEY)
    if kind == 3:  # replace the value by a random number (may be harmless)
        new = _rand_number(rng, entry.get("value"))
        entry["value"] = new
        return f"value of {dotted} -> {new!r}", ({(sec, key)} if sec == "options" else ANY_KEY)
    if kind == 4:  # replace the value by garbage of another type, nan or inf
        new = _rand_garbage(rng)
        entry["value"] = new
        if sec == "options" and new in ("paper", "textbook"):
            return f"value of {dotted} -> {new!r}", ANY_KEY
        return f"value of {dotted} -> {new!r}", {(sec, key)}
    if kind == 5:  # add a random section
        new = _rand_key(rng, set(sections))
        d[new] = {"k": {"value": 1.0, "unit": "1"}} if rng.random() < 0.5 else {}
        return f"add section {new!r}", {(new,)}
    if kind == 6:  # drop a section
        del d[sec]
        return f"drop section {sec}", {(sec, k) for k in keys}
    if kind == 7:  # an extra field in an entry, or drop value/unit
        if rng.random() < 0.5:
            field = _rand_key(rng, {"value", "unit", "source"})
            entry[field] = _rand_str(rng)
            return f"extra field {field!r} in {dotted}", {(sec, key)}
        field = ["value", "unit"][int(rng.integers(0, 2))]
        del entry[field]
        return f"drop field {field} of {dotted}", {(sec, key)}
    if kind == 8:  # bare value / non-table entry
        if isinstance(entry, dict) and "value" in entry and rng.random() < 0.5:
            d[sec][key] = entry["value"]
        else:
            d[sec][key] = _rand_garbage(rng)
        return f"bare value for {dotted}", {(sec, key)}
    raw = holder.get("raw")
    if raw is None:
        raw = dumps_toml(d).encode("utf-8")
    if kind == 9:  # corrupt bytes of the text
        raw = bytearray(raw)
        for _ in range(int(rng.integers(1, 6))):
            if not raw:
                break
            i = int(rng.integers(0, len(raw)))
            op = int(rng.integers(0, 3))
            if op == 0:
                raw[i] = int(rng.integers(0, 256))
            elif op == 1:
                del raw[i]
            else:
                raw.insert(i, int(rng.integers(0, 256)))
        holder["raw"] = bytes(raw)
        return "corrupt bytes", None
    cut = int(rng.integers(0, len(raw) + 1))  # kind 10: truncate
    holder["raw"] = raw[:cut]
    return f"truncate at {cut}/{len(raw)}", None


def _check_accepted(p: VehicleParams, where: str):
    for f in dataclasses.fields(p):
        v = getattr(p, f.name)
        if f.name == "source":
            assert v == where
        elif f.name == "mass_rate_terms":
            assert v in ("paper", "textbook")
        elif f.name == "axis_shift":
            assert v in ("independence", "literal")
        else:
            assert type(v) is float and math.isfinite(v), (f.name, v)
    for name in ("m0", "L_b", "R_b", "rho_b", "R_n", "S_n", "C_x0", "S_f", "L_f", "c", "s", "rho", "nu_k", "g", "V"):
        assert getattr(p, name) > 0.0, name
    assert p.mdot <= 0.0
    assert 0.0 < p.sigma < 1.0
    assert 0.0 < p.eta <= 2.0
    for lim in p.deflection_limits:
        assert 0.0 < lim < math.pi / 2
    assert p.R_n < p.R_b
    assert p.x_p_frac < p.x_f_frac < 0.0 < p.x_c_frac < 1.0
    m_geom = 7.0 / 9.0 * p.rho_b * math.pi * p.R_b**2 * p.L_b
    assert abs(p.m0 - m_geom) <= 5e-3 * m_geom


N_SINGLE = 320  # one mutation per file
N_MULTI = 120  # two or three mutations per file


def _names(rest: str, keys) -> bool:
    """One of ``keys`` ((table, key) or (table,)) named in the one format, ``[table] key:``."""
    return any((f"[{label(k[0])}] {label(k[1])}:" if len(k) == 2 else f"[{label(k[0])}]") in rest for k in keys)


def test_fuzz_mutated_files(tmp_path):
    rng = np.random.default_rng(20230819)
    failures = []
    outcomes = {"accepted": 0, "refused": 0}
    for i in range(N_SINGLE + N_MULTI):
        d = copy.deepcopy(DEFAULT_DATA)
        holder: dict = {}
        n_mut = 1 if i < N_SINGLE else int(rng.integers(2, 4))
        descs, expects = [], []
        for _ in range(n_mut):
            # once the text is damaged only byte-level mutations make sense
            kinds = BYTE_KINDS if "raw" in holder else range(11)
            desc, exp = _mutate(rng, d, holder, kinds)
            descs.append(desc)
            expects.append(exp)
        path = tmp_path / f"fuzz_{i:03d}.toml"
        if "raw" in holder:
            path.write_bytes(holder["raw"])
        else:
            write_model(path, d)
        label = f"#{i}: {'; '.join(descs)}"
        try:
            p = load_params(path)
        except ValueError as exc:
            outcomes["refused"] += 1
            msg = str(exc)
            if str(path) not in msg:
                failures.append(f"{label}: path not in message {msg!r}")
                continue
            rest = msg.replace(str(path), "")
            if "raw" in holder:
                continue  # byte-level damage: any ValueError naming the file will do
            if n_mut == 1:
                exp = expects[0]
                if exp == ANY_KEY:
                    if not _names(rest, ALL_PAIRS):
                        failures.append(f"{label}: no key of the file named in {msg!r}")
                elif not _names(rest, exp):
                    failures.append(f"{label}: expected one of {sorted(exp)} named in {msg!r}")
            elif not re.search(r"\[.+\]", rest):
                failures.append(f"{label}: no key named in {msg!r}")
        except Exception as exc:  # noqa: BLE001 - the point of the test
            failures.append(f"{label}: {type(exc).__name__}: {exc}")
        else:
            outcomes["accepted"] += 1
            if n_mut == 1 and isinstance(expects[0], set):
                failures.append(f"{label}: accepted, expected a refusal naming {sorted(expects[0])}")
            try:
                _check_accepted(p, str(path))
            except AssertionError as exc:
                failures.append(f"{label}: accepted params violate a constraint: {exc!r}")
    assert not failures, f"{len(failures)} bad outcomes:\n" + "\n".join(failures[:30])
    # the generator really exercised both outcomes
    assert outcomes["refused"] > 250, outcomes
    assert outcomes["accepted"] > 5, outcomes


def test_shipped_uncertainty_is_centred_on_the_vehicle_files_nominal_values():
    """Every vehicle parameter of models/uncertainty/yang2023.toml is centred (the triangular's mode, the
    normal's mean, the uniform's midpoint) on models/yang2023.toml's value, to 0.5 %; the C_x0 entry was
    centred on 0.82 while the model's (the paper's) nominal is 0.83. C_x0's range is +-5 % of it."""
    from supercav_casadi.studies.uncertainty import load_uncertainty

    p = load_params()
    unc = load_uncertainty()
    checked = []
    for d in unc.parameters:
        if not hasattr(p, d.name):
            continue  # scenario factors (disturbance amplitude, noise), not vehicle parameters
        centre = {"triangular": d.mode, "normal": d.mean, "uniform": 0.5 * (d.low + d.high)}[d.kind]
        assert d.to_si(centre) == pytest.approx(getattr(p, d.name), rel=5e-3), d.name
        checked.append(d.name)
    assert {"m0", "sigma", "C_x0", "delta_r_max"} <= set(checked)
    [c] = [d for d in unc.parameters if d.name == "C_x0"]
    assert (c.low, c.mode, c.high) == pytest.approx((0.95 * p.C_x0, p.C_x0, 1.05 * p.C_x0), rel=1e-12)
