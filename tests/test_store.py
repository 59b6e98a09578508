"""The compact study store: read-back exactness, resume after a kill, refusals, size per run."""

from __future__ import annotations

import json
import math
import struct

import numpy as np
import pytest

from supercav_casadi.studies import engine, montecarlo as mc_study, runfolder as rf
from supercav_casadi.studies.options import RunOptions
from supercav_casadi.studies.series import (MAX_SERIES, SERIES_IF_FAILED, SERIES_NO, SERIES_YES, SeriesPlan,
                                            keep_series, wants_series)
from supercav_casadi.studies.store import ROWS, SERIES, DuplicateRun, SeriesMismatch, StudyStore, flatten, read_study

from test_studies import mc_scenario


def _man(**kw):
    return rf.manifest("test-study", {"seed": 1} | kw)


def _same(a, b) -> bool:
    """Equal values of the same type; floats bit for bit (NaN, -0.0)."""
    if type(a) is not type(b):
        return False
    if isinstance(a, float):
        return struct.pack("<d", a) == struct.pack("<d", b)
    return a == b


ROW = {"i": 3, "big": 2**53 + 1, "x": 0.1 + 0.2, "tiny": 5e-324, "neg0": -0.0, "nan": float("nan"),
       "inf": float("inf"), "minf": -float("inf"), "ok": True, "no": False, "name": "é,\"q\"\n", "none": None,
       "np_f": np.float64(1 / 3), "np_i": np.int32(-7), "np_b": np.bool_(True), "np_f32": np.float32(0.1)}
EXPECTED = {k: (v.item() if isinstance(v, np.generic) else v) for k, v in ROW.items()}


def test_rows_and_series_read_back_exactly_with_their_types(tmp_path):
    series = {"t": np.linspace(0, 1, 101), "x": np.random.default_rng(0).normal(size=(101, 12)),
              "k": np.arange(5, dtype=np.int32), "names": np.array(["u", "w", "q"]),
              "empty": np.zeros((0, 2))}
    with StudyStore.open(tmp_path / "s", _man()) as st:
        st.append(0, ROW, series)
        st.append("case-b.1", {"y": 1.5})
        st.append(7, {"y": float("nan")})
    back = read_study(tmp_path / "s")
    assert list(back.rows) == [0, "case-b.1", 7]  # the order written, ids with their types
    assert set(back.rows[0]) == set(EXPECTED)
    for k, v in EXPECTED.items():
        assert _same(back.rows[0][k], v), (k, back.rows[0][k], v)
    assert back.series_ids == [0]
    got = back.series(0)
    assert set(got) == set(series)
    for k, a in series.items():
        assert got[k].dtype == a.dtype and got[k].shape == a.shape and np.array_equal(got[k], a), k
    with pytest.raises(KeyError, match="kept no series"):
        back.series(7)
    assert back.manifest == _man()


def test_a_row_must_be_flat_scalars_and_an_id_is_an_int_or_a_plain_str(tmp_path):
    with StudyStore.open(tmp_path / "s", _man()) as st:
        with pytest.raises(TypeError, match="'theta'"):
            st.append(0, {"theta": {"m0": 1.0}})
        with pytest.raises(ValueError, match="run id"):
            st.append("a/b", {"x": 1})
        with pytest.raises(TypeError, match="run id"):
            st.append(1.0, {"x": 1})
        assert st.done_ids() == set()


def test_flatten_makes_nested_dicts_columns():
    assert flatten({"run": 1, "theta": {"m0": 25.0, "lim": {"r": 0.4}}, "ok": True}) == {
        "run": 1, "theta.m0": 25.0, "theta.lim.r": 0.4, "ok": True}


def test_an_id_twice_is_refused_also_after_reopening(tmp_path):
    with StudyStore.open(tmp_path / "s", _man()) as st:
        st.append(1, {"x": 1.0})
        with pytest.raises(DuplicateRun):
            st.append(1, {"x": 2.0})
    with StudyStore.open(tmp_path / "s", _man()) as st:
        assert st.done_ids() == {1}
        with pytest.raises(DuplicateRun):
            st.append(1, {"x": 3.0})
    assert read_study(tmp_path / "s").rows == {1: {"x": 1.0}}
    assert (tmp_path / "s" / ROWS).read_text().count("\n") == 1


