"""Sobol' indices by pick-freeze against analytic values: Ishigami, the g-function, the N^-1/2
shrinkage of the intervals and their coverage over repeated designs."""

from __future__ import annotations

import re

import chaospy
import numpy as np
import pytest
from scipy.stats import qmc
from sens_helpers import G_A, design_dataset, g_function, g_indices, ishigami, ishigami_indices

from uqdrill.stats.sensitivity import indices, indices_ci, replicate_indices_ci, sobol_indices
from uqdrill.study import Study

PI = np.pi


def ishigami_study(n_base, second_order=False, base="sobol", seed=12, n_replicates=None):
    d = 3
    k = 2 + d * (2 if second_order else 1)
    return Study(name="ishigami", model=lambda v: {"y": 0.0},
                 random={f"x{i}": chaospy.Uniform(-PI, PI) for i in (1, 2, 3)}, qois=["y"],
                 rule="saltelli", sensitivity={"base": base, "second_order": second_order},
                 n_samples=n_base * k * (n_replicates or 1), n_replicates=n_replicates, seed=seed)


def g_study(n_base, seed=3):
    return Study(name="gfun", model=lambda v: {"y": 0.0},
                 random={f"x{i}": chaospy.Uniform(0, 1) for i in range(1, 9)}, qois=["y"],
                 rule="sobol", sensitivity=True, n_samples=n_base * 10, seed=seed)


def test_ishigami_indices_lie_in_their_95_percent_intervals_at_2_12_base_points():
    ds = design_dataset(ishigami_study(2**12, second_order=True), ishigami)
    r = sobol_indices(ds, "y", convergence=False)
    first, total, second = ishigami_indices()
    np.testing.assert_allclose(first, [0.3139, 0.4424, 0.0], atol=5e-5)  # the published values
    np.testing.assert_allclose(total, [0.5576, 0.4424, 0.2437], atol=5e-5)
    assert r["n_base_points"] == 4096 and r["ci_method"].startswith("bootstrap (BCa) over 4096 base points")
    for i, k in enumerate(("x1", "x2", "x3")):
        for key, exact in (("first", first), ("total", total)):
            e = r[key][k]
            assert e["low"] <= exact[i] <= e["high"], (key, k, e, exact[i])
            assert e["high"] - e["low"] < 0.1  # informative, not merely wide
            assert abs(e["value"] - exact[i]) < 0.04
    for pair, exact in second.items():
        e = r["second"][pair]
        assert e["low"] <= exact <= e["high"], (pair, e, exact)
    assert r["accounting"]["n_incomplete"] == 0
    assert re.match(r"y variance: 3[12] % from x1 alone \(first order 0\.3[12] ± 0\.0\d, total 0\.5[56] ± 0\.0\d\); "
                    r"next x2 \(total 0\.44 ± 0\.0\d\); interactions 2[345] % \(95 %, 4096 base points\)$", r["verdict"]), \
        r["verdict"]


def test_g_function_indices_lie_in_their_intervals_and_the_intervals_shrink_like_n_to_the_minus_half():
    ds = design_dataset(g_study(2**13), g_function)
    first, total = g_indices()
    r = sobol_indices(ds, "y", n_resamples=999)
    names = [f"x{i}" for i in range(1, 9)]
    for i, k in enumerate(names):
        for key, exact in (("first", first), ("total", total)):
            e = r[key][k]
            assert e["low"] <= exact[i] <= e["high"], (key, k, e, exact[i])
    # interval widths against N on the design's prefixes (2^8 ... 2^13 base points)
    conv = r["convergence"]
    n = np.array(conv["n"])
    sel = n >= 2**8
    assert list(n[sel]) == [2**j for j in range(8, 14)]
    for key in ("first", "total"):
        width = np.array(conv[f"{key}_high"], dtype=float) - np.array(conv[f"{key}_low"], dtype=float)
        for i, k in enumerate(names[:4]):  # the influential inputs (a = 0, 1, 4.5, 9)
            slope = np.polyfit(np.log(n[sel]), np.log(width[sel, i]), 1)[0]
            assert abs(slope + 0.5) < 0.1, (key, k, slope)
    # the four a = 99 inputs are negligible and found so
    assert all(r["total"][k]["high"] < 0.01 for k in names[4:])


