"""Fixtures of the cluster tests: the test SLURM of ``.ci/slurm`` and profiles derived from
tests/cluster/slurm-local.yaml.

A test that needs SLURM skips when no test SLURM answers, unless CI is set: under CI
(``.ci/run`` starts it) a missing SLURM is a failure, not a silent skip."""

from __future__ import annotations

import itertools
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
import yaml

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))
LOCAL_PROFILE = HERE / "slurm-local.yaml"
_names = itertools.count()


def slurm_problem() -> str | None:
    """Why the test SLURM cannot be used (None: it answers and its node is up)."""
    if shutil.which("sbatch") is None or shutil.which("sinfo") is None:
        return "SLURM is not installed (sbatch/sinfo not found)"
    try:
        out = subprocess.run(["sinfo", "-h", "-N", "-o", "%t"], capture_output=True, text=True, timeout=20)
    except subprocess.TimeoutExpired:
        return "sinfo did not answer within 20 s"
    if out.returncode != 0:
        return f"sinfo failed: {out.stderr.strip()[:200]}"
    if not any(s.strip().rstrip("*~#") in ("idle", "mix", "alloc") for s in out.stdout.split()):
        return f"the SLURM node is not up (sinfo: {out.stdout.strip()!r})"
    return None


@pytest.fixture(scope="session")
def slurm():
    why = slurm_problem()
    if why:
        msg = f"no test SLURM: {why}; start one (as root) with `.ci/slurm up`"
        if os.environ.get("CI"):
            pytest.fail(f"{msg} (CI is set: the SLURM tests must run, see .ci/run)", pytrace=False)
        pytest.skip(msg)


@pytest.fixture
def profile(tmp_path):
    """profile(**changes) -> path of a copy of slurm-local.yaml; ``cluster.KEY`` changes a cluster
    keyword, ``watchdog=``/``adapt=``/``scale=`` the top level (None removes). Every job of the
    test has its own name and is cancelled at teardown."""
    names = []

    def make(name: str = "prof", **changes) -> Path:
        prof = yaml.safe_load(LOCAL_PROFILE.read_text())
        job = f"uqt{os.getpid()}-{next(_names)}"
        names.append(job)
        prof["cluster"].update(job_name=job, log_directory=str(tmp_path / "logs"),
                               shared_temp_directory=str(tmp_path / "creds"))
        for k, v in changes.items():
            top, _, sub = k.partition("__")
            where, key = (prof["cluster"], sub) if top == "cluster" else (prof, top)
            if v is None:
                where.pop(key, None)
            else:
                where[key] = v
        path = tmp_path / f"{name}.yaml"
        path.write_text(yaml.safe_dump(prof))
        return path

    yield make
    for job in names:
        if shutil.which("scancel"):
            subprocess.run(["scancel", "-n", job], capture_output=True, timeout=30)
