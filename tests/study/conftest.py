"""Fixtures of the study-runner tests: a shared 2-worker LocalCluster, process helpers.

Every process a test starts binds 127.0.0.1 only and is killed at teardown.
"""

from __future__ import annotations

import contextlib
import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).parent))
import study_models  # noqa: E402
from processes import Procs, free_port, wait_for  # noqa: E402,F401  (shared with tests/faults)

try:  # workers must unpickle the test models whatever their sys.path
    import cloudpickle

    cloudpickle.register_pickle_by_value(study_models)
except Exception:  # pragma: no cover
    pass

PYTHON = sys.executable
REPO = Path(__file__).resolve().parents[2]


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


def write_study(tmp_path: Path, body: str, name: str = "study_file.py") -> Path:
    p = tmp_path / name
    p.write_text(body)
    return p
