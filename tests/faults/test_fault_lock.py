"""One driver per store: a second driver is refused naming the owner; a stale lock (its driver
gone) is taken over with a message; a driver whose lock was taken over stops; the run history
keeps every run."""

from __future__ import annotations

import json
import os
import platform
import signal
import textwrap
import time

import chaospy
import numpy as np
import fault_models as fm
import pytest
import xarray as xr
import zarr
from fault_helpers import PYTHON, wait_for, write_file
from processes import ok_count

from uqdrill.cli import main
from uqdrill.store import lock as lockmod
from uqdrill.store.errors import StoreLocked, StoreLockLost
from uqdrill.study import Study, run

SLOW_STUDY = textwrap.dedent("""
    import time
    import chaospy
    from uqdrill.study import Study

    def model(v):
        time.sleep(0.05)
        return {"y": 2.0 * v["a"]}

    study = Study(name="locked", model=model, random={"a": chaospy.Uniform(0, 1)}, qois=["y"], n_samples=400, seed=1)
""")


_ok = ok_count


def test_a_second_driver_on_a_locked_store_exits_2_naming_the_owner(tmp_path, procs, capsys):
    study = write_file(tmp_path / "locked.py", SLOW_STUDY)
    store = tmp_path / "locked.zarr"
    first = procs.start([PYTHON, "-m", "uqdrill", "run", str(study), "--store", str(store), "--scheduler",
                         "synchronous", "--no-progress"], cwd=str(tmp_path))
    wait_for(lambda: _ok(store) >= 5, timeout=60, what="the first driver's results")
    before = json.loads(zarr.open_group(store, mode="r").attrs["runs"])
    rc = main(["run", str(study), "--store", str(store), "--resume", "--scheduler", "synchronous", "--no-progress"])
    err = capsys.readouterr().err
    lines = [line for line in err.splitlines() if line.strip()]
    assert rc == 2 and len(lines) == 1, err
    assert lines[0].startswith(f"uqdrill run: error: store {str(store)!r} is locked by another driver: ")
    assert f"pid {first.pid}" in lines[0] and platform.node() in lines[0] and "its process is running" in lines[0]
    # `uqdrill status` names the holder too
    assert main(["status", str(store)]) == 0
    out = capsys.readouterr().out
    assert "lock     " in out and f"pid {first.pid}" in out and "running" in out
    procs.kill(first, signal.SIGTERM, group=False)  # Ctrl-C-like stop of the first driver
    assert first.wait(timeout=60) == 130
    runs = json.loads(zarr.open_group(store, mode="r").attrs["runs"])
    assert len(runs) == len(before) == 1 and runs[0]["pid"] == first.pid and runs[0]["outcome"] == "interrupted"
    assert not (store / "uqdrill_lock").exists()  # released when it stopped


def _fake_lock(store, **info):
    d = store / "uqdrill_lock"
    d.mkdir()
    record = {"token": "f" * 32, "owner": "someone", "host": "otherhost", "pid": 4242, "started": "earlier",
              "started_unix": time.time() - 3600, "heartbeat_unix": time.time(), "command": "uqdrill run x.py"}
    record.update(info)
    (d / "zarr.json").write_text(json.dumps({"zarr_format": 3, "node_type": "group",
                                             "attributes": {"uqdrill_lock": record}}))


def _small(tmp_path):
    s = Study(name="lk", model=fm.double, random={"a": chaospy.Uniform(0, 1)}, qois=["y"], n_samples=20, seed=2)
    run(s, store=tmp_path / "lk.zarr", scheduler="synchronous", echo=lambda m: None)
    return s, tmp_path / "lk.zarr"


def test_a_live_lock_of_another_host_is_refused_and_a_stale_one_taken_over(tmp_path):
    s, store = _small(tmp_path)
    _fake_lock(store)  # another host, fresh heartbeat
    with pytest.raises(StoreLocked, match=r"locked by another driver: someone on otherhost, pid 4242 "
                                          r"\(uqdrill run x.py; since earlier, heartbeat 0 s ago\); "
                                          r"its heartbeat is 0 s old"):
        run(s, store=store, scheduler="synchronous", resume=True)
    (store / "uqdrill_lock" / "zarr.json").unlink()
    (store / "uqdrill_lock").rmdir()
    _fake_lock(store, heartbeat_unix=time.time() - 2 * lockmod.STALE_SECONDS)
    lines: list[str] = []
    ds = run(s, store=store, scheduler="synchronous", resume=True, n_samples=30, echo=lines.append)
    assert ds.sizes["realization"] == 30 and (ds.status == 1).all()
    assert any(m.startswith(f"note: took over the lock of {store}: its driver is gone (someone on otherhost, "
                            "pid 4242") and "heartbeat is 120 s old" in m for m in lines), lines
    runs = json.loads(ds.attrs["runs"])
    assert [r["outcome"] for r in runs] == ["complete", "complete"]


