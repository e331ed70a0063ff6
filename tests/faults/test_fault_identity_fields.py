"""Only what changes the results is identity (issue 24): editing a study file's ``n_samples``,
``description`` or a design study's ``objective`` / ``constraints`` (in the ``Study(...)`` call or
in a module constant used only there) continues the store; a change of what the model computes
in the same file is still refused."""

from __future__ import annotations

import textwrap

from fault_helpers import write_file

from uqdrill.cli import main

STUDY = textwrap.dedent('''
    import chaospy
    from uqdrill.study import Study

    OBJECTIVE = {"quantity": "y", "sense": "max"}
    OFFSET = 0.0

    def model(v):
        return {"y": -(v["x"] - 0.3) ** 2 + v["a"] + OFFSET}

    study = Study(name="fields", description="first wording", model=model, random={"a": chaospy.Uniform(0, 1)},
                  qois=["y"], design={"x": (0.0, 1.0)}, design_grid={"x": 3}, objective=OBJECTIVE,
                  constraints=[{"quantity": "y", "statistic": "mean", "upper": 5.0}], n_samples=12, seed=5)
''')


def test_editing_n_samples_description_or_the_objective_continues_the_store(tmp_path, capsys):
    study = write_file(tmp_path / "fields.py", STUDY)
    store = tmp_path / "fields.zarr"
    args = ["run", str(study), "--store", str(store), "--scheduler", "synchronous", "--no-progress"]
    assert main(args) == 0
    edits = [("n_samples=12", "n_samples=24"),
             ('description="first wording"', 'description="second wording, longer"'),
             ('OBJECTIVE = {"quantity": "y", "sense": "max"}',
              'OBJECTIVE = {"quantity": "y", "statistic": "mean_minus_k_std", "k": 1.0, "sense": "max"}'),
             ('"upper": 5.0', '"upper": 4.0')]
    text = STUDY
    for old, new in edits:
        text = text.replace(old, new)
        study.write_text(text)
        capsys.readouterr()
        assert main(args + ["--resume"]) == 0, (new, capsys.readouterr().err)
    err = capsys.readouterr().err
    assert "24 realisations" in err or "done" in err
    # the model's own constant is still code
    study.write_text(text.replace("OFFSET = 0.0", "OFFSET = 1.0"))
    assert main(args + ["--resume"]) == 2
    assert "the study file (fields.py) changed" in capsys.readouterr().err
