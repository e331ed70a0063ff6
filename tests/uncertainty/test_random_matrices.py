"""The SG+ ensemble (uqdrill.random_matrices): mean, dispersion, positivity, inverse moments.

References: the ensemble's defining properties (E[G] = I, delta^2 = E||G - I||_F^2 / n, Soize
2000) and its identity with a scaled Wishart matrix (Bartlett decomposition), whose
inverse-Wishart moments give E[G^-1] and E||G^-1||_F^2 in closed form; scipy.stats.wishart is
an independent sampler of the same law. Pure NumPy, a few seconds.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy import stats

from uqdrill.random_matrices import (
    admissible_dispersion,
    check_dispersion,
    factor,
    germ_moments,
    measured_dispersion,
    numerical_rank,
    random_matrix,
    sample_germ,
    wishart_parameters,
)

N = 2000


@pytest.fixture(scope="module", params=[(10, 0.4), (10, 0.8), (55, 0.3), (55, 0.9)], ids=lambda p: f"n{p[0]}-d{p[1]}")
def germs(request):
    n, delta = request.param
    return n, delta, sample_germ(n, delta, np.random.default_rng(1000 * n + int(100 * delta)), size=N)


def test_sample_mean_is_the_identity_within_monte_carlo_error(germs):
    n, delta, G = germs
    mean = G.mean(axis=0)
    m = germ_moments(n, delta)
    sd = np.sqrt(np.where(np.eye(n, dtype=bool), m["var_diagonal"], m["var_off_diagonal"]) / N)
    z = (mean - np.eye(n)) / sd
    iu = np.triu_indices(n)
    # the largest of n(n+1)/2 (nearly) independent standard normals stays below ~4.5
    assert np.abs(z[iu]).max() < 4.5
    # and ||mean - I||_F^2 matches its expectation n delta^2 / N (a sum of n^2 squares)
    ratio = float(np.sum((mean - np.eye(n)) ** 2)) / (n * delta**2 / N)
    assert abs(ratio - 1.0) < 6.0 / math.sqrt(n * (n + 1) / 2)


def test_measured_dispersion_is_the_declared_one_within_two_percent(germs):
    n, delta, G = germs
    assert abs(measured_dispersion(G) / delta - 1.0) < 0.02


def test_entries_have_the_soize_variances(germs):
    n, delta, G = germs
    m = germ_moments(n, delta)
    d = G[:, np.arange(n), np.arange(n)].ravel()
    off = G[:, np.triu_indices(n, 1)[0], np.triu_indices(n, 1)[1]].ravel()
    # Var(G_jj) = 2 delta^2 / (n+1), Var(G_jk) = delta^2 / (n+1); pooled over entries: tight estimates
    assert d.var() == pytest.approx(m["var_diagonal"], rel=0.05)
    assert off.var() == pytest.approx(m["var_off_diagonal"], rel=0.05)
    assert m["var_diagonal"] == pytest.approx(2 * delta**2 / (n + 1))


def test_every_sample_is_symmetric_positive_definite(germs):
    n, delta, G = germs
    assert np.array_equal(G, np.swapaxes(G, 1, 2))
    assert np.linalg.eigvalsh(G).min() > 0.0
    np.linalg.cholesky(G)  # raises if any is not positive-definite


def test_inverse_has_the_finite_inverse_wishart_moments(germs):
    n, delta, G = germs
    m = germ_moments(n, delta)
    Gi = np.linalg.inv(G)
    # E[G^-1] = I / (1 - delta^2): the mean of the diagonal, pooled over the n entries
    diag = Gi[:, np.arange(n), np.arange(n)]
    assert m["inverse_mean"] == pytest.approx(1.0 / (1.0 - delta**2))
    se = diag.mean(axis=1).std() / math.sqrt(N)
    assert abs(diag.mean() - m["inverse_mean"]) < 4.5 * se
    # E ||G^-1||_F^2 finite, and the sample mean of ||G^-1||_F^2 within MC error of its closed form
    f2 = np.einsum("kij,kij->k", Gi, Gi)
    assert math.isfinite(m["inverse_frobenius_mean"])
    assert abs(f2.mean() - m["inverse_frobenius_mean"]) < 4.5 * f2.std() / math.sqrt(N)
    # bounded: by Jensen ||E G^-1||_F^2 <= E||G^-1||_F^2, both of order n near the bound
    assert n / (1 - delta**2) ** 2 <= m["inverse_frobenius_mean"] < 10 * n / (1 - delta**2) ** 3


def test_same_law_as_an_independent_wishart_sampler(germs):
    n, delta, G = germs
    nu, s2 = wishart_parameters(n, delta)
    W = stats.wishart(df=nu, scale=s2 * np.eye(n)).rvs(N, random_state=7)
    # two-sample KS on the smallest eigenvalue and on a diagonal entry
    for a, b in ((np.linalg.eigvalsh(G)[:, 0], np.linalg.eigvalsh(W)[:, 0]), (G[:, 0, 0], W[:, 0, 0])):
        assert stats.ks_2samp(a, b).pvalue > 1e-3


def test_delta_zero_is_the_identity_and_draws_nothing():
    rng = np.random.default_rng(3)
    state = rng.bit_generator.state
    assert np.array_equal(sample_germ(7, 0.0, rng), np.eye(7))
    assert rng.bit_generator.state == state


def test_same_stream_same_germ():
    a = sample_germ(12, 0.3, np.random.default_rng(5))
    b = sample_germ(12, 0.3, np.random.default_rng(5))
    assert np.array_equal(a, b)


@pytest.mark.parametrize("bad", [-0.1, 1.0, math.sqrt(11 / 15), 0.99, float("nan"), True, "0.1", None])
def test_bad_dispersion_is_refused_naming_the_admissible_range(bad):
    with pytest.raises(ValueError, match=r"delta = .* \[0, 0\.856349\)"):
        sample_germ(10, bad, np.random.default_rng(0))


def test_admissible_range_is_soizes_bound():
    for n in (1, 10, 55, 57):
        assert admissible_dispersion(n) == pytest.approx(math.sqrt((n + 1) / (n + 5)))
    assert check_dispersion(0.96, 57, "x") == 0.96
    with pytest.raises(ValueError, match=r"model_uncertainty\['mass'\] = 0\.97 .*n = 57"):
        check_dispersion(0.97, 57, "model_uncertainty['mass']")


def test_semi_definite_matrix_keeps_its_null_space():
    """A stiffness with rigid-body modes: the germ has the size of the elastic part, and the
    random matrix gives the rigid-body modes no stiffness."""
    rng = np.random.default_rng(2)
    V = np.linalg.qr(rng.standard_normal((6, 6)))[0]
    lam = np.array([0.0, 0.0, 1.0, 4.0, 9.0, 16.0])
    A = (V * lam) @ V.T
    L = factor(A)
    assert L.shape == (4, 6)
    np.testing.assert_allclose(L.T @ L, A, atol=1e-12)
    for _ in range(20):
        K = random_matrix(A, 0.5, rng)
        np.testing.assert_allclose(K @ V[:, :2], 0.0, atol=1e-10)
        assert np.linalg.eigvalsh(K)[2:].min() > 0
    with pytest.raises(ValueError, match="not positive semi-definite"):
        factor(-A)


@pytest.mark.parametrize("jitter", [0.0, 1e-15, 1e-13])
def test_rank_of_random_semi_definite_matrices_is_decided_by_the_spectrum_not_by_rounding(jitter):
    """Property: 300 random semi-definite matrices (sizes 5-14, 1-3 zero eigenvalues, the zeros
    computed as they round or pushed to +-jitter times the largest on purpose, as on another
    CPU): the factor always has the rank n - k, reproduces [A] and annihilates its null space.
    (Trying Cholesky first gave rank n on 71 of 300 on an AMD EPYC: the zeros rounded positive.)"""
    rng = np.random.default_rng(22)
    for _ in range(300):
        n = int(rng.integers(5, 15))
        k = int(rng.integers(1, 4))
        lam = np.concatenate([np.zeros(k), 10.0 ** rng.uniform(-3, 3, n - k)])
        lam[k] = 1e3
        lam[:k] = jitter * 1e3 * rng.choice([-1.0, 1.0], size=k)
        V = np.linalg.qr(rng.standard_normal((n, n)))[0]
        A = (V * lam) @ V.T
        A = 0.5 * (A + A.T)
        rank, _, _ = numerical_rank(A)
        L = factor(A)
        assert rank == n - k and L.shape == (n - k, n), (n, k)
        np.testing.assert_allclose(L.T @ L, A, atol=1e-9 * 1e3)
        np.testing.assert_allclose(L @ V[:, :k], 0.0, atol=1e-9 * np.sqrt(1e3))


def test_positive_definite_matrix_keeps_its_cholesky_factor_and_full_rank():
    rng = np.random.default_rng(5)
    B = rng.standard_normal((7, 7))
    A = B @ B.T + 0.1 * np.eye(7)
    L = factor(A)
    assert L.shape == (7, 7) and np.allclose(np.triu(L), L)
    np.testing.assert_allclose(L.T @ L, A, rtol=1e-12, atol=1e-12)


def test_an_eigenvalue_near_the_rank_tolerance_is_refused_not_guessed():
    V = np.linalg.qr(np.random.default_rng(1).standard_normal((5, 5)))[0]
    A = (V * np.array([3e-10, 1.0, 2.0, 3.0, 4.0])) @ V.T  # 7.5e-11 of the largest: rtol 1e-10 +- a decade
    with pytest.raises(ValueError, match=r"rank of stiffness is ambiguous.*rtol = 1e-10"):
        factor(A, "stiffness")
    assert factor(A, "stiffness", rtol=1e-6).shape == (4, 5)  # a tolerance the spectrum clears
    assert factor(A, "stiffness", rtol=1e-13).shape == (5, 5)
