"""The drillstring design study over (omega, v0) runs end to end through `uqdrill run` and `uqdrill report`
(tiny mesh and window); the shipped studies/robust_rop.py validates."""

from __future__ import annotations

import json
import textwrap
from pathlib import Path

import numpy as np
import pytest
import xarray as xr

from uqdrill.cli import main

REPO = Path(__file__).resolve().parents[2]

STUDY = textwrap.dedent("""
    import chaospy
    from uqdrill.params import M_PER_H, RPM
    from uqdrill.study import Study

    study = Study(
        name="tiny_design", random={"mu_fs": chaospy.Uniform(2.5e-4, 7.5e-4)},
        design={"omega": (45 * RPM, 60 * RPM), "v0": (10 * M_PER_H, 30 * M_PER_H)}, design_grid=2,
        objective={"quantity": "rop", "statistic": "mean_minus_k_std", "k": 1.0, "sense": "max"},
        constraints=[{"quantity": "stick_slip_severity", "statistic": "exceedance", "threshold": 2.0, "upper": 1.0},
                     {"quantity": "max_impact_speed", "statistic": "mean", "upper": 10.0}],
        qois=["rop", "stick_slip_severity", "max_impact_speed", "efficiency", "axial_efficiency"],
        n_samples=12, seed=4, simulation={"n_elements": 12, "t_end": 0.3, "transient": 0.1},
    )
""")


@pytest.mark.timeout(600)
def test_drillstring_design_study_through_uqdrill_run_and_report(tmp_path, capsys):
    f = tmp_path / "tiny_design.py"
    f.write_text(STUDY)
    store = tmp_path / "tiny.zarr"
    assert main(["run", str(f), "--store", str(store), "--scheduler", "synchronous", "--no-progress"]) == 0
    ds = xr.open_zarr(store, consolidated=False)
    assert ds.sizes["realization"] == 12 and (ds.status.values == 1).all()
    om = ds.omega.values.reshape(3, 4)
    v0 = ds.v0.values.reshape(3, 4)
    assert np.allclose(om[0], [45 * np.pi / 30, 45 * np.pi / 30, 60 * np.pi / 30, 60 * np.pi / 30])
    assert np.allclose(v0[0] * 3600, [10, 30, 10, 30]) and (om == om[0]).all()
    mu = ds.mu_fs.values.reshape(3, 4)
    assert (mu == mu[:, :1]).all()  # common random numbers
    assert ds.omega.attrs["units"] == "rad/s" and ds.v0.attrs["role"] == "design"
    # the model ran at the design values: a faster feed drills faster
    rop = ds.rop.values.reshape(3, 4)
    assert (rop[:, 1] > rop[:, 0]).all() and (rop[:, 3] > rop[:, 2]).all()
    assert (ds.axial_efficiency.values < ds.efficiency.values).all()
    assert main(["status", str(store)]) == 0
    capsys.readouterr()
    out = tmp_path / "rep"
    assert main(["report", str(store), "--out", str(out), "--n-resamples", "99"]) == 0
    summary = json.loads((out / "summary.json").read_text())
    opt = summary["optimisation"]
    assert opt["variables"] == ["omega", "v0"] and opt["n_points"] == 4
    r = opt["result"]
    assert set(r["optimum"]) == {"omega", "v0"} and r["n_samples"] == 3
    assert 45 * np.pi / 30 - 1e-9 <= r["optimum"]["omega"] <= 60 * np.pi / 30 + 1e-9
    assert [c["label"] for c in r["constraints"]] == ["P(stick_slip_severity > 2) <= 1", "E[max_impact_speed] <= 10"]
    html = (out / "report.html").read_text()
    assert 'id="optimisation"' in html and "Robust optimisation" in html and "maps of the objective" in html
    assert "at the design point nearest to the optimum" in summary["quantities"]["rop"]["verdict"]


def test_the_shipped_robust_rop_study_validates():
    from uqdrill.params import M_PER_H, RPM
    from uqdrill.study import load_study

    s = load_study(REPO / "studies" / "robust_rop.py").validate()
    assert s.is_drillstring and s.is_design
    assert s.design["omega"] == pytest.approx([45 * RPM, 60 * RPM])
    assert s.design["v0"] == pytest.approx([10 * M_PER_H, 30 * M_PER_H])
    assert s.problem.objective.quantity in s.qoi_names()
    assert any(c.statistic.is_probability for c in s.problem.constraints)
    assert s.n_samples % s.n_design == 0
    # the settled window of the window check, on the convergence study's mesh
    assert s.simulation["transient"] >= 13.0 and s.simulation["t_end"] - s.simulation["transient"] >= 20.0
    assert s.simulation["n_elements"] >= 100
