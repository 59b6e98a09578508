"""The compiled-code cache's folders (supercav_casadi.verify, supercav_casadi.build): private
(0700 under any umask; one writable by others, of another user or under a writable parent
refused in one line), no path taken as a compiler option, and a full disk (OSError(ENOSPC),
nothing half-written; one line and exit 3 from the CLI).

The CLI tests run ``supercav simulate`` as a subprocess on a copy of one cache built once for
the session (tests/cache_helpers.py), with no C compiler on PATH. Loading only verified
libraries: test_verified_load.py.
"""

from __future__ import annotations

import errno
import json
import os
import stat
import subprocess
import sys
from pathlib import Path

import pytest
from cache_helpers import SIM, built_cache, cache, check_sample, one_line, run_cli, sample_fn  # noqa: F401

from supercav_casadi import build, verify

pytestmark = pytest.mark.skipif(build.find_c_compiler() is None, reason="needs a C compiler")


# --- folders ---------------------------------------------------------------------------
def test_cache_folders_are_0700_under_umask_000(tmp_path, monkeypatch):
    monkeypatch.setenv("SUPERCAV_CACHE", str(tmp_path / "a" / "b" / "cache"))
    old = os.umask(0)
    try:
        folder = build.cache_folder("closed_loop")
        _, lib = build.build_function(sample_fn(2.0), tmp_path / "bd" / "x")
    finally:
        os.umask(old)
    for d in (tmp_path / "a", tmp_path / "a" / "b", folder.parent, folder, tmp_path / "bd", lib.parent):
        assert stat.S_IMODE(d.stat().st_mode) == 0o700, d


@pytest.mark.parametrize("mode", [0o777, 0o770, 0o702, 0o1777])
def test_cache_writable_by_others_is_refused(tmp_path, mode):
    d = tmp_path / "shared"
    d.mkdir()
    d.chmod(mode)
    with pytest.raises(ValueError, match="writable by group or others") as exc:
        build.compile_function(sample_fn(2.0), d)
    assert str(d) in str(exc.value) and "\n" not in str(exc.value)
    assert list(d.iterdir()) == []


def test_cache_of_another_user_is_refused(tmp_path):
    if os.geteuid() != 0:
        pytest.skip("chown to another uid needs root")
    d = tmp_path / "theirs"
    d.mkdir(mode=0o700)
    os.chown(d, 65534, 65534)  # nobody
    with pytest.raises(ValueError, match="owned by uid 65534, not by you"):
        build.compile_function(sample_fn(2.0), d)


def test_folder_under_a_writable_parent_is_refused(tmp_path):
    parent = tmp_path / "open"
    parent.mkdir()
    parent.chmod(0o777)  # no sticky bit: anyone could swap the folder below
    with pytest.raises(ValueError, match="the folder above it"):
        verify.secure_folder(parent / "cache", "--build-dir")
    parent.chmod(0o1777)  # sticky (like /tmp): a folder of one's own below it is fine
    assert verify.secure_folder(parent / "cache", "--build-dir") == parent / "cache"
    parent.chmod(0o775)  # group-writable: fine only when the group is the owner's private group
    st = parent.stat()
    if verify._private_group(st.st_gid, st.st_uid):
        assert verify.secure_folder(parent / "cache2", "--build-dir") == parent / "cache2"
    else:
        with pytest.raises(ValueError, match="the folder above it"):
            verify.secure_folder(parent / "cache2", "--build-dir")


def test_build_dir_starting_with_a_dash_is_a_folder(tmp_path, monkeypatch):
    """No path reaches the compiler as an option: ``-x`` is a folder called ``-x``."""
    monkeypatch.chdir(tmp_path)
    f, lib = build.build_function(sample_fn(2.0), "-x")
    assert lib.parent == tmp_path / "-x" and lib.is_file()
    check_sample(f, 2.0)
    assert verify.secure_folder("-o", "--build-dir") == tmp_path / "-o"
    with pytest.raises(ValueError, match="empty path"):
        verify.secure_folder("", "--build-dir")


# --- a full disk -----------------------------------------------------------------------
def _tmpfs(d: Path, size: str) -> Path:
    d.mkdir()
    if subprocess.run(["mount", "-t", "tmpfs", "-o", f"size={size},mode=0700", "tmpfs", str(d)],
                      capture_output=True).returncode != 0:
        pytest.skip("cannot mount a tmpfs here (needs root)")
    return d


