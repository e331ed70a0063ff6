"""Fixtures of the study-runner tests: a shared 2-worker LocalCluster, process helpers.

Every process a test starts binds 127.0.0.1 only and is killed at teardown.
"""

from __future__ import annotations

import contextlib
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).parent))
import study_models  # noqa: E402

try:  # workers must unpickle the test models whatever their sys.path
    import cloudpickle

    cloudpickle.register_pickle_by_value(study_models)
except Exception:  # pragma: no cover
    pass

PYTHON = sys.executable
REPO = Path(__file__).resolve().parents[2]


def free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@contextlib.contextmanager
def make_client(n_workers: int):
    """A client on a real LocalCluster; both are closed at exit (closing a Client does not
    close a cluster passed to it)."""
    from distributed import Client, LocalCluster

    cluster = LocalCluster(n_workers=n_workers, threads_per_worker=1, processes=True, dashboard_address="127.0.0.1:0",
                           host="127.0.0.1", silence_logs=40)
    client = Client(cluster)
    try:
        yield client
    finally:
        client.close()
        cluster.close()


@pytest.fixture(scope="session")
def client2():
    """A real LocalCluster: 2 worker processes x 1 thread."""
    with make_client(2) as client:
        yield client


class Procs:
    """Start processes in their own session; kill every one of them (whole group) at the end."""

    def __init__(self):
        self.procs: list[subprocess.Popen] = []

    def start(self, args, **kw) -> subprocess.Popen:
        kw.setdefault("stdout", subprocess.PIPE)
        kw.setdefault("stderr", subprocess.PIPE)
        env = dict(os.environ)
        env.update(kw.pop("env", {}))
        env.setdefault("PYTHONUNBUFFERED", "1")
        p = subprocess.Popen(args, start_new_session=True, env=env, **kw)
        self.procs.append(p)
        return p

    def kill(self, p: subprocess.Popen, sig=signal.SIGKILL, group: bool = True) -> None:
        try:
            if group:
                os.killpg(p.pid, sig)
            else:
                p.send_signal(sig)
        except ProcessLookupError:
            pass

    def close(self) -> None:
        for p in self.procs:
            self.kill(p, signal.SIGKILL)
        for p in self.procs:
            try:
                p.wait(timeout=10)
            except subprocess.TimeoutExpired:  # pragma: no cover
                pass
            for f in (p.stdout, p.stderr):
                if f:
                    f.close()


@pytest.fixture
def procs():
    pr = Procs()
    try:
        yield pr
    finally:
        pr.close()


def wait_for(cond, timeout: float, interval: float = 0.05, what: str = "condition"):
    t0 = time.monotonic()
    while time.monotonic() - t0 < timeout:
        v = cond()
        if v:
            return v
        time.sleep(interval)
    raise AssertionError(f"timed out after {timeout} s waiting for {what}")


def write_study(tmp_path: Path, body: str, name: str = "study_file.py") -> Path:
    p = tmp_path / name
    p.write_text(body)
    return p
