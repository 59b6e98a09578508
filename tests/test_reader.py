"""A study folder read as data (studies/reader.py), and rows.jsonl as standard JSON.

The study of this module (:func:`make_study`) is a real 6-run robustness study of the
steady 20 deg/s circle for 1 s (the compiled loop the other robustness tests build), its
pass/fail limit on the max cross-track set between the runs' values (0.12 m: run 0 reaches
0.1198 m, the others 0.124 to 1.03 m) so that some runs pass and some fail, at most 2 kept series (run 0
and the first failed run), and one run without a series superseded by a second attempt
whose row has NaN and infinite values.
"""

from __future__ import annotations

import hashlib
import json
import math
import shutil
import struct

import numpy as np
import pytest

from supercav_casadi.cli import main
from supercav_casadi.layout import DEFLECTIONS, STATE
from supercav_casadi.simulation.closed_loop import LOG
from supercav_casadi.studies import reader as reader_mod, runfolder as rf
from supercav_casadi.studies.reader import read_study
from supercav_casadi.studies.records import ROWS
from supercav_casadi.studies.row_units import STUDY_COLUMNS, undeclared
from supercav_casadi.studies.store import StudyStore, read_study as read_store

HAVE_CC = (shutil.which("gcc") or shutil.which("cc")) is not None
needs_cc = pytest.mark.skipif(not HAVE_CC, reason="the study runs the compiled fast path: needs gcc or cc")

SUPERSEDED = 5  # the run given a second attempt
NONFINITE = {"max_allocation_residual": math.nan, "final_yaw_rate_deg_s": math.inf,
             "longest_saturation_s": -math.inf}


def make_study(out, build_dir):
    """The module's study (see the module docstring) into ``out``; returns ``out``."""
    args = ["robustness", "--maneuver", "circle", "--yaw-rate", "20", "--duration", "1", "--runs", "6",
            "--workers", "1", "--max-cross-track", "0.12", "--max-series", "2", "--out", str(out),
            "--build-dir", str(build_dir)]
    assert main(args) == 0
    man = rf.read_json(out / "manifest.json")
    with StudyStore.open(out, man) as st:
        row = st.rows()[SUPERSEDED]
        st.supersede(SUPERSEDED, row | NONFINITE | {"wall_time_s": row["wall_time_s"] + 1.0})
    return out


@pytest.fixture(scope="module")
def study(tmp_path_factory, build_dir):
    if not HAVE_CC:
        pytest.skip("the study runs the compiled fast path: needs gcc or cc")
    return make_study(tmp_path_factory.mktemp("reader") / "rob", build_dir)


def same(a, b) -> bool:
    """Equal values of the same type; floats bit for bit."""
    if isinstance(a, float) and isinstance(b, float):
        return struct.pack("<d", a) == struct.pack("<d", b) or (math.isnan(a) and math.isnan(b))
    return type(a) is type(b) and a == b


def strict(line: str):
    """json.loads that refuses NaN, Infinity and -Infinity, as JSON.parse does."""
    def refuse(c):
        raise ValueError(f"non-standard JSON token {c}")
    return json.loads(line, parse_constant=refuse)


# ----------------------------------------------------------------- rows.jsonl as standard JSON
def test_a_row_with_nan_and_inf_is_standard_json_and_reads_back_bit_exactly(tmp_path):
    man = rf.manifest("test-study", {"seed": 1})
    row = {"a": math.nan, "b": math.inf, "c": -math.inf, "d": -0.0, "e": 5e-324, "f": None, "g": "nan"}
    with StudyStore.open(tmp_path / "s", man) as st:
        st.append(0, row)
        st.append(1, {"a": 1.0})
    lines = (tmp_path / "s" / ROWS).read_text().splitlines()
    recs = [strict(x) for x in lines]
    assert recs[0]["row"]["a"] is None and recs[0]["nonfinite"] == {"a": "nan", "b": "inf", "c": "-inf"}
    assert "nonfinite" not in recs[1]
    back = read_store(tmp_path / "s").rows[0]
    assert set(back) == set(row) and all(same(back[k], v) for k, v in row.items()), back
    assert back["f"] is None and back["g"] == "nan"  # a null stays null, the text "nan" stays text