@pytest.fixture
def small_tmpfs(tmp_path):
    """A 160 kB tmpfs."""
    yield _tmpfs(tmp_path / "tmpfs", "160k")
    subprocess.run(["umount", str(tmp_path / "tmpfs")], check=False)


@pytest.fixture
def run_tmpfs(tmp_path):
    """An 800 kB tmpfs: room for a 0.5 s run's numbers (about 0.56 MB), not for its figures (about 1 MB)."""
    yield _tmpfs(tmp_path / "tmpfs", "800k")
    subprocess.run(["umount", str(tmp_path / "tmpfs")], check=False)


def _fill(folder: Path, leave: int = 0) -> None:
    """Fill the file system of ``folder`` up to ``leave`` bytes."""
    with open(folder / "ballast", "wb") as fh:
        try:
            while True:
                s = os.statvfs(folder)
                room = s.f_bavail * s.f_frsize - leave
                if room <= 0:
                    break
                fh.write(b"\0" * min(room, 1 << 16))
                fh.flush()
        except OSError as exc:
            assert exc.errno == errno.ENOSPC


@pytest.mark.parametrize("leave", [0, 12_000])
def test_full_disk_while_compiling_is_enospc_and_leaves_nothing(small_tmpfs, leave):
    """No room for the C (``leave`` 0) or for the library (12 kB: the C fits, the library
    does not): OSError(ENOSPC), never a compiler error; no library, no record, no temporary."""
    cache = small_tmpfs / "cache"
    cache.mkdir(mode=0o700)
    _fill(small_tmpfs, leave)
    with pytest.raises(OSError) as exc:
        build.compile_function(sample_fn(2.0), cache)
    assert exc.value.errno == errno.ENOSPC
    assert list(cache.iterdir()) == []


def test_enospc_anywhere_is_one_line_exit_3(monkeypatch, capsys, tmp_path):
    """The CLI's one line for a full disk, from a write anywhere (here: the build folder check)."""
    from supercav_casadi.cli import main

    def full(*a, **k):
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC), str(tmp_path / "x"))

    monkeypatch.setattr(verify, "secure_folder", full)
    assert main(SIM + ["--build-dir", str(tmp_path / "bd"), "--out", str(tmp_path / "run")]) == 3
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "no space left on the device" in err and str(tmp_path / "x") in err


@pytest.mark.parametrize("how", ["world-writable", "group-writable", "other-user", "subfolder-writable"])
def test_cli_refuses_an_unsafe_cache(cache, tmp_path, how):
    target = cache
    if how == "world-writable":
        cache.chmod(0o777)
    elif how == "group-writable":
        cache.chmod(0o770)
    elif how == "subfolder-writable":
        target = cache / "closed_loop"
        target.chmod(0o777)
    else:
        if os.geteuid() != 0:
            pytest.skip("chown to another uid needs root")
        os.chown(cache, 65534, 65534)
    r = run_cli(SIM + ["--out", str(tmp_path / "run")], cache, compiler=False)
    one_line(r, 2, str(target))


def test_cli_build_dir_starting_with_a_dash(cache, tmp_path):
    """``--build-dir=-x`` is the folder ``-x`` (checked like any other: here refused,
    because it is writable by others, which proves the path was not taken as an option)."""
    (tmp_path / "-x").mkdir()
    (tmp_path / "-x").chmod(0o777)
    r = subprocess.run([sys.executable, "-m", "supercav_casadi", *SIM, "--build-dir=-x", "--out", "run"],
                       cwd=tmp_path, env=dict(os.environ, SUPERCAV_CACHE=str(cache)), capture_output=True,
                       text=True, timeout=600)
    one_line(r, 2, "--build-dir", str(tmp_path / "-x"), "writable by group or others")


def test_cli_full_disk_while_writing_figures(cache, run_tmpfs):
    """The run folder on a disk that fills while the figures are drawn: one line, exit 3;
    the numbers written before are kept, no PNG under its final name, no temporary folder left."""
    out = run_tmpfs / "run"
    r = run_cli(SIM[:-1] + ["--out", str(out)], cache, compiler=False)
    one_line(r, 3, "no space left on the device")
    assert (out / "summary.json").is_file() and json.loads((out / "summary.json").read_text())
    assert not list(out.glob("*.png")) and not list(out.glob(".figures-*"))
