"""The command line under hostile input: a seeded fuzz of every option of every command, and one
test for each way it used to fail (a traceback, a hang, a NaN result, a folder left behind, a
refusal on many lines, a run beyond the steady envelope without a word).

The fuzz runs ``SUPERCAV_FUZZ_N`` invocations (default 80, mostly refused at argument or input
checking; 2000, the long mode, under ``SUPERCAV_FULL_TESTS=1`` or ``SUPERCAV_FUZZ_N=2000``), each
in a forked child under a timeout (``tests/cli_fuzz.py``), from one fixed seed: the first 80 of
the long mode are the default run.
"""

from __future__ import annotations

import collections
import math
import os
import subprocess
import sys
import time
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).parent))
import cli_fuzz  # noqa: E402
from helpers import fast_or_full  # noqa: E402

from supercav_casadi.cli import main  # noqa: E402
from supercav_casadi.guidance.path import MAX_SEGMENTS, PlanarPath, load_path  # noqa: E402
from supercav_casadi.studies.runfolder import differences  # noqa: E402

FUZZ_N = int(os.environ.get("SUPERCAV_FUZZ_N", fast_or_full(80, 2000)))
FUZZ_SEED = 20261217


def _err_lines(capsys) -> list[str]:
    return [ln for ln in capsys.readouterr().err.splitlines() if ln.strip()]


def test_fuzz_every_option_no_traceback_one_line_nothing_left(tmp_path):
    timeout = float(os.environ.get("SUPERCAV_FUZZ_TIMEOUT", "8" if FUZZ_N <= 300 else "30"))
    recs = cli_fuzz.run_fuzz(FUZZ_N, FUZZ_SEED, tmp_path, timeout=timeout)
    codes = collections.Counter(str(r["rc"]) for r in recs)
    print(f"\n{len(recs)} invocations, exit codes {dict(codes)}, "
          f"tracebacks {sum('Traceback' in r['stderr'] for r in recs)}")
    bad = cli_fuzz.problems(recs)
    assert bad == [], "\n".join(bad)
    # what may be refused at once is: a hang on an input file is a timeout with a FIFO among the arguments
    hangs = [r["argv"] for r in recs if r["rc"] == "timeout" and any("fifo" in a or a == "/dev/zero"
                                                                     for a in r["argv"])]
    assert hangs == []
    assert codes["2"] > len(recs) // 2  # the fuzz mostly reaches the checks it is meant to test


@pytest.mark.parametrize("text, key", [("start = [nan, 0.0]\n", "p.toml: start: must be finite"),
                                       ("start = [0.0, inf]\n", "p.toml: start: must be finite"),
                                       ("heading_deg = nan\n", "p.toml: heading_deg: must be finite")])
def test_non_finite_path_data_refused_naming_the_key(tmp_path, text, key):
    f = tmp_path / "p.toml"
    f.write_text(text + "[[segment]]\ntype = 'line'\nlength = 100.0\n")
    with pytest.raises(ValueError, match=key):
        load_path(f)


def test_non_finite_segment_value_refused(tmp_path):
    f = tmp_path / "p.toml"
    f.write_text("[[segment]]\ntype = 'arc'\nradius = nan\nangle_deg = 90.0\n")
    with pytest.raises(ValueError, match=r"p.toml: \[segment 0\] radius: must be finite, got nan"):
        load_path(f)