def test_an_older_store_with_bare_nan_tokens_is_read_verified_and_resumed(tmp_path):
    """The lines of the previous version: bare NaN and Infinity, the checksum over those bytes."""
    folder = tmp_path / "old"
    folder.mkdir()
    man = rf.manifest("test-study", {"seed": 1})
    rf.write_json(folder / "manifest.json", man)
    body = json.dumps({"id": 0, "attempt": 0, "series": None, "row": {"x": math.nan, "y": -math.inf}},
                      allow_nan=True, separators=(",", ":"))
    assert "NaN" in body and "-Infinity" in body
    sha = hashlib.sha256(body.encode()).hexdigest()
    (folder / ROWS).write_text(f'{body[:-1]},"sha256":"{sha}"}}\n')
    st = read_store(folder)
    assert st.verified and not st.problems
    assert math.isnan(st.rows[0]["x"]) and st.rows[0]["y"] == -math.inf
    with StudyStore.open(folder, man) as s:
        assert s.done_ids() == {0} and not s.problems
        s.append(1, {"x": math.inf})
    lines = (folder / ROWS).read_text().splitlines()
    assert lines[0] == f'{body[:-1]},"sha256":"{sha}"}}'  # the old line kept as written
    strict(lines[1])
    assert read_store(folder).rows[1] == {"x": math.inf}


def test_a_nonfinite_field_that_names_no_null_is_set_aside(tmp_path):
    man = rf.manifest("test-study", {"seed": 1})
    folder = tmp_path / "s"
    with StudyStore.open(folder, man):
        pass
    for i, nf in enumerate(({"x": "nan"}, {"y": "nan"}, {"x": "NaN"})):  # x not null; no y; an unknown name
        body = json.dumps({"id": i, "attempt": 0, "series": None, "row": {"x": 1.0} if i == 0 else {"x": None},
                           "nonfinite": nf}, separators=(",", ":"))
        sha = hashlib.sha256(body.encode()).hexdigest()
        with open(folder / ROWS, "a") as fh:
            fh.write(f'{body[:-1]},"sha256":"{sha}"}}\n')
    st = read_store(folder)
    assert st.rows == {} and len(st.problems) == 3 and all("nonfinite" in p for p in st.problems), st.problems


@needs_cc
def test_every_line_of_a_study_with_nan_rows_is_standard_json(study):
    pd = pytest.importorskip("pandas")
    lines = (study / ROWS).read_text().splitlines()
    recs = [strict(x) for x in lines]
    assert any("nonfinite" in r for r in recs)
    df = pd.read_json(study / ROWS, lines=True)
    assert len(df) == len(lines)


# ----------------------------------------------------------------- read_study
@needs_cc
def test_read_study_holds_the_rows_in_force_in_run_order(study):
    data = read_study(study)
    store = read_store(study)
    assert list(data.rows) == list(range(6))
    for i in range(6):
        assert data.rows[i].keys() == store.rows[i].keys()
        assert all(same(data.rows[i][k], v) for k, v in store.rows[i].items()), i
    raw = [strict(x) for x in (study / ROWS).read_text().splitlines()]
    assert sum(1 for r in raw if r["id"] == SUPERSEDED and "row" in r) == 2  # two attempts stored
    r5 = data.rows[SUPERSEDED]  # the second is in force, once
    assert math.isnan(r5["max_allocation_residual"]) and r5["final_yaw_rate_deg_s"] == math.inf
    assert r5["longest_saturation_s"] == -math.inf
    passed = [r["passed"] for r in data.rows.values()]
    assert any(passed) and not all(passed), passed  # the limit lies between the runs' values
    first_failed = min(i for i, r in data.rows.items() if not r["passed"] and i != 0)
    assert data.series_ids == [0, first_failed]  # --max-series 2: run 0 and the first failed run
    assert data.study == "robustness" and data.verified and not data.problems


