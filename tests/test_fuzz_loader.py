"""Fuzz of the vehicle-file loader through the real command line.

Seeded mutations (40 in the default run, the first 40 of the full run's 1,000 under
``SUPERCAV_FULL_TESTS=1``) of the default file (values scaled, zeroed, negated,
made tiny, huge, NaN, of the wrong type; keys removed or added; units
changed; text truncated or bytes flipped) are each given to a separate
``python -m supercav_casadi params --json --model FILE`` subprocess, two at a
time, under a timeout. Every one must end with status 0 or 2 (never a crash,
never a hang), a refusal must be one line on stderr naming the file, and an
accepted file must lie within the documented physical ranges and give finite
derived numbers. The values once found accepted (V = 5e8 m/s, and 1e-300
for V, rho, g, S_f and the deflection limits) must be refused with the key
named.
"""

from __future__ import annotations

import copy
import json
import math
import random
import subprocess
import sys
import tomllib
from concurrent.futures import ThreadPoolExecutor

import pytest

from supercav_casadi.params import PHYSICAL_RANGES, default_model_path

from helpers import fast_or_full
from test_params import dumps_toml

pytestmark = pytest.mark.slow

N_FILES = fast_or_full(40, 1000)
TIMEOUT_S = 60
DEFAULT_TEXT = default_model_path().read_text(encoding="utf-8")
DEFAULT = tomllib.loads(DEFAULT_TEXT)
KEYS = [(s, k) for s, t in DEFAULT.items() for k in t]


def _value_mutation(rng: random.Random, v):
    if isinstance(v, str):
        return rng.choice(["paperx", "", 1.0, True])
    choice = rng.randrange(12)
    return [
        lambda: v * 10 ** rng.uniform(-8, 8),
        lambda: v * rng.uniform(0.5, 1.5),
        lambda: 0.0,
        lambda: -v,
        lambda: 1e-300,
        lambda: 5e8,
        lambda: 1e300,
        lambda: float("nan"),
        lambda: float("inf") * rng.choice([1, -1]),
        lambda: 10 ** rng.randrange(20, 400),  # huge integer
        lambda: rng.choice(["1.0", True, [1.0], {"a": 1}]),
        lambda: v + rng.uniform(-1, 1) * abs(v) * 1e-3,
    ][choice]()


def mutate(rng: random.Random) -> bytes:
    data = copy.deepcopy(DEFAULT)
    for _ in range(rng.choice([1, 1, 1, 2, 3])):
        sec, key = rng.choice(KEYS)
        if not isinstance(data[sec].get(key), dict):  # removed or replaced by an earlier mutation
            continue
        kind = rng.randrange(10)
        if kind < 6:
            data[sec][key]["value"] = _value_mutation(rng, data[sec][key]["value"])
        elif kind == 6:
            del data[sec][key]
        elif kind == 7:
            data[sec][key]["unit"] = rng.choice(["mm", "", "deg", "rad", "kg", "m/s"])
        elif kind == 8:
            data[sec][rng.choice(["bogus", key + "_x"])] = {"value": 1.0, "unit": "1"}
        else:
            data[sec][key] = rng.choice([1.0, "x", [1, 2], {"value": 1.0}])
    text = dumps_toml(data).encode("utf-8")
    r = rng.randrange(10)
    if r == 0:
        text = text[: rng.randrange(len(text))]
    elif r == 1:
        b = bytearray(text)
        for _ in range(rng.randrange(1, 4)):
            b[rng.randrange(len(b))] = rng.randrange(256)
        text = bytes(b)
    return text


def _run(path):
    try:
        r = subprocess.run([sys.executable, "-m", "supercav_casadi", "params", "--json", "--model", str(path)],
                           capture_output=True, text=True, timeout=TIMEOUT_S)
    except subprocess.TimeoutExpired:
        return path, None, "", f"timed out after {TIMEOUT_S} s"
    return path, r.returncode, r.stdout, r.stderr


def _check_accepted(path, out):
    d = json.loads(out)
    data = tomllib.loads(path.read_text(encoding="utf-8"))
    for name, (lo, hi) in PHYSICAL_RANGES.items():
        sec, key = name.split(".")
        v = data[sec][key]["value"]
        assert lo <= v <= hi, (path, name, v)
    for k, v in d.items():
        if isinstance(v, float):
            assert math.isfinite(v), (path, k, v)


def test_fuzzed_files_through_the_cli(tmp_path):
    rng = random.Random(20230817)
    paths = []
    for i in range(N_FILES):
        p = tmp_path / f"m{i:04d}.toml"
        p.write_bytes(mutate(rng))
        paths.append(p)
    with ThreadPoolExecutor(2) as pool:
        results = list(pool.map(_run, paths))
    accepted = 0
    for path, rc, out, err in results:
        assert rc in (0, 2), (path.read_bytes()[:2000], rc, err[-2000:])
        if rc == 2:
            lines = err.strip().splitlines()
            assert len(lines) == 1 and lines[0].startswith("supercav: error: ") and str(path) in lines[0], err
        else:
            accepted += 1
            _check_accepted(path, out)
    assert accepted > 0 and accepted < N_FILES // 2  # both outcomes exercised


@pytest.mark.parametrize("key, value", [
    ("flight.V", 5e8), ("flight.V", 1e-300), ("environment.rho", 1e-300), ("environment.g", 1e-300),
    ("fins.S_f", 1e-300), ("limits.delta_r_max", 1e-300), ("limits.delta_psi_max", 1e-300),
    ("cavity.sigma", 1e-300), ("vehicle.rho_b", 1e-300),
])
def test_bad_values_are_refused_naming_the_key(tmp_path, key, value):
    data = copy.deepcopy(DEFAULT)
    sec, k = key.split(".")
    data[sec][k]["value"] = value
    p = tmp_path / "m.toml"
    p.write_text(dumps_toml(data))
    path, rc, out, err = _run(p)
    assert rc == 2 and f"[{sec}] {k}:" in err and "physical range" in err and len(err.strip().splitlines()) == 1, err
