"""`uqdrill run --cluster <profile>` end to end on the test SLURM of `.ci/slurm` (dask-jobqueue
SLURMCluster, TLS on, loopback): a study completes; `scancel` of a worker job mid-run loses
nothing; workers that reach their `--lifetime` are replaced; a burst of 1000 one-realisation
tasks runs each realisation once; the driver SIGKILLed while jobs wait in the queue resumes to
the uninterrupted store bit for bit. Tiny custom models: each test takes seconds."""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import textwrap
import time

import numpy as np
import pytest
import xarray as xr
import zarr
from cluster_helpers import jobs
from faults.fault_helpers import assert_same_store
from processes import ok_count, wait_for

from uqdrill.study import load_study, run

PYTHON = sys.executable

# the driver's environment sets the model's sleep (the worker jobs inherit it through sbatch); the
# reference run, in this process, has none: the same study file, the same code identity
STUDY = textwrap.dedent("""
    import os
    import time
    import chaospy
    from uqdrill.study import Study

    def model(v, rng):
        time.sleep(float(os.environ.get("UQT_SLEEP", "0")))
        return {"y": 2.0 * v["a"] + 1.0, "u": rng.random()}

    study = Study(name="slurm", model=model, random={"a": chaospy.Uniform(0, 1)}, qois=["y", "u"],
                  n_samples=N, seed=11)
""")


def _study(tmp_path, n: int, sleep: float):
    p = tmp_path / "slurm_study.py"
    p.write_text(STUDY.replace("=N,", f"={n},"))
    return p, {"UQT_SLEEP": repr(sleep)}


def _start(procs, tmp_path, study, store, prof, *extra, env=None):
    log = open(tmp_path / f"driver-{store.name}.log", "ab")
    p = procs.start([PYTHON, "-m", "uqdrill", "run", str(study), "--store", str(store), "--cluster", str(prof),
                     "--no-progress", *extra], cwd=str(tmp_path), stdout=log, stderr=log, env=env or {})
    log.close()
    return p


def _finish(p, tmp_path, store, timeout=240):
    try:
        rc = p.wait(timeout=timeout)
    except subprocess.TimeoutExpired:
        p.kill()
        raise AssertionError(f"the driver did not finish within {timeout} s")
    out = (tmp_path / f"driver-{store.name}.log").read_text()
    assert rc == 0, out
    return out


def _reference(tmp_path, study_file):
    """The same study, uninterrupted, in this process (same machine and libraries)."""
    ref = tmp_path / "ref.zarr"
    run(load_study(study_file), store=ref, scheduler="synchronous", progress=False)
    return ref


def _job_name(prof) -> str:
    import yaml

    return yaml.safe_load(prof.read_text())["cluster"]["job_name"]


@pytest.mark.timeout(300)
def test_a_study_completes_through_slurm_with_tls(slurm, profile, procs, tmp_path):
    study, env = _study(tmp_path, 200, 0.01)
    store = tmp_path / "a.zarr"
    prof = profile()
    out = _finish(_start(procs, tmp_path, study, store, prof, env=env), tmp_path, store)
    assert "done: 200 realisations: 200 ok" in out
    ds = xr.open_zarr(store, consolidated=False)
    assert (ds.status == 1).all()
    np.testing.assert_array_equal(ds.y.values, 2 * ds.a.values + 1)
    workers = set(ds.worker.values)
    assert all(w.startswith("tls://127.0.0.1:") for w in workers), workers  # TLS, loopback only
    assert len(workers) == 2  # both worker jobs
    assert_same_store(store, _reference(tmp_path, study))
    runs = json.loads(zarr.open_group(store, mode="r").attrs["runs"])
    assert "(slurm)" in json.dumps(runs[-1])
    wait_for(lambda: not jobs(_job_name(prof)), timeout=60, what="the worker jobs to end with the run")


