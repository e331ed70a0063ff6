"""The window check (uqdrill.stats.windowcheck) on a synthetic simulator with closed forms.

Each trajectory is x(t_i) = mu_p + A exp(-t_i / tau_r) + y_i, y an Ornstein-Uhlenbeck path sampled
exactly (AR(1), phi = exp(-dt / tau_c), stationary sd sigma): tau_int = (1 + phi) / (1 - phi)
samples, the long-run variance of the mean sigma^2 tau_int / n, and the mean of the transient over
any set of samples in closed form (a geometric sum). The transient falls below the noise at
t* = tau_r ln(|A| / sigma). P = 2 points (mu = 10, 12) x K = 8 twins, seeded.
"""

import math

import numpy as np
import pytest
from scipy.signal import lfilter

from uqdrill.stats import windowcheck as W

DT, TAU_C, SIGMA, A, TAU_R, T_RUN = 0.01, 0.05, 1.0, -8.0, 1.0, 60.0
MUS = (10.0, 12.0)
K = 8
PHI = math.exp(-DT / TAU_C)
TAU_INT = (1 + PHI) / (1 - PHI)  # samples
STUDY = (0.5, 2.0)


def paths(seed=3, mus=MUS, k=K):
    n = int(round(T_RUN / DT))
    t = np.arange(n) * DT
    e = np.random.default_rng(seed).normal(0.0, SIGMA * math.sqrt(1 - PHI**2), size=(len(mus), k, n))
    e[..., 0] = np.random.default_rng(seed + 1).normal(0.0, SIGMA, size=(len(mus), k))
    y = lfilter([1.0], [1.0, -PHI], e, axis=-1)
    return t, np.asarray(mus)[:, None, None] + A * np.exp(-t / TAU_R) + y


def transient_mean(t, a, b):
    sel = (t >= a - 1e-9) & (t < b - 1e-9)
    return float(np.mean(A * np.exp(-t[sel] / TAU_R)))


@pytest.fixture(scope="module")
def check():
    t, x = paths()
    q = W.WindowQuantity("x", "mean", ("x",))
    return t, W.analyse({"x": x}, DT, [q], [STUDY], target=0.01, noise="within")


def test_spin_up_where_the_transient_falls_below_the_noise(check):
    t, res = check
    r = res.row("x")
    t_star = TAU_R * math.log(abs(A) / (SIGMA / math.sqrt(K)))  # 3.1 s: MSER of the twin mean
    assert t_star - 2 * TAU_R <= r["spin_up"] <= t_star + 4 * TAU_R
    assert r["mser_settled"] and r["spin_up"] == max(r["spin_up_by_point"])
    # what the cut leaves of the transient is below the trajectory noise of the long mean
    left = transient_mean(t, r["spin_up"], T_RUN)
    assert abs(left) < r["long_rel_se"] * min(MUS)


def test_long_mean_and_its_error_against_the_closed_forms(check):
    t, res = check
    r = res.row("x")
    a = r["long_window"][0]
    n = T_RUN / DT - round(a / DT)
    sd_mean = SIGMA * math.sqrt(TAU_INT / n)
    for mu, m in zip(MUS, r["long_mean_by_point"]):
        exact = mu + transient_mean(t, a, T_RUN)
        assert abs(m - exact) < 3 * sd_mean / math.sqrt(K)
    # the within-trajectory se (tau_int) is the exact sd of the mean within 20 %, and so is the spread
    # of the twins (8 values: +-27 % sd, so 60 %); an se that ignores the autocorrelation is 0.3 of it
    est = r["long_rel_se"] / np.mean(1 / np.asarray(MUS))
    assert est == pytest.approx(sd_mean, rel=0.2)
    assert r["tau_int"] / DT == pytest.approx(TAU_INT, rel=0.2)
    assert sd_mean / math.sqrt(TAU_INT) < 0.35 * est


