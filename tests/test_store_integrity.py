"""Study folders that are locked, checksummed and resumed exactly.

Two writers, a stale lock, edited/doubled/foreign/cut lines, damaged series, an edited manifest, wrongly
shaped contents, killed workers, a full disk and leftovers of a kill: each is one line, and a resume redoes
exactly the runs whose records are damaged or missing. The store API with synthetic rows, except for the
few tests that run ``supercav montecarlo`` (4-8 runs of 1-3 s) as a user would.
"""

from __future__ import annotations

import errno
import json
import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

from supercav_casadi.cli import main
from supercav_casadi.studies import batch, lock, records
from supercav_casadi.studies import runfolder as rf
from supercav_casadi.studies.store import REJECTED, ROWS, SERIES, StoreFull, StudyStore, read_study

from test_cli_report import needs_cc

RUNS = 5


def _man(**kw):
    return rf.manifest("test-study", {"seed": 1} | kw)


def _valid(i):
    return i in range(RUNS)


def _study(folder, series=(0,)):
    """Runs 0..4 (x = i / 10), run 0 with its series; the lines as written."""
    with StudyStore.open(folder, _man(), valid_id=_valid) as st:
        for i in range(RUNS):
            st.append(i, {"x": i / 10, "name": f"r{i}"}, {"a": np.full(4, float(i))} if i in series else None)
    return (folder / ROWS).read_bytes().splitlines(keepends=True)


def _reopen(folder):
    said = []
    st = StudyStore.open(folder, _man(), valid_id=_valid, progress=said.append)
    st.close()
    return st, said


def _rewrite(folder, lines):
    (folder / ROWS).write_bytes(b"".join(lines))


def _forge(rec) -> bytes:
    """A line with a right checksum around ``rec`` (a checksum is not a signature)."""
    return records.line(rec)


# ----------------------------------------------------------------- checksummed lines
def test_an_edited_number_is_named_by_its_line_and_only_that_run_is_redone(tmp_path):
    folder = tmp_path / "s"
    lines = _study(folder)
    lines[2] = lines[2].replace(b'"x":0.2', b'"x":0.25')  # run 2, line 3
    _rewrite(folder, lines)
    assert read_study(folder).problems == ["rows.jsonl line 3: its checksum does not match (edited or damaged), "
                                           "run 2: set aside"]  # a reader says so too, and writes nothing
    st, said = _reopen(folder)
    assert st.done_ids() == {0, 1, 3, 4}  # the lines after the damaged one are kept
    assert len(said) == 1 and said[0].endswith("rows.jsonl line 3: its checksum does not match (edited or "
                                               "damaged), run 2: set aside")
    rejected = [json.loads(x) for x in (folder / REJECTED).read_text().splitlines()]
    assert [(r["line"], r["text"].encode() + b"\n") for r in rejected] == [(3, lines[2])]  # kept, with why
    with StudyStore.open(folder, _man(), valid_id=_valid) as st:  # the table was rewritten without it
        assert st.problems == [] and st.done_ids() == {0, 1, 3, 4}
        st.append(2, {"x": 0.2, "name": "r2"})
    assert read_study(folder).rows[2] == {"x": 0.2, "name": "r2"}


def test_an_injected_second_line_for_a_run_is_a_doubled_run_redone(tmp_path):
    folder = tmp_path / "s"
    lines = _study(folder)
    _rewrite(folder, lines + [lines[1]])  # run 1 again (a second writer, a copied line)
    st, said = _reopen(folder)
    assert st.done_ids() == {0, 2, 3, 4}
    assert said == [f"{folder}: rows.jsonl lines 2, 6: run 1 recorded twice (a second writer, or a copied line): "
                    "every line of it set aside, the run is redone"]


def test_a_foreign_id_is_set_aside_naming_its_line(tmp_path):
    folder = tmp_path / "s"
    lines = _study(folder)
    forged = _forge({"id": 99, "attempt": 0, "series": None, "row": {"x": 9.9, "name": "r99"}})
    _rewrite(folder, lines[:2] + [forged] + lines[2:])
    st, said = _reopen(folder)
    assert st.done_ids() == set(range(RUNS))
    assert said == [f"{folder}: rows.jsonl line 3: run id 99 is not one of this study's runs, run 99: set aside"]


