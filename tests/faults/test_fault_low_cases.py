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
