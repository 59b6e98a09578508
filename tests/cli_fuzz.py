"""A seeded fuzz of ``supercav``: every option of every command, given values good and bad.

Each invocation runs ``supercav_casadi.cli.main(argv)`` in a forked child process (its own
process group, working folder, compiled-code cache, stdout/stderr files and a 4 GB address-space
limit) under a timeout; forking from a process that has already imported the package costs
milliseconds where a fresh interpreter costs a second or two, so thousands of invocations fit
in minutes. :func:`run_fuzz` returns one record per invocation; :func:`problems` lists the
records that break the command line's promises (see ``tests/test_cli_fuzz.py``).
"""

from __future__ import annotations

import os
import random
import resource
import signal
import time
import traceback
from pathlib import Path

OK_CODES = {0, 1, 2, 3, 130}
USAGE_ERRORS = ("unrecognized arguments", "the following arguments are required", "expected one argument",
                "expected at least one argument", "argument COMMAND", "not allowed with")


def make_inputs(d: Path) -> dict:
    """Files the fuzz hands out as inputs: good, malformed, hostile."""
    from supercav_casadi.params import default_model_path

    d.mkdir(parents=True, exist_ok=True)
    good_model = default_model_path()
    f = {"good_model": str(good_model)}
    (d / "bad.toml").write_text("this is = = not toml\n")
    (d / "empty.toml").write_text("")
    (d / "nan_path.toml").write_text("start = [nan, 0.0]\nheading_deg = 0.0\n[[segment]]\ntype = 'line'\n"
                                      "length = 100.0\n")
    (d / "nanhead_path.toml").write_text("heading_deg = nan\n[[segment]]\ntype = 'line'\nlength = 100.0\n")
    (d / "big_path.toml").write_text("".join("[[segment]]\ntype = 'line'\nlength = 1.0\n" for _ in range(10000)))
    (d / "long_path.toml").write_text("[[segment]]\ntype = 'line'\nlength = 1e300\n")
    (d / "short_path.toml").write_text("[[segment]]\ntype = 'line'\nlength = 5.0\n")
    (d / "binary.toml").write_bytes(bytes(range(256)) * 4)
    (d / "adir").mkdir(exist_ok=True)
    fifo = d / "fifo"
    if not fifo.exists():
        os.mkfifo(fifo)
    for k in ("bad", "empty", "nan_path", "nanhead_path", "big_path", "long_path", "short_path", "binary"):
        f[k] = str(d / f"{k}.toml")
    f.update(dir=str(d / "adir"), fifo=str(fifo), zero="/dev/zero", null="/dev/null", nope="/nope.toml",
             toolong="/tmp/" + "a" * 300 + ".toml", newline=str(d / "x\ny.toml"), nul_free_dash="-model.toml")
    return f


NUMBERS = ["0", "1", "-1", "2", "5", "20", "1000", "1e308", "-1e308", "1e-320", "1e400", "nan", "inf", "-inf",
           "0.5", "abc", "", " ", "1_000", "0x10", "4294967296", "1024", "3", "100"]


def _values(rng: random.Random, action, files: dict, tmp: Path, i: int) -> list[str]:
    """Values for one option (a list: nargs='+' gets several)."""
    dest = action.dest
    if action.choices is not None and rng.random() < 0.85:
        return [str(rng.choice(list(action.choices)))]
    if dest in ("out", "build_dir", "folder", "write"):
        pool = [str(tmp / f"o{i}" / "x"), str(tmp / f"o{i}"), "/", "/usr", "/etc", "/home", os.path.expanduser("~"),
                "", "-", "--x", files["fifo"], files["good_model"], "/proc/self", "a" * 300, "x\ny",
                "/dev/null", str(tmp / f"o{i}" / ("b" * 256)), "/nonexistent/deep/" + "c" * 10]
        return [rng.choice(pool)]
    if dest in ("model", "scenario", "path_file", "uncertainty"):
        keys = ["bad", "empty", "nan_path", "nanhead_path", "big_path", "long_path", "short_path", "binary", "dir",
                "fifo", "zero", "null", "nope", "toolong", "newline", "nul_free_dash"]
        if dest == "model":
            keys += ["good_model"] * 3
        return [files[rng.choice(keys)]]
    if dest == "scheduler":
        return [rng.choice(["local:1", "local:8", "local:0", "local:x", "local:1024", "", "tcp://", "nope",
                            "local:-1"])]
    if dest in ("params", "param"):
        return [rng.choice(["sigma", "C_x0", "nope", "", "m0", "delta_r_max", "x" * 1000])
                for _ in range(rng.randint(1, 3) if action.nargs == "+" else 1)]
    n = rng.randint(1, 3) if action.nargs == "+" else 1
    out = []
    for _ in range(n):
        r = rng.random()
        out.append(rng.choice(NUMBERS) if r < 0.9 else ("9" * rng.randint(50, 400) if r < 0.95 else "1e-" + "9" * 5))
    return out


