"""Time-average error, spin-up and window (uqdrill.stats.timeaverage) against the closed forms of AR(1) paths.

x_{t+1} = mu + phi (x_t - mu) + sigma e_t, e_t iid N(0, 1): stationary variance
gamma0 = sigma^2 / (1 - phi^2), rho(k) = phi^k, tau_int = (1 + phi) / (1 - phi) samples, and the
exact variance of the mean of n stationary samples
Var(xbar) = gamma0 / n [tau_int - 2 phi (1 - phi^n) / (n (1 - phi)^2)].
A start x_0 = mu + A sqrt(gamma0) adds the transient A sqrt(gamma0) phi^t, which falls below the
noise level sqrt(gamma0) at t* = ln A / (-ln phi); the relaxation time is -1 / ln phi samples.
Every check is over P = 400 independent paths (seeded), so a coverage has binomial sd 1.1 %.
"""

import math

import numpy as np
import pytest
from scipy.signal import lfilter

from uqdrill.stats import timeaverage as T

PHI, SIGMA, MU, DT = 0.9, 0.5, 3.0, 1e-3
P = 400
TAU = (1 + PHI) / (1 - PHI)  # 19 samples
GAMMA0 = SIGMA**2 / (1 - PHI**2)
RELAX = -1.0 / math.log(PHI)  # 9.5 samples


def ar1(P, n, *, seed, start=None):
    """P independent AR(1) paths of n samples; stationary start, or x_0 = ``start``."""
    e = np.random.default_rng(seed).normal(0.0, SIGMA, size=(P, n))
    e[:, 0] = e[:, 0] / math.sqrt(1 - PHI**2) if start is None else start - MU
    return MU + lfilter([1.0], [1.0, -PHI], e, axis=1)


def exact_sd_mean(n):
    return math.sqrt(GAMMA0 / n * (TAU - 2 * PHI * (1 - PHI**n) / (n * (1 - PHI) ** 2)))


def binomial_band(p=0.95, n=P, k=3.0):
    h = k * math.sqrt(p * (1 - p) / n)
    return p - h, p + h


def _se_check(se_estimates, sd, tol):
    """The check of item (a): the mean of the estimated se within ``tol`` (relative) of the true sd."""
    return abs(np.mean(se_estimates) / sd - 1.0) <= tol


@pytest.fixture(scope="module")
def stationary():
    n = 20000
    x = ar1(P, n, seed=18)
    return n, x, [T.time_average(xi, DT) for xi in x]


def test_autocorrelation_and_tau_of_ar1(stationary):
    n, x, res = stationary
    rho = T.autocorrelation(x[0])
    np.testing.assert_allclose(rho[:6], PHI ** np.arange(6), atol=0.05)
    tau = np.array([r.tau_int for r in res])
    # closed form 19 samples; the windowed estimator is biased low by O(M tau / n) (~1 %)
    assert abs(tau.mean() / TAU - 1) < 0.03
    assert abs(np.mean([r.tau_int_seconds for r in res]) / (TAU * DT) - 1) < 0.03
    assert all(r.reliable for r in res)  # n / tau ~ 1000 >= 50
    ess = np.array([r.ess for r in res])
    assert abs(np.median(ess) / (n / TAU) - 1) < 0.05


def test_se_agrees_with_closed_form_and_covers(stationary):
    n, x, res = stationary
    sd = exact_sd_mean(n)
    assert abs(np.std([r.mean for r in res], ddof=1) / sd - 1) < 0.12  # the paths themselves (sd ~ 3.5 %)
    lo, hi = binomial_band()
    for se, low, high in (("se", "low", "high"), ("se_batch", "low_batch", "high_batch")):
        est = np.array([getattr(r, se) for r in res])
        assert _se_check(est, sd, 0.05), (se, est.mean(), sd)
        cover = np.mean([getattr(r, low) <= MU <= getattr(r, high) for r in res])
        assert lo <= cover <= hi, (se, cover)
        bm = res[0].batch_means
        assert len(bm) == res[0].n_batches == T.N_BATCHES and res[0].batch_length == n // T.N_BATCHES
        np.testing.assert_allclose(np.mean(bm), x[0, : len(bm) * res[0].batch_length].mean(), rtol=1e-12)


def test_naive_iid_se_fails_the_same_check(stationary):
    n, x, res = stationary
    sd = exact_sd_mean(n)
    naive = np.array([math.sqrt(r.variance / n) for r in res])
    assert not _se_check(naive, sd, 0.05)
    assert abs(naive.mean() / sd - 1 / math.sqrt(TAU)) < 0.05  # too small by sqrt(tau_int)
    z = 1.959964
    cover = np.mean([abs(r.mean - MU) <= z * s for r, s in zip(res, naive)])
    assert cover < binomial_band()[0]
    assert cover < 0.5


