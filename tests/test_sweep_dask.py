"""The Dask engine gives the same results as the local process pool; one scene alone equals
its rows in the sweep.

One Dask ``LocalCluster`` (2 worker processes, 1 thread each) is started for the module by
:class:`~pinavoid.sweep.engines.DaskEngine` itself, and the sweeps reach it through its
scheduler address, the way a real cluster is used (``--scheduler tcp://host:8786``). The
reference is the same sweep on the ``local`` engine (a spawn process pool): every column
but ``wall_time_s`` must be identical, NaN included.
"""

from __future__ import annotations

import math

import pytest

pytest.importorskip("dask.distributed")
pytest.importorskip("pyarrow")

from pinavoid.cli import main
from pinavoid.errors import SweepError
from pinavoid.sweep.engines import DaskEngine
from pinavoid.sweep.job import work_items
from pinavoid.sweep.run import run_single, run_sweep
from pinavoid.sweep.spec import load_spec
from pinavoid.sweep.store import read_table, table_rows
from test_sweep_run import SMOKE, _reference, fake_job, same_rows, tiny


@pytest.fixture(scope="module")
def scheduler():
    engine = DaskEngine(2)  # a LocalCluster(n_workers=2, threads_per_worker=1, processes=True)
    try:
        assert engine.workers == 2
        yield engine.address
    finally:
        engine.close()


@pytest.fixture(scope="module")
def smoke_local(tmp_path_factory):
    """The smoke spec's 4 scenes on the local engine with 2 workers: the reference table."""
    out = tmp_path_factory.mktemp("local")
    res = run_sweep(SMOKE, out, workers=2, engine="local", scenes=4, progress=False)
    assert res.computed == 4
    return table_rows(read_table(res.results))


def test_dask_sweep_equals_the_local_one(tmp_path, scheduler, smoke_local, capsys):
    out = tmp_path / "dask"
    rc = main(
        ["sweep", str(SMOKE), "--out", str(out), "--engine", "dask", "--scheduler", scheduler]
        + ["--scenes", "4"]
    )
    assert rc == 0, capsys.readouterr().err
    rows = table_rows(read_table(out / "results.parquet"))
    spec = load_spec(SMOKE)
    assert len(rows) == 4 * len(work_items(spec))
    assert same_rows(rows, smoke_local)  # every column but wall_time_s
    # and the rows are not trivially equal: the scenes and methods differ from each other
    assert len({(r["min_clearance_m"], r["max_tracking_error_m"]) for r in rows}) > len(rows) / 2
    assert not any(math.isnan(r["max_tracking_error_m"]) for r in rows if r["status"] == "ok")


def test_fake_job_on_dask_and_resume(tmp_path, scheduler):
    spec = tiny()
    out = tmp_path / "out"
    res = run_sweep(spec, out, engine="dask", scheduler=scheduler, job=fake_job, progress=False)
    assert res.engine == "dask" and res.workers == 2 and res.computed == 6
    assert same_rows(table_rows(read_table(res.results)), _reference(spec, 6), ignore=())
    (out / "parts" / "scene_000005.parquet").unlink()
    res = run_sweep(spec, out, engine="dask", scheduler=scheduler, job=fake_job, progress=False)
    assert (res.computed, res.skipped) == (1, 5)
    assert same_rows(table_rows(read_table(res.results)), _reference(spec, 6), ignore=())


def test_an_error_on_a_dask_worker_reaches_the_caller(tmp_path, scheduler):
    spec = tiny()
    object.__setattr__(spec, "_explode_at", 3)  # travels with the pickled spec
    with pytest.raises(SweepError, match="boom"):
        run_sweep(
            spec, tmp_path / "o", engine="dask", scheduler=scheduler, job=fake_job, progress=False
        )
    assert not (tmp_path / "o" / "results.parquet").exists()


def test_unreachable_scheduler_is_a_sweep_error():
    with pytest.raises(SweepError, match="cannot connect"):
        DaskEngine(1, "tcp://127.0.0.1:9", timeout=1.0)


def test_one_scene_alone_equals_its_rows_in_the_sweep(tmp_path, smoke_local, capsys):
    for index in (1, 2):
        alone = run_single(SMOKE, index).rows
        inside = [r for r in smoke_local if r["scene"] == index]
        assert alone and same_rows(alone, inside)
    # the command: the table of scene 2 and one self-contained HTML player per method
    out = tmp_path / "html"
    assert main(["sweep", str(SMOKE), "--scene", "2", "--html", "--out", str(out)]) == 0
    printed = capsys.readouterr().out
    inside = [r for r in smoke_local if r["scene"] == 2]
    for r in inside:
        assert f"\n{r['method']:<10s} {r['grid']:>4d} " in printed
    pages = sorted(p.name for p in out.iterdir())
    ok = [r for r in inside if r["status"] == "ok"]
    assert len(pages) == len(ok) and all(p.startswith("scene_000002_") for p in pages)
    html = (out / pages[0]).read_text()
    assert html.lstrip().lower().startswith("<!doctype html") or "<html" in html[:200].lower()


def _log_in_worker(level: int) -> str:
    import logging
    import os

    logging.getLogger("distributed.worker").log(level, "pinavoid-test-message")
    return str(os.getpid())


def test_local_cluster_workers_log_nothing_below_critical(capfd):
    """The local cluster's worker processes print no ERROR (an interrupted sweep closes the
    scheduler first; a worker's heartbeat then logs an ERROR with a traceback) but still a
    CRITICAL; a second local cluster starts without a port warning."""
    import logging
    import os
    import warnings

    engine = DaskEngine(1)
    try:
        pids = engine._client.run(_log_in_worker, logging.ERROR)
        assert all(pid != str(os.getpid()) for pid in pids.values())  # another process
        engine._client.run(_log_in_worker, logging.CRITICAL)
        # a second local cluster (its scheduler's HTTP port 8787 is taken): no warning
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            DaskEngine(1).close()
        assert not [w for w in caught if "already in use" in str(w.message)], caught
    finally:
        engine.close()
    err = capfd.readouterr().err
    assert err.count("pinavoid-test-message") == 1 and "CRITICAL" in err, err
