"""Study files load without touching the interpreter's own modules (issue 24, item 4): a study
named like a standard module (``random.py``, ``queue.py``) runs on a real local cluster, a local
helper that would shadow a standard module is refused in one line naming the clash, and
``load_study()`` called from a script in the study's folder leaves ``__main__`` alone."""

from __future__ import annotations

import shutil
import subprocess
import sys
import textwrap

import pytest
from fault_helpers import PYTHON, Procs, write_file

STUDY = textwrap.dedent('''
    import chaospy
    from uqdrill.study import Study

    def model(v):
        return {"y": 2 * v["a"]}

    study = Study(name="NAME", model=model, random={"a": chaospy.Uniform(0, 1)}, qois=["y"], n_samples=6,
                  seed=1)
''')


@pytest.fixture
def procs():
    p = Procs()
    try:
        yield p
    finally:
        p.close()


def _uqdrill(procs, cwd, *argv, timeout=180):
    p = procs.start([PYTHON, "-c", "import sys; from uqdrill.cli import main; sys.exit(main(sys.argv[1:]))",
                     *map(str, argv)], cwd=str(cwd))
    out, err = p.communicate(timeout=timeout)
    return p.returncode, out.decode(), err.decode()


def _ok(store) -> int:
    import zarr

    return int((zarr.open_group(store, mode="r")["status"][:] == 1).sum())


@pytest.mark.parametrize("stem", ["random", "queue"])
def test_a_study_named_like_a_standard_module_runs_on_a_local_cluster(tmp_path, procs, stem):
    study = write_file(tmp_path / f"{stem}.py", STUDY.replace("NAME", stem))
    # run from another folder: `python -c` puts the current folder first on sys.path itself
    code, out, err = _uqdrill(procs, tmp_path.parent, "run", study, "--store", tmp_path / "s.zarr", "--workers", "1",
                              "--no-progress")
    assert code == 0, err[-3000:]
    assert "Traceback" not in err and _ok(tmp_path / "s.zarr") == 6


def test_a_local_helper_named_like_a_standard_module_is_refused_in_one_line(tmp_path, procs):
    write_file(tmp_path / "queue.py", "def scale(a):\n    return 2 * a\n")
    study = write_file(tmp_path / "s.py", STUDY.replace("NAME", "helper").replace(
        "def model(v):\n        return {\"y\": 2 * v[\"a\"]}", "def model(v):\n        return {\"y\": queue.scale(v[\"a\"])}")
        .replace("import chaospy\n", "import chaospy\nimport queue\n", 1))
    code, out, err = _uqdrill(procs, tmp_path.parent, "run", study, "--store", tmp_path / "s.zarr",
                              "--scheduler", "synchronous", "--no-progress")
    lines = [line for line in err.splitlines() if line.strip()]
    assert code == 2 and len(lines) == 1, err[-3000:]
    assert "queue.py" in lines[0] and "standard" in lines[0] and "rename" in lines[0]


def test_load_study_from_a_script_in_the_study_folder_leaves_main_alone(tmp_path, procs):
    write_file(tmp_path / "s.py", STUDY.replace("NAME", "script"))
    script = write_file(tmp_path / "drive.py", textwrap.dedent('''
        import sys
        from uqdrill.study import load_study, run

        if __name__ == "__main__":
            main = sys.modules.get("__main__")
            study = load_study("s.py")
            assert sys.modules.get("__main__") is main, "load_study removed __main__ from sys.modules"
            ds = run(study, store="s.zarr", workers=1, echo=lambda m: None)
            print("ok", int((ds.status.values == 1).sum()))
    '''))
    p = procs.start([PYTHON, str(script)], cwd=str(tmp_path))
    out, err = p.communicate(timeout=180)
    assert p.returncode == 0, err.decode()[-3000:]
    assert out.decode().split() == ["ok", "6"]


def test_the_study_folder_does_not_shadow_standard_modules_in_the_driver(tmp_path):
    """In process: after loading a study from a folder holding random.py, ``random`` is still the
    standard module."""
    import importlib

    from uqdrill.study import load_study

    write_file(tmp_path / "random.py", STUDY.replace("NAME", "inproc"))
    s = load_study(tmp_path / "random.py")
    assert s.name == "inproc"
    orig = sys.modules["random"]
    try:
        sys.modules.pop("random", None)
        mod = importlib.import_module("random")
        assert hasattr(mod, "Random") and str(tmp_path) not in (mod.__file__ or "")
    finally:
        sys.modules["random"] = orig
    assert shutil.which  # the standard library is intact
    subprocess.run([sys.executable, "-c", "pass"], check=True)
