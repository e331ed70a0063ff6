"""On a half-finished design store the optimisation section says how many common-random-numbers
samples are finished per design point, not the store's size ("bootstrap over 40 CRN samples"
where 20 are done) (issue 24)."""

from __future__ import annotations

import textwrap

import numpy as np
import zarr
from fault_helpers import write_file

from uqdrill.cli import main

STUDY = textwrap.dedent("""
    import chaospy
    from uqdrill.study import Study

    def model(v):
        return {"y": -(v["x1"] - 0.4) ** 2 + 0.1 * v["a"], "z": v["x2"] + 0.1 * v["a"]}

    study = Study(name="halfdesign", model=model, random={"a": chaospy.Normal(0, 1)}, qois=["y", "z"],
                  design={"x1": (0.0, 1.0), "x2": (0.0, 1.0)}, design_grid={"x1": 3, "x2": 2},
                  objective={"quantity": "y", "sense": "max"},
                  constraints=[{"quantity": "z", "statistic": "mean", "upper": 0.8}], n_samples=240, seed=3)
""")


def test_the_optimisation_section_counts_the_finished_samples(tmp_path, capsys):
    study = write_file(tmp_path / "halfdesign.py", STUDY)
    store = tmp_path / "hd.zarr"
    assert main(["run", str(study), "--store", str(store), "--scheduler", "synchronous", "--no-progress"]) == 0
    g = zarr.open_group(store, mode="r+")
    st = g["status"][:]
    sample = g["design_sample"][:]
    st[sample >= 20] = 0  # samples 20..39 pending at every design point, as in a run stopped half-way
    st[(sample == 5) & (g["design_point"][:] == 2)] = 2  # and one failed row
    g["status"][:] = st
    out = tmp_path / "rep"
    assert main(["report", str(store), "--out", str(out), "--no-bootstrap"]) == 0, capsys.readouterr().err
    html = (out / "report.html").read_text()
    assert "over 40 CRN samples" not in html and "40 common-random-numbers samples each" not in html
    assert "bootstrap over the CRN samples finished: 19-20 per design point (of 40 in the store)" in html, \
        [ln for ln in html.splitlines() if "CRN" in ln or "common-random" in ln]
    assert "19-20 finished common-random-numbers samples per design point (of 40 in the store)" in html