def test_sqrt_batch_rule_is_flegal_jones(stationary):
    n, x, _ = stationary
    r = T.time_average(x[0], DT, batch_rule="sqrt")
    assert r.batch_length == math.isqrt(n) and r.n_batches == n // math.isqrt(n)
    means, b = T.batch_means(np.arange(50.0), min_batch_length=10)
    assert b == 10 and means.size == 5  # fewer batches rather than batches under 10 samples


def test_mser_finds_the_transient_and_removes_its_bias():
    n, A = 20000, 100.0
    x = ar1(P, n, seed=7, start=MU + A * math.sqrt(GAMMA0))
    t_star = math.log(A) / (-math.log(PHI))  # 43.7 samples: transient below the noise
    cut = [T.mser(xi, DT) for xi in x]
    d = np.array([c.index for c in cut])
    assert all(c.settled for c in cut)
    assert abs(np.median(d) - t_star) <= 2 * RELAX, np.median(d)
    assert np.mean(np.abs(d - t_star) <= 6 * RELAX) >= 0.9
    assert cut[0].time == pytest.approx(cut[0].index * DT)
    full = x.mean(axis=1) - MU
    trunc = np.array([xi[c.index:].mean() for xi, c in zip(x, cut)]) - MU
    se_across = trunc.std(ddof=1) / math.sqrt(P)
    assert full.mean() > 10 * se_across  # the transient biases the whole-run average (by ~0.5 sd of a path)
    assert abs(trunc.mean()) < 3 * se_across  # after the truncation no bias is detectable over 400 paths
    res = [T.time_average(xi[c.index:], DT) for xi, c in zip(x, cut)]
    lo, hi = binomial_band()
    assert lo <= np.mean([r.low <= MU <= r.high for r in res]) <= hi


def test_mser_flags_a_transient_longer_than_half_the_run():
    x = MU + 10.0 * np.exp(-np.arange(2000) / 3000.0)  # decays over 3000 samples, run of 2000
    assert not T.mser(x).settled


def test_required_window_matches_closed_form(stationary):
    n, x, res = stationary
    target = 0.02
    closed = GAMMA0 * TAU / target**2  # asymptotic n*: 8.9e4 samples
    est = np.array([T.required_window(r, target_se=target)["n_samples"] for r in res])
    assert abs(np.median(est) / closed - 1) < 0.2
    assert np.mean(np.abs(est / closed - 1) < 0.5) > 0.9
    rel = T.required_window(res[0], target_rel=target / MU)
    assert rel["n_samples"] == pytest.approx(res[0].sigma2_inf / (target / MU * abs(res[0].mean)) ** 2)
    assert rel["seconds"] == pytest.approx(rel["n_samples"] * DT)
    assert exact_sd_mean(int(closed)) == pytest.approx(target, rel=0.01)  # the closed form is the right n


def test_window_bias_of_a_short_window_with_a_transient():
    n, A = 20000, 20.0
    x = ar1(P, n, seed=11, start=MU + A * math.sqrt(GAMMA0))
    short, long = (0.0, 2.0), (5.0, 20.0)  # 2000 samples from the start, 15000 settled samples
    exact = A * math.sqrt(GAMMA0) * (1 - PHI**2000) / (1 - PHI) / 2000  # E[short] - mu
    r = T.window_bias(x[:8], DT, short, long)  # eight twins
    assert r["n_traj"] == 8 and r["low"] <= exact <= r["high"]
    lo, hi = binomial_band()
    twins = [T.window_bias(x[k : k + 8], DT, short, long) for k in range(0, P, 8)]  # 50 groups of 8 twins
    lo50, hi50 = binomial_band(n=len(twins))
    assert lo50 <= np.mean([s["low"] <= exact <= s["high"] for s in twins]) <= hi50
    b = np.array([s["bias"] for s in twins])
    assert abs(b.mean() - exact) < 3 * b.std(ddof=1) / math.sqrt(b.size)  # unbiased for the closed form
    # one trajectory: the transient counts as noise in the short window's own se (conservative)
    singles = [T.window_bias(xi, DT, short, long) for xi in x]
    assert np.mean([s["low"] <= exact <= s["high"] for s in singles]) >= lo
    ratio = np.mean([s["se"] for s in singles]) / np.std([s["bias"] for s in singles], ddof=1)
    assert 0.9 < ratio < 1.5, ratio  # ... but not uselessly so
    # overlapping windows: the covariance term keeps the interval honest
    ov = [T.window_bias(xi, DT, (5.0, 10.0), (5.0, 20.0)) for xi in x]
    assert lo <= np.mean([s["low"] <= 0.0 <= s["high"] for s in ov]) <= hi


def test_running_average_band():
    x = ar1(P, 20000, seed=3)
    k_end = []
    for xi in x:
        r = T.running_average(xi, DT, n_points=50)
        k_end.append(r["low"][-1] <= MU <= r["high"][-1])
    lo, hi = binomial_band()
    assert lo <= np.mean(k_end) <= hi
    assert r["time"][-1] == pytest.approx(20000 * DT)
    assert r["reliable"][-1] and not r["reliable"][0]
    assert np.all(np.diff(r["se"]) < 0)
