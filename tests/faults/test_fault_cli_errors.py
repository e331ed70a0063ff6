"""Every failure a user meets is one ``uqdrill <command>: error: ...`` line and exit status 2:
a read-only disk, a scheduler that dies, a study store given to `plot`, an unknown keyword in
a profile, a non-finite threshold, an empty --store."""

from __future__ import annotations

import errno
import textwrap
import threading

import pytest
import zarr
from fault_helpers import make_client, wait_for, write_file
from processes import ok_count

from uqdrill.cli import main

STUDY = textwrap.dedent("""
    import time
    import chaospy
    from uqdrill.study import Study

    def model(v):
        time.sleep(0.02)
        return {"y": 2.0 * v["a"]}

    study = Study(name="cli", model=model, random={"a": chaospy.Uniform(0, 1)}, qois=["y"], n_samples=NS, seed=2)
""")


def _error_line(err: str, command: str) -> str:
    lines = [line for line in err.splitlines() if line.strip()]
    errors = [line for line in lines if line.startswith(f"uqdrill {command}: error: ")]
    assert len(errors) == 1 and "Traceback" not in err, err
    return errors[0]


@pytest.fixture
def study_file(tmp_path):
    return write_file(tmp_path / "cli_study.py", STUDY.replace("NS", "20"))


def test_a_read_only_file_system_is_one_error_line(tmp_path, study_file, monkeypatch, capsys):
    import pathlib

    import zarr.storage._local as local

    store = tmp_path / "ro.zarr"
    args = ["run", str(study_file), "--store", str(store), "--scheduler", "synchronous", "--no-progress"]
    assert main(args) == 0
    capsys.readouterr()

    def read_only(*a, **k):
        raise OSError(errno.EROFS, "Read-only file system", str(tmp_path))

    real_mkdir = pathlib.Path.mkdir

    def mkdir(self, mode=0o777, parents=False, exist_ok=False):
        if self.is_dir():  # as on a read-only file system: an existing directory is no error
            return real_mkdir(self, mode, parents, exist_ok)
        read_only()

    monkeypatch.setattr(pathlib.Path, "mkdir", mkdir)
    monkeypatch.setattr(local.LocalStore, "_set", read_only)
    assert main(args + ["--resume", "--n-samples", "30"]) == 2
    line = _error_line(capsys.readouterr().err, "run")
    assert "taking the lock of" in line and "Read-only file system" in line
    assert main(["run", str(study_file), "--store", str(tmp_path / "new.zarr"), "--scheduler", "synchronous"]) == 2
    line = _error_line(capsys.readouterr().err, "run")
    assert "creating the store" in line and "Read-only file system" in line and "nothing was written" in line


def test_a_scheduler_that_dies_is_one_error_line_and_the_results_are_kept(tmp_path, monkeypatch, capsys):
    import uqdrill.study.driver as driver

    monkeypatch.setattr(driver, "SCHEDULER_LOST_SECONDS", 1.0)
    study_file = write_file(tmp_path / "cli_study.py", STUDY.replace("NS", "400"))
    store = tmp_path / "lost.zarr"
    with make_client(1) as c:
        address = c.scheduler.address

        def kill_scheduler():
            wait_for(lambda: ok_count(store) >= 10, timeout=60, what="10 results")
            c.cluster.close(timeout=5)

        threading.Thread(target=kill_scheduler, daemon=True).start()
        rc = main(["run", str(study_file), "--store", str(store), "--scheduler", address, "--no-progress"])
    err = capsys.readouterr().err
    assert rc == 2
    line = _error_line(err, "run")
    assert "lost the Dask scheduler" in line and "continue with --resume" in line
    st = zarr.open_group(store, mode="r")["status"][:]
    assert 10 <= (st == 1).sum() < 400


def test_plot_of_a_study_store_is_one_error_line(tmp_path, study_file, capsys):
    store = tmp_path / "s.zarr"
    assert main(["run", str(study_file), "--store", str(store), "--scheduler", "synchronous", "--no-progress"]) == 0
    capsys.readouterr()
    assert main(["plot", str(store), "--out", str(tmp_path / "fig")]) == 2
    line = _error_line(capsys.readouterr().err, "plot")
    assert "is a study store" in line and "uqdrill report" in line
    (tmp_path / "junk.zarr").mkdir()
    assert main(["plot", str(tmp_path / "junk.zarr"), "--out", str(tmp_path / "fig")]) == 2
    assert "cannot read" in _error_line(capsys.readouterr().err, "plot")


def test_an_unknown_local_cluster_keyword_in_a_profile_is_one_error_line_before_any_work(tmp_path, study_file,
                                                                                           capsys):
    prof = write_file(tmp_path / "mine.yaml", "type: local\ncluster:\n  n_workers: 1\n  memory_limt: 2GB\n")
    store = tmp_path / "p.zarr"
    assert main(["run", str(study_file), "--store", str(store), "--cluster", str(prof)]) == 2
    line = _error_line(capsys.readouterr().err, "run")
    assert "'memory_limt' is not a keyword of distributed.LocalCluster" in line and "memory_limit" in line
    assert not store.exists()