def _pick_freeze_arrays(f, d, n, reps, rng, lo, hi, sobol):
    if sobol:
        ab = np.stack([qmc.Sobol(2 * d, rng=np.random.default_rng(rng.integers(2**32))).random(n)
                       for _ in range(reps)])
    else:
        ab = rng.random((reps, n, 2 * d))
    x = lo + (hi - lo) * ab
    A, B = x[..., :d], x[..., d:]
    call = lambda X: f(*np.moveaxis(X, -1, 0))  # noqa: E731
    fAB = np.stack([call(np.where(np.arange(d) == i, B, A)) for i in range(d)], axis=-2)
    return call(A), call(B), fAB


def test_bootstrap_intervals_cover_the_ishigami_indices_95_percent_of_the_time():
    """200 independent designs of 256 iid base points; one vectorised bootstrap (BCa) each."""
    first, total, _ = ishigami_indices()
    fA, fB, fAB = _pick_freeze_arrays(ishigami, 3, 256, 200, np.random.default_rng(1), -PI, PI, sobol=False)
    r = indices_ci(fA, fB, fAB, seed=2)
    assert r["method"].startswith("bootstrap (BCa)")
    for key, exact in (("first", first), ("total", total)):
        cover = np.mean((r["low"][key] <= exact) & (exact <= r["high"][key]), axis=0)
        assert np.all((cover >= 0.9) & (cover <= 0.99)), (key, cover)


def test_replicate_intervals_of_scrambled_sobol_designs_cover_95_percent_of_the_time():
    """200 designs of R = 8 scrambled Sobol' replicates x 64 base points: t over the replicates."""
    first, total, _ = ishigami_indices()
    rng = np.random.default_rng(4)
    R, m, reps = 8, 64, 200
    fA, fB, fAB = _pick_freeze_arrays(ishigami, 3, m, reps * R, rng, -PI, PI, sobol=True)
    # (reps, R * m): replicate r of design j is row j * R + r
    fA, fB = fA.reshape(reps, R * m), fB.reshape(reps, R * m)
    fAB = np.moveaxis(fAB.reshape(reps, R, 3, m), 1, 2).reshape(reps, 3, R * m)
    rep = np.repeat(np.arange(R), m)
    r = replicate_indices_ci(fA, fB, fAB, rep)
    for key, exact in (("first", first), ("total", total)):
        cover = np.mean((r["low"][key] <= exact) & (exact <= r["high"][key]), axis=0)
        assert np.all((cover >= 0.9) & (cover <= 0.99)), (key, cover)


def test_bootstrap_over_sobol_base_points_is_near_nominal_or_conservative():
    """Treating scrambled Sobol' points as iid: about nominal for S_3 = 0, conservative elsewhere."""
    first, total, _ = ishigami_indices()
    fA, fB, fAB = _pick_freeze_arrays(ishigami, 3, 256, 200, np.random.default_rng(5), -PI, PI, sobol=True)
    r = indices_ci(fA, fB, fAB, seed=3)
    covers = []
    for key, exact in (("first", first), ("total", total)):
        cover = np.mean((r["low"][key] <= exact) & (exact <= r["high"][key]), axis=0)
        assert np.all(cover >= 0.9), (key, cover)
        covers.append(cover)
    assert np.mean(covers) >= 0.95


def test_estimators_are_the_published_formulas():
    rng = np.random.default_rng(0)
    fA, fB = rng.normal(size=50), rng.normal(size=50)
    fAB, fBA = rng.normal(size=(2, 50)), rng.normal(size=(2, 50))
    r = indices(fA + 1e3, fB + 1e3, fAB + 1e3, fBA + 1e3)  # centred: a constant shift changes nothing
    c = np.mean(np.r_[fA, fB])
    fA, fB, fAB, fBA = fA - c, fB - c, fAB - c, fBA - c
    V = np.var(np.r_[fA, fB], ddof=1)
    np.testing.assert_allclose(r["first"], [np.mean(fB * (fAB[i] - fA)) / V for i in range(2)])
    np.testing.assert_allclose(r["total"], [np.mean((fA - fAB[i]) ** 2) / (2 * V) for i in range(2)])
    s01 = np.mean(fBA[0] * fAB[1] - fA * fB) / V - r["first"][0] - r["first"][1]
    np.testing.assert_allclose(r["second"][0, 1], s01)
    np.testing.assert_allclose(r["second"][1, 0], s01)


