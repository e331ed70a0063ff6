"""The drillstring model through the real study runner: same quantities whatever the workers."""

import chaospy
import numpy as np
import pytest

from uqdrill.study import Study, run


@pytest.mark.timeout(600)
def test_drillstring_study_gives_identical_quantities_on_one_and_two_workers(tmp_path):
    study = Study(
        name="tiny_drillstring",
        preset="enoc2014",
        random={"mu_fs": chaospy.Uniform(2.5e-4, 7.5e-4), "alpha_br": chaospy.Gamma(100.0, scale=1.8)},
        rule="random",
        n_samples=6,
        seed=7,
        qois=["rop", "n_shocks", "efficiency"],
        series=["bit_velocity"],
        simulation={"n_elements": 12, "t_end": 0.3, "transient": 0.1, "series_interval": 0.01},
    )
    one = run(study, store=str(tmp_path / "one.zarr"), workers=1)
    two = run(study, store=str(tmp_path / "two.zarr"), workers=2)
    assert (one.status.values == 1).all() and (two.status.values == 1).all()
    for name in ("mu_fs", "alpha_br", "rop", "n_shocks", "efficiency", "bit_velocity"):
        np.testing.assert_array_equal(one[name].values, two[name].values)
    assert np.all(np.isfinite(one.rop.values)) and one.bit_velocity.shape == (6, 31)


@pytest.mark.timeout(600)
def test_a_realisation_with_a_large_energy_residual_is_flagged_in_the_store_and_the_report(tmp_path):
    from uqdrill.report import build_report
    from uqdrill.simulation import ENERGY_WARNING

    study = Study(
        name="flagged", preset="enoc2014", random={"mu_fs": chaospy.Uniform(2.5e-4, 7.5e-4)}, rule="random",
        n_samples=3, seed=1, qois=["rop", "energy_error"],
        # an absurdly tight bound: every realisation is flagged, none is failed
        simulation={"n_elements": 12, "t_end": 0.2, "energy_bound": 1e-12},
    )
    ds = run(study, store=str(tmp_path / "f.zarr"), scheduler="synchronous")
    assert (ds.status.values == 1).all()
    assert all(str(w).startswith(ENERGY_WARNING + ":") for w in ds.warning.values)
    assert np.all(ds.energy_error.values > 1e-12)
    rep = build_report(tmp_path / "f.zarr", tmp_path / "rep")
    w = rep["summary"]["warnings"]
    assert w["n_flagged"] == 3 and w["by_name"][0]["name"] == ENERGY_WARNING
    assert ENERGY_WARNING in (tmp_path / "rep" / "report.html").read_text()
