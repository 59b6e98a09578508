"""Tests of the command line ``supercav params`` (``supercav_casadi.cli``).

Expected numbers are computed here by hand from the paper's formulas
(Yang, Lu & Xu 2023, Table 1, eqs. 2-6, 14, 15, 19, 22) and the default
file's one assumption the CLI output depends on, V = 75 m/s.
"""

from __future__ import annotations

import json
import math
import re
import subprocess
import sys

import pytest

from supercav_casadi.cli import main
from supercav_casadi.params import default_model_path

# --- Table 1 and Section 2.4 -------------------------------------------------
M0 = 23.1545
L_B = 1.8
R_B = 0.0508
RHO_B = 2040.0
R_N = 0.0191
L_F = 0.09
C_X0 = 0.83
SIGMA = 0.03
ETA = 0.85
V = 75.0  # assumption of models/yang2023.toml (the paper gives no speed)


def hand_cavity(sigma=SIGMA, R_n=R_N, C_x0=C_X0, eta=ETA):
    """L_c, R_c and the radius function of eqs. (3)-(6)."""
    L_c = 2.0 * R_n / sigma * math.sqrt(C_x0 * (1.0 + sigma) * math.log(1.0 / sigma))  # (4)
    k = (1.0 + 50.0 * sigma) / (1.0 + 56.2 * sigma)  # (6)
    C_x = C_x0 * (1.0 + sigma)
    R_c = R_n * math.sqrt(C_x / (k * sigma))  # (5)

    def R(x):  # (3), mirrored about L_c/2 for the closing half
        return R_c * math.sqrt(1.0 - (1.0 - R_n**2 / R_c**2) * abs(1.0 - 2.0 * x / L_c) ** (2.0 / eta))

    return L_c, R_c, R


HAND_MASS = 7.0 / 9.0 * RHO_B * math.pi * R_B**2 * L_B
HAND_JXX = 11.0 / 30.0 * RHO_B * math.pi * R_B**4 * L_B
HAND_JYY = 11.0 * RHO_B * math.pi * R_B**4 * L_B / 60.0 + 1891.0 * RHO_B * math.pi * R_B**2 * L_B**3 / 45360.0
HAND_LC, HAND_RC, _R = hand_cavity()
X_FINS = 17.0 / 28.0 * L_B + L_B / 7.0  # cavitator (x_c) to fins (x_f), = 1.35 m
HAND_R_FINS = _R(X_FINS)
HAND_R_TRANSOM = _R(L_B)  # cavitator to transom: 17/28 + 11/28 = 1 L_b
HAND_FIN_EFF = (R_B + L_F - HAND_R_FINS) / L_F  # eq. (15) with Delta_y = Delta_z = 0

REQUIRED_KEYS = [
    "mass_kg",
    "Jxx_kgm2",
    "Jyy_kgm2",
    "Jzz_kgm2",
    "cavity_max_radius_m",
    "cavity_length_m",
    "cavity_radius_at_fins_m",
    "cavity_radius_at_transom_m",
    "fin_efficiency_straight",
    "delay_s",
    "speed_m_s",
]


def _run_module(*args, cwd):
    return subprocess.run(
        [sys.executable, "-m", "supercav_casadi", *args],
        cwd=cwd,
        capture_output=True,
        text=True,
        timeout=300,
    )


def _params_json(capsys, *extra):
    rc = main(["params", "--json", *extra])
    out, err = capsys.readouterr()
    assert rc == 0, err
    assert err == ""
    return json.loads(out)


# --- sanity of the hand numbers themselves -----------------------------------


def test_hand_numbers_match_the_paper():
    assert HAND_MASS == pytest.approx(23.1545, rel=1e-3)  # Table 1 mass = 7/9 rho_b pi R_b^2 L_b
    assert X_FINS == pytest.approx(1.35, rel=1e-12)  # Section 2.1: fins 1.35 m from the nose
    assert HAND_LC > L_B  # supercavitating: the cavity is longer than the body
    assert R_B < HAND_R_TRANSOM < HAND_R_FINS < HAND_RC
    assert 0.0 < HAND_FIN_EFF < 1.0


# --- params --json -------------------------------------------------------------


