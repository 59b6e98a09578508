"""A run as a table, a labelled array and a plot (``SimResult.to_pandas``, ``to_xarray``, ``plot``).

The result is built by hand (no simulation), so every number is known: the state column
``q`` is 0.1 k rad/s at t_k = 0.01 k s, the log column ``h_p`` 1e-3 k m at the step starts.
"""

from __future__ import annotations

import sys

import numpy as np
import pytest

from supercav_casadi.layout import DEFLECTIONS, STATE
from supercav_casadi.simulation import tabular
from supercav_casadi.simulation.closed_loop import LOG
from supercav_casadi.simulation.runner import SimResult

N = 4  # steps: N + 1 state times, N log rows


@pytest.fixture
def res():
    t = np.arange(N + 1) * 0.01
    x = np.zeros((N + 1, STATE.size))
    x[:, STATE.index("u")] = 75.0
    x[:, STATE.index("q")] = 0.1 * np.arange(N + 1)
    delta = np.zeros((N + 1, DEFLECTIONS.size))
    delta[:, DEFLECTIONS.index("delta_r1")] = 0.02
    log = np.zeros((N, LOG.size))
    log[:, LOG.index("h_p")] = 1e-3 * np.arange(N)
    log[:, LOG.index("alloc_ok")] = 1.0
    return SimResult(t=t, x=x, delta=delta, adaptive=np.zeros((N + 1, 0)), log=log,
                     summary={"final_yaw_rate_deg_s": 22.9, "stopped": "", "seed": 3, "theta": {"m0": 1.0},
                              "yaw_rate_command_deg_s": None})


def test_every_layout_entry_is_a_column_once_with_its_declared_unit():
    sig = tabular.signal_table()
    assert len(sig) == STATE.size + DEFLECTIONS.size + LOG.size  # no name in two layouts
    assert list(sig)[: STATE.size] == list(STATE.names)
    assert set(DEFLECTIONS.names) | set(LOG.names) <= set(sig)
    assert sig["q"] == ("rad/s", STATE.doc[STATE.index("q")])
    assert sig["delta_r1"][0] == "rad" and sig["h_p"] == ("m", "planing immersion")
    assert sig["D_q_hat"][0] == "rad/s^2" and sig["thrust"][0] == "N"


def test_to_pandas_columns_units_and_the_log_on_the_step_starts(res):
    pytest.importorskip("pandas")
    df = res.to_pandas()
    assert df.index.name == "t" and len(df) == N + 1
    np.testing.assert_allclose(df.index, [0.0, 0.01, 0.02, 0.03, 0.04])
    np.testing.assert_allclose(df["q"], 0.1 * np.arange(N + 1))
    np.testing.assert_allclose(df["delta_r1"], 0.02)
    # the log row k is computed at the start of step k (t_k); nothing starts at the last time
    np.testing.assert_allclose(df["h_p"].iloc[:N], 1e-3 * np.arange(N))
    assert np.isnan(df["h_p"].iloc[N])
    assert df.attrs["units"]["q"] == "rad/s" and df.attrs["units"]["t"] == "s" and df.attrs["units"]["u"] == "m/s"
    assert df.attrs["descriptions"]["h_p"] == "planing immersion"
    assert set(df.attrs["units"]) == set(df.columns) | {"t"} == set(df.attrs["descriptions"])
    for name in ("q", "h_p", "delta_r1"):  # the table is SimResult.series, aligned
        np.testing.assert_array_equal(df[name].to_numpy()[: len(res.series(name))], res.series(name))


def test_to_xarray_dimension_units_and_summary(res):
    pytest.importorskip("xarray")
    ds = res.to_xarray()
    assert dict(ds.sizes) == {"time": N + 1}
    assert ds["q"].attrs == {"units": "rad/s", "long_name": STATE.doc[STATE.index("q")]}
    assert ds["time"].attrs["units"] == "s"
    np.testing.assert_allclose(ds["q"].values, 0.1 * np.arange(N + 1))
    assert np.isnan(ds["h_p"].values[-1])
    # scalar summary entries only (a netCDF attribute cannot be None or a dict)
    assert ds.attrs["final_yaw_rate_deg_s"] == 22.9 and ds.attrs["seed"] == 3 and ds.attrs["stopped"] == ""
    assert "theta" not in ds.attrs and "yaw_rate_command_deg_s" not in ds.attrs


@pytest.mark.parametrize("method, module", [("to_pandas", "pandas"), ("to_xarray", "xarray")])
def test_a_missing_data_library_names_the_extra(res, monkeypatch, method, module):
    monkeypatch.setitem(sys.modules, module, None)  # import fails as if not installed
    with pytest.raises(ImportError, match=rf"needs {module}: pip install 'supercav-casadi\[data\]'"):
        getattr(res, method)()


def test_plot_draws_in_degrees_and_returns_the_lines(res):
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots()
    try:
        lines = res.plot(ax=ax, signals=("q", "h_p"))
        assert [ln.get_label() for ln in lines] == ["q [deg/s]", "h_p [m]"]
        assert all(ln.axes is ax for ln in lines)
        np.testing.assert_allclose(lines[0].get_ydata(), np.degrees(0.1 * np.arange(N + 1)))
        si = res.plot(ax=ax, signals="q", degrees=False, color="k")
        np.testing.assert_allclose(si[0].get_ydata(), 0.1 * np.arange(N + 1))
        assert si[0].get_color() == "k" and ax.get_xlabel() == "t [s]"
    finally:
        plt.close(fig)


def test_plot_without_axes_makes_its_own_figure(res):
    import matplotlib.pyplot as plt

    before = set(plt.get_fignums())
    lines = res.plot(signals=("delta_r1",))
    try:
        assert lines[0].axes.figure.number not in before
        assert lines[0].axes.get_ylabel() == "[deg]"
    finally:
        plt.close(lines[0].axes.figure)


@pytest.mark.parametrize("bad, why", [(("q", "yaw_rte"), "no signal named 'yaw_rte'"), ((), "signals is empty")])
def test_plot_refuses_an_unknown_signal_in_one_line(res, bad, why):
    with pytest.raises(ValueError, match=why) as exc:
        res.plot(signals=bad)
    assert "\n" not in str(exc.value)
