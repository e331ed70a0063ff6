"""The code behind the numbers: a changed helper module, a changed constant of the study file,
a changed model, a changed uqdrill physics make ``--resume`` refuse, naming what changed;
``--accept-code-change`` continues and records the change in the run history; comments and
formatting do not count."""

from __future__ import annotations

import json
import textwrap

import chaospy
import pytest
import zarr
from fault_helpers import write_file

from uqdrill.cli import main
from uqdrill.study import Study, load_study, run
from uqdrill.study.code import CodeChanged, code_identity

HELPERS = textwrap.dedent('''
    SCALE = 1.0

    def response(a):
        return SCALE * a
''')

STUDY = textwrap.dedent('''
    import chaospy
    from uqdrill.study import Study

    import helpers

    OFFSET = 0.0

    def model(v):
        return {"y": helpers.response(v["a"]) + OFFSET}

    study = Study(name="code", model=model, random={"a": chaospy.Uniform(1, 2)}, qois=["y"], n_samples=10, seed=4)
''')


@pytest.fixture
def project(tmp_path):
    write_file(tmp_path / "helpers.py", HELPERS)
    study = write_file(tmp_path / "code_study.py", STUDY)
    store = tmp_path / "code.zarr"
    args = ["run", str(study), "--store", str(store), "--scheduler", "synchronous", "--no-progress"]
    assert main(args) == 0
    return tmp_path, study, store, args


def test_a_changed_helper_module_makes_resume_refuse_naming_it(project, capsys):
    d, study, store, args = project
    capsys.readouterr()
    (d / "helpers.py").write_text(HELPERS.replace("SCALE = 1.0", "SCALE = 5.0"))
    before = (store / "zarr.json").read_text()
    assert main(args + ["--resume", "--n-samples", "20"]) == 2
    err = capsys.readouterr().err
    lines = [line for line in err.splitlines() if line.strip()]
    assert len(lines) == 1 and lines[0].startswith("uqdrill run: error: store ")
    assert "was made by other code than this run's: module 'helpers' (helpers.py) changed" in lines[0]
    assert "--accept-code-change" in lines[0]
    assert (store / "zarr.json").read_text() == before and not (store / "uqdrill_lock").exists()
    # explicitly accepted: it runs, and the run history says so
    assert main(args + ["--resume", "--n-samples", "20", "--accept-code-change"]) == 0
    assert "continuing" in capsys.readouterr().err
    g = zarr.open_group(store, mode="r")
    runs = json.loads(g.attrs["runs"])
    change = runs[-1]["code_change"]
    assert change["accepted"] and [c["name"] for c in change["changes"]] == ["helpers"]
    assert change["changes"][0]["change"] == "changed" and runs[0]["code_sha256"] != runs[-1]["code_sha256"]
    y, a = g["y"][:], g["a"][:]
    assert (y[:10] == a[:10]).all() and (y[10:] == 5 * a[10:]).all()  # two models, as accepted and recorded
    # the store continues with the accepted code: no refusal for it any more
    assert main(args + ["--resume"]) == 0


def test_a_changed_constant_of_the_study_file_refuses_but_a_comment_does_not(project, capsys):
    d, study, store, args = project
    study.write_text(STUDY.replace("OFFSET = 0.0", "OFFSET = 0.0  # a comment, and\n\n\n# formatting"))
    assert main(args + ["--resume"]) == 0
    study.write_text(STUDY.replace("OFFSET = 0.0", "OFFSET = 1.0"))
    capsys.readouterr()
    assert main(args + ["--resume"]) == 2
    assert "the study file (code_study.py) changed" in capsys.readouterr().err


def test_a_new_local_import_is_a_change_too(project, capsys):
    d, study, store, args = project
    write_file(d / "extra.py", "K = 2\n")
    study.write_text(STUDY.replace("import helpers", "import helpers\nimport extra"))
    capsys.readouterr()
    assert main(args + ["--resume"]) == 2
    err = capsys.readouterr().err
    assert "module 'extra' (extra.py) is new (now imported)" in err and "the study file" in err


