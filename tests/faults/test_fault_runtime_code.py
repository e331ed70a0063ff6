"""Modules a model loads at run time (``importlib.import_module``, ``__import__``) are part of the
code identity (issue 24, item 2): the workers record them from ``sys.modules`` after the
realisations, and a changed one makes ``--resume`` / ``--n-samples`` refuse instead of mixing
y = 2a and y = 2a + 1 rows in one store."""

from __future__ import annotations

import json
import textwrap

import pytest
import zarr
from fault_helpers import PYTHON, Procs, write_file

from uqdrill.cli import main

DYN = "def response(a):\n    return 2 * a\n"
STUDY = textwrap.dedent('''
    import importlib

    import chaospy
    from uqdrill.study import Study

    def model(v):
        dyn = importlib.import_module("dyn")   # not an import statement: invisible to the file scan
        return {"y": dyn.response(v["a"])}

    study = Study(name="dyn", model=model, random={"a": chaospy.Uniform(1, 2)}, qois=["y"], n_samples=8, seed=2)
''')


def _code(store):
    return json.loads(zarr.open_group(store, mode="r").attrs["uqdrill_code"])


@pytest.mark.parametrize("loader", ["importlib", "__import__"])
def test_a_changed_module_loaded_at_run_time_makes_an_extension_refuse(tmp_path, capsys, loader):
    write_file(tmp_path / "dyn.py", DYN)
    text = STUDY if loader == "importlib" else STUDY.replace('importlib.import_module("dyn")', '__import__("dyn")')
    study = write_file(tmp_path / "dyn_study.py", text)
    store = tmp_path / "dyn.zarr"
    args = ["run", str(study), "--store", str(store), "--scheduler", "synchronous", "--no-progress"]
    assert main(args) == 0
    entry = _code(store)["entries"].get("dyn")
    assert entry and entry["file"] == "dyn.py" and "run time" in entry["kind"]
    assert main(args + ["--resume", "--n-samples", "16"]) == 0  # unchanged: it extends
    (tmp_path / "dyn.py").write_text(DYN.replace("2 * a", "2 * a + 1"))
    capsys.readouterr()
    before = (store / "zarr.json").read_text()
    assert main(args + ["--resume", "--n-samples", "24"]) == 2
    lines = [line for line in capsys.readouterr().err.splitlines() if line.strip()]
    assert len(lines) == 1 and "module 'dyn' (dyn.py, loaded at run time) changed" in lines[0], lines
    assert (store / "zarr.json").read_text() == before
    g = zarr.open_group(store, mode="r")
    assert g["y"].shape == (16,) and (g["y"][:] == 2 * g["a"][:]).all()
    # accepted explicitly: the store continues with the new module, recorded
    assert main(args + ["--resume", "--n-samples", "24", "--accept-code-change"]) == 0
    runs = json.loads(zarr.open_group(store, mode="r").attrs["runs"])
    assert [c["name"] for c in runs[-1]["code_change"]["changes"]] == ["dyn"]
    assert main(args + ["--resume"]) == 0


def test_modules_loaded_at_run_time_on_a_local_cluster_are_recorded_by_the_workers(tmp_path):
    write_file(tmp_path / "dyn.py", DYN)
    study = write_file(tmp_path / "dyn_study.py", STUDY)
    store = tmp_path / "dyn.zarr"
    procs = Procs()
    cli = [PYTHON, "-c", "import sys; from uqdrill.cli import main; sys.exit(main(sys.argv[1:]))"]
    try:
        p = procs.start(cli + ["run", str(study), "--store", str(store), "--workers", "1", "--no-progress"],
                        cwd=str(tmp_path.parent))
        _, err = p.communicate(timeout=180)
        assert p.returncode == 0, err.decode()[-2000:]
        assert "dyn" in _code(store)["entries"]
        (tmp_path / "dyn.py").write_text(DYN.replace("2 * a", "2 * a + 1"))
        p = procs.start(cli + ["run", str(study), "--store", str(store), "--scheduler", "synchronous",
                               "--no-progress", "--resume", "--n-samples", "16"], cwd=str(tmp_path.parent))
        _, err = p.communicate(timeout=180)
        assert p.returncode == 2 and "module 'dyn' (dyn.py, loaded at run time) changed" in err.decode()
    finally:
        procs.close()
    assert zarr.open_group(store, mode="r")["y"].shape == (8,)