def test_a_large_mean_does_not_spoil_the_first_order_estimates():
    """Ishigami + 1e4: the same indices and intervals as Ishigami (the estimators centre the values)."""
    s = ishigami_study(512)
    a = sobol_indices(design_dataset(s, ishigami), "y", convergence=False)
    b = sobol_indices(design_dataset(s, lambda **x: ishigami(**x) + 1e4), "y", convergence=False)
    for key in ("first", "total"):
        for k in ("x1", "x2", "x3"):
            assert b[key][k]["value"] == pytest.approx(a[key][k]["value"], abs=1e-6)
            assert b[key][k]["high"] - b[key][k]["low"] == pytest.approx(a[key][k]["high"] - a[key][k]["low"],
                                                                         rel=1e-3)


def test_replicates_give_the_main_interval_and_the_bootstrap_stays_beside_it():
    ds = design_dataset(ishigami_study(128, n_replicates=8), ishigami)
    r = sobol_indices(ds, "y", convergence=False, level=0.99)
    assert r["ci_method"] == "Student t over 8 independent scrambled replicates"
    assert r["replicates"]["n_replicates"] == 8 and r["bootstrap"]["method"].startswith("bootstrap")
    # the replicate of each base point is its index modulo R: t over the 8 per-replicate estimates
    y = ds.y.values.reshape(1024, 5)
    rep = ds.replicate.values.reshape(1024, 5)[:, 0]
    assert (rep == np.arange(1024) % 8).all()
    ref = replicate_indices_ci(y[:, 0], y[:, 1], y[:, 2:].T, rep, level=0.99)
    first, total, _ = ishigami_indices()
    for i, k in enumerate(("x1", "x2", "x3")):
        assert r["first"][k]["low"] == pytest.approx(ref["low"]["first"][i])
        assert r["total"][k]["high"] == pytest.approx(ref["high"]["total"][i])
        assert r["first"][k]["low"] <= first[i] <= r["first"][k]["high"]
        assert r["total"][k]["low"] <= total[i] <= r["total"][k]["high"]


def test_a_constant_quantity_has_undefined_indices_said_so():
    ds = design_dataset(ishigami_study(32), lambda x1, x2, x3: np.ones_like(x1))
    r = sobol_indices(ds, "y", convergence=False)
    assert "no variance" in r["verdict"]


def test_bad_options_are_refused_naming_the_allowed_values():
    ds = design_dataset(ishigami_study(32), ishigami)
    with pytest.raises(ValueError, match="incomplete = 'skip'.*'drop_tuple', 'pairwise'"):
        sobol_indices(ds, "y", incomplete="skip")
    with pytest.raises(ValueError, match="method = 'bca'.*'BCa'"):
        indices_ci(np.ones(8), np.arange(8.0), np.ones((1, 8)), method="bca")
    other = Study(name="r", model=lambda v: {"y": 0.0}, random={"x": chaospy.Uniform(0, 1)}, qois=["y"], n_samples=8)
    with pytest.raises(ValueError, match="need a store of the 'saltelli' design.*rule is 'random'"):
        sobol_indices(design_dataset(other, lambda x: x), "y")


@pytest.mark.parametrize("base", ["sobol", "random"])
def test_the_design_swaps_exactly_one_column_per_ab_matrix(base):
    s = ishigami_study(16, second_order=True, base=base)
    ds = design_dataset(s, ishigami)
    X = np.column_stack([ds[k].values for k in ("x1", "x2", "x3")]).reshape(16, 8, 3)
    m = ds.saltelli_matrix.values.reshape(16, 8)
    assert (m == np.arange(8)).all() and (ds.saltelli_point.values.reshape(16, 8) == np.arange(16)[:, None]).all()
    A, B = X[:, 0], X[:, 1]
    assert not np.any(A == B)
    for i in range(3):
        other = [j for j in range(3) if j != i]
        np.testing.assert_array_equal(X[:, 2 + i, i], B[:, i])
        np.testing.assert_array_equal(X[:, 2 + i, other], A[:, other])
        np.testing.assert_array_equal(X[:, 5 + i, i], A[:, i])
        np.testing.assert_array_equal(X[:, 5 + i, other], B[:, other])
    assert ds.attrs["sampling_rule"] == "saltelli"
