"""The low cases of the second fault sweep (issue 24): each is one line naming its cause, exit
status 2 where the run is refused, and nothing written."""

from __future__ import annotations

import textwrap

import pytest
from fault_helpers import write_file

from uqdrill.cli import main

STUDY = textwrap.dedent("""
    import chaospy
    from uqdrill.study import Study

    def model(v):
        return {"y": 2.0 * v["a"]}

    study = Study(name="low", model=model, random={"a": chaospy.Uniform(0, 1)}, qois=["y"], n_samples=NS, seed=1)
""")


def _error_line(err: str, command: str = "run") -> str:
    lines = [line for line in err.splitlines() if line.strip()]
    assert len(lines) == 1 and "Traceback" not in err, err
    assert lines[0].startswith(f"uqdrill {command}: error: "), err
    return lines[0]


def _files(d):
    return sorted(str(p.relative_to(d)) for p in d.rglob("*"))


@pytest.fixture
def study_file(tmp_path):
    return write_file(tmp_path / "low_study.py", STUDY.replace("NS", "20"))


# (b) a store path below a regular file --------------------------------------------------------
def test_a_store_path_below_a_file_names_the_file_and_writes_nothing(tmp_path, study_file, capsys):
    write_file(tmp_path / "somefile", "not a folder\n")
    before = _files(tmp_path)
    rc = main(["run", str(study_file), "--store", str(tmp_path / "somefile" / "x.zarr"), "--scheduler",
               "synchronous", "--no-progress"])
    line = _error_line(capsys.readouterr().err)
    assert rc == 2
    assert "free space" not in line, line
    assert f"{str(tmp_path / 'somefile')!r} is a file, not a folder" in line, line
    assert _files(tmp_path) == before


# (h) a huge --n-samples --------------------------------------------------------------------------
@pytest.mark.parametrize("n", [10**15, 2**40 + 1])
def test_a_huge_n_samples_is_refused_before_any_work(tmp_path, study_file, capsys, n):
    store = tmp_path / "huge.zarr"
    rc = main(["run", str(study_file), "--store", str(store), "--n-samples", str(n), "--scheduler", "synchronous",
               "--no-progress"])
    line = _error_line(capsys.readouterr().err)
    assert rc == 2
    assert f"--n-samples = {n}" in line and "at most" in line, line
    assert "ArrayMemoryError" not in line and "Unable to allocate" not in line
    assert not store.exists() and not [p for p in tmp_path.iterdir() if p.name.startswith(".huge")]


def test_a_huge_n_samples_in_the_study_file_is_refused(tmp_path, capsys):
    study = write_file(tmp_path / "huge_study.py", STUDY.replace("NS", str(10**15)))
    store = tmp_path / "huge.zarr"
    rc = main(["run", str(study), "--store", str(store), "--scheduler", "synchronous", "--no-progress"])
    line = _error_line(capsys.readouterr().err)
    assert rc == 2 and f"n_samples = {10**15}" in line and "at most" in line, line
    assert not store.exists()


def test_an_extension_to_a_huge_n_samples_is_refused(tmp_path, study_file, capsys):
    store = tmp_path / "e.zarr"
    base = ["run", str(study_file), "--store", str(store), "--scheduler", "synchronous", "--no-progress"]
    assert main(base) == 0
    capsys.readouterr()
    before = _files(tmp_path)
    rc = main([*base, "--resume", "--n-samples", str(10**15)])
    line = _error_line(capsys.readouterr().err)
    assert rc == 2 and f"--n-samples = {10**15}" in line and "at most" in line, line
    assert _files(tmp_path) == before


# (i) sys.exit() in a study file ------------------------------------------------------------------
@pytest.mark.parametrize("call,code", [("sys.exit(3)", "3"), ("sys.exit()", "None"), ("raise SystemExit('bye')", "'bye'")])
def test_sys_exit_in_a_study_file_is_one_line_and_exit_2(tmp_path, capsys, call, code):
    study = write_file(tmp_path / "quits.py", f"import sys\n\n{call}\n")
    store = tmp_path / "q.zarr"
    rc = main(["run", str(study), "--store", str(store), "--scheduler", "synchronous", "--no-progress"])
    line = _error_line(capsys.readouterr().err)
    assert rc == 2
    assert f"{study}:3: the study file called sys.exit ({code}) while loading" in line, line
    assert not store.exists()


