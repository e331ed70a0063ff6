"""SIGKILL of the driver at 21 moments spread over creation, extension, running, flushing and
the lock hand-over: every time, the same command run again completes and the store equals
the uninterrupted one bit for bit (docs/store-format.md, "Transactions").

The scenario: ``uqdrill run S --n-samples 40`` (creates the store, runs it), then
``uqdrill run S --n-samples 72`` (extends it, runs the new realisations), with the
synchronous scheduler, chunks of 16 realisations and a flush after every batch (the fork
server), so that a small study crosses many chunk boundaries.
"""

from __future__ import annotations

import json
import shutil
from collections import Counter
from dataclasses import dataclass
from pathlib import Path

import pytest
import zarr
from fault_helpers import SWEEP_STUDY, assert_same_store, write_file


def command(study: Path, store: Path, n: int) -> list:
    return ["run", study, "--store", store, "--n-samples", str(n), "--scheduler", "synchronous", "--no-progress"]


SIZES = (40, 72)


@dataclass
class Sweep:
    dir: Path
    study: Path
    refs: list[Path]  # the uninterrupted store after each command
    counts: list[Counter]  # events per phase of each command of the uninterrupted run

    @property
    def ref(self) -> Path:
        return self.refs[-1]

    def store_before(self, cmd: int, store: Path) -> Path:
        """``store`` as the uninterrupted commands before ``cmd`` left it."""
        if cmd:
            shutil.copytree(self.refs[cmd - 1], store)
        return store

    def n_at(self, cmd: int, phase: str, frac: float) -> int:
        total = self.counts[cmd][phase]
        assert total >= 3, (cmd, phase, self.counts[cmd])
        return min(total, max(1, round(frac * total)))


@pytest.fixture(scope="module")
def sweep(forkserver, tmp_path_factory):
    d = tmp_path_factory.mktemp("sweep")
    study = write_file(d / "sweep_study.py", SWEEP_STUDY)
    ref = d / "ref.zarr"
    counts, refs = [], []
    for i, n in enumerate(SIZES):
        rec = d / f"ref{i}.events"
        rc, _, err = forkserver.run(command(study, ref, n), record=rec)
        assert rc == 0, err
        counts.append(Counter(json.loads(line)[0] for line in rec.read_text().splitlines()))
        refs.append(d / f"ref-after-{i}.zarr")
        shutil.copytree(ref, refs[-1])
    return Sweep(d, study, refs, counts)


# (command, phase, position within the phase's events of the uninterrupted run). The flushes are
# timed (every flush_interval), so a run faster than the uninterrupted one may flush less: the last
# flush moment is taken at 0.85 of its events, not at its very last one, which such a run may not reach
MOMENTS = [
    (0, "create", 0.02), (0, "create", 0.3), (0, "create", 0.6), (0, "create", 0.9), (0, "create", 1.0),
    (0, "run", 0.1), (0, "run", 0.5), (0, "run", 0.95),
    (0, "flush", 0.1), (0, "flush", 0.5), (0, "flush", 0.85),
    (1, "idle", 0.5),
    (1, "extend", 0.05), (1, "extend", 0.4), (1, "extend", 0.8), (1, "extend", 1.0),
    (1, "run", 0.3), (1, "run", 0.8),
    (1, "flush", 0.2), (1, "flush", 0.6), (1, "flush", 0.85),
]


def test_the_sweep_covers_every_phase(sweep):
    assert len(MOMENTS) >= 20
    for cmd, counts in enumerate(sweep.counts):
        assert counts["flush"] >= 20 and counts["run"] == SIZES[cmd] - (SIZES[0] if cmd else 0)
    assert sweep.counts[0]["create"] >= 20 and sweep.counts[1]["extend"] >= 20


@pytest.mark.parametrize("cmd,phase,frac", MOMENTS, ids=[f"cmd{c}-{p}-{f:g}" for c, p, f in MOMENTS])
def test_sigkill_then_the_same_command_gives_the_uninterrupted_store(sweep, forkserver, cmd, phase, frac):
    store = sweep.store_before(cmd, sweep.dir / f"kill-{cmd}-{phase}-{frac:g}.zarr")
    marker = sweep.dir / f"kill-{cmd}-{phase}-{frac:g}.json"
    n = sweep.n_at(cmd, phase, frac)
    rc, _, err = forkserver.run(command(sweep.study, store, SIZES[cmd]), kill={"phase": phase, "n": n,
                                                                                 "marker": str(marker)})
    assert rc == -9, f"not killed ({rc}): {err}"
    where = json.loads(marker.read_text())
    assert where[0] == phase
    pending_txn = store.exists() and "uqdrill_transaction" in zarr.open_group(store, mode="r").attrs
    rc, _, err = forkserver.run(command(sweep.study, store, SIZES[cmd]))
    assert rc == 0, err
    if pending_txn:
        assert "rolled back an interrupted extension" in err
    if store.exists() and cmd == 0 and phase == "create":
        assert "took over the lock" not in err or "its driver is gone" in err
    assert_same_store(store, sweep.refs[cmd])


def test_a_kill_during_the_roll_back_of_an_interrupted_extension_is_rolled_back_next_time(sweep, forkserver):
    store = sweep.store_before(1, sweep.dir / "nested.zarr")
    n = sweep.n_at(1, "extend", 0.7)
    assert forkserver.run(command(sweep.study, store, 72), kill={"phase": "extend", "n": n,
                                                                 "marker": str(sweep.dir / "n1.json")})[0] == -9
    assert "uqdrill_transaction" in zarr.open_group(store, mode="r").attrs
    # the next run is killed while it rolls the extension back
    rc, _, _ = forkserver.run(command(sweep.study, store, 72), kill={"phase": "recover", "n": 3,
                                                                     "marker": str(sweep.dir / "n2.json")})
    assert rc == -9
    rc, _, err = forkserver.run(command(sweep.study, store, 72))
    assert rc == 0 and "rolled back an interrupted extension of" in err, err
    assert_same_store(store, sweep.ref)


def test_status_and_report_on_a_store_with_an_interrupted_extension(sweep, forkserver):
    store = sweep.store_before(1, sweep.dir / "txn.zarr")
    n = sweep.n_at(1, "extend", 0.5)
    assert forkserver.run(command(sweep.study, store, 72), kill={"phase": "extend", "n": n,
                                                                 "marker": str(sweep.dir / "t.json")})[0] == -9
    rc, out, _ = forkserver.run(["status", store])
    assert rc == 0 and "total    40" in out and "unfinished (interrupted)" in out, out
    assert "- stale: process" in out and "the next run takes it over" in out
    rc, _, err = forkserver.run(["report", store, "--no-bootstrap", "--out", sweep.dir / "txn_report"])
    assert rc == 2 and err.count("\n") == 1 and "has an unfinished extension (from 40 to 72" in err, err
