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