def test_a_lock_of_a_dead_process_on_this_host_is_taken_over_at_once(tmp_path):
    s, store = _small(tmp_path)
    dead = procs_dead_pid()
    _fake_lock(store, host=platform.node(), pid=dead)
    lines: list[str] = []
    run(s, store=store, scheduler="synchronous", resume=True, echo=lines.append)
    assert any(f"process {dead} is not running on this host" in m for m in lines), lines
    # a lock whose record cannot be read is stale once it is a few seconds old
    (store / "uqdrill_lock").mkdir()
    (store / "uqdrill_lock" / "zarr.json").write_text('{"zarr_format": 3, "node_type": "group", "attributes": {}}')
    old = time.time() - 60
    os.utime(store / "uqdrill_lock", (old, old))
    run(s, store=store, scheduler="synchronous", resume=True, echo=lines.append)
    assert any("its driver is gone (an unreadable lock; its metadata is unreadable" in m for m in lines), lines


def procs_dead_pid() -> int:
    import subprocess

    p = subprocess.Popen([PYTHON, "-c", "pass"])
    p.wait()
    return p.pid


def test_a_driver_whose_lock_was_taken_over_stops_at_its_next_flush(tmp_path, monkeypatch):
    import threading

    monkeypatch.setattr(lockmod, "HEARTBEAT_SECONDS", 0.1)
    s = Study(name="lost", model=fm.slow, random={"a": chaospy.Uniform(0, 1)}, qois=["y"], n_samples=200, seed=3)
    store = tmp_path / "lost.zarr"
    monkeypatch.setenv("UQDRILL_FAULT_SLEEP", "0.02")

    def thief():
        wait_for(lambda: _ok(store) >= 5, timeout=60, what="results")
        d = store / "uqdrill_lock"
        info = json.loads((d / "zarr.json").read_text())
        info["attributes"]["uqdrill_lock"].update(token="e" * 32, owner="thief", host="elsewhere", pid=7)
        tmp = d / "x.tmp"
        tmp.write_text(json.dumps(info))
        os.replace(tmp, d / "zarr.json")
        g = zarr.open_group(store, mode="r+")  # the new holder records its run
        g.attrs["runs"] = json.dumps(json.loads(g.attrs["runs"]) + [{"pid": 7, "outcome": None}])

    threading.Thread(target=thief, daemon=True).start()
    with pytest.raises(StoreLockLost, match=r"lock was taken over by thief on elsewhere, pid 7"):
        run(s, store=store, scheduler="synchronous", batch_size=1, flush_interval=0.05, echo=lambda m: None)
    g = zarr.open_group(store, mode="r")
    st = g["status"][:]
    assert 5 <= (st == 1).sum() < 200
    # the stopped driver wrote nothing more, not its run's end over the new holder's attributes either
    assert [r["pid"] for r in json.loads(g.attrs["runs"])] == [os.getpid(), 7]
    holder = json.loads((store / "uqdrill_lock" / "zarr.json").read_text())["attributes"]["uqdrill_lock"]
    assert holder["owner"] == "thief"


def _another_driver_before_the_lock(monkeypatch, study, store, n_samples):
    """The lock is taken once another driver, started after this run opened the store, has extended it
    to ``n_samples`` and released it (the moment between the plan's reading of the store and its lock)."""
    take = lockmod.StoreLock.acquire
    done: list = []

    def acquire(self, *args, **kwargs):
        if not done:
            done.append(None)  # the other driver's own lock is taken as usual
            done[0] = run(study, store=store, scheduler="synchronous", resume=True, n_samples=n_samples,
                          echo=lambda m: None)
        return take(self, *args, **kwargs)

    monkeypatch.setattr(lockmod.StoreLock, "acquire", acquire)
    return done


def test_a_store_extended_by_another_driver_before_the_lock_is_planned_from_its_new_size(tmp_path, monkeypatch):
    s, store = _small(tmp_path)
    other = _another_driver_before_the_lock(monkeypatch, s, store, 30)
    lines: list[str] = []
    ds = run(s, store=store, scheduler="synchronous", resume=True, n_samples=40, echo=lines.append)
    kept = other[0]
    assert kept.sizes["realization"] == 30
    # the other driver's 10 realisations kept (not written over by an extension from 20), its run recorded
    assert f"extended {store} from 30 to 40 realisations" in lines
    assert "30 realisations already finished, 10 to run" in lines
    assert np.array_equal(ds.finished_at.values[:30], kept.finished_at.values)
    assert np.array_equal(ds.a.values[:30], kept.a.values) and (ds.status == 1).all()
    assert json.loads(ds.attrs["sample_blocks"]) == [[0, 20], [20, 30], [30, 40]]
    assert [r["outcome"] for r in json.loads(ds.attrs["runs"])] == ["complete"] * 3


def test_a_size_passed_by_another_driver_before_the_lock_is_refused_with_the_store_as_it_left_it(tmp_path, monkeypatch):
    s, store = _small(tmp_path)
    other = _another_driver_before_the_lock(monkeypatch, s, store, 30)
    with pytest.raises(ValueError, match=r"already has 30 realisations; --n-samples can only extend it \(got 25\)"):
        run(s, store=store, scheduler="synchronous", resume=True, n_samples=25, echo=lambda m: None)
    g = zarr.open_group(store, mode="r")
    assert g["status"].shape == (30,) and (g["status"][:] == 1).all() and len(json.loads(g.attrs["runs"])) == 2
    assert np.array_equal(xr.open_zarr(store, consolidated=False).finished_at.values, other[0].finished_at.values)
    assert not (store / "uqdrill_lock").exists()  # the lock this run took is released
