"""The command line at its edges: help texts, bad options and output places,
study manifests and resume, Ctrl-C, orphaned workers."""

from __future__ import annotations

import argparse
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from supercav_casadi import __version__
from supercav_casadi.cli import main
from supercav_casadi.cli.parser import build_parser
from supercav_casadi.params import data_file

EXE = [sys.executable, "-m", "supercav_casadi"]


def _cli(args, env=None, timeout=600, cwd=None):
    return subprocess.run(EXE + args, capture_output=True, text=True, timeout=timeout, env=env, cwd=cwd)


# ----------------------------------------------------------------- help, version, usage
def _actions():
    parser, subs = build_parser()
    yield "supercav", parser
    yield from subs.items()


def test_every_option_of_every_command_has_plain_help_and_its_default():
    parser, subs = build_parser()
    assert set(subs) == {"params", "trim", "max-yaw-rate", "envelope", "sensitivity", "calibrate", "codegen",
                         "simulate", "sweep",
                         "montecarlo", "robustness", "tune", "reproduce", "report", "export", "plot", "bench"}
    n = 0
    for name, p in _actions():
        text = p.format_help()
        assert "``" not in text and ":class:" not in text, name  # no RST markup
        for a in p._actions:
            if isinstance(a, (argparse._HelpAction, argparse._SubParsersAction)):
                continue
            n += 1
            label = f"{name} {'/'.join(a.option_strings) or a.dest}"
            assert a.help and a.help.strip() and a.help is not argparse.SUPPRESS, label
            if a.option_strings and not isinstance(a, (argparse._StoreTrueAction, argparse._VersionAction)):
                # either argparse shows the default, or the text says what happens without the option
                assert "default" in p._get_formatter()._get_help_string(a) or a.required, label
    assert n > 60


def test_version():
    r = _cli(["--version"])
    assert r.returncode == 0 and r.stdout.strip() == f"supercav_casadi {__version__}"


def test_wrong_flag_shows_the_subcommand_usage(capsys):
    assert main(["simulate", "circle", "--yaw-rate", "10", "--no-such-flag"]) == 2
    err = capsys.readouterr().err
    assert "usage: supercav simulate" in err and "unrecognized arguments: --no-such-flag" in err


@pytest.mark.parametrize("args, flag, words", [
    (["simulate", "circle", "--yaw-rate", "nan"], "--yaw-rate", "finite"),
    (["simulate", "circle", "--yaw-rate", "1000"], "--yaw-rate", "deg/s"),
    (["trim", "--yaw-rate", "inf"], "--yaw-rate", "finite"),
    (["montecarlo", "--workers", "-3"], "--workers", ">= 1"),
    (["montecarlo", "--runs", "0"], "--runs", ">= 1"),
    (["montecarlo", "--seed", "-1"], "--seed", ">= 0"),
    (["montecarlo", "--noise-deg-s", "nan"], "--noise-deg-s", "finite"),
    (["sweep", "--duration", "0"], "--duration", "> 0"),
    (["sweep", "--yaw-rates", "10", "1e4"], "--yaw-rates", "deg/s"),
    (["codegen", "--out", "x", "--max-iter", "0"], "--max-iter", ">= 1"),
    (["bench", "--repeats", "1.5"], "--repeats", "whole number"),
])
def test_numeric_flags_are_checked_and_named(capsys, args, flag, words):
    assert main(args) == 2
    err = capsys.readouterr().err
    assert f"argument {flag}" in err.splitlines()[-1] and words in err.splitlines()[-1]