def test_params_json_keys_and_values(capsys):
    d = _params_json(capsys)
    for key in REQUIRED_KEYS:
        assert key in d, key
    assert set(d["fin_efficiency_straight"]) == {"r1", "r2", "e3", "e4"}

    assert d["mass_kg"] == pytest.approx(HAND_MASS, rel=1e-3)
    assert d["mass_kg"] == pytest.approx(M0, rel=1e-12)
    assert d["Jxx_kgm2"] == pytest.approx(HAND_JXX, rel=1e-9)
    assert d["Jyy_kgm2"] == pytest.approx(HAND_JYY, rel=1e-9)
    assert d["Jzz_kgm2"] == pytest.approx(HAND_JYY, rel=1e-9)
    assert d["cavity_length_m"] == pytest.approx(HAND_LC, rel=1e-9)
    assert d["cavity_max_radius_m"] == pytest.approx(HAND_RC, rel=1e-9)
    assert d["cavity_radius_at_fins_m"] == pytest.approx(HAND_R_FINS, rel=1e-9)
    assert d["cavity_radius_at_transom_m"] == pytest.approx(HAND_R_TRANSOM, rel=1e-9)
    for fin in ("r1", "r2", "e3", "e4"):
        assert d["fin_efficiency_straight"][fin] == pytest.approx(HAND_FIN_EFF, rel=1e-9), fin
    assert d["delay_s"] == pytest.approx(L_B / V, rel=1e-12)
    assert d["speed_m_s"] == V
    assert d["model_file"] == str(default_model_path())


def test_params_json_rough_magnitudes(capsys):
    # independent of the formulas above: order-of-magnitude numbers
    d = _params_json(capsys)
    assert 2.1 < d["cavity_length_m"] < 2.3
    assert 0.10 < d["cavity_max_radius_m"] < 0.11
    assert d["delay_s"] == pytest.approx(0.024, abs=1e-12)
    assert 0.02 < d["Jxx_kgm2"] < 0.04 and 3.5 < d["Jyy_kgm2"] < 4.5


def test_params_json_via_subprocess_matches_in_process(capsys, tmp_path):
    in_process = _params_json(capsys)
    r = _run_module("params", "--json", cwd=tmp_path)  # cwd elsewhere: the default file is found anyway
    assert r.returncode == 0, r.stderr
    assert "Traceback" not in r.stderr
    d = json.loads(r.stdout)
    assert d == in_process
    assert d["mass_kg"] == pytest.approx(HAND_MASS, rel=1e-3)
    assert d["delay_s"] == pytest.approx(1.8 / 75.0, rel=1e-12)


def _write_variant(tmp_path, sigma, name="variant.toml"):
    """The default file with another cavitation number (text edit)."""
    text = default_model_path().read_text(encoding="utf-8")
    old = "sigma = { value = 0.03,"
    assert old in text
    p = tmp_path / name
    p.write_text(text.replace(old, f"sigma = {{ value = {sigma!r},"), encoding="utf-8")
    return p


def test_model_option_is_used(capsys, tmp_path):
    p = _write_variant(tmp_path, 0.025)
    d = _params_json(capsys, "--model", str(p))
    L_c, R_c, R = hand_cavity(sigma=0.025)
    assert d["model_file"] == str(p)
    assert d["cavity_length_m"] == pytest.approx(L_c, rel=1e-9)
    assert d["cavity_max_radius_m"] == pytest.approx(R_c, rel=1e-9)
    assert d["cavity_radius_at_fins_m"] == pytest.approx(R(X_FINS), rel=1e-9)
    assert d["cavity_length_m"] > HAND_LC  # a lower sigma gives a longer cavity
    assert d["mass_kg"] == M0


# --- bad model files -------------------------------------------------------------


def _bad_files(tmp_path):
    """One bad file per key, by text edits of the default file (each edit checked)."""
    text = default_model_path().read_text(encoding="utf-8")
    edits = {
        "cavity.sigma": ("sigma = { value = 0.03,", "sigma = { value = 1.5,"),  # outside (0, 1)
        "vehicle.L_b": ('value = 1.8,     unit = "m"', 'value = 1.8,     unit = "mm"'),  # wrong unit
        "flight.V": (re.search(r"(?m)^V = .*\n", text).group(0), ""),  # missing key
        "limits.delta_r_max": ('delta_r_max     = { value = 25.0,', 'delta_r_max     = { value = 95.0,'),
    }
    files = {}
    for key, (old, new) in edits.items():
        assert text.count(old) == 1, key
        path = tmp_path / f"bad_{key.replace('.', '_')}.toml"
        path.write_text(text.replace(old, new), encoding="utf-8")
        files[key] = path
    return files


BAD_KEYS = ["cavity.sigma", "vehicle.L_b", "flight.V", "limits.delta_r_max"]


