"""Estimators against distributions with known moments, on a store made by a cheap model.

rop = a ~ Gamma(4, 0.5): mean 2, std 1, quantiles from scipy; n_shocks ~ Poisson(3);
y = a + b, b ~ N(0, 0.5): mean 2, variance 1.25. The seed is fixed, so each check is
deterministic; the intervals are at 99.9 % to make "the truth lies inside" a sound test.
"""

import math

import numpy as np
import pytest
from scipy import stats as st

from uqdrill import stats as S
from stats_helpers import A_SCALE, A_SHAPE

GAMMA = st.gamma(A_SHAPE, scale=A_SCALE)
L = 0.999


@pytest.fixture(scope="module")
def ds(known_store):
    return S.open_store(known_store)


def test_open_store_is_lazy_dask(ds):
    import dask.array as da

    assert isinstance(ds["rop"].data, da.Array)
    assert isinstance(ds["curve"].data, da.Array)
    assert S.quantity_names(ds) == ["rop", "n_shocks", "y"]
    assert S.series_names(ds) == ["curve"]
    assert S.input_names(ds) == ["a", "u", "b"]


def test_accounting_all_ok(ds):
    acc = S.accounting(ds, "rop")
    assert acc["n_total"] == acc["n_ok"] == acc["n"] == 2000
    assert acc["n_failed"] == acc["n_pending"] == 0 and acc["failure_rate"] == 0.0


def test_mean_std_cv_se_match_numpy_and_truth(ds):
    x = S.ok_values(ds, "rop")
    assert S.mean(ds, "rop") == pytest.approx(np.mean(x))
    assert S.std(ds, "rop") == pytest.approx(np.std(x, ddof=1))
    assert S.standard_error(ds, "rop") == pytest.approx(np.std(x, ddof=1) / math.sqrt(x.size))
    assert S.cv(ds, "rop") == pytest.approx(np.std(x, ddof=1) / np.mean(x))
    assert S.normal_ci(ds, "rop", level=L).covers(GAMMA.mean())
    assert abs(S.std(ds, "rop") - GAMMA.std()) < 0.1
    ci = S.normal_ci(ds, "y", level=L)
    assert ci.covers(2.0)
    assert S.std(ds, "y") == pytest.approx(math.sqrt(1.25), rel=0.06)


def test_bootstrap_ci_agrees_with_t_interval_and_covers(ds):
    b = S.bootstrap_ci(ds, "rop", level=L, n_resamples=999, seed=1)
    t = S.normal_ci(ds, "rop", level=L)
    assert b.covers(GAMMA.mean())
    assert b.low == pytest.approx(t.low, abs=0.25 * t.half_width)
    assert b.high == pytest.approx(t.high, abs=0.25 * t.half_width)
    bs = S.bootstrap_ci(ds, "rop", statistic="std", level=L, seed=2)
    assert bs.covers(GAMMA.std())
    # reproducible
    assert S.bootstrap_ci(ds, "rop", seed=1).low == S.bootstrap_ci(ds, "rop", seed=1).low


@pytest.mark.parametrize("p", [0.05, 0.5, 0.95])
def test_quantile_intervals_cover_true_quantile(ds, p):
    q = S.quantile_ci(ds, "rop", p=p, level=L)
    assert q.covers(GAMMA.ppf(p))
    assert q.estimate == pytest.approx(np.quantile(S.ok_values(ds, "rop"), p))
    assert q.extra["coverage"] >= L


def test_exceedance_covers_true_probability(ds):
    t = 3.5
    e = S.exceedance(ds, "rop", threshold=t, level=L)
    assert e.covers(GAMMA.sf(t))
    ew = S.exceedance(ds, "rop", threshold=t, level=L, method="wilson")
    assert ew.covers(GAMMA.sf(t))
    assert e.extra["n_missing"] == 0 and e.extra["bound_low"] == e.extra["bound_high"] == e.estimate


def test_counts_pmf_and_dispersion(ds):
    assert S.is_count(ds, "n_shocks") and not S.is_count(ds, "rop")
    pm = S.pmf(ds, "n_shocks", level=L)
    assert pm["prob"].sum() == pytest.approx(1.0)
    for v, lo, hi in zip(pm["values"], pm["low"], pm["high"]):
        assert lo <= st.poisson.pmf(v, 3.0) <= hi, v
    di = S.dispersion_index(ds, "n_shocks")
    assert di["index"] == pytest.approx(1.0, abs=0.12)
    assert di["pvalue"] > 0.001
    assert S.normal_ci(ds, "n_shocks", level=L).covers(3.0)


def test_kde_and_histogram_integrate_to_one_and_track_density(ds):
    k = S.kde(ds, "rop")
    assert np.trapezoid(k["density"], k["grid"]) == pytest.approx(1.0, abs=0.01)
    g = np.linspace(1.0, 3.5, 6)
    kk = S.kde(ds, "rop", grid=g)
    np.testing.assert_allclose(kk["density"], GAMMA.pdf(g), atol=0.05)
    h = S.histogram(ds, "rop")
    assert np.sum(h["values"] * np.diff(h["edges"])) == pytest.approx(1.0)
    assert len(h["edges"]) <= 101


def test_rank_correlations_find_the_driving_input(ds):
    rc = S.rank_correlations(ds, "rop")
    assert rc["a"]["rho"] == pytest.approx(1.0)
    assert abs(rc["u"]["rho"]) < 0.1 and abs(rc["b"]["rho"]) < 0.1
    rn = S.rank_correlations(ds, "n_shocks")
    assert rn["u"]["rho"] > 0.95


def test_describe_has_the_summary_fields(ds):
    d = S.describe(ds, "rop", n_resamples=199)
    for k in ("n", "mean", "std", "ci_low", "ci_high", "se", "cv", "quantiles", "exceedance",
              "batch_means", "ks_split_half", "required_n", "verdict"):
        assert k in d, k
    assert d["n"] == 2000 and d["kind"] == "continuous"
    assert d["ci_low"] < 2.0 < d["ci_high"]
    assert "known to ±" in d["verdict"]
    dc = S.describe(ds, "n_shocks", n_resamples=199)
    assert dc["kind"] == "count" and dc["exceedance"][0]["threshold"] == 0.0
    assert dc["exceedance"][0]["p"] == pytest.approx(1 - st.poisson.pmf(0, 3.0), abs=0.02)
