"""A full disk (ENOSPC) at each phase of a run: the run stops with a clear error, and once space
is freed the same call completes and the store equals the uninterrupted one bit for bit.

The disk is "full" through a patched writer: from the n-th write event of a phase on, every
zarr chunk or metadata write and every lock write raises ``OSError(ENOSPC)`` until freed.
"""

from __future__ import annotations

import errno
import shutil
import threading
from collections import Counter

import pytest
from fault_helpers import SWEEP_STUDY, assert_same_store, write_file

from uqdrill.store import faults, lock
from uqdrill.store.errors import StoreWriteError
from uqdrill.study import load_study, run

SIZES = (40, 72)


class Disk:
    """Counts write events per phase; fills up at the n-th one of a phase, until `free()`."""

    def __init__(self, monkeypatch):
        import zarr.storage._local as local

        self.counts: Counter = Counter()
        self.full = False
        self.trigger: tuple[str, int] | None = None
        self.failed = 0
        orig_set, orig_json = local.LocalStore._set, lock._write_json
        disk = self

        async def _set(self, key, value, exclusive=False):
            disk.event("zarr.set")
            return await orig_set(self, key, value, exclusive=exclusive)

        def _write_json(path, data):
            disk.event("lock")
            return orig_json(path, data)

        monkeypatch.setattr(local.LocalStore, "_set", _set)
        monkeypatch.setattr(lock, "_write_json", _write_json)

    def event(self, what: str) -> None:
        ph = faults.current_phase()
        # the lock's heartbeat (a thread of its own, every HEARTBEAT_SECONDS) writes when it wakes, so how
        # many of its writes fall in a phase depends on the machine's load: they fail on a full disk but are
        # not counted, so that the n-th write of a phase is the same write in every run
        if threading.current_thread().name != lock.HEARTBEAT_THREAD:
            self.counts[ph] += 1
            if self.trigger and ph == self.trigger[0] and self.counts[ph] >= self.trigger[1]:
                self.full = True
        if self.full:
            self.failed += 1
            raise OSError(errno.ENOSPC, "No space left on device")

    def fill_at(self, phase: str, n: int) -> None:
        self.counts.clear()
        self.trigger = (phase, n)

    def free(self) -> None:
        self.full, self.trigger = False, None


def _run(study, store, n):
    return run(study, store=store, scheduler="synchronous", n_samples=n, chunk_size=16, flush_interval=0.0,
               echo=lambda msg: None)


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    d = tmp_path_factory.mktemp("enospc")
    study = load_study(write_file(d / "enospc_study.py", SWEEP_STUDY))
    refs, counts = [], []
    with pytest.MonkeyPatch.context() as mp:
        disk = Disk(mp)
        for i, n in enumerate(SIZES):
            disk.counts.clear()
            _run(study, d / "ref.zarr", n)
            counts.append(Counter(disk.counts))
            refs.append(d / f"ref-{i}.zarr")
            shutil.copytree(d / "ref.zarr", refs[-1])
    return d, study, refs, counts


CASES = [(0, "create", 0.05), (0, "create", 0.5), (0, "create", 0.95),
         (0, "idle", 0.5), (0, "flush", 0.3), (0, "flush", 0.9),
         (1, "idle", 0.5), (1, "extend", 0.05), (1, "extend", 0.5), (1, "extend", 0.95),
         (1, "flush", 0.5), (1, "flush", 1.0)]


@pytest.mark.parametrize("cmd,phase,frac", CASES, ids=[f"cmd{c}-{p}-{f:g}" for c, p, f in CASES])
def test_a_full_disk_stops_the_run_and_once_freed_the_same_call_completes(reference, monkeypatch, cmd, phase, frac):
    d, study, refs, counts = reference
    store = d / f"full-{cmd}-{phase}-{frac:g}.zarr"
    if cmd:
        shutil.copytree(refs[cmd - 1], store)
    disk = Disk(monkeypatch)
    total = counts[cmd][phase]
    assert total >= 2, counts[cmd]
    disk.fill_at(phase, min(total, max(1, round(frac * total))))
    with pytest.raises(StoreWriteError, match="No space left on device") as info:
        _run(study, store, SIZES[cmd])
    assert disk.failed >= 1
    msg = str(info.value)
    assert "free space" in msg and str(store) in msg
    disk.free()
    _run(study, store, SIZES[cmd])
    assert_same_store(store, refs[cmd])


def test_the_cli_reports_a_full_disk_as_one_error_line(reference, monkeypatch, capsys):
    from uqdrill.cli import main

    d, study, refs, counts = reference
    store = d / "cli-full.zarr"
    shutil.copytree(refs[0], store)
    disk = Disk(monkeypatch)
    disk.fill_at("extend", 3)
    rc = main(["run", study.source_file, "--store", str(store), "--n-samples", "72", "--scheduler", "synchronous",
               "--no-progress"])
    err = capsys.readouterr().err
    errors = [line for line in err.splitlines() if "error:" in line]
    assert rc == 2 and len(errors) == 1 and "Traceback" not in err
    assert errors[0].startswith("uqdrill run: error: extending ") and "No space left on device" in errors[0]
    assert "run the same command again" in errors[0]
