"""Intrinsic / parametric variance split (uqdrill.stats.intrinsic) against a simulator with closed forms.

Q(X, w) = g(X) + s(X) eps_w, X ~ U(0, 1)^2, eps ~ N(0, 1), g = a + b1 x1 + b2 x2^2, s = s0 (1 + x1):
V_p = Var g = b1^2 / 12 + b2^2 Var(x2^2) = b1^2 / 12 + 4 b2^2 / 45, V_i = E s^2 = 7 s0^2 / 3,
first-order indices of g: S_1 = (b1^2 / 12) / V_p, S_2 = (4 b2^2 / 45) / V_p. The noise depends on X
(heteroscedastic), the case the unweighted-means estimator is built for.
"""

import math

import chaospy
import numpy as np
import pytest

from uqdrill.stats import intrinsic as I

A, B1, B2, S0 = 2.0, 1.0, 2.0, 0.3
VP = B1**2 / 12 + 4 * B2**2 / 45
VI = 7 * S0**2 / 3
VT = VP + VI
ETA = VI / VT  # 0.324
S1, S2 = B1**2 / 12 / VP, 4 * B2**2 / 45 / VP


def simulate(N, R, rng, *, missing=0.0):
    X = rng.uniform(size=(N, 2))
    g = A + B1 * X[:, 0] + B2 * X[:, 1] ** 2
    Y = g[:, None] + (S0 * (1 + X[:, 0]))[:, None] * rng.normal(size=(N, R))
    if missing:
        Y[rng.uniform(size=Y.shape) < missing] = np.nan
    return X, Y


def band(n, p=0.95, k=3.0):
    h = k * math.sqrt(p * (1 - p) / n)
    return p - h, p + h


def test_moment_estimators_equal_anova_for_equal_r():
    X, Y = simulate(50, 3, np.random.default_rng(1))
    c = I.components(Y)
    N, R = Y.shape
    ybar = Y.mean(axis=1)
    msw = ((Y - ybar[:, None]) ** 2).sum() / (N * (R - 1))
    msb = R * ((ybar - Y.mean()) ** 2).sum() / (N - 1)
    assert c["intrinsic"] == pytest.approx(msw, rel=1e-12)
    assert c["parametric"] == pytest.approx((msb - msw) / R, rel=1e-12)


def test_split_is_unbiased_with_unequal_replicates():
    """200 experiments of N = 200 inputs x R = 4, 25 % of the values missing at random: the mean of
    the estimates over the experiments agrees with the closed forms within 3 standard errors."""
    rng = np.random.default_rng(5)
    Ys = []
    for _ in range(200):
        _, Y = simulate(200, 4, rng, missing=0.25)
        Ys.append(Y[np.isfinite(Y).any(axis=1)][:190])  # every row with one value or more
    c = I.components(np.stack(Ys))
    for key, exact in (("parametric", VP), ("intrinsic", VI), ("total", VT)):
        v = c[key]
        assert abs(v.mean() - exact) < 3 * v.std(ddof=1) / math.sqrt(v.size), key
    assert abs(np.median(c["intrinsic_share"]) - ETA) < 0.01
    # the same check fails for the variance of the replicate means taken as V_p (no noise correction)
    naive = np.nanvar(np.nanmean(np.stack(Ys), axis=-1), axis=-1, ddof=1)
    assert abs(naive.mean() - VP) > 3 * naive.std(ddof=1) / math.sqrt(naive.size)


def test_bootstrap_intervals_cover_the_closed_forms():
    """Coverage over 120 repeated experiments (N = 200, R = 4, 10 % missing), within 3 binomial sd."""
    rng = np.random.default_rng(18)
    hits = []
    for k in range(120):
        _, Y = simulate(200, 4, rng, missing=0.1)
        s = I.variance_split(Y, n_resamples=399, seed=k)
        hits.append([s.parametric[1] <= VP <= s.parametric[2], s.intrinsic[1] <= VI <= s.intrinsic[2],
                     s.total[1] <= VT <= s.total[2], s.intrinsic_share[1] <= ETA <= s.intrinsic_share[2]])
    cover = np.mean(hits, axis=0)
    lo, hi = band(120)
    assert np.all((lo <= cover) & (cover <= hi)), cover
    assert s.replicates[0] >= 1 and s.n_values < 800
    assert "trajectory noise" in s.line("rop")


