"""A driver that stalled (a hung NFS write, a paused VM) long enough for its lock to look stale, and
was taken over by another driver: whatever it was doing when it wakes up, the new holder's store,
results and lock are left as they are. Also two drivers taking over one stale lock at once, and a
new store's lock while its cluster is slow to start."""

from __future__ import annotations

import contextlib
import json
import platform
import shutil
import signal
import subprocess
import textwrap
import time
from pathlib import Path

import chaospy
import fault_models as fm
import numpy as np
import pytest
import xarray as xr
import zarr
from fault_helpers import PYTHON, wait_for

import uqdrill.study.runner as runner
import uqdrill.study.store_plan as store_plan
from uqdrill.store import Store, faults
from uqdrill.store import lock as lockmod
from uqdrill.store.errors import StoreLocked, StoreLockLost
from uqdrill.study import Study, run
from uqdrill.study.sampling import extension


def _small(tmp_path):
    s = Study(name="lk", model=fm.double, random={"a": chaospy.Uniform(0, 1)}, qois=["y"], n_samples=20, seed=2)
    run(s, store=tmp_path / "lk.zarr", scheduler="synchronous", echo=lambda m: None)
    return s, tmp_path / "lk.zarr"


def _take_over(store) -> lockmod.StoreLock:
    """What another driver's take-over of a stale lock does on disk: the lock directory renamed away and
    deleted, its own renamed into place."""
    other = lockmod.StoreLock(store, command="the other driver")
    trash = store.parent / "taken-over"
    (store / lockmod.LOCK_NAME).rename(trash)
    shutil.rmtree(trash)
    other._staged().rename(store / lockmod.LOCK_NAME)
    other.held = True
    return other


@contextlib.contextmanager
def _taken_over_after_the_next_read(monkeypatch, store):
    """The next read of the lock is followed by another driver's take-over (`_take_over`, its lock in
    the list yielded)."""
    read = lockmod.read_lock
    taken: list = []

    def read_then_taken_over(path):
        info = read(path)
        if not taken:
            taken.append(_take_over(store))
        return info

    monkeypatch.setattr(lockmod, "read_lock", read_then_taken_over)
    try:
        yield taken
    finally:
        monkeypatch.setattr(lockmod, "read_lock", read)


def _token(store) -> str:
    return lockmod.read_lock(store)["token"]


def _once(fn):
    done: list = []

    def first(*args):
        if not done:
            done.append(1)
            fn(*args)
    return first


@pytest.mark.parametrize("stalled_at", ["extend.written", "extend.commit"])
def test_a_driver_taken_over_in_an_extension_leaves_the_new_holders_extension(tmp_path, stalled_at):
    s, store = _small(tmp_path)
    a = Store.open(store)
    a.lock = lockmod.StoreLock(store).acquire()

    def new_holder(name, detail):  # rolls the stalled extension back, extends to 30 and runs its rows
        other = _take_over(store)
        b = Store.open(store)
        b.lock = other
        assert b.recover()
        b.extend(extension(s, b, 30))
        for i in range(20, 30):
            b.record(i, 1, np.array([123.0]), None, "", 0.1, "B", 1.0)
        b.flush(final=True)

    first = _once(new_holder)
    faults.set_hook(lambda name, detail: first(name, detail) if name == stalled_at else None)
    try:
        with pytest.raises(StoreLockLost):
            a.extend(extension(s, a, 40))
    finally:
        faults.set_hook(None)
    g = zarr.open_group(store, mode="r")
    # neither rolled back by the stalled driver nor written over by its rows
    assert json.loads(g.attrs["sample_blocks"]) == [[0, 20], [20, 30]] and "uqdrill_transaction" not in g.attrs
    assert g["status"].shape == (30,) and (g["status"][:] == 1).all() and (g["y"][20:30] == 123.0).all()
    assert np.array_equal(g["a"][:], Store.open(store).read("a")) and _token(store) != a.lock.token


def test_a_driver_taken_over_while_it_verifies_repairs_nothing(tmp_path, monkeypatch):
    s, store = _small(tmp_path)
    (store / "y" / "c" / "0").unlink()  # a damaged chunk: the plan would make its rows pending
    verify = store_plan.verify_store

    def slow_verify(st):  # the new holder repaired the chunk and ran its rows meanwhile
        report = verify(st)
        _take_over(store)
        b = Store.open(store)
        b.reset_rows(0)
        for i in range(20):
            b.record(i, 1, np.array([7.0]), None, "", 0.1, "B", 1.0)
        b.flush(final=True)
        return report

    monkeypatch.setattr(store_plan, "verify_store", slow_verify)
    with pytest.raises(StoreLockLost, match="lock was taken over"):
        run(s, store=store, scheduler="synchronous", resume=True, echo=lambda m: None)
    g = zarr.open_group(store, mode="r")
    assert (g["status"][:] == 1).all() and (g["y"][:] == 7.0).all()


@pytest.mark.parametrize("late", ["heartbeat", "release"])
def test_a_late_heartbeat_or_release_leaves_the_new_holders_lock(tmp_path, monkeypatch, late):
    _, store = _small(tmp_path)
    a = lockmod.StoreLock(store).acquire()
    with _taken_over_after_the_next_read(monkeypatch, store) as taken:  # between its read of the lock and its write
        getattr(a, late)()
    assert _token(store) == taken[0].token  # the heartbeat wrote into its own lock, moved away
    if late == "heartbeat":
        with pytest.raises(StoreLockLost):
            a.check()
        a.release()
        assert _token(store) == taken[0].token


