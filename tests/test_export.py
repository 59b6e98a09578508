"""``supercav export`` and ``supercav plot``: every format read back equals the store's rows
and kept series (float64 bit for bit) with their units; Octave reads the .mat; the figures
drawn again from the folder are the study's. The study: :func:`test_reader.make_study`."""

from __future__ import annotations

import json
import math
import shutil
import subprocess

import numpy as np
import pytest

from supercav_casadi.cli import main
from supercav_casadi.layout import STATE
from supercav_casadi.studies.export import mat_field
from supercav_casadi.studies.reader import read_study

from test_reader import HAVE_CC, make_study, same

pytestmark = pytest.mark.skipif(not HAVE_CC, reason="the study runs the compiled fast path: needs gcc or cc")


@pytest.fixture(scope="module")
def study(tmp_path_factory, build_dir):
    return make_study(tmp_path_factory.mktemp("export") / "rob", build_dir)


@pytest.fixture(scope="module")
def data(study):
    return read_study(study)


def _check_rows(data, got: dict) -> None:
    """``got``: column -> sequence over the runs in order; a gap is NaN (number) or "" (text)."""
    for c in data.column_names:
        vals = list(got[c])
        assert len(vals) == len(data.rows), c
        for v, row in zip(vals, data.rows.values()):
            want = row.get(c)
            if isinstance(want, str):
                assert str(v) == want, (c, v, want)
            elif isinstance(want, bool):
                assert bool(v) is want, (c, v, want)
            elif want is None:
                assert (isinstance(v, str) and v == "") or math.isnan(float(v)), (c, v)
            else:
                assert same(float(v), float(want)), (c, v, want)


def _check_series(data, run_id, got: dict) -> None:
    """``got``: signal -> values over time of one kept series (at least the run's length)."""
    d = data.series(run_id)
    n = len(d["t"])
    assert np.array_equal(np.asarray(got["t"])[:n], d["t"])
    for name, s in data.signals(run_id).items():
        a = np.asarray(d[s.block], dtype=np.float64)[:, s.index]
        assert np.array_equal(np.asarray(got[name], dtype=np.float64)[: len(a)], a), name


def test_csv_reads_back_with_pandas_and_has_a_units_line(data, tmp_path):
    pd = pytest.importorskip("pandas")
    out = tmp_path / "rob.csv"
    assert main(["export", str(data.folder), "--format", "csv", "--out", str(out)]) == 0
    df = pd.read_csv(out, header=[0, 1], keep_default_na=False, na_values=["nan"])
    units = dict(df.columns)
    assert units["max_cross_track_m"] == "m" and units["params.m0"] == "kg"
    df.columns = [c for c, _ in df.columns]
    assert [int(i) for i in df["run_id"]] == list(data.rows)
    _check_rows(data, {c: df[c] for c in data.column_names})
    meta = json.loads(out.with_name("rob.csv.units.json").read_text())
    assert meta["columns"]["max_cross_track_m"]["unit"] == "m" and meta["signals"]["q"]["unit"] == "rad/s"
    for i in data.series_ids:
        s = pd.read_csv(tmp_path / f"rob.series-{i}.csv", header=[0, 1])
        assert dict(s.columns)["q"] == "rad/s"
        s.columns = [c for c, _ in s.columns]
        _check_series(data, i, {c: s[c] for c in s.columns})


def test_parquet_reads_back_with_pandas_and_has_units_in_its_schema(data, tmp_path):
    pd = pytest.importorskip("pandas")
    pq = pytest.importorskip("pyarrow.parquet")
    out = tmp_path / "rob.parquet"
    assert main(["export", str(data.folder), "--format", "parquet", "--out", str(out)]) == 0
    df = pd.read_parquet(out)
    assert list(df["run_id"]) == list(data.rows)
    _check_rows(data, {c: df[c] for c in data.column_names})
    schema = pq.read_schema(out)
    assert schema.field("max_cross_track_m").metadata[b"unit"] == b"m"
    assert json.loads(schema.metadata[b"units"])["params.delta_r_max"] == "deg"
    assert json.loads(schema.metadata[b"config"]) == data.config
    s = pd.read_parquet(tmp_path / "rob.series.parquet")
    assert pq.read_schema(tmp_path / "rob.series.parquet").field("x_E").metadata[b"unit"] == b"m"
    assert sorted(set(s["run_id"])) == data.series_ids
    for i in data.series_ids:
        _check_series(data, i, {c: s[s["run_id"] == i][c].to_numpy() for c in s.columns})


def test_netcdf_reads_back_with_xarray_and_has_units_attributes(data, tmp_path):
    xr = pytest.importorskip("xarray")
    pytest.importorskip("h5netcdf")
    out = tmp_path / "rob.nc"
    assert main(["export", str(data.folder), "--format", "netcdf", "--out", str(out)]) == 0
    with xr.open_dataset(out, engine="h5netcdf") as ds:
        ds.load()
    assert list(ds["run"].values) == list(data.rows)
    _check_rows(data, {c: (list(data.rows) if c == "run" else ds[c].values) for c in data.column_names})
    assert ds["max_cross_track_m"].attrs["units"] == "m" and ds["q"].attrs["units"] == "rad/s"
    assert ds["passed"].dtype == bool
    for j, i in enumerate(data.series_ids):
        _check_series(data, i, {v: ds[v].values[j] for v in ds.data_vars if "step" in ds[v].dims})