@pytest.mark.timeout(300)
def test_scancel_of_a_worker_job_mid_run_loses_nothing(slurm, profile, procs, tmp_path):
    study, env = _study(tmp_path, 300, 0.05)
    store = tmp_path / "b.zarr"
    prof = profile()
    p = _start(procs, tmp_path, study, store, prof, "--batch-size", "3",
               env={**env, "DASK_DISTRIBUTED__DEPLOY__LOST_WORKER_TIMEOUT": "2s"})
    wait_for(lambda: ok_count(store) >= 40, timeout=120, what="40 results")
    running = [j for j, s in jobs(_job_name(prof)) if s == "RUNNING"]
    assert len(running) == 2
    subprocess.run(["scancel", running[0]], check=True, timeout=30)
    n_at_kill = ok_count(store)
    out = _finish(p, tmp_path, store)
    assert n_at_kill < 300, "the run ended before the scancel: nothing was tested"
    ds = xr.open_zarr(store, consolidated=False).load()
    assert (ds.status == 1).all(), out
    assert_same_store(store, _reference(tmp_path, study))
    # only what was in flight on the cancelled job ran again: at most the tasks in flight (4 x 3)
    rerun = int((ds.attempts.values > 1).sum())
    assert (ds.attempts.values >= 1).all() and rerun <= 12, rerun
    assert len(set(ds.worker.values)) >= 2


@pytest.mark.timeout(300)
def test_worker_jobs_that_reach_their_lifetime_are_replaced(slurm, profile, procs, tmp_path):
    study, env = _study(tmp_path, 300, 0.05)  # about 8 s of work on 2 workers, each retires after ~4 s
    store = tmp_path / "c.zarr"
    prof = profile(cluster__worker_extra_args=["--lifetime", "4s", "--lifetime-stagger", "1s"],
                   cluster__walltime="00:01:00")
    out = _finish(_start(procs, tmp_path, study, store, prof, "--batch-size", "2",
                         env={**env, "DASK_DISTRIBUTED__DEPLOY__LOST_WORKER_TIMEOUT": "1s"}), tmp_path, store)
    ds = xr.open_zarr(store, consolidated=False).load()
    assert (ds.status == 1).all(), out
    assert_same_store(store, _reference(tmp_path, study))
    n_jobs = len(list((tmp_path / "logs").glob("*.err")))
    assert n_jobs >= 3 and len(set(ds.worker.values)) >= 3, (n_jobs, set(ds.worker.values))


@pytest.mark.timeout(300)
def test_a_burst_of_1000_short_tasks_runs_every_realisation_once(slurm, profile, procs, tmp_path):
    study, env = _study(tmp_path, 1000, 0.0)
    store = tmp_path / "d.zarr"
    t0 = time.monotonic()
    out = _finish(_start(procs, tmp_path, study, store, profile(), "--batch-size", "1", env=env), tmp_path, store)
    ds = xr.open_zarr(store, consolidated=False).load()
    assert (ds.status == 1).all(), out
    assert (ds.attempts.values == 1).all()  # every realisation submitted exactly once
    assert_same_store(store, _reference(tmp_path, study))
    print(f"1000 one-realisation tasks on 2 SLURM workers: {time.monotonic() - t0:.1f} s")


@pytest.mark.timeout(400)
def test_the_driver_killed_while_jobs_are_queued_resumes_bit_identically(slurm, profile, procs, tmp_path):
    study, env = _study(tmp_path, 400, 0.05)
    store = tmp_path / "e.zarr"
    prof = profile(adapt={"minimum_jobs": 4, "maximum_jobs": 4})  # 2 cores: 2 jobs run, 2 wait
    name = _job_name(prof)
    p = _start(procs, tmp_path, study, store, prof, "--batch-size", "2", env=env)
    wait_for(lambda: ok_count(store) >= 30, timeout=120, what="30 results")
    states = [s for _, s in jobs(name)]
    assert states.count("PENDING") == 2 and states.count("RUNNING") == 2, states
    procs.kill(p, signal.SIGKILL)
    p.wait(timeout=30)
    n_kept = ok_count(store)
    assert 30 <= n_kept < 400
    # the killed driver's jobs: their workers would exit after death_timeout; cancel them now
    subprocess.run(["scancel", "-n", name], timeout=30)
    wait_for(lambda: not jobs(name), timeout=60, what="the orphaned jobs to go")
    out = _finish(_start(procs, tmp_path, study, store, prof, "--resume", env=env), tmp_path, store)
    assert f"{n_kept} realisations already finished" in out or "already finished" in out, out
    assert_same_store(store, _reference(tmp_path, study))