def test_a_kill_loses_only_the_runs_in_flight(tmp_path):
    """What a SIGKILL can leave: a row line cut short, a series written without its row, a temporary file."""
    folder = tmp_path / "s"
    with StudyStore.open(folder, _man()) as st:
        st.append(0, {"x": 0.5}, {"a": np.ones(3)})
        st.append(1, {"x": 1.5})
    whole = (folder / ROWS).read_bytes()
    with open(folder / ROWS, "ab") as fh:
        fh.write(b'{"id":2,"series":true,"row":{"x":2.')  # the kill came mid-line
    rf.write_npz(folder / SERIES / "run_000002.npz", a=np.zeros(3))  # its series came first
    (folder / SERIES / ".run_000003.npz.x.tmp").write_bytes(b"PK")
    assert set(read_study(folder).rows) == {0, 1}  # a reader skips the cut line
    with StudyStore.open(folder, _man()) as st:
        assert st.done_ids() == {0, 1}
        assert (folder / ROWS).read_bytes() == whole  # the cut tail is gone, the whole lines untouched
        assert sorted(p.name for p in (folder / SERIES).iterdir()) == ["run_000000.npz"]
        st.append(2, {"x": 2.5}, {"a": np.full(3, 2.0)})
    back = read_study(folder)
    assert back.rows == {0: {"x": 0.5}, 1: {"x": 1.5}, 2: {"x": 2.5}}
    assert np.array_equal(back.series(2)["a"], np.full(3, 2.0))


def test_a_damaged_line_costs_only_its_own_run(tmp_path):
    folder = tmp_path / "s"
    with StudyStore.open(folder, _man()) as st:
        for i in range(3):
            st.append(i, {"x": float(i)})
    lines = (folder / ROWS).read_text().splitlines(keepends=True)
    (folder / ROWS).write_text(lines[0] + "{ damaged\n" + lines[2])
    with StudyStore.open(folder, _man()) as st:
        assert st.done_ids() == {0, 2}  # the line after the damaged one is kept


def test_a_damaged_kept_series_is_redone_not_refused(tmp_path):
    folder = tmp_path / "s"
    with StudyStore.open(folder, _man()) as st:
        st.append(0, {"x": 0.5}, {"a": np.ones(3)})
    (folder / SERIES / "run_000000.npz").write_bytes(b"PK\x03\x04 truncated")
    said = []
    with StudyStore.open(folder, _man(), progress=said.append) as st:
        assert st.done_ids() == set() and st.series_ids() == []
    assert len(said) == 1 and "series/run_000000.npz does not match the digest" in said[0], said
    assert "run 0 is redone" in said[0] and not (folder / SERIES / "run_000000.npz").exists()


def test_another_studys_folder_is_refused_and_fresh_starts_over(tmp_path):
    folder = tmp_path / "s"
    with StudyStore.open(folder, _man()) as st:
        st.append(0, {"x": 0.5}, {"a": np.ones(3)})
    with pytest.raises(rf.ManifestMismatch, match="seed 1 there, 2 here"):
        StudyStore.open(folder, _man(seed=2))
    with StudyStore.open(folder, _man(seed=2), fresh=True) as st:
        assert st.done_ids() == set()
    assert read_study(folder).rows == {} and not list((folder / SERIES).iterdir())
    (tmp_path / "other").mkdir()
    (tmp_path / "other" / "x.txt").write_text("not a study")
    with pytest.raises(rf.ManifestMismatch, match="not empty"):
        StudyStore.open(tmp_path / "other", _man(), fresh=True)


def test_keep_series_policies():
    assert [keep_series("first,failed", f, x) for f, x in ((1, 0), (0, 1), (0, 0))] == [True, True, False]
    assert [keep_series("first", f, x) for f, x in ((1, 0), (0, 1))] == [True, False]
    assert [keep_series("failed", f, x) for f, x in ((1, 0), (0, 1))] == [False, True]
    assert keep_series("all", False, False) and not keep_series("none", True, True)
    with pytest.raises(ValueError, match="--keep-series"):
        keep_series("some", True, True)


def test_bytes_per_run_meet_the_size_targets(tmp_path, model, build_dir):
    """A short Monte Carlo (1 s runs, every series kept) measured and scaled: per-run row cost and
    per-step series cost. Targets: the 50-run Section 4.3 Monte Carlo (21 s runs, the first
    series kept) <= 30 MB; a 10,000-run study <= 200 MB with the default policy however many runs
    fail (first,failed within --max-series 10: 10 series)."""
    out = tmp_path / "mc"
    runs = 3
    s = mc_study.montecarlo(model, mc_scenario(),
                            RunOptions(out, workers=1, build_dir=build_dir, keep="all", figures=False), runs=runs)
    assert s["kept_series"] == [0, 1, 2]
    row_bytes = (out / ROWS).stat().st_size / runs
    steps = len(read_study(out).series(0)["t"])
    series_bytes = np.mean([p.stat().st_size for p in (out / SERIES).iterdir()])
    per_step = series_bytes / steps
    manifest = (out / rf.MANIFEST).stat().st_size
    steps_43 = 21001  # the Section 4.3 path at V = 75 m/s: 21 s at dt = 1 ms
    series_43 = per_step * steps_43
    assert row_bytes < 1500, row_bytes  # about 0.8 kB
    assert 100 < per_step < 600, per_step  # 71 float64 a step, compressed: about 430 B
    mc50 = manifest + 50 * row_bytes + 1 * series_43
    n_series = len(SeriesPlan().chosen(10_000, range(10_000)))  # every run failed: the bound holds
    assert n_series == MAX_SERIES == 10
    big = manifest + 10_000 * row_bytes + n_series * series_43
    assert mc50 <= 30e6, mc50
    assert big <= 200e6, big
    for f in out.iterdir():  # the folder holds the store, the table and the summary only
        assert f.name in {rf.MANIFEST, ROWS, SERIES, "montecarlo.csv", "summary.json", engine.WALL_TIME}, f.name
    summ = json.loads((out / "summary.json").read_text())
    assert math.isfinite(summ["mean_max_cross_track_m"])


