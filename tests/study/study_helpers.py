"""Helpers of the study-runner tests, imported by name (``from study_helpers import ...``): a module of its
own rather than ``conftest``, whose name every test folder shares (``from conftest import`` found the conftest
of another folder first when both were collected in one run)."""

from __future__ import annotations

import contextlib
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from processes import Procs, free_port, wait_for  # noqa: E402,F401  (shared with tests/faults)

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


def write_study(tmp_path: Path, body: str, name: str = "study_file.py") -> Path:
    p = tmp_path / name
    p.write_text(body)
    return p