def test_anova_f_intervals_cover_in_the_normal_model():
    """Balanced normal model (m(X) ~ N(0, V_p), constant noise), the model of the F formulas: 400 experiments."""
    rng = np.random.default_rng(2)
    vp, vi = 0.5, 1.0
    hits = []
    for _ in range(400):
        Y = math.sqrt(vp) * rng.normal(size=(40, 1)) + math.sqrt(vi) * rng.normal(size=(40, 5))
        s = I.variance_split(Y, method="anova-f")
        hits.append([s.intrinsic[1] <= vi <= s.intrinsic[2], s.intrinsic_share[1] <= vi / (vp + vi) <= s.intrinsic_share[2]])
    cover = np.mean(hits, axis=0)
    lo, hi = band(400)
    assert np.all((lo <= cover) & (cover <= hi)), cover


def test_q2_bound_formula():
    assert I.q2_bound(0.3) == pytest.approx(0.7)
    assert I.q2_bound(0.3, 4) == pytest.approx(0.7 / (0.7 + 0.3 / 4))
    assert I.q2_bound(0.3, [2, 4]) == pytest.approx(0.7 / (0.7 + 0.3 * 0.375))
    assert I.conditional_mean_q2(I.q2_bound(0.3, 4), 0.3, 4) == pytest.approx(1.0)
    assert I.conditional_mean_q2(0.0, 0.0) == pytest.approx(0.0)


@pytest.mark.parametrize("R", [1, 4])
def test_pce_of_the_conditional_mean_reaches_the_q2_bound(R):
    """g is a degree-2 polynomial, so the PCE can reach the bound: single replicates give
    Q^2 -> 1 - eta = 0.676, means of 4 replicates (1 - eta) / (1 - eta + eta / 4) = 0.893."""
    rng = np.random.default_rng(30 + R)
    X, Y = simulate(3000, 4, rng)
    split = I.variance_split(Y, n_resamples=199)
    joint = chaospy.J(chaospy.Uniform(0, 1), chaospy.Uniform(0, 1))
    res = I.fit_conditional_mean_pce(X, Y[:, :R], joint, degree=2, input_names=["x1", "x2"], split=split)
    closed = I.q2_bound(ETA, R)
    assert abs(res["q2"] - closed) < 0.02, (res["q2"], closed)
    assert abs(res["q2_bound"] - closed) < 0.03
    assert abs(res["q2_conditional_mean"] - 1.0) < 0.05
    f = res["first"]
    assert abs(f["x1"] - S1 * (1 - ETA)) < 0.03 and abs(f["x2"] - S2 * (1 - ETA)) < 0.03
    assert f["intrinsic"] == pytest.approx(split.intrinsic_share[0])
    # the closed-form total-variance indices add up to one with the intrinsic entry (g is additive)
    assert S1 * (1 - ETA) + S2 * (1 - ETA) + ETA == pytest.approx(1.0)


def test_with_intrinsic_rescales_indices_and_intervals():
    out = I.with_intrinsic({"a": 0.6, "b": 0.4}, 0.25)
    assert out == pytest.approx({"a": 0.45, "b": 0.3, "intrinsic": 0.25})
    iv = I.with_intrinsic({"a": (0.6, 0.5, 0.7)}, (0.25, 0.2, 0.3))
    assert iv["a"] == pytest.approx((0.45, 0.35, 0.56)) and iv["intrinsic"] == (0.25, 0.2, 0.3)
    with pytest.raises(ValueError):
        I.with_intrinsic({"intrinsic": 0.1}, 0.2)


def test_rejects_tables_without_replicates():
    with pytest.raises(ValueError):
        I.variance_split(np.ones((10, 1)))
    with pytest.raises(ValueError):
        I.variance_split(np.ones((10, 2, 2)))