# (a) a driver given --resume that loses a creation race -----------------------------------------
@pytest.mark.parametrize("resume", [True, False])
def test_a_driver_losing_a_creation_race_is_told_to_wait_not_to_use_resume(tmp_path, study_file, capsys, resume):
    import os
    import platform
    import shutil

    from uqdrill.store import faults

    ref = tmp_path / "ref.zarr"
    assert main(["run", str(study_file), "--store", str(ref), "--scheduler", "synchronous", "--no-progress"]) == 0
    store = tmp_path / "race.zarr"

    def other_driver_wins(name, detail):  # the other driver's rename lands just before this one's
        if name == "create.rename" and not store.exists():
            shutil.copytree(ref, store)
            (store / "uqdrill_lock").mkdir()
            record = {"token": "d" * 32, "owner": "other", "host": platform.node(), "pid": os.getppid(),
                      "started": "now", "command": "uqdrill run low_study.py --resume"}
            (store / "uqdrill_lock" / "zarr.json").write_text(
                '{"zarr_format": 3, "node_type": "group", "attributes": {"uqdrill_lock": %s}}'
                % __import__("json").dumps(record))

    capsys.readouterr()
    faults.set_hook(other_driver_wins)
    try:
        rc = main(["run", str(study_file), "--store", str(store), "--scheduler", "synchronous", "--no-progress",
                   *(["--resume"] if resume else [])])
    finally:
        faults.set_hook(None)
    line = _error_line(capsys.readouterr().err)
    assert rc == 2
    assert "created meanwhile by another driver (other on" in line and "creating/running it" in line, line
    assert f"wait for it to finish or check `uqdrill status {store}`" in line, line
    assert "use --resume" not in line
    assert ("continue the store with --resume" in line) is (not resume), line
    assert not [p.name for p in tmp_path.iterdir() if p.name.startswith(".race.zarr.")]
    assert (store / "uqdrill_lock").exists()  # the winner's lock is left alone


# (g) reading a store mid-extension ---------------------------------------------------------------
@pytest.mark.parametrize("stop_at", [("extend.resized", 3), ("extend.commit", 1)])
def test_a_store_mid_extension_reads_as_its_committed_rows(tmp_path, study_file, capsys, monkeypatch, stop_at):
    import numpy as np
    import xarray as xr

    from uqdrill.store import faults
    from uqdrill.store.reader import open_store
    from uqdrill.store.writer import Store

    store = tmp_path / "mid.zarr"
    base = ["run", str(study_file), "--store", str(store), "--scheduler", "synchronous", "--no-progress"]
    assert main(base) == 0
    ref = open_store(store).load()
    seen = []

    def killed_here(name, detail):  # the driver dies here: no roll-back
        if name == stop_at[0]:
            seen.append(detail)
            if len(seen) == stop_at[1]:
                raise KeyboardInterrupt

    monkeypatch.setattr(Store, "recover", lambda self, echo=None: False)
    faults.set_hook(killed_here)
    try:
        assert main([*base, "--resume", "--n-samples", "50"]) == 130
    finally:
        faults.set_hook(None)
        monkeypatch.undo()
    capsys.readouterr()
    assert "uqdrill_transaction" in __import__("zarr").open_group(store, mode="r").attrs
    # uqdrill's reader: one line naming the state, or the committed rows when asked
    with pytest.raises(ValueError, match=r"unfinished extension \(from 20 to 50 .*pending='committed'") as info:
        open_store(store)
    assert "\n" not in str(info.value)
    ds = open_store(store, pending="committed")
    assert ds.sizes["realization"] == 20 and ds.attrs["uqdrill_pending_extension"]
    for k in ("a", "y", "status", "realization"):
        np.testing.assert_array_equal(ds[k].values, ref[k].values)
    # status works; the report refuses in one line
    assert main(["status", str(store)]) == 0
    assert "unfinished" in capsys.readouterr().out
    assert main(["report", str(store), "--no-bootstrap", "--out", str(tmp_path / "rep")]) == 2
    assert "unfinished extension" in _error_line(capsys.readouterr().err, "report")
    # xr.open_zarr: raw xarray (documented in docs/store-format.md): it opens n_to rows or refuses
    try:
        raw = xr.open_zarr(store, consolidated=False)
    except ValueError as exc:
        assert "conflicting sizes" in str(exc) or "realization" in str(exc)
    else:
        assert raw.sizes["realization"] == 50
    # the next run rolls back and completes
    assert main([*base, "--resume", "--n-samples", "50"]) == 0
    assert open_store(store).sizes["realization"] == 50
