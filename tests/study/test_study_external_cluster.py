"""A real `dask scheduler` and two `dask worker` processes on 127.0.0.1: one worker is killed
mid-run and nothing is lost."""

from __future__ import annotations

import signal
import textwrap
import threading

import numpy as np
import zarr
from study_helpers import PYTHON, free_port, wait_for, write_study
from processes import ok_count

from uqdrill.study import load_study, run

STUDY = textwrap.dedent("""
    import time
    import chaospy
    from uqdrill.study import Study

    def model(v, rng):
        time.sleep(0.05)
        return {"y": 2.0 * v["a"] + 1.0, "u": rng.random()}

    study = Study(name="ext", model=model, random={"a": chaospy.Uniform(0, 1)}, qois=["y", "u"],
                  n_samples=120, seed=21)
""")


def _start_cluster(procs, tmp_path):
    port = free_port()
    address = f"tcp://127.0.0.1:{port}"
    log = open(tmp_path / "dask.log", "wb")  # not a pipe: a full pipe would block the processes
    sched = procs.start([PYTHON, "-m", "distributed.cli.dask_scheduler", "--host", "127.0.0.1", "--port", str(port),
                         "--no-dashboard", "--dashboard-address", "127.0.0.1:0"], cwd=str(tmp_path), stdout=log, stderr=log)
    workers = []
    for name in ("w1", "w2"):
        workers.append(procs.start([PYTHON, "-m", "distributed.cli.dask_worker", address, "--nthreads", "1",
                                    "--no-nanny", "--host", "127.0.0.1", "--no-dashboard", "--dashboard-address",
                                    "127.0.0.1:0", "--name", name,
                                    "--local-directory", str(tmp_path / name)], cwd=str(tmp_path),
                                   stdout=log, stderr=log))
    log.close()
    return address, sched, workers


def test_study_against_a_scheduler_address_survives_a_killed_worker(tmp_path, procs):
    from distributed import Client

    address, sched, workers = _start_cluster(procs, tmp_path)
    with Client(address, timeout="30s") as c:
        wait_for(lambda: len(c.nthreads()) == 2, timeout=60, what="two workers")
        victim_addr = next(a for a, w in c.scheduler_info()["workers"].items() if w["name"] == "w1")
    study = load_study(write_study(tmp_path, STUDY, "ext.py"))
    store = tmp_path / "ext.zarr"
    killed = threading.Event()

    def killer():
        wait_for(lambda: ok_count(store) >= 20, timeout=60, what="20 results")
        procs.kill(workers[0], signal.SIGKILL)
        killed.set()

    t = threading.Thread(target=killer, daemon=True)
    t.start()
    ds = run(study, store=store, scheduler=address, batch_size=3).load()
    t.join(timeout=5)
    assert killed.is_set()
    assert workers[0].poll() is not None  # the worker is really dead
    assert (ds.status == 1).all(), ds.error.values[ds.status.values != 1]
    np.testing.assert_array_equal(ds.y.values, 2 * ds.a.values + 1)
    ref = run(study.replace(model=_same_model_without_sleep(study)), store=tmp_path / "ref.zarr",
              scheduler="synchronous")
    np.testing.assert_array_equal(ds.u.values, ref.u.values)  # the realisation streams survived the move
    ran_on = set(ds.worker.values)
    assert victim_addr in ran_on and len(ran_on) == 2
    assert (ds.attempts.values >= 1).all()


def _same_model_without_sleep(study):
    def model(v, rng):
        return {"y": 2.0 * v["a"] + 1.0, "u": rng.random()}

    return model


def test_lost_scheduler_stops_the_run_keeping_finished_results(tmp_path, procs, monkeypatch):
    import pytest

    import uqdrill.study.driver as driver

    monkeypatch.setattr(driver, "SCHEDULER_LOST_SECONDS", 1.0)
    address, sched, workers = _start_cluster(procs, tmp_path)
    study = load_study(write_study(tmp_path, STUDY.replace("n_samples=120", "n_samples=400"), "ext.py"))
    store = tmp_path / "lost.zarr"

    def killer():
        wait_for(lambda: ok_count(store) >= 10, timeout=60, what="10 results")
        procs.kill(sched, signal.SIGKILL)

    t = threading.Thread(target=killer, daemon=True)
    t.start()
    with pytest.raises(ValueError, match="lost the Dask scheduler.*--resume"):
        run(study, store=store, scheduler=address, batch_size=2)
    t.join(timeout=5)
    g = zarr.open_group(store, mode="r")
    st = g["status"][:]
    assert 10 <= (st == 1).sum() < 400
    np.testing.assert_array_equal(g["y"][:][st == 1], 2 * g["a"][:][st == 1] + 1)
