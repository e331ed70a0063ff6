"""A lock record edited while its driver runs (its pid made to look dead, or its host and
heartbeat made to look foreign and stale) does not let a second driver take the store over
while the first still runs: the record carries a digest, an edited record is not trusted as
stale until no driver has rewritten it for STALE_SECONDS, and its holder restores it at its next
heartbeat. A holder also checks at each flush that the lock on disk is still its own. Two real
driver processes (issue 24, low case d)."""

from __future__ import annotations

import json
import os
import subprocess
import textwrap
import time

import pytest
import zarr
from fault_helpers import PYTHON, wait_for, write_file
from processes import ok_count

SLOW_STUDY = textwrap.dedent("""
    import os
    import time
    import chaospy
    from uqdrill.study import Study

    def model(v):  # slow while the hold file exists, so the first driver cannot finish early
        time.sleep(0.2 if os.path.exists(HOLD) else 0.02)
        return {"y": 2.0 * v["a"]}

    study = Study(name="edited", model=model, random={"a": chaospy.Uniform(0, 1)}, qois=["y"], n_samples=200, seed=1)
""")

#: the first driver, with a long heartbeat so that the edited record stays on disk while the second starts
FIRST = ("import sys, uqdrill.store.lock as l; l.HEARTBEAT_SECONDS = 30.0; from uqdrill.cli import main; "
         "sys.exit(main(sys.argv[1:]))")


def _dead_pid() -> int:
    p = subprocess.Popen([PYTHON, "-c", "pass"])
    p.wait()
    return p.pid


def _slow_study(tmp_path):
    """The study file, and the file whose presence keeps its model slow (created here)."""
    hold = tmp_path / "hold"
    hold.touch()
    return write_file(tmp_path / "edited.py", SLOW_STUDY.replace("HOLD", repr(str(hold)))), hold


def _edit(store, **changes):
    path = store / "uqdrill_lock" / "zarr.json"
    meta = json.loads(path.read_text())
    meta["attributes"]["uqdrill_lock"].update(changes)
    tmp = path.with_name("edit.tmp")
    tmp.write_text(json.dumps(meta))
    os.replace(tmp, path)


@pytest.mark.parametrize("edit", ["dead-pid", "foreign-stale"])
def test_an_edited_lock_record_does_not_let_a_second_driver_take_over(tmp_path, procs, edit):
    study, hold = _slow_study(tmp_path)
    store = tmp_path / "edited.zarr"
    args = ["run", str(study), "--store", str(store), "--scheduler", "synchronous", "--no-progress"]
    first = procs.start([PYTHON, "-c", FIRST, *args], cwd=str(tmp_path), stderr=subprocess.PIPE, text=True)
    wait_for(lambda: ok_count(store) >= 5, timeout=60, what="the first driver's results")
    if edit == "dead-pid":
        _edit(store, pid=_dead_pid())
    else:
        _edit(store, host="elsewhere", heartbeat_unix=time.time() - 3600)
    second = subprocess.run([PYTHON, "-m", "uqdrill", *args, "--resume"], capture_output=True, text=True,
                            timeout=120, cwd=str(tmp_path))
    lines = [ln for ln in second.stderr.splitlines() if ln.strip()]
    assert second.returncode == 2 and len(lines) == 1, second.stderr
    assert "is locked by another driver" in lines[0] and "edited" in lines[0], lines[0]
    hold.unlink()  # the first driver runs on at full speed
    assert first.wait(timeout=120) == 0, first.stderr.read()
    g = zarr.open_group(store, mode="r")
    assert (g["status"][:] == 1).all()
    runs = json.loads(g.attrs["runs"])
    assert [r["outcome"] for r in runs] == ["complete"] and runs[0]["pid"] == first.pid
    assert not (store / "uqdrill_lock").exists()


def test_a_holder_stops_at_its_next_flush_once_its_lock_is_not_its_own(tmp_path, procs):
    """Even between heartbeats (30 s here), the holder checks the lock on disk at each flush."""
    study, _ = _slow_study(tmp_path)
    store = tmp_path / "edited.zarr"
    args = ["run", str(study), "--store", str(store), "--scheduler", "synchronous", "--no-progress"]
    first = procs.start([PYTHON, "-c", FIRST, *args], cwd=str(tmp_path), stderr=subprocess.PIPE, text=True)
    wait_for(lambda: ok_count(store) >= 5, timeout=60, what="the first driver's results")
    _edit(store, token="e" * 32, owner="thief", host="elsewhere", pid=7)
    t0 = time.monotonic()
    assert first.wait(timeout=60) == 2
    assert time.monotonic() - t0 < 10
    err = first.stderr.read()
    assert "lock was taken over by thief on elsewhere, pid 7" in err, err
    assert 5 <= ok_count(store) < 200
