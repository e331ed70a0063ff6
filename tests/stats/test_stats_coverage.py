"""Coverage of the intervals over many repeated studies (vectorised with axis=).

2000 repetitions: the binomial standard deviation of an estimated 95 % coverage is
0.0049, so the band [0.93, 0.97] is about 4 standard deviations wide each side and
fails for an interval that is off by 2-3 points.
"""

import numpy as np
import pytest
from scipy import stats as st
from scipy.stats import qmc

from uqdrill import stats as S

REPS = 2000
BAND = (0.93, 0.97)


def _cov(iv, truth):
    return float(np.mean(iv.covers(truth)))


@pytest.mark.parametrize("dist,n", [(st.norm(3.0, 2.0), 20), (st.gamma(4.0, scale=0.5), 200),
                                    (st.expon(scale=2.0), 400)])
def test_t_interval_of_the_mean_covers_95_percent(dist, n):
    x = dist.rvs(size=(REPS, n), random_state=np.random.default_rng(1))
    iv = S.normal_ci(x, axis=-1, level=0.95)
    assert iv.low.shape == (REPS,)
    assert BAND[0] <= _cov(iv, dist.mean()) <= BAND[1]


def test_vectorised_interval_equals_the_one_dimensional_one():
    x = np.random.default_rng(2).normal(size=(5, 30))
    x[1, 3] = np.nan  # a missing value in one study
    iv = S.normal_ci(x, axis=-1)
    for i in range(5):
        one = S.normal_ci(x[i])
        assert iv.low[i] == pytest.approx(one.low) and iv.high[i] == pytest.approx(one.high)
    assert iv.n[1] == 29


@pytest.mark.parametrize("p", [0.05, 0.5, 0.9])
def test_order_statistic_quantile_interval_coverage(p):
    dist = st.lognorm(0.8)
    n = 200
    x = dist.rvs(size=(REPS, n), random_state=np.random.default_rng(3))
    iv = S.quantile_ci(x, p=p, axis=-1)
    exact = float(iv.extra["coverage"][0])  # discrete: >= 0.95, known exactly
    assert 0.95 <= exact <= 0.975
    emp = _cov(iv, dist.ppf(p))
    assert abs(emp - exact) < 4 * np.sqrt(exact * (1 - exact) / REPS)
    assert BAND[0] <= emp <= 0.98


def test_quantile_interval_is_unbounded_when_n_is_too_small():
    iv = S.quantile_ci(np.arange(10.0), p=0.99)
    assert iv.high == np.inf and np.isfinite(iv.low)


@pytest.mark.parametrize("method", ["clopper-pearson", "wilson"])
def test_binomial_exceedance_interval_coverage(method):
    dist = st.weibull_min(1.5)
    t, n = 2.0, 300
    p_true = dist.sf(t)  # ~0.059
    x = dist.rvs(size=(REPS, n), random_state=np.random.default_rng(4))
    iv = S.exceedance(x, threshold=t, axis=-1, method=method)
    emp = _cov(iv, p_true)
    hi = 0.985 if method == "clopper-pearson" else BAND[1]  # Clopper-Pearson is conservative
    assert BAND[0] <= emp <= hi


def test_bootstrap_percentile_interval_coverage():
    reps, n = 1000, 80
    x = st.norm(1.0, 1.0).rvs(size=(reps, n), random_state=np.random.default_rng(5))
    iv = S.bootstrap_ci(x, axis=-1, n_resamples=499, method="percentile", seed=6)
    emp = _cov(iv, 1.0)
    # percentile bootstrap of the mean under-covers slightly at small n (~0.94); sd 0.007
    assert 0.915 <= emp <= 0.97


def test_replicate_interval_coverage_for_scrambled_sobol():
    """QMC: t interval over R = 8 scrambled Sobol replicates of 64 points covers the integral."""
    reps, R, m = 400, 8, 64
    f = lambda u: np.exp(u[:, 0] + u[:, 1]) / (np.e - 1.0) ** 2  # noqa: E731  E f = 1
    rng = np.random.default_rng(7)
    hit = 0
    width_ratio = []
    for _ in range(reps):
        vals = np.concatenate([f(qmc.Sobol(2, scramble=True, seed=rng).random(m)) for _ in range(R)])
        rep = np.repeat(np.arange(R), m)
        iv = S.replicate_ci(vals, rep)
        hit += iv.covers(1.0)
        width_ratio.append(iv.half_width / S.normal_ci(vals).half_width)
    emp = hit / reps  # sd 0.011
    assert 0.91 <= emp <= 0.985
    # the (invalid) pooled CLT interval is much wider than the valid replicate interval here
    assert np.median(width_ratio) < 0.3