def test_required_window_against_the_closed_form(check):
    _, res = check
    r = res.row("x")
    z = 1.959963984540054
    se_star = 0.01 * MUS[0] / z  # the point with the smaller mean needs the longer window
    exact = SIGMA**2 * TAU_INT / se_star**2 * DT  # seconds (38 s)
    assert r["required_window"] == pytest.approx(exact, rel=0.25)
    # ignoring the autocorrelation would give exact / TAU_INT (3.8 s): far outside
    assert r["required_window"] > 3 * exact / TAU_INT
    rec = res.recommended
    assert rec["start"] == r["spin_up"] and rec["length"] == r["required_window"]
    # from the spread of 8 twins (the default with 3 or more): the variance of 8 values is uncertain
    # by +-53 %, so within a factor 2 (and not the autocorrelation-blind 3.8 s)
    assert exact / 2 < r["required_window_twins"] < 2 * exact


def test_bias_of_the_study_window_against_the_closed_form(check):
    t, res = check
    r = res.row("x")
    w = r["windows"][0]
    a = r["long_window"][0]
    for mu, rel, se in zip(MUS, w["rel_bias_by_point"], w["rel_se_by_point"]):
        exact = (transient_mean(t, *STUDY) - transient_mean(t, a, T_RUN)) / (mu + transient_mean(t, a, T_RUN))
        assert exact < -0.15  # a large negative bias: a sign error cannot pass the next line
        assert abs(rel - exact) < 3.5 * se
    assert w["fails"] and w["rel_high"] < -w["tolerance"]
    assert res.failures()[0]["quantity"] == "x"


def test_settled_window_passes_and_one_twin_uses_the_trajectory_se():
    t, x = paths(seed=11, mus=(10.0,), k=1)
    q = W.WindowQuantity("x", "mean", ("x",))
    res = W.analyse({"x": x}, DT, [q], [(20.0, 40.0), STUDY])
    late, early = res.row("x")["windows"]
    assert not late["fails"] and late["rel_low"] < 0 < late["rel_high"]
    assert early["fails"] and 0 < late["rel_se"] < 0.01
    exact = (transient_mean(t, *STUDY) - transient_mean(t, res.row("x")["long_window"][0], T_RUN)) / 10.0
    assert abs(early["rel_bias"] - exact) < 4 * early["rel_se"]


def test_twins_that_have_not_separated_are_not_taken_as_independent():
    t, x = paths(seed=7, mus=(10.0,), k=1)
    same = np.repeat(x, 4, axis=1) * (1 + 1e-12 * np.arange(4))[None, :, None]  # 4 copies of one path
    res = W.analyse({"x": same}, DT, [W.WindowQuantity("x", "mean", ("x",))], [STUDY], target=0.01)
    r = res.row("x")
    assert r["twins_separated"] == [False] and r["noise"] == "within"
    # the spread of the copies (~1e-12) would say "no noise"; the within-trajectory estimates stand
    assert r["required_window"] == r["required_window_within"] > 10.0
    w = r["windows"][0]
    assert w["se_from"] == "within" and w["rel_se"] > 1e-3
    _, ok = paths(seed=8, mus=(10.0,), k=4)
    assert W.analyse({"x": ok}, DT, [W.WindowQuantity("x", "mean", ("x",))], [STUDY]).row("x")["twins_separated"] == [True]


def test_ratio_and_cov_quantities():
    t, x = paths(seed=5, mus=(10.0,), k=3)
    quantities = [W.WindowQuantity("r", "ratio", ("num", "x")), W.WindowQuantity("c", "cov", ("x",))]
    res = W.analyse({"x": x, "num": 2.0 * x}, DT, quantities, [STUDY])
    r = res.row("r")
    assert r["long_mean"] == pytest.approx(2.0) and abs(r["windows"][0]["rel_bias"]) < 1e-12
    assert not r["windows"][0]["fails"]
    c = res.row("c")
    assert c["long_mean"] == pytest.approx(SIGMA / 10.0, rel=0.05)


def test_bad_input():
    q = W.WindowQuantity("x", "mean", ("x",))
    with pytest.raises(ValueError, match="not inside the run"):
        W.analyse({"x": np.zeros((1, 1, 100))}, DT, [q], [(0.5, 2.0)])
    with pytest.raises(ValueError, match="kind"):
        W.WindowQuantity("x", "median", ("x",))
