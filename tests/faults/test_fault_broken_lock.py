"""A lock whose zarr.json is not valid JSON: every reading command says so in one line and names
the remedy (not a bare JSONDecodeError); `run --resume` removes it once no driver can hold it
(a live driver rewrites its lock every heartbeat) and continues (issue 24)."""

from __future__ import annotations

import os
import textwrap
import time

import pytest
from fault_helpers import write_file

from uqdrill.cli import main

STUDY = textwrap.dedent("""
    import chaospy
    from uqdrill.study import Study

    def model(v):
        return {"y": 2.0 * v["a"]}

    study = Study(name="bl", model=model, random={"a": chaospy.Uniform(0, 1)}, qois=["y"], n_samples=12, seed=2)
""")


@pytest.fixture
def broken(tmp_path, capsys):
    study = write_file(tmp_path / "bl_study.py", STUDY)
    store = tmp_path / "bl.zarr"
    assert main(["run", str(study), "--store", str(store), "--scheduler", "synchronous", "--no-progress"]) == 0
    (store / "uqdrill_lock").mkdir()
    (store / "uqdrill_lock" / "zarr.json").write_text('{"zarr_format": 3, "node_ty')
    capsys.readouterr()
    return study, store


def _error(capsys, command):
    err = capsys.readouterr().err
    lines = [ln for ln in err.splitlines() if ln.startswith(f"uqdrill {command}: error: ")]
    assert len(lines) == 1 and "Traceback" not in err, err
    return lines[0]


@pytest.mark.parametrize("argv", [["status", "{store}"], ["status", "{store}", "--verify"],
                                  ["report", "{store}", "--out", "{tmp}/rep"], ["surrogate", "{store}", "--qoi", "y"]])
def test_every_reader_names_the_broken_lock_and_the_remedy(broken, tmp_path, capsys, argv):
    _, store = broken
    args = [a.format(store=store, tmp=tmp_path) for a in argv]
    assert main(args) == 2
    line = _error(capsys, args[0])
    assert "uqdrill_lock/zarr.json' is not valid JSON" in line and "--resume` removes it" in line, line
    assert f"remove the directory '{store / 'uqdrill_lock'}'" in line, line


def test_run_resume_removes_a_broken_lock_no_driver_holds(broken, capsys):
    study, store = broken
    old = time.time() - 60
    os.utime(store / "uqdrill_lock" / "zarr.json", (old, old))
    assert main(["run", str(study), "--store", str(store), "--scheduler", "synchronous", "--resume",
                 "--n-samples", "16", "--no-progress"]) == 0
    err = capsys.readouterr().err
    assert "removed the lock of" in err and "not valid JSON" in err, err
    assert not (store / "uqdrill_lock").exists()
    assert main(["status", str(store)]) == 0


def test_run_resume_leaves_a_fresh_broken_lock_alone(broken, capsys):
    study, store = broken
    assert main(["run", str(study), "--store", str(store), "--scheduler", "synchronous", "--resume",
                 "--no-progress"]) == 2
    assert "is not valid JSON" in _error(capsys, "run")
    assert (store / "uqdrill_lock" / "zarr.json").exists()


def test_a_live_driver_restores_its_lock_record_made_unreadable(tmp_path, monkeypatch):
    # the record a live driver holds, made invalid JSON in place: its next heartbeat writes it again
    # (as the remedy's message says), before another run would remove it as no driver's
    import zarr

    from uqdrill.store import lock as lockmod

    monkeypatch.setattr(lockmod, "HEARTBEAT_SECONDS", 0.1)
    store = tmp_path / "s.zarr"
    zarr.open_group(store, mode="w")
    held = lockmod.StoreLock(store).acquire()
    held.start_heartbeat()
    try:
        (store / "uqdrill_lock" / "zarr.json").write_text('{"zarr_format": 3, "node_ty')
        assert lockmod.broken_lock(store) is not None
        t0 = time.monotonic()
        while lockmod.broken_lock(store) is not None and time.monotonic() - t0 < 5:
            time.sleep(0.05)
        assert lockmod.broken_lock(store) is None and lockmod.read_lock(store)["token"] == held.token
        held.check()  # still its own
    finally:
        held.release()
    assert not (store / "uqdrill_lock").exists()