def _mat(data, tmp_path):
    out = tmp_path / "rob.mat"
    if not out.exists():
        assert main(["export", str(data.folder), "--format", "mat", "--out", str(out)]) == 0
    return out


def test_mat_reads_back_with_scipy_and_has_units(data, tmp_path):
    sio = pytest.importorskip("scipy.io")
    m = sio.loadmat(_mat(data, tmp_path), simplify_cells=True)
    assert list(m["column_names"]) == data.column_names
    rows = m["rows"]
    # scipy gives an empty text of a cell array back as an empty array
    _check_rows(data, {c: ["" if isinstance(v, np.ndarray) and v.size == 0 else v
                           for v in np.atleast_1d(rows[mat_field(c)])] for c in data.column_names})
    assert m["units"]["params_m0"] == "kg" and m["units"]["max_cross_track_m"] == "m"
    ser = m["series"]
    assert list(np.atleast_1d(ser["run_id"])) == data.series_ids
    for j, i in enumerate(data.series_ids):
        got = {"t": ser["t"][j]}
        for block in ("x", "delta", "adaptive", "log"):
            got |= {n: ser[block][j, :, k] for k, n in enumerate(ser[f"{block}_names"])}
        _check_series(data, i, got)
    assert list(ser["x_units"])[STATE.index("q")] == "rad/s"


def test_octave_reads_the_mat(data, tmp_path):
    if shutil.which("octave") is None:
        pytest.skip("GNU Octave is not installed (the CI image has it)")
    out = _mat(data, tmp_path)
    j = data.series_ids.index(0)
    code = (f"m = load('{out}'); r = m.rows; s = m.series; "
            "printf('%d %.17g %s %s\\n', numel(r.max_cross_track_m), r.max_cross_track_m(1), m.units.params_m0, "
            f"s.x_units{{{STATE.index('q') + 1}}}); "
            f"printf('%.17g\\n', s.x({j + 1}, end, {STATE.index('q') + 1}));")
    p = subprocess.run(["octave", "--no-gui", "--quiet", "--eval", code], capture_output=True, text=True, timeout=120)
    assert p.returncode == 0, p.stderr
    first, last = p.stdout.split("\n")[:2]
    n, mx, u_m0, u_q = first.split()
    assert (int(n), u_m0, u_q) == (len(data.rows), "kg", "rad/s")
    assert float(mx) == data.rows[0]["max_cross_track_m"]
    assert float(last) == data.series(0)["x"][-1, STATE.index("q")]


def test_supercav_plot_draws_the_figures_the_study_wrote(study, tmp_path):
    """By default into DIR/figures: the study's own PNGs stay as they were."""
    from matplotlib.image import imread

    wrote = sorted(p.name for p in study.glob("*.png"))
    assert wrote, "the study wrote no figures"
    before = {n: (study / n).read_bytes() for n in wrote}
    assert main(["plot", str(study)]) == 0
    out = study / "figures"
    assert sorted(p.name for p in out.glob("*.png")) == wrote
    for name in wrote:
        assert (study / name).read_bytes() == before[name], f"{name} was replaced"
        a, b = imread(study / name), imread(out / name)
        assert a.shape == b.shape, name
        assert float(np.std(b)) > 0.01, f"{name} is blank"
    shutil.rmtree(out)  # the other tests read the folder as the study left it


# ----------------------------------------------------------------- bad input
def _err(capsys) -> list[str]:
    return capsys.readouterr().err.strip().splitlines()


def test_bad_input_is_one_line_exit_2(study, tmp_path, capsys, monkeypatch):
    assert main(["export", str(tmp_path / "missing"), "--format", "csv", "--out", str(tmp_path / "x.csv")]) == 2
    err = _err(capsys)
    assert len(err) == 1 and "not a folder" in err[0]
    (tmp_path / "empty").mkdir()
    assert main(["plot", str(tmp_path / "empty")]) == 2
    err = _err(capsys)
    assert len(err) == 1 and "not a study folder" in err[0]
    assert main(["export", str(study), "--format", "xlsx", "--out", str(tmp_path / "x.xlsx")]) == 2
    assert "--format" in capsys.readouterr().err

    import importlib

    real = importlib.import_module

    def no_pyarrow(name, *a, **kw):
        if name.startswith("pyarrow"):
            raise ImportError(f"No module named {name!r}")
        return real(name, *a, **kw)

    monkeypatch.setattr(importlib, "import_module", no_pyarrow)
    out = tmp_path / "x.parquet"
    assert main(["export", str(study), "--format", "parquet", "--out", str(out)]) == 2
    err = _err(capsys)
    assert len(err) == 1 and "pyarrow is not installed" in err[0] and "supercav_casadi[data]" in err[0], err
    assert not out.exists()