def test_a_truncated_last_line_is_reported_and_only_its_run_redone(tmp_path):
    folder = tmp_path / "s"
    lines = _study(folder)
    _rewrite(folder, lines[:-1] + [lines[-1][:40]])  # the kill came while writing run 4
    st, said = _reopen(folder)
    assert st.done_ids() == {0, 1, 2, 3}
    assert said == [f"{folder}: rows.jsonl line 5 (the last): cut short, its writer stopped mid-line, run 4: set aside"]
    assert (folder / ROWS).read_bytes() == b"".join(lines[:-1])


def test_a_deleted_or_damaged_series_is_redone_without_fresh(tmp_path):
    folder = tmp_path / "s"
    _study(folder, series=(0, 3))
    (folder / SERIES / "run_000000.npz").unlink()
    path3 = folder / SERIES / "run_000003.npz"
    data = bytearray(path3.read_bytes())
    data[len(data) // 2] ^= 0x01  # one bit
    path3.write_bytes(bytes(data))
    st, said = _reopen(folder)
    assert st.done_ids() == {1, 2, 4} and st.series_ids() == []
    assert said == [f"{folder}: series/run_000000.npz is missing (rows.jsonl line 1): run 0 is redone",
                    f"{folder}: series/run_000003.npz does not match the digest recorded with it (rows.jsonl "
                    "line 4): run 3 is redone"]
    with StudyStore.open(folder, _man(), valid_id=_valid) as st:  # the resume redoes exactly runs 0 and 3
        for i in sorted(set(range(RUNS)) - st.done_ids()):
            st.append(i, {"x": i / 10, "name": f"r{i}"}, {"a": np.full(4, float(i))})
    back = read_study(folder)
    assert back.problems == [] and sorted(back.rows) == list(range(RUNS)) and back.series_ids == [0, 3]
    assert list(back.rows) == list(range(RUNS))  # at the place of their first line
    assert np.array_equal(back.series(3)["a"], np.full(4, 3.0))


def test_a_damaged_series_added_later_costs_only_the_series(tmp_path):
    folder = tmp_path / "s"
    _study(folder, series=())
    with StudyStore.open(folder, _man(), valid_id=_valid) as st:
        st.add_series(2, {"a": np.ones(3)})
    (folder / SERIES / "run_000002.npz").write_bytes(b"PK\x03\x04 not what was written")
    st, said = _reopen(folder)
    assert st.done_ids() == set(range(RUNS)) and st.series_ids() == []  # the row stays; the series is made again
    assert said == [f"{folder}: series/run_000002.npz does not match the digest recorded with it (rows.jsonl "
                    "line 6): the series of run 2 is made again"]
    back = read_study(folder)  # a reader finds the record and checks the file when it loads it
    assert back.series_ids == [2]
    with pytest.raises(ValueError, match="run_000002.npz: missing or damaged"):
        back.series(2)


def test_a_reader_refuses_a_series_that_does_not_match_its_digest(tmp_path):
    folder = tmp_path / "s"
    _study(folder)
    rf.write_npz(folder / SERIES / "run_000000.npz", a=np.ones(4))  # a whole NPZ, but not the run's
    st = read_study(folder)
    assert st.series_ids == [0]  # the reader checks on load, without writing
    with pytest.raises(ValueError, match="run_000000.npz: missing or damaged .*digest recorded with it"):
        st.series(0)


def test_an_edited_manifest_is_refused_naming_the_field(tmp_path, capsys):
    folder = tmp_path / "s"
    _study(folder)
    man = json.loads((folder / rf.MANIFEST).read_text())
    man["config"]["seed"] = 2  # the configuration edited under its old hash
    (folder / rf.MANIFEST).write_text(json.dumps(man))
    with pytest.raises(rf.ManifestMismatch, match=r"manifest.json: edited: its configuration no longer matches "
                                                   r"its own hash \(seed 2 there, 1 here"):
        StudyStore.open(folder, _man())
    assert main(["report", str(folder)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "edited: its configuration no longer matches its own hash" in err[0]


# ----------------------------------------------------------------- wrongly shaped contents
@pytest.mark.parametrize("rec, why", [
    ({"id": [1], "attempt": 0, "series": None, "row": {"x": 1.0}}, "its id [1] is not a run id"),
    ({"id": 1, "attempt": 0, "series": None, "row": "x=1"}, "its row is a str, not a table of scalars"),
    ({"id": 1, "attempt": 0, "series": None, "row": {"x": [1, 2]}}, "its row value 'x' is not a scalar"),
    ({"id": 1, "series": None, "row": {"x": 1.0}}, "its attempt None is not a whole number >= 0"),
    ({"id": 1, "attempt": 0, "row": {"x": 1.0}}, "its fields ['attempt', 'id', 'row'] are not those of a run"),
    ({"id": 1, "attempt": 0, "series": True, "row": {"x": 1.0}}, "its series True is neither null nor the digest"),
])
def test_a_wrongly_shaped_line_is_one_line_even_with_a_right_checksum(tmp_path, rec, why):
    folder = tmp_path / "s"
    lines = _study(folder)
    _rewrite(folder, lines[:1] + [_forge(rec)] + lines[2:])  # line 2 (run 1) replaced
    st, said = _reopen(folder)
    assert st.done_ids() == {0, 2, 3, 4}
    assert len(said) == 1 and f"rows.jsonl line 2: {why}" in said[0], said


def test_a_line_that_is_not_a_json_object_is_one_line(tmp_path):
    folder = tmp_path / "s"
    lines = _study(folder)
    _rewrite(folder, lines[:1] + [b"[1, 2, 3]\n", b"\xff\xfe\n"] + lines[1:])
    st, said = _reopen(folder)
    assert st.done_ids() == set(range(RUNS))
    assert [s.split(": ", 1)[1] for s in said] == [
        "rows.jsonl line 2: no checksum (not a line this store wrote, or damaged): set aside",
        "rows.jsonl line 3: no checksum (not a line this store wrote, or damaged): set aside"]


def test_a_directory_inside_series_is_one_line_and_nothing_is_removed(tmp_path, capsys):
    folder = tmp_path / "s"
    _study(folder)
    (folder / SERIES / "notes").mkdir()
    (folder / SERIES / "notes" / "mine.txt").write_text("mine")
    with pytest.raises(ValueError, match=r"series/notes: a directory or special file where only series files "
                                         r"written by supercav belong; remove it"):
        StudyStore.open(folder, _man())
    assert (folder / SERIES / "notes" / "mine.txt").read_text() == "mine"
    assert not (folder / lock.LOCK).exists()  # a refused open lets go of the lock


def test_a_manifest_of_the_wrong_shape_is_one_line(tmp_path, capsys):
    folder = tmp_path / "s"
    _study(folder)
    for text in ("[1, 2]", '{"config": [1], "hash": "x"}', '{"config": {}, "hash": 5}', "{"):
        (folder / rf.MANIFEST).write_text(text)
        with pytest.raises(rf.ManifestMismatch, match="manifest.json: damaged"):
            StudyStore.open(folder, _man())
        assert main(["report", str(folder)]) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and "manifest.json: damaged" in err[0], err


def test_report_of_rows_of_the_right_form_but_not_of_the_study_is_one_line(tmp_path, capsys):
    folder = tmp_path / "mc"
    with StudyStore.open(folder, rf.manifest("montecarlo", {"layout": "store-1"})) as st:
        st.append(0, {"run": 0, "rmse_cross_track_m": 1.0})  # no max_cross_track_m
    assert main(["report", str(folder)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "its rows are not those of its study (KeyError: 'max_cross_track_m')" in err[0]


def test_a_folder_without_checksums_is_read_unverified_and_not_resumed(tmp_path):
    """An older version's folder: supercav report still reads it (unverified); the writer refuses it."""
    folder = tmp_path / "old"
    rf.prepare_study_folder(folder, _man())
    (folder / SERIES).mkdir()
    (folder / ROWS).write_text('{"id":0,"series":false,"row":{"x":0.5}}\n{"id":1,"series":false,"row":{"x":1.5}}\n')
    st = read_study(folder)
    assert st.rows == {0: {"x": 0.5}, 1: {"x": 1.5}} and not st.verified
    assert st.problems == [f"{folder / ROWS}: written without checksums (an older version): read unverified"]
    with pytest.raises(ValueError, match="written without checksums .* not resumed.* use --fresh"):
        StudyStore.open(folder, _man())
    with StudyStore.open(folder, _man(), fresh=True) as st:
        assert st.done_ids() == set()


# ----------------------------------------------------------------- the lock
def _hold(folder) -> subprocess.Popen:
    """Another process holding ``folder``'s lock (until killed)."""
    code = ("import sys, time; from supercav_casadi.studies import lock; lock.acquire(sys.argv[1]); "
            "print('held', flush=True); time.sleep(120)")
    p = subprocess.Popen([sys.executable, "-c", code, str(folder)], stdout=subprocess.PIPE, text=True)
    assert p.stdout.readline().strip() == "held"
    return p


def test_a_second_writer_is_refused_and_a_dead_ones_lock_taken_over(tmp_path):
    folder = tmp_path / "s"
    _study(folder)
    p = _hold(folder)
    try:
        with pytest.raises(lock.StudyLocked, match=rf"{folder}: in use by pid {p.pid} on .*, which holds study.lock"):
            StudyStore.open(folder, _man())
        assert lock.holder(folder)["pid"] == p.pid
        assert sorted(read_study(folder).rows) == list(range(RUNS))  # a reader needs no lock
    finally:
        p.send_signal(signal.SIGKILL)
        p.wait()
    assert json.loads((folder / lock.LOCK).read_text())["pid"] == p.pid  # the dead one's file is left
    assert lock.holder(folder) is None  # its process is gone: nobody is writing
    said = []
    with StudyStore.open(folder, _man(), progress=said.append) as st:
        assert json.loads((folder / lock.LOCK).read_text())["pid"] == os.getpid()
        assert st.done_ids() == set(range(RUNS))
    assert len(said) == 1 and said[0].startswith(f"{folder}: took over the lock of pid {p.pid} on ")
    assert said[0].endswith("which is no longer running (the kernel released its lock when it ended)")
    assert not (folder / lock.LOCK).exists()  # a clean exit removes it


def test_the_lock_is_reentrant_in_one_process_and_released_by_the_last_holder(tmp_path):
    folder = tmp_path / "s"
    lock.acquire(folder)  # as the CLI holds it for the whole command
    with StudyStore.open(folder, _man()) as st:
        st.append(0, {"x": 1.0})
    assert (folder / lock.LOCK).exists()  # still the command's
    lock.release_all()
    assert not (folder / lock.LOCK).exists()


def test_a_refused_second_command_is_one_line_exit_2(tmp_path):
    folder = tmp_path / "s"
    _study(folder)
    p = _hold(folder)
    try:
        r = subprocess.run([sys.executable, "-m", "supercav_casadi", "montecarlo", "--runs", "2", "--out", str(folder)],
                           capture_output=True, text=True, timeout=120)
    finally:
        p.send_signal(signal.SIGKILL)
        p.wait()
    assert r.returncode == 2, r.stderr
    err = r.stderr.strip().splitlines()
    assert len(err) == 1 and err[0].startswith(f"supercav: error: {folder}: in use by pid {p.pid} on "), err


@needs_cc
def test_two_montecarlo_commands_on_one_folder(tmp_path, build_dir):
    """The first holds the folder from its start; the second is refused in one line (exit 2) and
    leaves it untouched; once the first is done, the same command again runs nothing."""
    out = tmp_path / "mc"
    cmd = [sys.executable, "-m", "supercav_casadi", "montecarlo", "--runs", "6", "--duration", "3", "--workers", "1",
           "--out", str(out), "--build-dir", str(build_dir), "--no-figures"]
    first = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    t0 = time.monotonic()
    while not (out / lock.LOCK).exists() and first.poll() is None and time.monotonic() - t0 < 60:
        time.sleep(0.01)
    second = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
    assert first.wait(timeout=300) == 0, first.stderr.read()[-2000:]
    assert second.returncode == 2, second.stderr
    err = second.stderr.strip().splitlines()
    assert len(err) == 1 and f"{out}: in use by pid {first.pid}" in err[0], err
    ids = [json.loads(x)["id"] for x in (out / ROWS).read_text().splitlines()]
    assert ids == list(range(6))  # each run once
    again = subprocess.run(cmd + ["--json"], capture_output=True, text=True, timeout=300)
    assert again.returncode == 0, again.stderr[-2000:]
    assert "resuming, 6 of 6 runs already done" in again.stderr
    assert json.loads(again.stdout)["runs_this_call"] == 0
    assert not (out / lock.LOCK).exists()


# ----------------------------------------------------------------- leftovers, workers, a full disk
def test_leftovers_of_a_kill_are_cleaned_on_open(tmp_path):
    folder = tmp_path / "s"
    _study(folder)
    (folder / ".figures-abc123").mkdir()
    (folder / ".figures-abc123" / "montecarlo.png").write_bytes(b"\x89PNG half")
    (folder / ".summary.json.x1y2.tmp").write_text("{")
    (folder / "notes.txt").write_text("the user's")
    _reopen(folder)
    assert sorted(p.name for p in folder.iterdir()) == [rf.MANIFEST, "notes.txt", ROWS, SERIES]


def _suicidal(kill_at):
    def work(task):
        if task == kill_at:
            os.kill(os.getpid(), signal.SIGKILL)
        time.sleep(0.05)
        return {"x": float(task)}, None
    return work


class _Maker:  # a picklable make_worker
    def __init__(self, kill_at):
        self.kill_at = kill_at

    def __call__(self):
        return _suicidal(self.kill_at)


def test_killed_pool_workers_are_one_line_and_the_study_resumes(tmp_path):
    folder = tmp_path / "s"
    st = StudyStore.open(folder, _man())
    tasks = [(i, i) for i in range(12)]
    with pytest.raises(batch.WorkersLost, match=r"a local worker process died with \d+ task\(s\) unfinished .*"
                                                r"run the same command again to resume"):
        batch.run_batch(tasks, _Maker(kill_at=6), lambda i, r: st.append(i, *r), workers=2)
    st.close()
    got = read_study(folder)
    assert got.problems == [] and 0 < len(got.rows) < 12
    with StudyStore.open(folder, _man()) as st:  # the resume runs the rest, each once
        batch.run_batch([t for t in tasks if t[0] not in st.done_ids()], _Maker(kill_at=None),
                        lambda i, r: st.append(i, *r), workers=2)
    ids = [json.loads(x)["id"] for x in (folder / ROWS).read_text().splitlines()]
    assert sorted(ids) == list(range(12))
    assert read_study(folder).rows == {i: {"x": float(i)} for i in range(12)}


def test_a_full_disk_is_one_error_and_nothing_written_is_lost(tmp_path, monkeypatch):
    folder = tmp_path / "s"
    st = StudyStore.open(folder, _man())
    st.append(0, {"x": 0.0})
    real = os.write

    def full(fd, data):  # half the line goes out, then the disk is full
        real(fd, data[: len(data) // 2])
        raise OSError(errno.ENOSPC, "No space left on device")
    monkeypatch.setattr(os, "write", full)
    with pytest.raises(StoreFull, match=rf"{folder}: the disk is full \(No space left on device\) writing rows.jsonl; "
                                        r"the 1 runs recorded are kept"):
        st.append(1, {"x": 1.0})
    monkeypatch.setattr(rf, "write_npz", lambda *a, **k: (_ for _ in ()).throw(OSError(errno.ENOSPC, "full")))
    with pytest.raises(StoreFull, match="writing run_000002.npz"):
        st.append(2, {"x": 2.0}, {"a": np.ones(3)})
    monkeypatch.undo()
    st.close()
    st, said = _reopen(folder)
    assert said == [] and st.done_ids() == {0}  # no half line was left behind


@needs_cc
def test_a_full_disk_during_a_montecarlo_is_one_line_exit_3_and_it_resumes(tmp_path, build_dir, capsys, monkeypatch):
    out = tmp_path / "mc"
    args = ["montecarlo", "--runs", "4", "--duration", "1", "--workers", "1", "--out", str(out), "--build-dir",
            str(build_dir), "--no-figures"]
    real = os.write

    def write(fd, data):  # the disk fills as run 2's line goes out
        if bytes(data[:8]) == b'{"id":2,':
            raise OSError(errno.ENOSPC, "No space left on device")
        return real(fd, data)
    monkeypatch.setattr(os, "write", write)
    assert main(args) == 3
    err = capsys.readouterr().err.strip().splitlines()
    assert err[-1] == (f"supercav: failed: {out}: the disk is full (No space left on device) writing rows.jsonl; the "
                       "2 runs recorded are kept: free some space and run the same command again to resume")
    assert sorted(read_study(out).rows) == [0, 1]
    monkeypatch.undo()
    assert main(args) == 0
    assert "resuming, 2 of 4 runs already done" in capsys.readouterr().err
    assert sorted(read_study(out).rows) == [0, 1, 2, 3]


def test_report_of_a_folder_being_written_reads_only_its_whole_lines(tmp_path, capsys):
    folder = tmp_path / "s"
    lines = _study(folder)
    _rewrite(folder, lines[:3] + [lines[3][:30]])  # the writer is in the middle of run 3's line
    p = _hold(folder)
    try:
        assert main(["report", "--json", str(folder)]) == 0
    finally:
        p.send_signal(signal.SIGKILL)
        p.wait()
    out, err = capsys.readouterr()
    d = json.loads(out)
    assert d["rows"] == 3 and d["problems"] == [] and d["being_written_by"]["pid"] == p.pid
    assert err.strip().splitlines() == [f"{folder}: being written by pid {p.pid} on {d['being_written_by']['host']}: "
                                        "the runs finished so far"]
    assert (folder / ROWS).read_bytes() == b"".join(lines[:3] + [lines[3][:30]])  # a reader writes nothing


class _Slow:  # a picklable make_worker: each task takes 0.3 s
    def __call__(self):
        def work(task):
            time.sleep(0.3)
            return {"x": float(task)}, None
        return work


def test_every_dask_worker_killed_is_one_line_and_the_study_resumes(tmp_path):
    distributed = pytest.importorskip("distributed")
    import logging

    folder = tmp_path / "s"
    cluster = distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None,
                                       silence_logs=logging.CRITICAL)
    try:
        st = StudyStore.open(folder, _man())

        def on_result(i, r):
            st.append(i, *r)
            if len(st.done_ids()) == 1:  # both workers, and their nannies, at once
                with distributed.Client(cluster) as c:
                    pids = list(c.run(os.getpid).values())
                pids += [w.process.pid for w in cluster.workers.values()]
                for pid in pids:
                    os.kill(pid, signal.SIGKILL)
        with pytest.raises(batch.WorkersLost, match=r"the Dask cluster lost task .* \(\w+.*\); "
                                                    r"the finished runs are kept: run the same command again"):
            batch.run_batch([(i, i) for i in range(12)], _Slow(), on_result, scheduler=cluster.scheduler_address,
                            retries=1)
        st.close()
    finally:
        cluster.close()
    with StudyStore.open(folder, _man()) as st:  # resumed on the local executor: the rest, each once
        assert 1 <= len(st.done_ids()) < 12 and st.problems == []
        batch.run_batch([(i, i) for i in range(12) if i not in st.done_ids()], _Slow(),
                        lambda i, r: st.append(i, *r), workers=1)
    assert read_study(folder).rows == {i: {"x": float(i)} for i in range(12)}
