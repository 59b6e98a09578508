"""A regular install works from any directory: sdist -> wheel -> fresh venv outside the checkout.

The source tree is copied (as a clean clone would be), an sdist is built from
it with setuptools, the wheel is built from the unpacked sdist (so both carry
the vehicle, scenario and path files), and the wheel is installed into a
fresh venv. Its dependencies (CasADi, NumPy, Matplotlib) are borrowed from
the running environment through a path entry, so the test needs no network;
the package itself must come from the new venv, not from the checkout. Then
four commands (params, trim, simulate circle, montecarlo) run with no model flags in an empty working
directory, which must stay empty.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import sysconfig
import tarfile
import zipfile
from pathlib import Path

import pytest

import supercav_casadi

REPO = Path(supercav_casadi.__file__).resolve().parent.parent
IGNORE = shutil.ignore_patterns(".git", ".venv", "build", "dist", "*.egg-info", "runs", "__pycache__",
                                ".pytest_cache", ".hypothesis", "*.so")

pytestmark = pytest.mark.slow


def _run(cmd, cwd, env, timeout=600):
    r = subprocess.run(cmd, cwd=cwd, env=env, capture_output=True, text=True, timeout=timeout)
    assert r.returncode == 0, f"{cmd} failed ({r.returncode}):\n{r.stdout[-3000:]}\n{r.stderr[-3000:]}"
    return r


@pytest.fixture(scope="module")
def installed(tmp_path_factory):
    base = tmp_path_factory.mktemp("install")
    src = base / "src"
    shutil.copytree(REPO, src, symlinks=True, ignore=IGNORE)
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH",)}
    dist = base / "dist"
    _run([sys.executable, "-c", "import sys; from setuptools import build_meta as b; "
          f"print(b.build_sdist({str(dist)!r}))"], src, env)
    sdists = list(dist.glob("*.tar.gz"))
    assert len(sdists) == 1
    with tarfile.open(sdists[0]) as tf:
        names = tf.getnames()
        assert any(n.endswith("supercav_casadi/models/yang2023.toml") for n in names)
        # the licence travels with the source and with the wheel (BSD-3-Clause asks for its text)
        assert any(n.count("/") == 1 and n.endswith("/LICENSE") for n in names), names[:20]
        tf.extractall(base / "unpacked")
    (unpacked,) = (base / "unpacked").iterdir()
    _run([sys.executable, "-m", "pip", "wheel", "--no-deps", "--no-build-isolation", "-q", "-w", str(dist),
          str(unpacked)], base, env)
    (wheel,) = dist.glob("*.whl")
    with zipfile.ZipFile(wheel) as zf:
        assert any(n.endswith(".dist-info/licenses/LICENSE") for n in zf.namelist())
    venv = base / "venv"
    _run([sys.executable, "-m", "venv", str(venv)], base, env)
    py = venv / "bin" / "python"
    site = Path(subprocess.run([str(py), "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"],
                               capture_output=True, text=True, check=True).stdout.strip())
    # the dependencies only: a path entry to this environment's site-packages (its .pth files,
    # among them the editable install of the checkout, are not processed from there)
    (site / "zz_borrowed_deps.pth").write_text(sysconfig.get_paths()["purelib"] + "\n")
    _run([str(py), "-m", "pip", "install", "-q", "--no-deps", "--no-index", str(wheel)], base, env)
    work = base / "work"
    work.mkdir()
    env = dict(env, SUPERCAV_CACHE=str(base / "cache"), MPLBACKEND="Agg")
    env.pop("XDG_CACHE_HOME", None)
    return venv / "bin" / "supercav", py, work, env, base


def test_installed_package_is_not_the_checkout(installed):
    exe, py, work, env, base = installed
    r = _run([str(py), "-c", "import supercav_casadi, supercav_casadi.params as p; "
              "print(supercav_casadi.__file__); print(p.default_model_path())"], work, env)
    pkg, model = r.stdout.split()
    assert Path(pkg).is_relative_to(base / "venv") and not Path(pkg).is_relative_to(REPO)
    assert Path(model).is_relative_to(base / "venv") and Path(model).is_file()


def test_the_top_level_api_from_outside_the_checkout(installed):
    exe, py, work, env, base = installed
    code = ("import json, sys, supercav_casadi as sc; heavy = 'casadi' in sys.modules; m = sc.load_model(); "
            "t = sc.trim(m, 10.0); print(json.dumps([heavy, t.feasible, sc.simulate.__module__, sc.__file__]))")
    heavy, feasible, module, where = json.loads(_run([str(py), "-c", code], work, env).stdout)
    assert not heavy and feasible and module == "supercav_casadi.simulation.runner"
    assert Path(where).is_relative_to(base / "venv")
    assert list(work.iterdir()) == []


def test_four_commands_from_an_empty_directory(installed):
    exe, py, work, env, base = installed
    out = base / "out"
    params = json.loads(_run([str(exe), "params", "--json"], work, env).stdout)
    assert params["speed_m_s"] == 75.0 and params["model_file"].endswith("yang2023.toml")
    trim = json.loads(_run([str(exe), "trim", "--yaw-rate", "10", "--json"], work, env).stdout)
    assert trim["feasible"] and trim["yaw_rate_deg_s"] == 10.0
    r = _run([str(exe), "simulate", "circle", "--yaw-rate", "10", "--duration", "1", "--json",
              "--out", str(out / "circle")], work, env)
    circ = json.loads(r.stdout)
    assert circ["sim_time_s"] == pytest.approx(1.0) and circ["stopped"] == ""
    assert list((out / "circle").glob("*.png"))  # the plotting works from the wheel
    r = _run([str(exe), "montecarlo", "--runs", "2", "--workers", "2", "--duration", "1", "--no-figures",
              "--json", "--out", str(out / "mc")], work, env)
    mc = json.loads(r.stdout)
    assert mc["runs"] == 2 and mc["complete"] and mc["path_length_m"] == pytest.approx(1575.0)
    assert list(work.iterdir()) == []  # nothing written to the working directory
    libs = list((base / "cache").rglob("*.so"))
    assert libs  # the compiled loops went to the per-user cache


def test_installed_wheel_ships_the_uncertainty_file_for_robustness(installed):
    exe, py, work, env, base = installed
    r = _run([str(exe), "robustness", "--runs", "2", "--workers", "1", "--duration", "0.5", "--no-figures",
              "--json", "--out", str(base / "out" / "rb")], work, env)
    summ = json.loads(r.stdout)
    assert summ["runs"] == 2 and summ["complete"]
    shipped = Path(summ["uncertainty"])
    assert shipped.name == "yang2023.toml" and shipped.parent.name == "uncertainty"
    assert shipped.is_relative_to(base / "venv") and shipped.is_file()
