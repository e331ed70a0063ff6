"""The trajectory-noise share of a study's spread, from a window check (uqdrill.report.noise)."""

import json
import math

import numpy as np
import pytest
import xarray as xr

from uqdrill.report.noise import noise_shares


def _store(y, status, t_end=30.0, transient=10.0):
    return xr.Dataset({"q": ("realization", y), "status": ("realization", status)},
                      attrs={"uqdrill_study": json.dumps({"simulation": {"t_end": t_end, "transient": transient}})})


def _check(rel_sd, mean, long_window):
    return {"quantities": [{"quantity": "q", "long_twin_rel_sd": rel_sd, "long_mean": mean, "long_window": long_window},
                           {"quantity": "absent", "long_twin_rel_sd": 0.1, "long_mean": 1.0, "long_window": [0, 1]}]}


def test_inputs_plus_trajectory_noise_gives_the_noise_share():
    # Q = 10 + input part (sd 0.3) + trajectory noise of a 20 s window (sd 0.4): share 0.16 / 0.25 = 0.64
    rng = np.random.default_rng(5)
    n = 40000
    y = 10.0 + 0.3 * rng.standard_normal(n) + 0.4 * rng.standard_normal(n)
    # the check measured the noise over a 45 s window: sd 0.4 sqrt(20 / 45), relative to its mean 10
    chk = _check(0.4 * math.sqrt(20.0 / 45.0) / 10.0, 10.0, [5.0, 50.0])
    r = noise_shares(_store(y, np.ones(n, int)), "", check=chk)
    assert set(r) == {"q"}
    assert r["q"]["noise_rel_sd"] == pytest.approx(0.4 / y.mean(), rel=1e-12)
    assert r["q"]["share"] == pytest.approx(0.64, abs=0.02)
    assert r["q"]["cov"] == pytest.approx(0.05, rel=0.02) and r["q"]["n"] == n


def test_failed_rows_are_left_out_and_the_share_is_capped():
    y = np.array([1.0, 1.001, 0.999, 50.0, np.nan])
    st = np.array([1, 1, 1, 2, 1])  # the outlier failed; the NaN is not a value
    r = noise_shares(_store(y, st), "", check=_check(0.1, 1.0, [10.0, 30.0]))["q"]
    assert r["n"] == 3 and r["share"] == 1.0  # noise sd 0.1 against a spread of 0.001


def test_no_check_no_shares_and_a_bad_window_is_refused(tmp_path):
    ds = _store(np.ones(3), np.ones(3, int))
    assert noise_shares(ds, tmp_path / "s.zarr") == {}
    with pytest.raises(ValueError, match="t_end - transient must be > 0"):
        noise_shares(_store(np.ones(3), np.ones(3, int), t_end=1.0, transient=1.0), "", check=_check(0.1, 1, [0, 1]))


def test_groups_of_a_design_store_get_their_own_shares():
    rng = np.random.default_rng(2)
    n = 20000
    point = np.repeat([0, 1], n)
    # point 0: input sd 0.3, point 1: input sd 0; both with trajectory noise sd 0.4 (20 s window)
    y = 10.0 + np.where(point == 0, 0.3, 0.0) * rng.standard_normal(2 * n) + 0.4 * rng.standard_normal(2 * n)
    ds = _store(y, np.ones(2 * n, int)).assign(design_point=("realization", point))
    r = noise_shares(ds, "", check=_check(0.4 * math.sqrt(20.0 / 45.0) / 10.0, 10.0, [5.0, 50.0]),
                     group="design_point")
    assert set(r) == {("q", 0), ("q", 1)}
    assert r[("q", 0)]["share"] == pytest.approx(0.64, abs=0.03)
    assert r[("q", 1)]["share"] == pytest.approx(1.0, abs=0.03) and r[("q", 1)]["n"] == n