def test_durations_past_the_fuel_or_memory_are_refused_before_the_run(tmp_path, capsys):
    cache = tmp_path / "cache"
    for d in ("1e9", "1e5", "231.6"):
        assert main(["simulate", "circle", "--yaw-rate", "10", "--duration", d, "--out", str(tmp_path / "o"),
                     "--build-dir", str(cache)]) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and "--duration" in err[0] and "outlasts the fuel" in err[0] and "231.5 s" in err[0]
    # without fuel consumption, the memory is the limit
    text = data_file("yang2023.toml").read_text().replace("value = -0.1,", "value = 0.0,")
    m = tmp_path / "nofuel.toml"
    m.write_text(text)
    assert main(["simulate", "circle", "--yaw-rate", "10", "--duration", "1e9", "--model", str(m),
                 "--out", str(tmp_path / "o"), "--build-dir", str(cache)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "cannot fit in memory" in err[0] and "--duration" in err[0]
    assert not cache.exists() or not list(cache.iterdir())  # nothing was compiled
    assert main(["trim", "--yaw-rate", "10", "--time", "300"]) == 2
    assert "--time" in capsys.readouterr().err


# ----------------------------------------------------------------- output places
def _bad_outs(tmp_path):
    f = tmp_path / "a_file"
    f.write_text("x")
    outs = {"a file": f, "under a file": f / "sub", "unwritable": Path("/proc/supercav_test")}
    if os.geteuid() != 0:  # root writes anywhere but /proc
        ro = tmp_path / "ro"
        ro.mkdir()
        ro.chmod(0o500)
        outs["read-only"] = ro / "x"
    return outs


COMMANDS = {
    "simulate": ["simulate", "circle", "--yaw-rate", "10", "--duration", "5"],
    "montecarlo": ["montecarlo", "--runs", "2"],
    "codegen": ["codegen"],
    "envelope": ["envelope"],
    "reproduce": ["reproduce", "--runs", "2"],
    "sweep": ["sweep"],
}


@pytest.mark.parametrize("command", sorted(COMMANDS))
def test_bad_out_is_one_line_exit_2_before_any_work(tmp_path, command):
    """Nothing computed: the (empty) compiled-code cache stays untouched and the refusal is quick
    enough to be a check, not a run (no timing asserted: the cache proves no compile started)."""
    cache = tmp_path / "cache"
    env = dict(os.environ, SUPERCAV_CACHE=str(cache))
    for what, out in _bad_outs(tmp_path).items():
        r = _cli(COMMANDS[command] + ["--out", str(out)], env=env)
        assert r.returncode == 2, (what, r.stderr)
        lines = r.stderr.strip().splitlines()
        assert len(lines) == 1 and lines[0].startswith("supercav: error: --out"), (what, r.stderr)
        assert "Traceback" not in r.stderr
        assert not cache.exists(), what


def test_unwritable_cache_is_one_line_exit_2(tmp_path):
    f = tmp_path / "file"
    f.write_text("x")
    env = dict(os.environ, SUPERCAV_CACHE=str(f / "cache"))
    r = _cli(["simulate", "circle", "--yaw-rate", "10", "--duration", "1", "--out", str(tmp_path / "o")], env=env)
    assert r.returncode == 2 and len(r.stderr.strip().splitlines()) == 1
    assert "SUPERCAV_CACHE" in r.stderr


def test_nothing_is_written_to_the_working_directory(tmp_path, build_dir):
    work = tmp_path / "work"
    work.mkdir()
    env = dict(os.environ, SUPERCAV_CACHE=str(tmp_path / "cache"))
    r = _cli(["simulate", "circle", "--yaw-rate", "10", "--duration", "0.2", "--no-figures", "--out",
              str(tmp_path / "o")], env=env, cwd=work)
    assert r.returncode == 0, r.stderr
    assert list(work.iterdir()) == []
    assert list((tmp_path / "cache").rglob("*.so"))


# ----------------------------------------------------------------- manifests and resume
MC = ["montecarlo", "--runs", "2", "--workers", "1", "--duration", "0.3", "--no-figures", "--json"]


def _mc(out, build_dir, *extra):
    return main(MC + ["--out", str(out), "--build-dir", str(build_dir), *extra])


def _changed_file(tmp_path, rel, old, new):
    text = data_file(*rel.split("/")).read_text()
    assert old in text
    p = tmp_path / Path(rel).name
    p.write_text(text.replace(old, new, 1))
    return str(p)


CHANGES = {
    "seed": (lambda tp: ["--seed", "5"], "seed"),
    "noise": (lambda tp: ["--noise-deg-s", "0.5"], "noise_deg_s"),
    "model": (lambda tp: ["--model", _changed_file(tp, "yang2023.toml", "value = 0.83", "value = 0.82")],
              "model.params.C_x0"),
    "scenario": (lambda tp: ["--scenario", _changed_file(tp, "scenarios/paper.toml", "k_psi = 10.0",
                                                          "k_psi = 11.0")], "scenario.smc.k_psi"),
    "path": (lambda tp: ["--path-file", _changed_file(tp, "paths/section43.toml", "length = 300.0",
                                                       "length = 310.0")], "path"),
    "controller-gains file, same content": None,
}


@pytest.fixture(scope="module")
def first_study(tmp_path_factory, build_dir):
    out = tmp_path_factory.mktemp("mc") / "study"
    assert _mc(out, build_dir) == 0
    return out


@pytest.mark.parametrize("field", [k for k, v in CHANGES.items() if v])
def test_resume_with_other_settings_is_refused_naming_the_difference(tmp_path, capsys, build_dir, first_study,
                                                                     field):
    flags, name = CHANGES[field]
    capsys.readouterr()
    before = {p.name: p.stat().st_mtime_ns for p in first_study.rglob("*")}
    assert _mc(first_study, build_dir, *flags(tmp_path)) == 2
    cap = capsys.readouterr()
    lines = cap.err.strip().splitlines()
    assert len(lines) == 1 and cap.out == "", cap.err
    assert name in lines[0] and "--fresh" in lines[0] and str(first_study) in lines[0]
    assert {p.name: p.stat().st_mtime_ns for p in first_study.rglob("*")} == before


def test_resume_with_the_same_settings_gives_identical_results(tmp_path, capsys, build_dir, first_study):
    capsys.readouterr()
    first = json.loads((first_study / "summary.json").read_text())
    # the same files by another name are the same study (content, not path, is compared)
    same_model = _changed_file(tmp_path, "yang2023.toml", "value = 0.83", "value = 0.83")
    assert _mc(first_study, build_dir, "--model", same_model) == 0
    cap = capsys.readouterr()
    again = json.loads(cap.out)
    assert "resuming, 2 of 2 runs already done" in cap.err
    for k in ("mean_max_cross_track_m", "mean_rmse_cross_track_m", "std_max_cross_track_m", "runs"):
        assert again[k] == first[k], k


def test_fresh_starts_over(tmp_path, capsys, build_dir):
    out = tmp_path / "study"
    assert _mc(out, build_dir, "--runs", "1") == 0
    assert _mc(out, build_dir, "--runs", "1", "--seed", "9") == 2
    capsys.readouterr()
    assert _mc(out, build_dir, "--runs", "1", "--seed", "9", "--fresh") == 0
    from supercav_casadi.studies.store import read_study

    assert read_study(out).rows[0]["seed"] == 9
    man = json.loads((out / "manifest.json").read_text())
    assert man["config"]["seed"] == 9 and len(man["hash"]) == 64


def test_every_study_writes_a_manifest_and_refuses_a_foreign_one(tmp_path, capsys, build_dir):
    out = tmp_path / "c"
    args = ["simulate", "circle", "--duration", "0.2", "--no-figures", "--out", str(out), "--build-dir",
            str(build_dir)]
    assert main(args + ["--yaw-rate", "10"]) == 0
    man = json.loads((out / "manifest.json").read_text())
    assert man["config"]["study"] == "circle" and man["config"]["package_version"] == __version__
    assert main(args + ["--yaw-rate", "10"]) == 0  # the same command twice
    capsys.readouterr()
    assert main(args + ["--yaw-rate", "12"]) == 2
    assert "scenario.yaw_rate" in capsys.readouterr().err


# ----------------------------------------------------------------- Ctrl-C and kill -9
def _start(args, tmp_path, env_extra=None):
    # the session's compiled-code cache (tests/conftest.py): the same closed loops are not compiled again
    env = dict(os.environ, PYTHONUNBUFFERED="1", **(env_extra or {}))
    err = open(tmp_path / "stderr.txt", "w+")
    p = subprocess.Popen(EXE + args, stdout=subprocess.DEVNULL, stderr=err, env=env, start_new_session=True)
    return p, err


def _wait_for(err_path: Path, needle: str, p, timeout=300.0):
    t0 = time.monotonic()
    while time.monotonic() - t0 < timeout:
        if needle in err_path.read_text():
            return
        if p.poll() is not None:
            raise AssertionError(f"ended early ({p.returncode}): {err_path.read_text()}")
        time.sleep(0.1)
    raise AssertionError(f"no {needle!r} within {timeout} s: {err_path.read_text()}")


def _after(err_text: str, marker: str) -> list[str]:
    return err_text[err_text.index(marker):].splitlines()[1:] if marker in err_text else err_text.splitlines()


def _all_files_load(folder: Path):
    names = []
    for f in folder.rglob("*"):
        if f.is_dir():
            continue
        names.append(f.name)
        assert not f.name.startswith(".") and not f.name.endswith(".tmp"), f"temporary file left: {f}"
        if f.suffix == ".json":
            json.loads(f.read_text())
        elif f.suffix == ".npz":
            with np.load(f) as d:
                for k in d.files:
                    d[k]
        elif f.suffix == ".png":
            import matplotlib.image

            matplotlib.image.imread(f)
    return names


def test_ctrl_c_during_simulate(tmp_path):
    out = tmp_path / "o"
    p, err = _start(["simulate", "circle", "--yaw-rate", "10", "--duration", "100", "--out", str(out)], tmp_path)
    _wait_for(tmp_path / "stderr.txt", "steps (", p)
    marker = (tmp_path / "stderr.txt").read_text()
    os.killpg(p.pid, signal.SIGINT)
    rc = p.wait(timeout=120)
    text = (tmp_path / "stderr.txt").read_text()
    assert rc == 130, text
    tail = [ln for ln in text[len(marker):].splitlines() if ln.strip() and "steps (" not in ln]
    assert len(tail) == 1 and tail[0].startswith("supercav: ") and "interrupted" in tail[0], text
    assert "Traceback" not in text
    names = _all_files_load(out)
    assert "timeseries.npz" not in names and "summary.json" not in names  # the run never finished


def test_ctrl_c_during_montecarlo_keeps_finished_runs_whole(tmp_path):
    out = tmp_path / "mc"
    # 40 runs of the whole path (~0.25 s of CPU each): the study is still running when
    # the interrupt arrives, however fast the machine (6 short runs could all finish
    # between the first progress line and the signal)
    p, err = _start(["montecarlo", "--runs", "40", "--workers", "2", "--no-figures",
                     "--out", str(out)], tmp_path)
    _wait_for(tmp_path / "stderr.txt", "[1/40]", p)
    os.killpg(p.pid, signal.SIGINT)
    assert p.wait(timeout=300) == 130  # generous: two xdist workers and two study workers share 2 cores
    text = (tmp_path / "stderr.txt").read_text()
    assert "Traceback" not in text and "KeyboardInterrupt" not in text
    last = text.strip().splitlines()[-1]
    assert last.startswith("supercav: montecarlo interrupted;") and "resume" in last
    _all_files_load(out)
    from supercav_casadi.studies.store import read_study

    st = read_study(out)  # every row written is whole; every series a row names loads
    assert 1 <= len(st.rows) < 40 and st.series_ids == ([0] if 0 in st.rows else [])
    time.sleep(0.5)
    with pytest.raises(ProcessLookupError):  # no worker left behind
        os.killpg(p.pid, 0)


def test_orphaned_workers_exit_quietly(tmp_path):
    out = tmp_path / "mc"
    p, err = _start(["montecarlo", "--runs", "8", "--workers", "2", "--duration", "4", "--no-figures",
                     "--out", str(out)], tmp_path)
    _wait_for(tmp_path / "stderr.txt", "[1/8]", p)
    os.kill(p.pid, signal.SIGKILL)  # the parent only
    p.wait(timeout=60)
    t0 = time.monotonic()
    while time.monotonic() - t0 < 30:
        try:
            os.killpg(p.pid, 0)
        except ProcessLookupError:
            break
        time.sleep(0.2)
    else:
        os.killpg(p.pid, signal.SIGKILL)
        raise AssertionError("workers outlived their parent by 30 s")
    text = (tmp_path / "stderr.txt").read_text()
    assert "Traceback" not in text and "BrokenPipe" not in text, text


# ----------------------------------------------------------------- bounded loops, report links
@pytest.mark.parametrize("speed", ["1500.0", "1.0"])
def test_params_returns_at_the_ends_of_the_speed_range(tmp_path, speed):
    """The planing-onset bisection stops on a relative tolerance and a count (V = 5e8 m/s once hung it)."""
    m = tmp_path / "m.toml"
    m.write_text(data_file("yang2023.toml").read_text().replace("value = 75.0,", f"value = {speed},"))
    r = _cli(["params", "--json", "--model", str(m)], timeout=120)
    assert r.returncode in (0, 2), r.stderr
    if r.returncode == 0:
        d = json.loads(r.stdout)
        assert 0.0 < d["planing_onset_sway_m_s"] < 0.5 * float(speed)
    else:
        assert len(r.stderr.strip().splitlines()) == 1


def test_report_links_every_figure(tmp_path):
    from supercav_casadi.studies.reproduce import _figure_links

    for rel in ("sweep/a.png", "disturbed_circle/rbfnn/b.png", "montecarlo/c.png"):
        (tmp_path / rel).parent.mkdir(parents=True, exist_ok=True)
        (tmp_path / rel).write_bytes(b"")
    text = "\n".join(_figure_links(tmp_path))
    for rel in ("sweep/a.png", "disturbed_circle/rbfnn/b.png", "montecarlo/c.png"):
        assert f"[{rel}]({rel})" in text


def test_a_folder_without_manifest_is_not_taken_over(tmp_path, capsys, build_dir):
    out = tmp_path / "old"
    (out / "runs").mkdir(parents=True)
    (out / "runs" / "run_000.json").write_text(json.dumps({"run": 0, "seed": 0}))  # an older version's run
    for extra in ([], ["--fresh"]):
        assert _mc(out, build_dir, *extra) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and "no manifest.json" in err[0], err
    assert (out / "runs" / "run_000.json").exists()  # nothing removed