#: Commands whose valid runs take minutes (a study, a compile): the fuzz mostly poisons them.
HEAVY = {"envelope", "codegen", "simulate", "sweep", "montecarlo", "robustness", "reproduce", "bench", "calibrate", "tune"}


def _poison(rng: random.Random, actions, files: dict) -> list[str]:
    bad_files = [files[k] for k in ("bad", "empty", "nan_path", "nanhead_path", "big_path", "long_path", "binary",
                                    "dir", "fifo", "zero", "null", "nope", "toolong", "newline")]
    menu = []
    for a in actions:
        if not a.option_strings:
            continue
        if a.dest in ("model", "scenario", "path_file", "uncertainty"):
            menu.append((a.option_strings[0], bad_files))
        elif a.dest in ("out", "build_dir"):
            menu.append((a.option_strings[0], ["/", "", "/usr", "/etc/x", "/home", "a" * 300, "/proc/1"]))
        elif a.dest in ("duration", "workers", "yaw_rate", "runs", "seed", "cases", "max_iter", "steps"):
            menu.append((a.option_strings[0], ["nan", "-1", "1e400", "abc", "0", "1024", "1e308", "-inf"]))
    if not menu:
        return []
    flag, values = rng.choice(menu)
    return [flag, rng.choice(values)]


def invocation(rng: random.Random, parser_subs: dict, files: dict, tmp: Path, i: int) -> list[str]:
    """One argv: a command, some of its options with fuzzed values, now and then a wrong flag or a huge value."""
    name = rng.choice(sorted(parser_subs))
    sub = parser_subs[name]
    actions = [a for a in sub._actions if a.dest != "help"]
    argv = [name]
    chosen = rng.sample(actions, k=min(len(actions), rng.randint(1, 5)))
    for a in chosen:
        if not a.option_strings:  # a positional
            argv += _values(rng, a, files, tmp, i)
            continue
        flag = a.option_strings[0]
        if a.nargs == 0:
            argv.append(flag)
        else:
            argv += [flag] + _values(rng, a, files, tmp, i)
    # the positional arguments, when required and not yet given
    for a in actions:
        if not a.option_strings and a.dest not in [c.dest for c in chosen] and rng.random() < 0.9:
            argv[1:1] = _values(rng, a, files, tmp, i)
    if name in HEAVY and rng.random() < 0.9:  # most heavy runs get one value sure to be refused
        argv += _poison(rng, actions, files)
    r = rng.random()
    if r < 0.03:
        argv.append("--no-such-flag")
    elif r < 0.05:
        argv += ["--out", "z" * 100000]  # a huge value (100 kB: below the kernel's limit of one exec argument)
    elif r < 0.07:
        argv.append("x\ny\nz")
    return argv


