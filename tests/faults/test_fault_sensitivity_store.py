"""A sensitivity (saltelli) store: a damaged ``saltelli_matrix`` or ``saltelli_point`` chunk is
repaired by --resume (it was never: every resume reran the same realisations and verify kept
failing); the report of a store with a constant quantity completes (issue 24)."""

from __future__ import annotations

import shutil
import textwrap

import pytest
from fault_helpers import assert_same_store, write_file
from test_fault_corruption import _chunk_file, _flip

from uqdrill.cli import main
from uqdrill.study import load_study, run

STUDY = textwrap.dedent('''
    import math
    import chaospy
    from uqdrill.study import Study

    def model(v):
        return {"y": math.sin(v["x1"]) + 7 * math.sin(v["x2"]) ** 2, "c": 1.0}

    study = Study(name="salt", model=model, random={k: chaospy.Uniform(-math.pi, math.pi) for k in ("x1", "x2")},
                  qois=["y", "c"], rule="sobol", sensitivity=True, n_samples=128, seed=5)
''')


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    d = tmp_path_factory.mktemp("salt")
    study_file = write_file(d / "salt_study.py", STUDY)
    ref = d / "ref.zarr"
    run(load_study(study_file), store=ref, scheduler="synchronous", chunk_size=16, echo=lambda m: None)
    return d, study_file, ref


@pytest.mark.parametrize("name,c,how", [("saltelli_matrix", 1, "flip"), ("saltelli_point", 2, "flip"),
                                        ("saltelli_matrix", 3, "delete")])
def test_a_damaged_saltelli_chunk_is_repaired_by_resume(reference, capsys, name, c, how):
    d, study_file, ref = reference
    store = d / f"{how}-{name}-{c}.zarr"
    shutil.copytree(ref, store)
    f = _chunk_file(store, name, c)
    _flip(f) if how == "flip" else f.unlink()
    assert main(["status", str(store), "--verify"]) == 1
    assert f"  {name} chunk {c}" in capsys.readouterr().out
    rc = main(["run", str(study_file), "--store", str(store), "--resume", "--scheduler", "synchronous",
               "--no-progress"])
    err = capsys.readouterr().err
    assert rc == 0, err
    assert "are pending again and will be run again" in err
    assert_same_store(store, ref)
    assert main(["status", str(store), "--verify"]) == 0
    assert "no damage" in capsys.readouterr().out
    # and a second resume has nothing to do
    assert main(["run", str(study_file), "--store", str(store), "--resume", "--scheduler", "synchronous",
                 "--no-progress"]) == 0
    assert "pending again" not in capsys.readouterr().err


def test_the_report_of_a_sensitivity_store_with_a_constant_quantity_completes(reference, capsys):
    d, _, ref = reference
    out = d / "rep-const"
    rc = main(["report", str(ref), "--out", str(out), "--no-bootstrap"])
    err = capsys.readouterr().err
    assert rc == 0, err
    html = (out / "report.html").read_text()
    assert "c: no variance over the design (constant)" in html
