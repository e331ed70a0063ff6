"""The hangs and the lost workers: a model's SystemExit / KeyboardInterrupt / BaseException is
its failure; no live worker, or workers paused for memory, stop the run after the watchdog
time with a clear message and correct statuses; a crash is charged to the realisation that
caused it only; a worker killed for memory is reported and the cause recorded."""

from __future__ import annotations

import json
import time

import chaospy
import fault_models as fm
import numpy as np
import pytest
from fault_helpers import make_client
from processes import ok_count

from uqdrill.study import Study, run
from uqdrill.study.driver import WatchdogStop
from uqdrill.study.sampling import generate


def study(model, n=20, seed=4, **kw):
    return Study(name=kw.pop("name", model.__name__), model=model, random={"a": chaospy.Uniform(0, 1)}, qois=["y"],
                 n_samples=n, seed=seed, **kw)


@pytest.fixture(scope="module")
def client2():
    with make_client(2) as c:
        yield c


@pytest.mark.parametrize("model,first_line", [
    (fm.system_exit, "SystemExit: 3"),
    (fm.keyboard_interrupt, "KeyboardInterrupt: the model raised KeyboardInterrupt"),
    (fm.base_exception, "Stop: the model raised a BaseException"),
])
def test_a_base_exception_in_the_model_is_its_failure_not_a_lost_worker(tmp_path, client2, model, first_line):
    s = study(model)
    a = generate(s, 0, 20).values[:, 0]
    bad = a > 0.7
    assert 2 <= bad.sum() <= 10
    t0 = time.monotonic()
    ds = run(s, store=tmp_path / "b.zarr", scheduler=client2, watchdog=30, echo=lambda m: None)
    assert time.monotonic() - t0 < 30
    np.testing.assert_array_equal(ds.status.values, np.where(bad, 2, 1))
    assert all(e.startswith(first_line + "\n") for e in ds.error.values[bad]), ds.error.values[bad][0]
    np.testing.assert_array_equal(ds.y.values[~bad], 2 * a[~bad])
    assert set(ds.worker.values[bad]) <= set(client2.nthreads())  # it ran on a worker that lived on


def test_system_exit_in_the_model_fails_it_in_the_synchronous_driver_too(tmp_path):
    s = study(fm.system_exit)
    ds = run(s, store=tmp_path / "s.zarr", scheduler="synchronous", echo=lambda m: None)
    bad = ds.a.values > 0.7
    assert (ds.status.values[bad] == 2).all() and (ds.status.values[~bad] == 1).all()


def test_no_live_workers_stops_the_run_after_the_watchdog_time(tmp_path, monkeypatch):
    import threading

    import zarr

    monkeypatch.setenv("UQDRILL_FAULT_SLEEP", "0.05")
    s = study(fm.slow, n=400, name="noworkers")
    store = tmp_path / "nw.zarr"
    lines: list[str] = []
    with make_client(2) as c:
        def retire():
            t0 = time.monotonic()
            while ok_count(store) < 10 and time.monotonic() - t0 < 60:
                time.sleep(0.05)
            c.cluster.scale(0)  # every worker and its nanny gone, none comes back

        threading.Thread(target=retire, daemon=True).start()
        t0 = time.monotonic()
        with pytest.raises(WatchdogStop, match=r"no progress for \d+ s .*watchdog = 3 s.*no live worker.*--resume"):
            run(s, store=store, scheduler=c, watchdog=3, echo=lines.append)
        stopped_after = time.monotonic() - t0
    assert stopped_after < 60
    g = zarr.open_group(store, mode="r")
    st, y, a = g["status"][:], g["y"][:], g["a"][:]
    assert 10 <= (st == 1).sum() < 400 and not (st == 2).any()
    np.testing.assert_array_equal(y[st == 1], 2 * a[st == 1])
    assert json.loads(g.attrs["runs"])[-1]["outcome"] == "stalled"
    # later, with workers: --resume completes
    monkeypatch.setenv("UQDRILL_FAULT_SLEEP", "0")
    ds = run(s, store=store, scheduler="synchronous", resume=True, echo=lambda m: None)
    assert (ds.status == 1).all()
    np.testing.assert_array_equal(ds.y.values, 2 * ds.a.values)


def test_the_collateral_of_a_crashing_realisation_is_not_failed(tmp_path):
    """~17 % of the inputs kill their worker (os._exit); realisations queued or batched beside them
    are run again alone without a strike: only the crashing ones are failed."""
    s = study(fm.crash, n=24, seed=3, name="crash")
    a = generate(s, 0, 24).values[:, 0]
    bad = a > 0.83
    assert 2 <= bad.sum() <= 6
    lines: list[str] = []
    with make_client(2) as c:
        ds = run(s, store=tmp_path / "c.zarr", scheduler=c, max_attempts=2, watchdog=60, echo=lines.append)
    st, err = ds.status.values, ds.error.values
    np.testing.assert_array_equal(st, np.where(bad, 2, 1))
    np.testing.assert_array_equal(ds.y.values[~bad], 2 * a[~bad])
    assert all(e.startswith("worker lost: KilledWorker") and "running alone on its worker when the worker died, "
               "2 time(s)" in e for e in err[bad]), err[bad]
    assert (ds.attempts.values[bad] >= 2).all()


def test_workers_paused_for_memory_are_reported_and_stop_the_run_after_the_watchdog_time(tmp_path):
    s = study(fm.leak_until_paused, n=40, name="paused")
    lines: list[str] = []
    with make_client(2, memory_limit="400MB") as c:
        t0 = time.monotonic()
        with pytest.raises(WatchdogStop, match=r"no progress.*paused for memory"):
            run(s, store=tmp_path / "p.zarr", scheduler=c, watchdog=4, echo=lines.append)
        assert time.monotonic() - t0 < 90
    assert any("is paused: its memory" in m and "distributed.worker.memory.pause" in m for m in lines), lines
    import xarray as xr

    ds = xr.open_zarr(tmp_path / "p.zarr", consolidated=False)
    st = ds.status.values
    assert not (st == 2).any() and (st == 0).any()
    np.testing.assert_array_equal(ds.y.values[st == 1], 2 * ds.a.values[st == 1])


def test_a_worker_killed_for_memory_is_reported_and_its_realisation_charged(tmp_path):
    s = study(fm.leak_to_death, n=10, seed=5, name="memkill")
    a = generate(s, 0, 10).values[:, 0]
    bad = a > 0.8
    assert 1 <= bad.sum() <= 3
    lines: list[str] = []
    with make_client(2, memory_limit="400MB") as c:
        ds = run(s, store=tmp_path / "m.zarr", scheduler=c, max_attempts=1, watchdog=60, echo=lines.append)
    np.testing.assert_array_equal(ds.status.values, np.where(bad, 2, 1))
    err = ds.error.values[bad]
    assert all("restarted by its nanny for memory" in e and "distributed.worker.memory.terminate" in e
               for e in err), err
    assert any("used too much memory" in m and "restarted by its nanny" in m for m in lines), lines