def _child(argv: list[str], work: Path, out: Path, err: Path, cache: Path) -> None:
    os.setpgid(0, 0)
    rc = 99
    try:
        resource.setrlimit(resource.RLIMIT_AS, (4 << 30, 4 << 30))
        work.mkdir(parents=True, exist_ok=True)
        os.chdir(work)
        os.environ["SUPERCAV_CACHE"] = str(cache)
        os.environ["MPLBACKEND"] = "Agg"
        fi = os.open(os.devnull, os.O_RDONLY)
        fo = os.open(out, os.O_WRONLY | os.O_CREAT | os.O_TRUNC)
        fe = os.open(err, os.O_WRONLY | os.O_CREAT | os.O_TRUNC)
        os.dup2(fi, 0)
        os.dup2(fo, 1)
        os.dup2(fe, 2)
        import sys

        # pytest's capture replaces sys.stdout/sys.stderr by objects of its own, not fds 1 and 2:
        # the child writes to the files through new streams on the redirected descriptors
        sys.stdin = open(0, "r", closefd=False)
        sys.stdout = open(1, "w", closefd=False)
        sys.stderr = open(2, "w", buffering=1, closefd=False)
        from supercav_casadi.cli import main

        rc = main(argv)
    except SystemExit as exc:
        rc = exc.code if isinstance(exc.code, int) else 98
    except BaseException:
        traceback.print_exc()
        rc = 97
    finally:
        try:
            import sys

            sys.stdout.flush()
            sys.stderr.flush()
        finally:
            os._exit(rc if isinstance(rc, int) and 0 <= rc < 256 else 96)


def run_one(argv: list[str], tmp: Path, i: int, timeout: float) -> dict:
    work, out, err, cache = tmp / f"w{i}", tmp / f"{i}.out", tmp / f"{i}.err", tmp / "cache"
    t0 = time.monotonic()
    pid = os.fork()
    if pid == 0:  # pragma: no cover - the child
        _child(argv, work, out, err, cache)
    status = None
    while time.monotonic() - t0 < timeout:
        done, status = os.waitpid(pid, os.WNOHANG)
        if done:
            break
        time.sleep(0.01)
    else:
        try:
            os.killpg(pid, signal.SIGKILL)
        except ProcessLookupError:
            pass
        os.waitpid(pid, 0)
        status = None
    rc = "timeout" if status is None else (os.WEXITSTATUS(status) if os.WIFEXITED(status)
                                           else f"signal {os.WTERMSIG(status)}")
    stderr = err.read_text(errors="replace") if err.exists() else ""
    return {"argv": argv, "rc": rc, "stderr": stderr, "seconds": time.monotonic() - t0, "work": str(work)}


def run_fuzz(n: int, seed: int, tmp: Path, timeout: float = 30.0) -> list[dict]:
    from supercav_casadi.cli.parser import build_parser

    import supercav_casadi.allocation.trim  # noqa: F401  (imported once here, not in every child)
    import supercav_casadi.cli.commands  # noqa: F401

    _, subs = build_parser()
    files = make_inputs(tmp / "inputs")
    rng = random.Random(seed)
    return [run_one(invocation(rng, subs, files, tmp, i), tmp, i, timeout) | {"i": i} for i in range(n)]


def problems(records: list[dict]) -> list[str]:
    """What breaks the promises: a traceback, an unknown exit code, a refusal of more than one line
    (but the usage for a flag error), a raw value echoed past 600 characters, an --out left by a refusal."""
    bad = []
    for r in records:
        err, rc, argv = r["stderr"], r["rc"], r["argv"]
        tag = f"#{r['i']} rc={rc} {[a[:60] for a in argv]}"
        if "Traceback" in err:
            bad.append(f"{tag}: traceback: {err.strip().splitlines()[-1][:200]}")
            continue
        if rc == "timeout":
            continue  # a run that was computing when the fuzz gave up on it (counted, not a failure here)
        if rc not in OK_CODES:
            bad.append(f"{tag}: exit {rc}: {err[-200:]!r}")
            continue
        lines = [ln for ln in err.splitlines() if ln.strip()]
        errors = [ln for ln in lines if "error:" in ln]
        if rc == 2:
            usage = any(ln.startswith("usage:") for ln in lines)
            if usage and not any(u in err for u in USAGE_ERRORS):
                bad.append(f"{tag}: usage block for a bad value: {errors[-1:]!r}")
            if len(errors) != 1:
                bad.append(f"{tag}: {len(errors)} error lines: {err[:300]!r}")
            if errors and len(errors[0]) > 600:
                bad.append(f"{tag}: error line of {len(errors[0])} chars")
            work = Path(r["work"])
            for left in (work.parent / f"o{r['i']}", work / "runs"):
                if left.exists():
                    bad.append(f"{tag}: refused but left {left.name}/ behind")
    return bad