def test_of_two_drivers_taking_over_one_stale_lock_one_holds_it(tmp_path, monkeypatch):
    _, store = _small(tmp_path)
    p = subprocess.Popen([PYTHON, "-c", "pass"])
    p.wait()
    d = store / lockmod.LOCK_NAME
    d.mkdir()
    (d / "zarr.json").write_text(json.dumps({"zarr_format": 3, "node_type": "group", "attributes": {"uqdrill_lock": {
        "token": "d" * 32, "owner": "x", "host": platform.node(), "pid": p.pid, "heartbeat_unix": 0}}}))
    judge = lockmod.is_stale
    c = lockmod.StoreLock(store)
    calls: list = []

    def judged_then_taken(info, now=None):  # c takes the dead lock over between b's judgement and its rename
        out = judge(info, now)
        calls.append(1)
        if len(calls) == 1:
            c.acquire()
        return out

    monkeypatch.setattr(lockmod, "is_stale", judged_then_taken)
    with pytest.raises(StoreLocked, match="is locked by another driver"):
        lockmod.StoreLock(store).acquire()
    assert c.held and _token(store) == c.token
    c.release()


def test_a_new_store_is_born_with_a_fresh_heartbeat_when_its_cluster_is_slow(tmp_path, monkeypatch):
    s, _ = _small(tmp_path)
    monkeypatch.setattr(lockmod, "STALE_SECONDS", 1.0)  # stands for 60 s
    connect = runner.connect

    @contextlib.contextmanager
    def slow_connect(*args, **kwargs):
        time.sleep(1.5)  # stands for job-queue workers that take more than 60 s to start
        with connect(*args, **kwargs) as x:
            yield x

    monkeypatch.setattr(runner, "connect", slow_connect)
    path = tmp_path / "new.zarr"
    seen: list = []

    def judged_from_another_host(name, detail):
        if name == "create.renamed" and not seen:
            info = lockmod.read_lock(path)
            node, lockmod.platform.node = lockmod.platform.node, lambda: "elsewhere"
            try:
                seen.append(lockmod.is_stale(info))
            finally:
                lockmod.platform.node = node

    faults.set_hook(judged_from_another_host)
    try:
        run(s, store=path, scheduler="synchronous", echo=lambda m: None)
    finally:
        faults.set_hook(None)
    assert seen and not seen[0][0], seen


STOPPING_STUDY = textwrap.dedent("""
    import os, signal, time
    import chaospy
    from uqdrill.study import Study

    CALLS = [0]

    def model(v):
        CALLS[0] += 1
        if CALLS[0] == 12 and os.environ.get("STOP_AT_12"):  # the driver stalls (in the model, not mid-write)
            os.kill(os.getpid(), signal.SIGSTOP)
        time.sleep(0.02)
        return {"y": 2.0 * v["a"]}

    study = Study(name="stall", model=model, random={"a": chaospy.Uniform(0, 1)}, qois=["y"], n_samples=60, seed=5)
""")


def _driver(host: str, *args: str) -> list[str]:
    """`uqdrill run` in a new process, on a host named ``host``, with a 2 s stale time (for 60 s)."""
    code = (f"import platform; platform.node = lambda: {host!r}; import uqdrill.store.lock as lk; "
            "lk.STALE_SECONDS = 2.0; lk.HEARTBEAT_SECONDS = 0.5; from uqdrill.cli import main; "
            f"raise SystemExit(main({['run', *args, '--scheduler', 'synchronous', '--no-progress']!r}))")
    return [PYTHON, "-c", code]


def _stopped(p) -> bool:
    try:
        return Path(f"/proc/{p.pid}/stat").read_text().rsplit(")", 1)[1].split()[0] == "T"
    except OSError:
        return False


@pytest.mark.skipif(not Path("/proc/self/stat").exists(), reason="reads a process's state in /proc")
def test_a_stalled_driver_taken_over_by_another_host_wakes_up_and_writes_nothing(tmp_path, procs):
    study = tmp_path / "stall.py"
    study.write_text(STOPPING_STUDY)
    store = tmp_path / "stall.zarr"
    a = procs.start(_driver("hosta", str(study), "--store", str(store)), cwd=str(tmp_path), env={"STOP_AT_12": "1"})
    wait_for(lambda: _stopped(a) or a.poll() is not None, timeout=60, what="the first driver's stall")
    assert _stopped(a), a.communicate()[1].decode()
    time.sleep(3.0)  # its heartbeat is older than the stale time now
    b = procs.start(_driver("hostb", str(study), "--store", str(store), "--resume", "--n-samples", "80"),
                    cwd=str(tmp_path))
    out_b, err_b = b.communicate(timeout=120)
    assert b.returncode == 0, err_b.decode()
    assert "took over the lock" in err_b.decode()
    before = (store / "zarr.json").read_bytes()
    procs.kill(a, signal.SIGCONT, group=False)
    _, err_a = a.communicate(timeout=120)
    assert a.returncode == 2 and "this driver's lock was taken over by" in err_a.decode(), err_a.decode()
    assert (store / "zarr.json").read_bytes() == before  # the woken driver wrote no attribute
    ds = xr.open_zarr(store, consolidated=False)
    assert ds.sizes["realization"] == 80 and (ds.status == 1).all() and np.allclose(ds.y, 2.0 * ds.a)
    assert json.loads(ds.attrs["sample_blocks"]) == [[0, 60], [60, 80]]
    runs = json.loads(ds.attrs["runs"])
    assert [(r["host"], r["outcome"]) for r in runs] == [("hosta", None), ("hostb", "complete")]
    assert not (store / lockmod.LOCK_NAME).exists()