# ------------------------------------------------------------------ the bound on the kept series
def test_series_plan_keeps_the_smallest_failed_ids_within_the_bound():
    """Hand cases: runs 0..9, runs 2, 3, 5, 8, 9 failed (and run 0 in the second set)."""
    failed = [9, 3, 8, 2, 5]  # in any order: the choice is by id
    p = SeriesPlan("first,failed", 3)
    assert [p.phase1(i) for i in range(3)] == [SERIES_YES, SERIES_NO, SERIES_NO]
    assert p.chosen(10, failed) == [0, 2, 3]  # run 0 and the 2 smallest failed ids: 3 in all
    assert p.chosen(10, [0, *failed]) == [0, 2, 3]  # run 0 failed: counted once
    assert SeriesPlan("failed", 3).chosen(10, failed) == [2, 3, 5]
    assert SeriesPlan("first,failed", 10).chosen(10, failed) == [0, 2, 3, 5, 8, 9]  # fewer failed than the bound
    assert SeriesPlan("first", 3).chosen(10, failed) == [0]
    assert SeriesPlan("none", 3).chosen(10, failed) == [] and SeriesPlan("none", 3).phase1(0) == SERIES_NO
    a = SeriesPlan("all", 3)
    assert [a.phase1(i) for i in (0, 2, 3)] == [SERIES_YES, SERIES_YES, SERIES_NO] and a.chosen(10, failed) == [0, 1, 2]
    assert p.chosen(4, failed) == [0, 2, 3] and p.chosen(3, failed) == [0, 2]  # ids beyond runs never chosen
    # a smaller study's choice is within a larger one's (a Monte Carlo extended keeps its series)
    assert set(p.chosen(4, failed)) <= set(p.chosen(10, failed))
    # no bound: failed runs keep their series as they finish (no re-run), all keeps every run
    u = SeriesPlan("first,failed", 0)
    assert [u.phase1(i) for i in (0, 1)] == [SERIES_YES, SERIES_IF_FAILED] and u.chosen(10, failed) == [0, 2, 3, 5, 8, 9]
    assert SeriesPlan("all", 0).phase1(10**6) == SERIES_YES
    assert wants_series(SERIES_IF_FAILED, True) and not wants_series(SERIES_IF_FAILED, False)
    # the default bound: 10,000 runs, 60 % failing, keep 10
    assert len(SeriesPlan().chosen(10_000, range(0, 10_000, 5))) == MAX_SERIES == 10


@pytest.mark.parametrize("bad", [-1, 1.5, "3", True, None])
def test_a_bad_bound_is_refused_naming_the_flag(bad):
    with pytest.raises(ValueError, match="--max-series"):
        SeriesPlan("first,failed", bad)
    with pytest.raises(ValueError, match="--keep-series"):
        SeriesPlan("every", 3)


@pytest.mark.parametrize("command", ["montecarlo", "robustness", "reproduce"])
@pytest.mark.parametrize("value, words", [("-1", "--max-series: -1 must be >= 0"),
                                          ("1.5", "--max-series: '1.5' is not a whole number"),
                                          ("ten", "--max-series: 'ten' is not a whole number")])
def test_the_cli_refuses_a_bad_max_series_in_one_line(tmp_path, capsys, command, value, words):
    from supercav_casadi.cli import main

    out = tmp_path / "o"
    assert main([command, "--out", str(out), "--max-series", value]) == 2
    err = capsys.readouterr().err
    assert "Traceback" not in err
    assert [ln for ln in err.splitlines() if "error" in ln] == [f"supercav {command}: error: argument {words}"]
    assert not out.exists() or not any(out.iterdir())