def test_the_code_of_a_study_built_in_python_is_its_models_module(tmp_path, monkeypatch):
    import importlib
    import sys

    write_file(tmp_path / "mymodel.py", "C = 1.0\n\ndef f(v):\n    return {'y': C * v['a']}\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    mod = importlib.import_module("mymodel")
    s = Study(name="inproc", model=mod.f, random={"a": chaospy.Uniform(0, 1)}, qois=["y"], n_samples=8)
    ident = code_identity(s)
    assert set(ident.entries) == {"mymodel"}
    run(s, store=tmp_path / "p.zarr", scheduler="synchronous", echo=lambda m: None)
    (tmp_path / "mymodel.py").write_text("C = 2.0\n\ndef f(v):\n    return {'y': C * v['a']}\n")
    del sys.modules["mymodel"]
    mod = importlib.import_module("mymodel")
    s2 = Study(name="inproc", model=mod.f, random={"a": chaospy.Uniform(0, 1)}, qois=["y"], n_samples=8)
    assert s2.hash == s.hash  # the same study ...
    with pytest.raises(CodeChanged, match=r"module 'mymodel' \(mymodel.py\) changed"):  # ... other code
        run(s2, store=tmp_path / "p.zarr", scheduler="synchronous", resume=True)


def test_a_changed_uqdrill_physics_refuses_a_drillstring_store(tmp_path, monkeypatch):
    """A uqdrill upgrade that changes the physics would mix two models: refused, naming the files."""
    from uqdrill.store import Store
    from uqdrill.study import code
    from uqdrill.study.runner import plan_store
    from uqdrill.study.sampling import generate

    s = Study(name="ds", random={"mu_fs": chaospy.Uniform(2e-4, 6e-4)}, n_samples=4,
              simulation={"n_elements": 10, "t_end": 0.2})
    ident = code_identity(s)
    assert "uqdrill/integrate/newmark.py" in ident.entries and "uqdrill/model.py" in ident.entries
    assert not any(k.startswith("uqdrill/study") or k.startswith("uqdrill/store") for k in ident.entries)
    Store.create(tmp_path / "ds.zarr", s.store_layout(), generate(s, 0, 4), version="test")
    real = code.physics_files()
    changed = tmp_path / "newmark.py"
    changed.write_text(real["uqdrill/integrate/newmark.py"].read_text() + "\nEXTRA_CONSTANT = 1\n")
    monkeypatch.setattr(code, "physics_files", lambda: {**real, "uqdrill/integrate/newmark.py": changed})
    with pytest.raises(CodeChanged, match=r"the uqdrill physics changed \(uqdrill/integrate/newmark.py\)"):
        plan_store(s, tmp_path / "ds.zarr", resume=True, n_samples=None)
    plan = plan_store(s, tmp_path / "ds.zarr", resume=True, n_samples=None, accept_code_change=True)
    plan.release()
    assert [c["name"] for c in plan.code_changes] == ["uqdrill/integrate/newmark.py"]


def test_a_format_1_store_whose_model_function_changed_is_a_code_change(tmp_path):
    from uqdrill.store import Store
    from uqdrill.study.sampling import generate

    def f(v):
        return {"y": v["a"]}

    s = Study(name="old", model=f, random={"a": chaospy.Uniform(0, 1)}, qois=["y"], n_samples=4)
    Store.create(tmp_path / "old.zarr", s.store_layout(), generate(s, 0, 4), version="0.1.0")
    zarr.open_group(tmp_path / "old.zarr", mode="r+").attrs.update(
        {"uqdrill_store_format": 1, "uqdrill_study_hash": s.legacy_hash})

    def f(v):  # noqa: F811 - the model function, edited
        return {"y": 2 * v["a"]}

    s2 = Study(name="old", model=f, random={"a": chaospy.Uniform(0, 1)}, qois=["y"], n_samples=4)
    with pytest.raises(CodeChanged, match="the source of the model function"):
        run(s2, store=tmp_path / "old.zarr", scheduler="synchronous", resume=True)
    ds = run(s2, store=tmp_path / "old.zarr", scheduler="synchronous", resume=True, accept_code_change=True,
             echo=lambda m: None)
    assert (ds.y.values == 2 * ds.a.values).all()
    assert ds.attrs["uqdrill_study_hash"] == s2.legacy_hash  # accepted: it continues as the new model


def test_local_helpers_of_a_study_file_are_importable_and_shipped_by_value(tmp_path):
    import cloudpickle

    write_file(tmp_path / "helpers.py", HELPERS)
    s = load_study(write_file(tmp_path / "code_study.py", STUDY))
    import helpers  # next to the study file: on sys.path, as for `python code_study.py`

    assert "helpers" in cloudpickle.cloudpickle._PICKLE_BY_VALUE_MODULES
    assert set(code_identity(s).entries) == {"study file", "helpers"}
    assert helpers.response(2.0) == 2.0
