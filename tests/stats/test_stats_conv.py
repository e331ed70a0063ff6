"""conv(N) = sqrt((1/N) sum_n ||Q_n||^2) against a direct computation."""

import math

import numpy as np
import pytest

from uqdrill import stats as S
from stats_models import GRID


def _direct_scalar(x):
    out = []
    for N in range(1, len(x) + 1):
        out.append(math.sqrt(sum(v * v for v in x[:N]) / N))
    return np.array(out)


def _direct_series(Q, t):
    norms = []
    for q in Q:  # trapezoid rule written out
        norms.append(sum((t[j + 1] - t[j]) * (q[j] ** 2 + q[j + 1] ** 2) / 2 for j in range(len(t) - 1)))
    return np.sqrt(np.cumsum(norms) / np.arange(1, len(norms) + 1))


def test_conv_scalar_array_equals_direct_sum():
    x = np.random.default_rng(0).normal(1.0, 2.0, 300)
    c = S.conv(x)
    np.testing.assert_allclose(c["conv"], _direct_scalar(x), rtol=1e-12)
    assert c["n"][0] == 1 and c["n"][-1] == 300
    assert c["plateau"] == pytest.approx(math.sqrt(np.mean(x**2)))


def test_conv_series_array_uses_trapezoid_on_the_grid():
    rng = np.random.default_rng(1)
    t = np.sort(rng.uniform(0, 2, 25))
    Q = rng.normal(size=(40, t.size))
    np.testing.assert_allclose(S.conv(Q, grid=t)["conv"], _direct_series(Q, t), rtol=1e-12)
    with pytest.raises(ValueError, match="grid"):
        S.conv(Q, grid=t[:-1])


def test_conv_on_a_store_scalar_and_series_match_direct(known_store):
    ds = S.open_store(known_store)
    x = S.ok_values(ds, "rop")
    np.testing.assert_allclose(S.conv(ds, "rop")["conv"], _direct_scalar(x), rtol=1e-10)
    Q = np.asarray(ds["curve"].values)[S.ok_mask(ds)]
    t = ds["x"].values
    np.testing.assert_allclose(t, GRID)
    np.testing.assert_allclose(S.conv(ds, "curve")["conv"], _direct_series(Q, t), rtol=1e-10)


def test_conv_plateaus_at_root_mean_square():
    # Q = a, a ~ Gamma(4, 0.5): E[Q^2] = var + mean^2 = 1 + 4 = 5
    x = np.random.default_rng(2).gamma(4.0, 0.5, 200_000)
    c = S.conv(x, n_points=50)
    assert len(c["n"]) <= 50 and c["n"][-1] == x.size
    assert c["plateau"] == pytest.approx(math.sqrt(5.0), rel=0.005)