def test_a_series_added_later_reads_back_and_is_checked_against_its_row(tmp_path):
    folder = tmp_path / "s"
    with StudyStore.open(folder, _man()) as st:
        st.append(0, {"x": 0.5, "nan": float("nan"), "wall_time_s": 0.1}, {"a": np.ones(3)})
        st.append(1, {"x": 1.5, "nan": float("nan"), "wall_time_s": 0.2})
        st.append(2, {"x": -0.0, "nan": 1.0, "wall_time_s": 0.3})
        assert st.series_ids() == [0]
        with pytest.raises(KeyError, match="append its row first"):
            st.add_series(3, {"a": np.zeros(3)})
        with pytest.raises(DuplicateRun, match="already has its series"):
            st.add_series(0, {"a": np.zeros(3)})
        # the re-run's row must be the stored one, bit for bit (NaN is NaN; -0.0 is not 0.0), wall time aside
        with pytest.raises(SeriesMismatch, match="run 2 re-run .* x: -0.0 stored, 0.0 now"):
            st.add_series(2, {"a": np.zeros(3)}, row={"x": 0.0, "nan": 1.0, "wall_time_s": 9.0}, ignore=("wall_time_s",))
        assert not (folder / SERIES / "run_000002.npz").exists()  # nothing written for a mismatch
        st.add_series(1, {"a": np.full(3, 7.0)}, row={"x": 1.5, "nan": float("nan"), "wall_time_s": 5.0},
                      ignore=("wall_time_s",))
        assert st.series_ids() == [0, 1] and np.array_equal(st.series(1)["a"], np.full(3, 7.0))
    back = read_study(folder)
    assert back.series_ids == [0, 1] and list(back.rows) == [0, 1, 2]
    assert np.array_equal(back.series(1)["a"], np.full(3, 7.0))
    last = json.loads((folder / ROWS).read_text().splitlines()[-1])
    assert {k: last[k] for k in ("id", "attempt", "kind")} == {"id": 1, "attempt": 0, "kind": "series"}
    assert last["series"] == rf.file_digest(folder / SERIES / "run_000001.npz")
    with StudyStore.open(folder, _man()) as st:  # reopened: the added series is known
        assert st.series_ids() == [0, 1] and st.done_ids() == {0, 1, 2}
        with pytest.raises(DuplicateRun):
            st.add_series(1, {"a": np.zeros(3)})


def test_a_kill_while_adding_series_loses_only_the_series_in_flight(tmp_path):
    """What a SIGKILL during the re-runs can leave: a series file without its record, a series record
    cut short, a temporary file; and a series record naming no stored run is damage, not a series."""
    folder = tmp_path / "s"
    with StudyStore.open(folder, _man()) as st:
        for i in range(3):
            st.append(i, {"x": float(i)})
        st.add_series(1, {"a": np.ones(3)})
    whole = (folder / ROWS).read_bytes()
    rf.write_npz(folder / SERIES / "run_000002.npz", a=np.zeros(3))  # written, its record never came
    with open(folder / ROWS, "ab") as fh:
        fh.write(b'{"id":2,"kind":"ser')
    (folder / SERIES / ".run_000002.npz.x.tmp").write_bytes(b"PK")
    assert read_study(folder).series_ids == [1]
    with StudyStore.open(folder, _man()) as st:
        assert (folder / ROWS).read_bytes() == whole
        assert sorted(p.name for p in (folder / SERIES).iterdir()) == ["run_000001.npz"]
        assert st.series_ids() == [1] and st.done_ids() == {0, 1, 2}
        st.add_series(2, {"a": np.full(3, 2.0)})
    assert read_study(folder).series_ids == [1, 2]
    with open(folder / ROWS, "ab") as fh:  # damage: a series of a run never stored, then a row
        fh.write(b'{"id":7,"kind":"series"}\n{"id":3,"series":false,"row":{"x":3.0}}\n')
    with StudyStore.open(folder, _man()) as st:
        assert st.done_ids() == {0, 1, 2} and st.series_ids() == [1, 2]


def test_a_superseded_run_can_then_get_its_series_and_no_row_after_it(tmp_path):
    """The two later records together: a new attempt of a run (supersede), then its series added;
    a run line of that id after its series is damage (a run with a series is finished)."""
    folder = tmp_path / "s"
    with StudyStore.open(folder, _man()) as st:
        st.append(0, {"x": 0.0})
        st.append(1, {"x": 1.0})
        st.supersede(0, {"x": 0.5})
        st.add_series(0, {"a": np.ones(2)}, row={"x": 0.5})
    back = read_study(folder)
    assert back.rows == {0: {"x": 0.5}, 1: {"x": 1.0}} and list(back.rows) == [0, 1] and back.series_ids == [0]
    with open(folder / ROWS, "ab") as fh:
        fh.write(b'{"id":0,"series":false,"row":{"x":9.0}}\n')
    with StudyStore.open(folder, _man()) as st:
        assert st.rows() == {0: {"x": 0.5}, 1: {"x": 1.0}} and st.series_ids() == [0]