@pytest.mark.parametrize("bad", ["y=nan", "y=inf", "y=-inf"])
def test_a_non_finite_report_threshold_is_refused(tmp_path, capsys, bad):
    with pytest.raises(SystemExit) as info:
        main(["report", str(tmp_path / "any.zarr"), "--threshold", bad])
    assert info.value.code == 2
    assert "uqdrill report: error: argument --threshold: threshold of 'y' must be a finite number" in \
        capsys.readouterr().err


@pytest.mark.parametrize("flags,message", [
    (["--store", ""], "--store is empty"),
    (["--store", "  "], "--store is empty"),
    (["--watchdog", "-1"], "--watchdog must be a number of seconds >= 0"),
    (["--target-rel-error", "inf", "--qoi", "y"], "--target-rel-error must be a positive finite number"),
])
def test_bad_run_flags_are_one_error_line(tmp_path, study_file, capsys, flags, message, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert main(["run", str(study_file), "--scheduler", "synchronous", *flags]) == 2
    assert message in _error_line(capsys.readouterr().err, "run")
    assert not (tmp_path / "results").exists()


@pytest.mark.parametrize("text,message", [
    ("n_workers: -2", "cluster.n_workers = -2 must be an integer >= 1 or auto"),
    ("n_workers: 1.5", "cluster.n_workers = 1.5 must be an integer >= 1 or auto"),
    ("threads_per_worker: 0", "cluster.threads_per_worker = 0 must be an integer >= 1"),
    ("memory_limit: lots", "cluster.memory_limit = 'lots' must be a size per worker"),
])
def test_a_bad_local_cluster_value_in_a_profile_is_one_error_line_before_any_work(tmp_path, study_file, capsys,
                                                                                  text, message):
    # n_workers -2 used to create the store and wait for the watchdog; the others failed as the cluster started
    prof = write_file(tmp_path / "mine.yaml", f"type: local\ncluster:\n  {text}\n")
    store = tmp_path / "p.zarr"
    assert main(["run", str(study_file), "--store", str(store), "--cluster", str(prof)]) == 2
    assert message in _error_line(capsys.readouterr().err, "run")
    assert not store.exists()


@pytest.mark.parametrize("flag,target,message", [
    ("--out", "afile/x.zarr", "'afile' is a file, not a folder"),
    ("--out", "missing/x.nc", "the folder 'missing' does not exist"),
    ("--out", "adir.nc", "it exists and is a folder"),
    ("--plots", "afile", "it exists and is a file; give a folder"),
])
def test_a_simulate_output_that_cannot_be_written_is_refused_before_the_simulation(tmp_path, capsys, monkeypatch,
                                                                                  flag, target, message):
    import uqdrill.physics.simulation as simulation

    monkeypatch.chdir(tmp_path)
    (tmp_path / "afile").write_text("x")
    (tmp_path / "adir.nc").mkdir()
    monkeypatch.setattr(simulation, "run_simulation", lambda *a, **k: pytest.fail("simulated first"))
    assert main(["simulate", "--t-end", "0.01", "--elements", "4", flag, target]) == 2
    assert f"{flag} '{target}': {message}" in _error_line(capsys.readouterr().err, "simulate")


def test_surrogate_checks_every_quantity_before_it_writes_a_fit(tmp_path, study_file, capsys):
    store = tmp_path / "s.zarr"
    assert main(["run", str(study_file), "--store", str(store), "--scheduler", "synchronous", "--no-progress"]) == 0
    out = tmp_path / "fits"
    assert main(["surrogate", str(store), "--qoi", "y", "nosuch", "--degree", "1", "--out", str(out)]) == 2
    assert "nosuch" in _error_line(capsys.readouterr().err, "surrogate")
    assert not out.exists()  # the fit of y was written first


@pytest.mark.parametrize("argv,message", [
    (["--dt", "1e-12"], "--dt 1e-12: the nominal time step must be a number >= 1e-08 s"),
    (["--params", "list.json"], "--params 'list.json': not a parameter file: it must hold a table"),
    (["--params", "broken.toml"], "--params 'broken.toml': Invalid value (at line 1, column 9)"),
    (["--params", "none.toml"], "--params 'none.toml': cannot be read (No such file or directory)"),
])
def test_a_bad_simulate_input_names_its_flag_before_the_simulation(tmp_path, capsys, monkeypatch, argv, message):
    import uqdrill.physics.simulation as simulation

    monkeypatch.chdir(tmp_path)
    (tmp_path / "list.json").write_text("[1, 2]")
    (tmp_path / "broken.toml").write_text("mu_fs = abc")
    monkeypatch.setattr(simulation, "run_simulation", lambda *a, **k: pytest.fail("simulated first"))
    assert main(["simulate", "--t-end", "0.01", "--elements", "4", *argv]) == 2
    assert message in _error_line(capsys.readouterr().err, "simulate")