def _assert_one_line_error(err: str, path, key):
    lines = err.strip("\n").splitlines()
    assert len(lines) == 1, err
    assert "Traceback" not in err
    assert str(path) in lines[0]
    if key is not None:  # "table.key", named in the one format "[table] key:"
        table, name = key.split(".", 1)
        assert f"[{table}] {name}:" in lines[0].replace(str(path), "")


@pytest.mark.parametrize("key", BAD_KEYS)
def test_bad_model_in_process(capsys, tmp_path, key):
    path = _bad_files(tmp_path)[key]
    rc = main(["params", "--model", str(path)])
    out, err = capsys.readouterr()
    assert rc == 2
    assert out == ""
    _assert_one_line_error(err, path, key)


@pytest.mark.parametrize("key", BAD_KEYS)
def test_bad_model_subprocess_exit_status(tmp_path, key):
    path = _bad_files(tmp_path)[key]
    r = _run_module("params", "--json", "--model", str(path), cwd=tmp_path)
    assert r.returncode == 2
    assert r.stdout == ""
    _assert_one_line_error(r.stderr, path, key)


def test_model_not_supercavitating_exits_2(capsys, tmp_path):
    # sigma = 0.5 passes the loader but gives a cavity shorter than the body
    path = _write_variant(tmp_path, 0.5)
    L_c, _, _ = hand_cavity(sigma=0.5)
    assert L_c < L_B
    rc = main(["params", "--json", "--model", str(path)])
    out, err = capsys.readouterr()
    assert rc == 2 and out == ""
    _assert_one_line_error(err, path, "cavity.sigma")


@pytest.mark.parametrize("what", ["missing", "not-utf8", "not-toml"])
def test_unreadable_model_exits_2(tmp_path, what):
    path = tmp_path / f"{what}.toml"
    if what == "not-utf8":
        path.write_bytes(b"\xff\xfe\x00garbage")
    elif what == "not-toml":
        path.write_text("[vehicle\n", encoding="utf-8")
    r = _run_module("params", "--model", str(path), cwd=tmp_path)
    assert r.returncode == 2
    assert r.stdout == ""
    _assert_one_line_error(r.stderr, path, None)


def test_huge_integer_model_exits_2(tmp_path):
    text = default_model_path().read_text(encoding="utf-8")
    path = tmp_path / "huge.toml"
    path.write_text(text.replace("L_b     = { value = 1.8,", "L_b     = { value = 1" + "0" * 400 + ","), encoding="utf-8")
    r = _run_module("params", "--model", str(path), cwd=tmp_path)
    assert r.returncode == 2
    _assert_one_line_error(r.stderr, path, "vehicle.L_b")


# --- human-readable form ---------------------------------------------------------


def test_params_human_readable(capsys):
    rc = main(["params"])
    out, err = capsys.readouterr()
    assert rc == 0 and err == ""
    with pytest.raises(json.JSONDecodeError):
        json.loads(out)
    lines = out.splitlines()
    assert lines[0] == f"model: {default_model_path()}"
    rows = {}
    for line in lines[1:]:
        parts = line.split()
        if len(parts) == 2:
            rows[parts[0]] = float(parts[1])
    assert "cavity_length_m" in rows
    assert rows["cavity_length_m"] == pytest.approx(HAND_LC, rel=1e-5)  # printed with 6 significant digits
    assert rows["mass_kg"] == pytest.approx(M0, rel=1e-5)
    assert rows["delay_s"] == pytest.approx(L_B / V, rel=1e-5)
    # nested tables: the four fin efficiencies are printed as indented rows
    for fin in ("r1", "r2", "e3", "e4"):
        assert rows[fin] == pytest.approx(HAND_FIN_EFF, rel=1e-5)


def test_human_readable_and_json_agree(capsys):
    d = _params_json(capsys)
    assert main(["params"]) == 0
    out = capsys.readouterr().out
    for key in REQUIRED_KEYS:
        assert key in out
        if not isinstance(d[key], dict):
            line = next(l for l in out.splitlines() if l.split()[:1] == [key])
            assert float(line.split()[1]) == pytest.approx(d[key], rel=1e-5)


def test_no_command_is_a_usage_error(capsys):
    assert main([]) == 2
    assert "usage" in capsys.readouterr().err


def test_misspelt_flag_is_refused_not_abbreviated(capsys):
    """``--yaw-rat`` is not taken for ``--yaw-rate`` (argparse's prefix matching is off):
    a typo is a usage error naming the flag, with the subcommand's usage, before any work."""
    from supercav_casadi.cli import main

    assert main(["simulate", "circle", "--yaw-rat", "10"]) == 2
    err = capsys.readouterr().err
    assert "--yaw-rat" in err and "usage: supercav simulate" in err
