"""Helpers of the cluster tests, imported by name (``from cluster_helpers import ...``): a module of its own
rather than ``conftest``, whose name every test folder shares."""

from __future__ import annotations

import subprocess
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]


def jobs(job_name: str, states: str = "PENDING,CONFIGURING,RUNNING") -> list[tuple[str, str]]:
    """(job id, state) of the test's jobs waiting or running (finished ones are not listed)."""
    out = subprocess.run(["squeue", "-h", "-n", job_name, "-t", states, "-o", "%i %T"], capture_output=True,
                         text=True, timeout=30)
    return [tuple(line.split()) for line in out.stdout.splitlines() if line.strip()]
