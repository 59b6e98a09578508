"""Platforms of the batch executor (``supercav_casadi.studies.batch``).

* The local pool forks only on Linux; elsewhere it spawns, so the worker
  factory must survive pickling: a 2-run study on spawned workers (forced on
  Linux) gives the rows of the in-process run, bit for bit.
* The scheduler probe uses Dask's public API only (it answers with
  ``distributed.core.rpc`` broken), and accepts a live scheduler.
* ``scheduler=`` takes a user's ``distributed.Client``, used and left open;
  the study's summary names it.
* A LocalCluster reports its dashboard (or, without bokeh, that it has none).

The Dask tests skip without Dask (the ``cluster`` extra).
"""

from __future__ import annotations

import importlib.util
import sys

import pytest

from supercav_casadi.studies import batch, dask_probe
from supercav_casadi.studies.montecarlo import montecarlo
from supercav_casadi.studies.options import RunOptions
from supercav_casadi.studies.store import read_study

from test_studies import mc_scenario


def _rows(out):
    return {i: {k: v for k, v in r.items() if k != "wall_time_s"} for i, r in read_study(out).rows.items()}


def test_the_start_method_forks_only_on_linux(monkeypatch):
    for platform, method in (("linux", "fork"), ("darwin", "spawn"), ("win32", "spawn")):
        monkeypatch.setattr(sys, "platform", platform)
        assert batch.start_method() == method


def test_a_study_on_spawned_local_workers_gives_the_rows_of_the_in_process_run(tmp_path, model, build_dir,
                                                                               monkeypatch):
    sc = mc_scenario(0.3)
    inline = montecarlo(model, sc, RunOptions(tmp_path / "inline", figures=False, build_dir=build_dir, workers=1),
                        runs=2)
    monkeypatch.setattr(batch, "start_method", lambda: "spawn")
    spawned = montecarlo(model, sc, RunOptions(tmp_path / "spawned", figures=False, build_dir=build_dir, workers=2),
                         runs=2)
    assert inline["complete"] and spawned["complete"]
    rows = _rows(tmp_path / "inline")
    assert len(rows) == 2 and _rows(tmp_path / "spawned") == rows


distributed = pytest.importorskip("distributed")


@pytest.fixture
def cluster():
    c = distributed.LocalCluster(n_workers=1, threads_per_worker=1, processes=False, dashboard_address=None,
                                 silence_logs=50)
    yield c
    c.close()


def test_the_probe_needs_no_internal_dask_api(cluster, monkeypatch):
    def internal(*a, **k):
        raise AssertionError("distributed.core.rpc is internal")

    monkeypatch.setattr(distributed.core, "rpc", internal)
    dask_probe.probe_scheduler(cluster.scheduler_address, timeout=10.0)  # a scheduler: no refusal
    for mod in ("batch", "dask_probe"):
        src = importlib.util.find_spec(f"supercav_casadi.studies.{mod}").origin
        assert "distributed.core" not in open(src).read(), mod


def _square_worker():
    return lambda task: task * task


def test_a_users_client_is_used_and_left_open(cluster, tmp_path, model, build_dir):
    with distributed.Client(cluster) as client:
        seen = {}
        batch.run_batch([(i, i) for i in range(4)], _square_worker, seen.__setitem__, scheduler=client)
        assert seen == {0: 0, 1: 1, 2: 4, 3: 9}
        assert client.status == "running"  # not closed by the executor
        s = montecarlo(model, mc_scenario(0.3),
                       RunOptions(tmp_path / "mc", figures=False, build_dir=build_dir, scheduler=client), runs=2)
        assert s["complete"] and s["scheduler"] == f"client of {cluster.scheduler_address}"
        assert client.status == "running"
    with pytest.raises(ValueError, match="--scheduler: give local:N, a Dask scheduler's address or a "
                                         "distributed.Client, got int"):
        batch.parse_scheduler(3)


def test_a_local_cluster_reports_its_dashboard():
    lines = []
    batch.run_batch([(0, 2)], _square_worker, lambda *a: None, scheduler="local:1", progress=lines.append)
    dash = [x for x in lines if x.startswith("Dask dashboard: ")]
    assert len(dash) == 1, lines
    if importlib.util.find_spec("bokeh") is None:
        assert dash[0] == "Dask dashboard: none (bokeh is not installed; pip install bokeh for one)"
    else:
        assert dash[0].startswith("Dask dashboard: http://127.0.0.1:") and dash[0].endswith("/status")