@needs_cc
def test_every_row_column_of_the_stored_studies_has_a_declared_unit(study):
    data = read_study(study)
    assert undeclared("robustness", data.rows.values(), data.manifest) == []
    assert data.columns["max_cross_track_m"].unit == "m" and data.columns["params.m0"].unit == "kg"
    assert data.columns["params.delta_r_max"].unit == "deg"  # the uncertainty file's unit
    for study_name, cols in STUDY_COLUMNS.items():
        for c in cols.values():
            assert c.doc and (c.unit or c.name in ("controller", "guidance", "disturbance", "disturbance_units",
                                                   "stopped", "error", "reasons", "axis", "binding", "status")), \
                (study_name, c)


@needs_cc
@pytest.mark.parametrize("kind", ["montecarlo", "sweep"])
def test_the_other_stored_studies_rows_have_declared_units(kind, tmp_path, build_dir):
    """The tiny studies of tests/test_cli_report.py (their compiled loops are shared in the session's
    build folder): every key their rows hold is declared, and the series signals are the layouts'."""
    from test_cli_report import batch_args

    out = tmp_path / kind
    assert main(batch_args(kind, out, build_dir)) == 0
    data = read_study(out)  # refuses an undeclared key in one line
    assert data.study == kind and data.rows and undeclared(kind, data.rows.values()) == []
    assert all(data.columns[c].unit for c in ("max_cross_track_m", "max_abs_sway_m_s", "sim_time_s"))
    sig = data.signals()
    assert sig["w"].unit == "m/s" and sig["planing_force"].unit == "N"
    if kind == "sweep":  # the PID cases' adaptive state is the PID's, the others' the RBFNN's
        assert sig["int_e_q"].unit == "rad" and "W_q0" in sig
        assert "W_q0" not in data.signals("pid_20") and "int_e_q" not in data.signals("rbfnn_10")


def test_the_envelopes_rows_have_declared_units(model):
    from supercav_casadi.studies import envelope

    row = envelope._point(model.params, ("sigma", 0.03))  # one point of the study: one NLP
    assert undeclared("envelope", [row]) == []
    assert STUDY_COLUMNS["envelope"]["max_yaw_rate_deg_s"].unit == "deg/s"


def test_a_row_column_without_a_declared_unit_is_refused_naming_it(tmp_path):
    man = rf.manifest("robustness", {"study": "robustness"})
    with StudyStore.open(tmp_path / "s", man) as st:
        st.append(0, {"run": 0, "max_cross_track_m": 0.1, "new_metric_xyz": 1.0})
    with pytest.raises(ValueError, match="'new_metric_xyz'.*no declared unit"):
        read_study(tmp_path / "s")


@needs_cc
def test_the_signals_carry_their_layouts_units(study):
    sig = read_study(study).signals()
    assert (sig["x_E"].unit, sig["q"].unit, sig["theta"].unit) == ("m", "rad/s", "rad")
    assert sig["delta_r1"].unit == "rad" and sig["F_h_d"].unit == "N" and sig["M_h"].unit == "N m"
    assert sig["W_q0"].unit == "rad/s^2" and sig["tau_hat"].unit == "kg/s"
    blocks = [s.block for s in sig.values()]
    assert blocks.count("x") == STATE.size and blocks.count("delta") == DEFLECTIONS.size
    assert blocks.count("log") == LOG.size