def test_a_fifo_is_refused_before_it_is_read(tmp_path):
    fifo = tmp_path / "model.toml"
    os.mkfifo(fifo)  # no writer: an open() or read() of it would block for ever
    r = subprocess.run([sys.executable, "-m", "supercav_casadi", "params", "--model", str(fifo)],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 2
    assert r.stderr.strip().count("\n") == 0 and "FIFO" in r.stderr and "--model" in r.stderr


@pytest.mark.parametrize("flag, cmd", [("--model", ["params"]), ("--scenario", ["simulate", "circle",
                                                                                 "--yaw-rate", "5"]),
                                       ("--path-file", ["montecarlo"]), ("--uncertainty", ["robustness"])])
def test_dev_zero_and_a_directory_refused_as_input(tmp_path, capsys, flag, cmd):
    for bad, why in (("/dev/zero", "character device"), (str(tmp_path), "directory")):
        out = tmp_path / "out"
        argv = cmd + [flag, bad] + (["--out", str(out)] if cmd[0] != "params" else [])
        assert main(argv) == 2
        err = _err_lines(capsys)
        assert len(err) == 1 and flag in err[0] and why in err[0]
        assert not out.exists()


def test_an_input_file_above_the_cap_is_refused(tmp_path, capsys):
    from supercav_casadi.inputs import MAX_INPUT_BYTES

    f = tmp_path / "big.toml"
    f.write_bytes(b"#" * (MAX_INPUT_BYTES + 1))
    assert main(["params", "--model", str(f)]) == 2
    assert f"more than the {MAX_INPUT_BYTES} bytes" in _err_lines(capsys)[0]


def test_a_path_of_ten_thousand_segments_is_refused_at_once(tmp_path):
    f = tmp_path / "p.toml"
    f.write_text("".join("[[segment]]\ntype = 'line'\nlength = 1.0\n" for _ in range(10000)))
    with pytest.raises(ValueError, match=rf"10000 segments, more than {MAX_SEGMENTS}: the guidance compiles"):
        load_path(f)
    ok = tmp_path / "ok.toml"
    ok.write_text("".join("[[segment]]\ntype = 'line'\nlength = 1.0\n" for _ in range(MAX_SEGMENTS)))
    assert len(load_path(ok).segments) == MAX_SEGMENTS  # the bound itself is allowed


def test_workers_above_the_cpu_count_need_oversubscribe(tmp_path, capsys):
    out = tmp_path / "mc"
    assert main(["montecarlo", "--workers", "1024", "--out", str(out)]) == 2
    err = _err_lines(capsys)
    assert len(err) == 1 and "--workers 1024" in err[0] and "--oversubscribe" in err[0]
    assert not out.exists()


@pytest.mark.parametrize("folder", ["/", "/usr", "/etc", "/home", "~", "/proc/self"])
def test_system_and_home_folders_refused_as_out(capsys, folder):
    folder = os.path.expanduser(folder)
    assert main(["reproduce", "--out", folder]) == 2
    err = _err_lines(capsys)
    assert len(err) == 1 and "--out" in err[0] and ("system folder" in err[0] or "home folder" in err[0])


def test_refusals_are_one_line_cut_and_quoted(tmp_path, capsys):
    assert main(["params", "--model", str(tmp_path / "a\nb.toml")]) == 2
    err = _err_lines(capsys)
    assert len(err) == 1 and "a\\nb.toml" in err[0]
    assert main(["trim", "--yaw-rate", "9" * 10_000_000]) == 2  # a 10 MB value
    err = _err_lines(capsys)
    assert len(err) == 1 and len(err[0]) < 600 and "usage" not in err[0]
    assert main(["montecarlo", "--runs", "9" * 400]) == 2  # a whole number too large for a double
    assert "--runs" in _err_lines(capsys)[0]
    assert main(["trim", "--yaw-rate", "abc"]) == 2  # a bad value: one line, no usage block
    assert _err_lines(capsys) == ["supercav trim: error: argument --yaw-rate: 'abc' is not a number"]
    assert main(["params", "--no-such-flag"]) == 2  # a wrong flag: the usage, then the error
    err = _err_lines(capsys)
    assert err[0].startswith("usage:") and "unrecognized arguments: --no-such-flag" in err[-1]


def test_a_refused_scenario_or_duration_leaves_no_out_folder(tmp_path, capsys):
    bad = tmp_path / "bad.toml"
    bad.write_text("[nope]\n")
    for extra in (["--scenario", str(bad)], ["--duration", "1000"], ["--model", str(bad)]):
        out = tmp_path / "runs" / "c"
        assert main(["simulate", "circle", "--yaw-rate", "5", "--out", str(out)] + extra) == 2
        assert len(_err_lines(capsys)) == 1
        assert not (tmp_path / "runs").exists()


def test_overflowing_and_denormal_numbers_are_refused_or_handled(tmp_path, capsys):
    assert main(["simulate", "circle", "--yaw-rate", "10", "--duration", "1e308", "--out", str(tmp_path / "o")]) == 2
    assert "--duration" in _err_lines(capsys)[0]
    assert main(["simulate", "circle", "--yaw-rate", "10", "--build-dir", "", "--out", str(tmp_path / "o")]) == 2
    assert "--build-dir ''" in _err_lines(capsys)[0]
    assert not (tmp_path / "o").exists()
    # a denormal yaw rate: a circle of radius V/1e-322 rad/s is a straight line at any sampling
    p = PlanarPath.circle(1e-322, 75.0)
    assert p.name == "straight" and math.isfinite(p.length)
    # a slow turn's arc is cut at the longest path a run can fly, not sampled for 3 turns of 4000 km
    slow = PlanarPath.circle(math.radians(1e-2), 75.0)  # R = 430 km
    assert slow.length == pytest.approx(1e6) and slow.segments[0].curvature == pytest.approx(math.radians(1e-2) / 75)


def test_a_yaw_rate_above_the_steady_maximum_is_warned_before_the_run(tmp_path, capsys):
    out = tmp_path / "c"
    rc = main(["simulate", "circle", "--yaw-rate", "100", "--duration", "0.002", "--backend", "fast-vm",
               "--no-figures", "--out", str(out)])
    assert rc in (0, 1)
    err = _err_lines(capsys)
    warn = [i for i, ln in enumerate(err) if "warning" in ln]
    build = [i for i, ln in enumerate(err) if "building" in ln]
    assert len(warn) == 1 and warn[0] < build[0]
    # the steady maximum of the package's vehicle is 35.1 deg/s (supercav max-yaw-rate; docs/model.md)
    assert "--yaw-rate 100 deg/s is above this vehicle's steady maximum of 35.1 deg/s" in err[warn[0]]


def test_settings_differ_in_the_users_units():
    old = {"scenario": {"yaw_rate": math.radians(20.0), "noise_q": math.radians(0.5)},
           "model": {"params": {"delta_r_max": math.radians(18.0), "V": 75.0}}}
    new = {"scenario": {"yaw_rate": math.radians(30.0), "noise_q": math.radians(0.5)},
           "model": {"params": {"delta_r_max": math.radians(20.0), "V": 75.0}}}
    d = differences(old, new)
    assert "scenario.yaw_rate 20 deg/s there, 30 deg/s here" in d
    assert "model.params.delta_r_max 18 deg there, 20 deg here" in d
    assert not any("0.349" in x or "0.5235" in x for x in d)
