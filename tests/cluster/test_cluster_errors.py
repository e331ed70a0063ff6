"""Cluster errors are one ``uqdrill run: error:`` line naming the profile field or the cause,
exit status 2, and the store untouched: the shipped profiles unedited (no ib0, no PBS and no
node0 here), and on the test SLURM a wrong queue or account, a job sbatch refuses, a worker or
nanny that does not start (retried a bounded number of times first)."""

from __future__ import annotations

import shutil
import textwrap
from pathlib import Path

import pytest
import yaml
from cluster_helpers import REPO
from faults.fault_helpers import store_arrays

from uqdrill.cli import main

STUDY = textwrap.dedent("""
    import chaospy
    from uqdrill.study import Study

    def model(v):
        return {"y": 2.0 * v["a"]}

    study = Study(name="err", model=model, random={"a": chaospy.Uniform(0, 1)}, qois=["y"], n_samples=8, seed=3)
""")


@pytest.fixture
def study_file(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)  # the shipped profiles' log_directory is relative
    p = tmp_path / "err_study.py"
    p.write_text(STUDY)
    return p


def _one_error(capsys, rc: int) -> str:
    err = capsys.readouterr().err
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert rc == 2, err
    assert len(lines) == 1 and lines[0].startswith("uqdrill run: error: cluster profile "), err
    return lines[0]


def _run(study_file, store, prof, *extra):
    return main(["run", str(study_file), "--store", str(store), "--cluster", str(prof), "--no-progress", *extra])


@pytest.mark.timeout(120)
@pytest.mark.parametrize("name", ["slurm", "pbs"])
def test_a_shipped_jobqueue_profile_unedited_names_its_interface(study_file, tmp_path, capsys, name):
    store = tmp_path / "s.zarr"
    line = _one_error(capsys, _run(study_file, store, REPO / "environments" / f"{name}.yaml"))
    assert "cluster.interface = 'ib0' is not a network interface of this machine" in line and "lo" in line
    assert not store.exists()


@pytest.mark.timeout(120)
def test_pbs_without_pbs_names_the_missing_qsub(study_file, tmp_path, capsys):
    if shutil.which("qsub"):
        pytest.skip("this machine has a qsub")
    prof = yaml.safe_load((REPO / "environments" / "pbs.yaml").read_text())
    prof["cluster"].update(interface="lo", shared_temp_directory=str(tmp_path / "creds"))
    p = tmp_path / "pbs-lo.yaml"
    p.write_text(yaml.safe_dump(prof))
    store = tmp_path / "s.zarr"
    line = _one_error(capsys, _run(study_file, store, p))
    assert "the PBS command 'qsub' was not found" in line
    assert not store.exists()


@pytest.mark.timeout(120)
def test_the_shipped_ssh_profile_unedited_names_its_hosts(study_file, tmp_path, capsys):
    pytest.importorskip("asyncssh")
    store = tmp_path / "s.zarr"
    line = _one_error(capsys, _run(study_file, store, REPO / "environments" / "ssh.yaml"))
    assert "cannot log in by SSH to cluster.hosts = ['node0'" in line
    assert not store.exists()


@pytest.mark.timeout(120)
def test_a_wrong_interface_leaves_an_existing_store_as_it_was(study_file, tmp_path, capsys):
    store = tmp_path / "s.zarr"
    assert main(["run", str(study_file), "--store", str(store), "--scheduler", "synchronous", "--no-progress",
                 "--n-samples", "4"]) == 0
    before = store_arrays(store)
    files = sorted((p.relative_to(store), p.stat().st_mtime_ns) for p in store.rglob("*"))
    capsys.readouterr()
    rc = _run(study_file, store, REPO / "environments" / "slurm.yaml", "--resume", "--n-samples", "8")
    assert "cluster.interface = 'ib0'" in _one_error(capsys, rc)
    assert store_arrays(store) == before
    assert sorted((p.relative_to(store), p.stat().st_mtime_ns) for p in store.rglob("*")) == files


@pytest.mark.timeout(120)
def test_a_wrong_queue_is_named(slurm, profile, study_file, tmp_path, capsys):
    store = tmp_path / "s.zarr"
    line = _one_error(capsys, _run(study_file, store, profile(cluster__queue="nosuchpartition")))
    assert "SLURM refused the worker job (check cluster.queue = 'nosuchpartition')" in line
    assert "Invalid partition" in line
    assert not store.exists()


@pytest.mark.timeout(120)
def test_a_wrong_account_is_named(slurm, profile, study_file, tmp_path, capsys):
    # the test SLURM's partition `restricted` allows the account uqdrill only, and without slurmdbd
    # no account is known: its jobs stay pending "account not known" for ever
    store = tmp_path / "s.zarr"
    line = _one_error(capsys, _run(study_file, store, profile(cluster__queue="restricted",
                                                              cluster__account="nosuch")))
    assert "SLURM keeps the worker job" in line and "check cluster.account = 'nosuch'" in line
    assert not store.exists()


@pytest.mark.timeout(120)
def test_a_job_sbatch_refuses_is_named(slurm, profile, study_file, tmp_path, capsys):
    store = tmp_path / "s.zarr"
    line = _one_error(capsys, _run(study_file, store, profile(cluster__memory="900GB")))
    assert "SLURM refused the worker job (check cluster.memory = '900GB')" in line
    assert "Requested node configuration is not available" in line
    assert not store.exists()


@pytest.mark.timeout(180)
@pytest.mark.parametrize("change,cause", [
    ({"cluster__python": "/nonexistent/python3"}, "No such file or directory"),
    ({"cluster__worker_extra_args": ["--preload", "uqdrill_no_such_module"]}, "uqdrill_no_such_module"),
], ids=["worker-python-missing", "nanny-preload-fails"])
def test_a_worker_that_does_not_start_is_retried_then_named(slurm, profile, study_file, tmp_path, capsys, change,
                                                            cause):
    import uqdrill.study.jobqueue as jq

    store = tmp_path / "s.zarr"
    prof = profile(**change, adapt={"minimum_jobs": 1, "maximum_jobs": 1})
    line = _one_error(capsys, _run(study_file, store, prof))
    assert f"the worker did not start in {jq.START_ATTEMPTS} worker jobs" in line and cause in line, line
    assert not store.exists()
    assert len(list(Path(tmp_path / "logs").glob("*.err"))) == jq.START_ATTEMPTS