@needs_cc
def test_to_pandas_is_the_rows_with_units(study):
    pytest.importorskip("pandas")
    data = read_study(study)
    df = data.to_pandas()
    assert list(df.index) == list(data.rows) and df.index.name == "run_id"
    for i, row in data.rows.items():
        for k, v in row.items():
            got = df.at[i, k]
            assert same(float(got), v) if isinstance(v, float) else got == v, (i, k, got, v)
    assert df.attrs["units"]["max_cross_track_m"] == "m" and set(df.attrs["units"]) == set(df.columns)
    assert set(df.attrs["descriptions"]) == set(df.columns)


@needs_cc
def test_series_frame_is_the_kept_series_by_name(study):
    pytest.importorskip("pandas")
    data = read_study(study)
    d = data.series(0)
    f = data.series_frame(0)
    assert np.array_equal(f.index.to_numpy(), d["t"])
    assert np.array_equal(f["q"].to_numpy(), d["x"][:, STATE.index("q")])
    log = f["F_h"].to_numpy()
    assert np.array_equal(log[:-1], d["log"][:, LOG.index("F_h")]) and math.isnan(log[-1])  # per step
    assert f.attrs["units"]["q"] == "rad/s" and f.attrs["units"]["t"] == "s"


@needs_cc
def test_to_xarray_holds_rows_over_run_and_series_over_series_run_and_step(study):
    pytest.importorskip("xarray")
    data = read_study(study)
    ds = data.to_xarray()
    assert list(ds["run"].values) == list(data.rows)
    assert np.array_equal(ds["max_cross_track_m"].values,
                          np.array([r["max_cross_track_m"] for r in data.rows.values()]), equal_nan=True)
    assert ds["max_cross_track_m"].attrs["units"] == "m"
    assert list(ds["series_run"].values) == data.series_ids
    for j, i in enumerate(data.series_ids):
        d = data.series(i)
        n = len(d["t"])
        assert np.array_equal(ds["t"].values[j, :n], d["t"])
        assert np.array_equal(ds["delta_r1"].values[j, :n], d["delta"][:, DEFLECTIONS.index("delta_r1")])
    assert json.loads(ds.attrs["config"]) == data.config


@needs_cc
def test_plot_on_given_axes_returns_the_artists(study):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots()
    arts = read_study(study).plot(ax=ax, column="max_cross_track_m")
    assert len(arts) == 1 and np.array_equal(arts[0].get_xdata(), np.arange(6.0))
    assert ax.get_ylabel() == "max_cross_track_m [m]"
    with pytest.raises(ValueError, match="'nope'"):
        read_study(study).plot(ax=ax, column="nope")
    plt.close(fig)


# ----------------------------------------------------------------- bad input
def test_a_path_that_is_not_a_study_is_one_line(tmp_path):
    with pytest.raises(ValueError, match="not a folder"):
        read_study(tmp_path / "missing")
    (tmp_path / "f").write_text("x")
    with pytest.raises(ValueError, match="not a folder"):
        read_study(tmp_path / "f")
    (tmp_path / "empty").mkdir()
    with pytest.raises(ValueError, match="not a study folder"):
        read_study(tmp_path / "empty")
    (tmp_path / "damaged").mkdir()
    (tmp_path / "damaged" / "manifest.json").write_text('{"config": {"study": "robustness"}, "hash": "0"')
    with pytest.raises(ValueError, match="damaged"):
        read_study(tmp_path / "damaged")
    (tmp_path / "norows").mkdir()
    rf.write_json(tmp_path / "norows" / "manifest.json", rf.manifest("circle", {"study": "circle"}))
    with pytest.raises(ValueError, match="without a table of runs"):
        read_study(tmp_path / "norows")


def test_a_missing_extra_is_one_line_naming_it(monkeypatch):
    import importlib

    real = importlib.import_module

    def no_pandas(name, *a, **kw):
        if name == "pandas":
            raise ImportError("No module named 'pandas'")
        return real(name, *a, **kw)

    monkeypatch.setattr(importlib, "import_module", no_pandas)
    with pytest.raises(ImportError, match=r"pandas is not installed.*supercav_casadi\[data\]"):
        reader_mod.need("pandas")
