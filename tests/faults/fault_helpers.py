"""Helpers of the fault suite: processes, the fork server, study files, comparing stores."""

from __future__ import annotations

import contextlib
import json
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
from processes import Procs, free_port, wait_for  # noqa: F401  (tests/processes.py, shared with tests/study)

PYTHON = sys.executable
HERE = Path(__file__).resolve().parent
REPO = HERE.parents[1]

#: variables that depend on the run (timing, worker, submissions), not on the model
RUN_DEPENDENT = ("wall_time", "worker", "finished_at", "attempts")
#: attributes two stores of the same study and the same code share
SAME_ATTRS = ("uqdrill_study", "uqdrill_study_hash", "uqdrill_code", "sample_blocks", "input_names", "qoi_names",
              "series_names", "chunk_size", "uqdrill_store_format", "seed", "sampling_rule", "n_replicates",
              "study_name")

#: the study of the kill and ENOSPC sweeps: two quantities, a series, a failing subset, the
#: realisation's own stream; the model marks its calls (phase "run" of the fork server)
SWEEP_STUDY = textwrap.dedent('''
    import time

    import chaospy
    import numpy as np

    from uqdrill.store import faults
    from uqdrill.study import Study

    GRID = np.linspace(0.0, 1.0, 5)


    def model(v, rng):
        faults.point("model.call")
        time.sleep(0.001)
        if v["a"] > 0.9:
            raise ValueError(f"a = {v['a']:.4f} is too large")
        return {"y": v["a"] ** 2 + v["b"], "u": rng.random(), "curve": v["a"] * GRID}


    study = Study(name="sweep", model=model, random={"a": chaospy.Uniform(0, 1), "b": chaospy.Normal(0, 1)},
                  qois=["y", "u"], series={"curve": {"dim": "x", "grid": GRID}}, n_samples=40, seed=7)
''')


def write_file(path: Path, text: str) -> Path:
    path.write_text(text)
    return path


class ForkServer:
    """Client of tests/faults/forkserver.py (see its docstring)."""

    def __init__(self, procs: Procs, workdir: Path):
        self.workdir = workdir
        self.p = procs.start([PYTHON, str(HERE / "forkserver.py")], stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                             stderr=open(workdir / "forkserver.log", "wb"), cwd=str(workdir))
        ready = json.loads(self.p.stdout.readline() or "{}")
        assert ready.get("ready"), "the fork server did not start (see forkserver.log)"
        self.n = 0

    def run(self, argv: list[str], *, kill: dict | None = None, record: Path | None = None,
            cwd: Path | None = None) -> tuple[int, str, str]:
        """(exit code, stdout, stderr) of ``uqdrill <argv>`` in a forked child (-9: SIGKILLed)."""
        self.n += 1
        out, err = self.workdir / f"cmd{self.n}.out", self.workdir / f"cmd{self.n}.err"
        req = {"argv": [str(a) for a in argv], "cwd": str(cwd or self.workdir), "stdout": str(out),
               "stderr": str(err), "kill": kill, "record": str(record) if record else None}
        self.p.stdin.write((json.dumps(req) + "\n").encode())
        self.p.stdin.flush()
        line = self.p.stdout.readline()
        reply = json.loads(line or "{}")
        assert "exitcode" in reply, f"fork server: {reply or 'no reply'}"
        return reply["exitcode"], out.read_text(), err.read_text()


def _array_bytes(a) -> object:
    a = np.asarray(a)
    if a.dtype.kind in "OTU":
        return [str(x) for x in a.ravel()]
    return a.tobytes()


def store_arrays(path: Path) -> dict[str, object]:
    import zarr

    g = zarr.open_group(path, mode="r")
    return {k: (tuple(g[k].shape), str(g[k].dtype), _array_bytes(g[k][...])) for k in sorted(g.array_keys())}


def assert_same_store(path: Path, ref: Path, *, ignore: tuple[str, ...] = RUN_DEPENDENT) -> None:
    """Every array (but the run-dependent ones) equal bit for bit, the identity attributes equal,
    no transaction, no lock, no leftovers next to the store."""
    import zarr

    a, b = store_arrays(path), store_arrays(ref)
    assert sorted(a) == sorted(b)
    for k in a:
        if k in ignore:
            assert a[k][0] == b[k][0], k
            continue
        assert a[k][0] == b[k][0] and a[k][1] == b[k][1], (k, a[k][:2], b[k][:2])
        assert a[k][2] == b[k][2], f"{k} differs from the uninterrupted run"
    ga, gb = zarr.open_group(path, mode="r").attrs, zarr.open_group(ref, mode="r").attrs
    for k in SAME_ATTRS:
        assert ga.get(k) == gb.get(k), k
    assert "uqdrill_transaction" not in ga
    runs = json.loads(ga["runs"])
    assert runs[-1]["outcome"] == "complete"
    assert not (path / "uqdrill_lock").exists()
    leftovers = [p.name for p in path.parent.iterdir() if p.name.startswith(f".{path.name}.")]
    assert not leftovers, leftovers


@contextlib.contextmanager
def make_client(n_workers: int, **kw):
    """A client on a real LocalCluster of uqdrill's kind (allowed_failures 0); both closed at exit."""
    from distributed import Client

    from uqdrill.study.cluster import local_cluster

    import dask

    kw.setdefault("silence_logs", 50)
    before = dict(dask.config.config)
    cluster = local_cluster(n_workers=n_workers, **kw)
    client = Client(cluster)
    try:
        yield client
    finally:
        with contextlib.suppress(Exception):
            client.close()
        with contextlib.suppress(Exception):
            cluster.close(timeout=30)
        for k in ("scheduler", "shuffle"):  # a client whose scheduler died leaves itself the default
            if k in before:
                dask.config.config[k] = before[k]
            else:
                dask.config.config.pop(k, None)
