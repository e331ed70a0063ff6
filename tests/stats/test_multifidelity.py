"""Multifidelity estimators (uqdrill.stats.multifidelity) against the closed forms of the papers and a
synthetic hierarchy with a known covariance.

Models: the M outputs at an input are the components of a Gaussian vector Y ~ N(mu, C) with a chosen C
(Y_k = a_k X + noise_k: correlations rho_0k known exactly). The true mean of the high-fidelity model is
mu_0 and the exact variance of any estimator is its formula with the true C. Closed forms:
Peherstorfer, Willcox, Gunzburger, SIAM J. Sci. Comput. 38(5) A3163 (2016), Thm 3.4 and Cor 3.5 (MFMC);
Gorodetsky, Geraci, Eldred, Jakeman, J. Comput. Phys. 408 (2020), Thm 3 / Prop 1-2 (ACV-IS, ACV-MF).
"""

import math

import numpy as np
import pytest

from uqdrill.stats import multifidelity as mf


def cov_from(rho, sigma, rho_lf=None):
    """Covariance of models with correlations rho_0k to model 0 and (default) the correlations of a
    one-factor model between the low-fidelity ones (rho_jk = rho_0j rho_0k)."""
    rho = np.asarray(rho, dtype=float)
    r = np.outer(rho, rho) if rho_lf is None else np.asarray(rho_lf, dtype=float)
    r[0, :], r[:, 0] = rho, rho
    np.fill_diagonal(r, 1.0)
    s = np.asarray(sigma, dtype=float)
    return r * np.outer(s, s)


RHO4 = [1.0, 0.98, 0.9, 0.7]
SIG4 = [2.0, 1.5, 3.0, 0.5]
W4 = [1.0, 0.1, 0.01, 0.0005]
C4 = cov_from(RHO4, SIG4)
MU4 = np.array([2.0, 1.0, -1.0, 0.5])
WB = [1.0, 0.1, 0.02, 0.005]  # costs of the repeated-estimate tests: a few thousand inputs per estimate


def draw(cov, mu, n, rng):
    return rng.standard_normal((n, len(mu))) @ np.linalg.cholesky(cov).T + mu


# ----------------------------------------------------------------- (a) MFMC closed forms
def test_mfmc_ratios_weights_variance_equal_peherstorfer_closed_forms():
    cf = mf.mfmc_closed_form(C4, W4)
    assert cf["order"] == [0, 1, 2, 3] and cf["admissible"]
    rho2 = np.array(RHO4 + [0.0]) ** 2
    for i in range(1, 4):
        r_i = math.sqrt(W4[0] * (rho2[i] - rho2[i + 1]) / (W4[i] * (1 - rho2[1])))
        assert cf["ratios"][i] == pytest.approx(r_i, rel=1e-12)
        assert cf["weights"][i - 1] == pytest.approx(RHO4[i] * SIG4[0] / SIG4[i], rel=1e-12)
    factor = SIG4[0] ** 2 * sum(math.sqrt(W4[i] * (rho2[i] - rho2[i + 1])) for i in range(4)) ** 2
    assert cf["variance_factor"] == pytest.approx(factor, rel=1e-12)
    # Peherstorfer's variance sigma_0^2/m_0 + sum (1/m_{i-1} - 1/m_i)(alpha^2 sigma_i^2 - 2 alpha rho sigma_0 sigma_i)
    budget = 1000.0
    m0 = budget / float(np.dot(W4, cf["ratios"]))
    m = m0 * cf["ratios"]
    v = SIG4[0] ** 2 / m[0] + sum((1 / m[i - 1] - 1 / m[i]) * (cf["weights"][i - 1] ** 2 * SIG4[i] ** 2
                                  - 2 * cf["weights"][i - 1] * RHO4[i] * SIG4[0] * SIG4[i]) for i in range(1, 4))
    assert v == pytest.approx(factor / budget, rel=1e-12)
    # the general set-overlap covariance with MFMC's sets gives the same variance and weights
    v_gen, a_gen = mf.acv_variance("mfmc", C4, cf["ratios"][1:], n_hf=m0)
    assert v_gen == pytest.approx(v, rel=1e-10)
    np.testing.assert_allclose(a_gen, cf["weights"], rtol=1e-10)


def test_mfmc_allocation_is_the_floor_of_the_closed_form_and_within_budget():
    a = mf.allocate(cov=C4, costs=W4, budget=2000.0, method="mfmc", select_models=False)
    cf = mf.mfmc_closed_form(C4, W4)
    m0 = 2000.0 / float(np.dot(W4, cf["ratios"]))
    assert a.method == "mfmc" and not a.fell_back and a.models == (0, 1, 2, 3)
    assert a.samples[0] == math.floor(m0)
    assert list(a.samples[1:]) == [math.floor(r * m0) for r in cf["ratios"][1:]]
    assert a.cost == pytest.approx(float(np.dot(W4, a.samples))) and a.cost <= 2000.0
    np.testing.assert_allclose(a.weights, cf["weights"], rtol=1e-12)
    assert a.variance_continuous == pytest.approx(cf["variance_factor"] / 2000.0, rel=1e-12)
    assert a.variance == pytest.approx(a.variance_continuous, rel=0.01)  # rounding only


def test_mfmc_orders_by_correlation_and_rejects_inadmissible_costs():
    perm = [0, 3, 1, 2]
    cf = mf.mfmc_closed_form(C4[np.ix_(perm, perm)], np.array(W4)[perm])
    assert cf["order"] == [0, 2, 3, 1] and cf["admissible"]
    # a low-fidelity model almost as expensive as the high-fidelity one: the cost condition fails
    ok, why = mf.mfmc_admissible([1.0, 0.9, 0.8], [1.0, 0.9, 0.85])
    assert not ok and "cost ratio" in why
    assert not mf.mfmc_admissible([1.0, 0.8, 0.9], [1.0, 0.1, 0.01])[0]
    # subset selection drops the model that breaks the condition and keeps an admissible subset
    c = cov_from([1.0, 0.99, 0.3], [1, 1, 1])
    w = [1.0, 0.01, 0.005]  # w_1 / w_2 = 2 < (0.99^2 - 0.3^2) / 0.3^2 = 9.9: (0, 1, 2) inadmissible
    assert not mf.mfmc_closed_form(c, w)["admissible"]
    a = mf.allocate(cov=c, costs=w, budget=500.0, method="mfmc")
    assert a.method == "mfmc" and a.models in [(0, 1), (0, 2)]
    tried = {tuple(cd["models"]): cd["admissible"] for cd in a.candidates if cd["method"] == "mfmc"}
    assert tried[(0, 1, 2)] is False and tried[(0, 1)] is True


def test_acv_is_and_mf_variances_equal_the_gorodetsky_closed_forms():
    rng = np.random.default_rng(3)
    r = np.array([3.0, 17.5, 8.25])
    cl, c0 = C4[1:, 1:], C4[1:, 0]
    for kind in ("acvis", "acvmf"):
        if kind == "acvis":
            f = np.outer((r - 1) / r, (r - 1) / r)
            np.fill_diagonal(f, (r - 1) / r)
        else:
            rmin = np.minimum.outer(r, r)
            f = (rmin - 1) / rmin
            np.fill_diagonal(f, (r - 1) / r)
        a = np.diag(f) * c0
        n = 40.0
        v_closed = C4[0, 0] / n * (1 - a @ np.linalg.solve(cl * f, a) / C4[0, 0])
        v, _ = mf.acv_variance(kind, C4, r, n_hf=n)
        assert v == pytest.approx(v_closed, rel=1e-10)
    # integer sample sets: the overlaps of the explicit index sets are the ones of the formulas
    for kind in ("acvis", "acvmf", "mfmc"):
        n, nl = 8, [24, 140, 200]
        st = mf.structure(kind, (0, 1, 2, 3), n, nl)
        b = st.membership().astype(int)
        np.testing.assert_array_equal(b @ b.T, st.overlaps())
        np.testing.assert_array_equal(b.sum(axis=1), st.sizes())
        _, v_int = mf.optimal_weights(st, C4)
        v_cont, _ = mf.acv_variance(kind, C4, np.array(nl) / n, n_hf=n)
        assert v_int == pytest.approx(v_cont, rel=1e-10)
    del rng


def test_two_model_acv_optimum_equals_the_mfmc_closed_form():
    """With one low-fidelity model ACV-MF and MFMC are the same estimator: the numerical optimum must
    reproduce the closed form (ratio and variance)."""
    for rho, w1 in [(0.9, 0.05), (0.99, 0.001), (0.8, 0.02)]:
        c = cov_from([1.0, rho], [1.3, 0.4])
        cf = mf.mfmc_closed_form(c, [1.0, w1])
        a = mf.allocate(cov=c, costs=[1.0, w1], target_variance=1e-4, method="acvmf", select_models=False)
        assert a.ratios[0] == pytest.approx(cf["ratios"][1], rel=1e-4)
        v, _ = mf.acv_variance("acvmf", c, [a.ratios[0]])
        assert v * (1 + w1 * a.ratios[0]) == pytest.approx(cf["variance_factor"], rel=1e-6)


# ----------------------------------------------------------------- (b) unbiased, variance as predicted
@pytest.mark.parametrize("method", ["mfmc", "acvmf", "acvis"])
def test_estimators_are_unbiased_and_their_variance_is_the_predicted_one(method):
    rng = np.random.default_rng({"mfmc": 11, "acvmf": 12, "acvis": 13}[method])
    a = mf.allocate(cov=C4, costs=WB, budget=40.0, method=method, select_models=False)
    assert a.method == method and not a.fell_back
    st = a.structure
    reps = 1000
    est, real = np.empty(reps), np.empty(reps)
    for i in range(reps):
        y = draw(C4, MU4, st.n_inputs, rng)
        e = mf.evaluate(a, y, n_resamples=0)
        est[i], real[i] = e.estimate, e.realised_variance
    se = est.std(ddof=1) / math.sqrt(reps)
    assert abs(est.mean() - MU4[0]) < 3 * se
    # sd of a sample variance over 1000 repetitions: sqrt(2/999) = 4.5 %; a wrong formula is off by more
    assert est.var(ddof=1) == pytest.approx(a.variance, rel=0.15)
    assert real.mean() == pytest.approx(a.variance, rel=0.05)  # the realised variance estimate is unbiased
    assert a.variance < C4[0, 0] * WB[0] / a.cost  # and below plain MC at the same cost


def test_pilot_based_allocation_is_unbiased_and_counts_the_pilot():
    rng = np.random.default_rng(21)
    pilot = draw(C4, MU4, 50, rng)
    a = mf.allocate(pilot, W4, budget=400.0, method="acvmf")
    assert a.pilot_cost == pytest.approx(50 * sum(W4))
    assert a.cost <= 400.0 - a.pilot_cost + 1e-9 and a.total_cost <= 400.0 + 1e-9
    assert a.variance_mc == pytest.approx(a.cov[0, 0] * W4[0] / a.total_cost)
    reps = 600
    est = np.array([mf.evaluate(a, draw(C4, MU4, a.structure.n_inputs, rng), n_resamples=0).estimate
                    for _ in range(reps)])
    assert abs(est.mean() - MU4[0]) < 3 * est.std(ddof=1) / math.sqrt(reps)
    # the true variance of the realised estimator (pilot weights, true covariance) is what is observed
    true_var = mf.structure_variance(a.structure, C4, a.weights)
    assert est.var(ddof=1) == pytest.approx(true_var, rel=0.2)


# ----------------------------------------------------------------- (c) the control-variate ceiling
@pytest.mark.parametrize("rho", [0.9, 0.99])
def test_variance_reduction_is_bounded_by_one_over_one_minus_rho2_and_reaches_it(rho):
    c = cov_from([1.0, rho], [1.0, 2.0])
    bound = 1.0 / (1.0 - rho**2)
    gains = []
    for w1 in [0.3, 0.1, 1e-2, 1e-3, 1e-5, 1e-8]:
        for method in ("mfmc", "acvmf", "acvis"):
            a = mf.allocate(cov=c, costs=[1.0, w1], budget=1e4, method=method, select_models=False)
            assert a.variance_reduction <= bound * (1 + 1e-9)
            assert c[0, 0] / 1e4 / a.variance_continuous <= bound * (1 + 1e-9)
            cf = mf.mfmc_closed_form(c, [1.0, w1])
            assert 1.0 / cf["reduction"] == pytest.approx((math.sqrt(1 - rho**2) + math.sqrt(w1 * rho**2)) ** -2)
        gains.append(c[0, 0] / 1e4 / a.variance_continuous)
    assert all(g2 >= g1 * (1 - 1e-6) for g1, g2 in zip(gains, gains[1:]))  # grows as the model gets cheaper
    assert gains[-1] == pytest.approx(bound, rel=0.01)
    assert a.samples[1] == 10**7  # clipped at max_samples; the realised gain is then a little lower
    assert bound / 2 < a.variance_reduction <= bound


# ----------------------------------------------------------------- (d) bootstrap coverage
@pytest.mark.parametrize("method", ["mfmc", "acvis"])
def test_bootstrap_interval_of_the_realised_estimator_covers_near_nominal(method):
    rng = np.random.default_rng({"mfmc": 31, "acvis": 32}[method])
    c = C4[:3, :3]
    a = mf.allocate(cov=c, costs=W4[:3], budget=60.0, method=method, select_models=False)
    assert a.samples[0] >= 20
    hits, ratio = 0, []
    reps = 200
    for i in range(reps):
        e = mf.evaluate(a, draw(c, MU4[:3], a.structure.n_inputs, rng), level=0.9, n_resamples=499,
                        method="percentile", seed=i)
        hits += bool(e.interval.covers(MU4[0]))
        ratio.append(e.bootstrap_variance / e.predicted_variance)
    assert 0.80 <= hits / reps <= 0.97
    assert 0.8 < np.mean(ratio) < 1.1  # the bootstrap variance of the realised estimator ~ the predicted one


def test_bootstrap_resamples_inputs_consistently_across_models():
    """A low-fidelity model equal to the high-fidelity one on every input: the estimator is then the mean
    of model 0 over z_0 plus alpha (mean over z_1 - mean over z_0) of the same values; resampling an input
    for one model but not the other would give a wider interval than resampling it for both."""
    rng = np.random.default_rng(5)
    c = cov_from([1.0, 0.9], [1.0, 1.0])
    a = mf.allocate(cov=c, costs=[1.0, 0.01], budget=100.0, method="acvmf", select_models=False)
    x = rng.normal(size=a.structure.n_inputs)
    e = mf.evaluate(a, np.column_stack([x, x]), n_resamples=999, method="percentile")
    # with y_1 = y_0 the estimate is (1 - alpha) mean(z_0) + alpha mean(z_1); its variance is known
    n, n1, al = a.samples[0], a.samples[1], a.weights[0]
    v = (1 - al) ** 2 / n + al**2 / n1 + 2 * al * (1 - al) / n1
    assert e.bootstrap_variance == pytest.approx(v, rel=0.15)
    assert e.realised_variance == pytest.approx(v * np.var(x, ddof=1), rel=0.35)


# ----------------------------------------------------------------- (e) fall-back to plain Monte Carlo
def test_uncorrelated_low_fidelity_model_falls_back_to_plain_mc():
    c = np.diag([1.0, 4.0])
    for method in ("mfmc", "acvmf", "acvis", "best"):
        a = mf.allocate(cov=c, costs=[1.0, 0.01], budget=100.0, method=method)
        assert a.fell_back and a.method == "mc" and a.models == (0,) and a.samples == (100,)
        assert "correlated" in a.reason or "plain Monte Carlo" in a.reason
    rng = np.random.default_rng(41)
    pilot = np.column_stack([rng.normal(size=30), rng.normal(size=30)])  # independent columns
    a = mf.allocate(pilot, [1.0, 0.1], budget=200.0, method="best")
    assert a.fell_back and a.method == "mc" and "no model subset" in a.reason
    assert a.samples == (math.floor(200.0 - 30 * 1.1),)
    e = mf.evaluate(a, [rng.normal(size=a.samples[0])], n_resamples=0)
    assert e.method == "mc" and np.isfinite(e.estimate)


def test_expensive_correlated_model_falls_back_too():
    c = cov_from([1.0, 0.5], [1.0, 1.0])
    a = mf.allocate(cov=c, costs=[1.0, 0.9], budget=100.0, method="acvis")
    assert a.fell_back and a.method == "mc"


# ----------------------------------------------------------------- (f) ACV against MFMC
def test_acv_beats_mfmc_when_the_low_fidelity_models_carry_different_information():
    """Y_0 = X_1 + 0.8 X_2, Y_1 = X_1 + small noise, Y_2 = X_2 + small noise, both cheap: MFMC is capped
    at the single-model control variate (1 - rho_01^2), ACV-MF/IS approach the two-model one (~ 0)."""
    s = 0.05
    b = np.array([[1.0, 0.8, 0, 0], [1.0, 0, s, 0], [0, 1.0, 0, s]])  # Y = B [X1, X2, e1, e2]
    c = b @ b.T
    w = [1.0, 1e-3, 1e-3]
    res = {m: mf.allocate(cov=c, costs=w, budget=1e4, method=m, select_models=False) for m in mf.METHODS}
    rho = c[0, 1] / math.sqrt(c[0, 0] * c[1, 1])
    mc = c[0, 0] * w[0] / 1e4
    assert res["mfmc"].variance > mc * (1 - rho**2) * 0.99  # the CV-1 ceiling
    for m in ("acvmf", "acvis"):
        assert res[m].variance < 0.5 * res["mfmc"].variance
    best = mf.allocate(cov=c, costs=w, budget=1e4, method="best")
    assert best.method in ("acvmf", "acvis") and best.variance == min(r.variance for r in res.values())


def test_acv_is_never_worse_than_plain_mc_on_random_hierarchies():
    rng = np.random.default_rng(51)
    for _ in range(8):
        m = int(rng.integers(2, 5))
        b = rng.normal(size=(m, m + 2))
        c = b @ b.T
        w = np.concatenate([[1.0], 10 ** rng.uniform(-4, 0, size=m - 1)])
        for method in ("acvmf", "acvis", "mfmc"):
            a = mf.allocate(cov=c, costs=w, budget=500.0, method=method)
            assert a.variance <= c[0, 0] * w[0] / 500.0 * (1 + 1e-9)
            assert a.cost <= 500.0 + 1e-9


# ----------------------------------------------------------------- target variance / interval
def test_target_half_width_is_met_at_lower_cost_than_plain_mc():
    a = mf.allocate(cov=C4, costs=W4, half_width=0.02, level=0.95, method="best")
    z = 1.959963984540054
    assert a.target_variance == pytest.approx((0.02 / z) ** 2)
    assert a.variance <= a.target_variance * (1 + 1e-12)
    assert a.variance > 0.95 * a.target_variance  # not grossly over-sampled
    assert a.mc_cost == pytest.approx(C4[0, 0] * W4[0] / a.variance)
    assert a.cost_ratio < 0.5
    mc = mf.allocate(cov=np.diag([C4[0, 0], 1.0]), costs=[1.0, 0.1], half_width=0.02)
    assert mc.fell_back and mc.samples == (math.ceil(C4[0, 0] / a.target_variance),)


def test_exceedance_probability_through_indicators():
    rng = np.random.default_rng(61)
    t = np.array([3.0, 1.8, -0.5, 0.6])
    pilot = mf.indicators(draw(C4, MU4, 200, rng), t)
    a = mf.allocate(pilot, W4, budget=2000.0, method="acvmf", pilot_cost=0.0)
    from scipy.stats import norm
    p_true = norm.sf((t[0] - MU4[0]) / SIG4[0])
    est = [mf.evaluate(a, mf.indicators(draw(C4, MU4, a.structure.n_inputs, rng), t), n_resamples=0).estimate
           for _ in range(200)]
    assert abs(np.mean(est) - p_true) < 3 * np.std(est, ddof=1) / math.sqrt(200)


# ----------------------------------------------------------------- structures and input checks
def test_sample_structures_are_explicit_index_sets():
    st = mf.structure("acvis", (0, 2, 3), 5, [12, 9])
    assert st.n_inputs == 5 + 7 + 4 and st.samples == (5, 12, 9)
    extra1, extra2 = np.setdiff1d(st.runs[1], st.hf), np.setdiff1d(st.runs[2], st.hf)
    assert extra1.size == 7 and extra2.size == 4 and np.intersect1d(extra1, extra2).size == 0
    st = mf.structure("mfmc", (0, 1, 2), 5, [12, 30])
    np.testing.assert_array_equal(st.star[2], np.arange(12))
    np.testing.assert_array_equal(st.plain[2], np.arange(30))
    d = st.to_dict()
    assert d["runs"][0] == [0, 1, 2, 3, 4] and len(d["runs"][2]) == 30
    with pytest.raises(ValueError, match="non-decreasing"):
        mf.structure("mfmc", (0, 1, 2), 5, [12, 8])
    with pytest.raises(ValueError, match="at least n_hf"):
        mf.structure("acvmf", (0, 1), 5, [3])


@pytest.mark.parametrize("kwargs, match", [
    ({"pilot": np.ones((3, 4)), "costs": [1, 1, 1, 1], "budget": 10}, r"n_pilot >= M \+ 1 = 5"),
    ({"pilot": np.ones((10, 2, 2)), "costs": [1, 1], "budget": 10}, r"pilot: need a 2-d array"),
    ({"pilot": [[np.nan, 1], [1, 2], [2, 3]], "costs": [1, 1], "budget": 10}, r"rows \[0\]"),
    ({"pilot": np.column_stack([np.ones(5), np.arange(5.0)]), "costs": [1, 1], "budget": 100},
     "column 0"),
    ({"cov": C4, "costs": [1, 0.1, 0], "budget": 10}, r"costs: need one cost per model, 4 values"),
    ({"cov": C4, "costs": [1, 0.1, 0, 0.1], "budget": 10}, r"costs\[2\] = 0.0: every cost must be finite and > 0"),
    ({"cov": C4, "costs": W4, "budget": 0.5}, r"budget = 0.5: must be >= pilot cost \+ one high-fidelity"),
    ({"pilot": np.random.default_rng(0).normal(size=(10, 2)), "costs": [1, 0.1], "budget": 11.5},
     r"= 11 \+ 1 = 12"),
    ({"cov": C4, "costs": W4}, "exactly one of budget, target_variance, half_width"),
    ({"cov": C4, "costs": W4, "budget": 10, "half_width": 0.1}, "exactly one of"),
    ({"cov": C4, "costs": W4, "half_width": -1}, r"half_width = -1: must be finite and > 0"),
    ({"cov": C4, "costs": W4, "target_variance": 0}, r"target_variance = 0"),
    ({"cov": C4, "costs": W4, "budget": 10, "method": "mlmc"}, r"method = 'mlmc': one of"),
    ({"cov": C4, "costs": W4, "budget": 10, "level": 1.5}, r"level = 1.5: must be in \(0, 1\)"),
    ({"cov": C4[:3], "costs": W4, "budget": 10}, r"cov: need a square"),
    ({"cov": -C4, "costs": W4, "budget": 10}, r"cov\[0, 0\]"),
    ({"cov": C4, "costs": W4, "budget": 10, "pilot_cost": -1}, r"pilot_cost = -1"),
    ({"costs": W4, "budget": 10}, "either pilot= "),
])
def test_bad_input_is_refused_before_any_work(kwargs, match):
    with pytest.raises(ValueError, match=match):
        mf.allocate(**kwargs)


def test_bad_outputs_are_refused():
    a = mf.allocate(cov=C4, costs=W4, budget=50.0, method="acvmf", select_models=False)
    y = draw(C4, MU4, a.structure.n_inputs, np.random.default_rng(0))
    good = [y[r, m] for r, m in zip(a.structure.runs, a.models)]
    assert mf.evaluate(a, good, n_resamples=0).estimate == pytest.approx(mf.evaluate(a, y, n_resamples=0).estimate)
    d = dict(zip(a.models, good))
    assert mf.evaluate(a, d, n_resamples=0).estimate == pytest.approx(mf.evaluate(a, y, n_resamples=0).estimate)
    with pytest.raises(ValueError, match=r"outputs for model 1: \d+ values, the structure runs it at"):
        mf.evaluate(a, [good[0], good[1][:-1]] + good[2:])
    bad = [g.copy() for g in good]
    bad[2][3] = np.nan
    with pytest.raises(ValueError, match="outputs for model 2: non-finite values at positions"):
        mf.evaluate(a, bad)
    with pytest.raises(ValueError, match=r"one array per model of the allocation \(4\)"):
        mf.evaluate(a, good[:2])
    with pytest.raises(ValueError, match="no values for models"):
        mf.evaluate(a, {0: good[0]})
    with pytest.raises(ValueError, match="n_resamples"):
        mf.evaluate(a, good, n_resamples=-1)


# ----------------------------------------------------------------- a nonlinear hierarchy: Ishigami
def ishigami_models(x):
    """Ishigami (a = 7, b = 0.1; E[f_0] = a / 2) and two cheaper, biased perturbations of it."""
    s1, s2, x3 = np.sin(x[:, 0]), np.sin(x[:, 1]), x[:, 2]
    f0 = s1 + 7.0 * s2**2 + 0.1 * x3**4 * s1
    f1 = s1 + 6.3 * s2**2 + 0.08 * x3**4 * s1 + 0.2
    f2 = 1.2 * s1 + 5.0 * s2**2 + 0.3 * x3**2 * s1
    return np.column_stack([f0, f1, f2])


@pytest.mark.parametrize("method", ["mfmc", "acvmf", "acvis"])
def test_ishigami_hierarchy_over_200_estimates(method):
    """Unbiased within 2 standard errors over 200 estimates and the realised variance within 20 % of the
    predicted one (covariance from a large pilot, pilot cost not counted)."""
    rng = np.random.default_rng({"mfmc": 71, "acvmf": 72, "acvis": 73}[method])
    pilot = ishigami_models(rng.uniform(-np.pi, np.pi, size=(4000, 3)))
    a = mf.allocate(pilot, [1.0, 0.05, 0.002], budget=100.0, method=method, select_models=False, pilot_cost=0.0)
    assert a.method == method and a.variance_reduction > 2
    est = np.array([mf.evaluate(a, ishigami_models(rng.uniform(-np.pi, np.pi, size=(a.structure.n_inputs, 3))),
                                n_resamples=0).estimate for _ in range(200)])
    assert abs(est.mean() - 3.5) < 2 * est.std(ddof=1) / math.sqrt(200)
    assert est.var(ddof=1) == pytest.approx(a.variance, rel=0.2)


# ----------------------------------------------------------------- an independent implementation
@pytest.mark.parametrize("costs, budget", [(WB, 40.0), (W4, 2000.0)])
def test_against_mxmcpy_when_installed(costs, budget, monkeypatch):
    """MXMCPy (nasa/MXMCPy, optional): the same covariance and costs give the same MFMC allocation, and
    for every estimator our variance at MXMCPy's integer allocation equals its variance; our ACV optimum
    is never worse than its optimiser's."""
    torch = pytest.importorskip("torch")
    # MXMCPy 1.0 calls torch.solve(B, A), removed from recent torch: the same solve, for this test only
    monkeypatch.setattr(torch, "solve", lambda b, a: (torch.linalg.solve(a, b), None), raising=False)
    mxmc = pytest.importorskip("mxmc")
    w = np.asarray(costs, dtype=float)
    for alg in mf.METHODS:
        res = mxmc.Optimizer(w, C4).optimize(alg, budget)
        ns = [int(v) for v in res.allocation.get_number_of_samples_per_model()]
        _, v_at_theirs = mf.optimal_weights(mf.structure(alg, (0, 1, 2, 3), ns[0], ns[1:]), C4)
        assert v_at_theirs == pytest.approx(res.variance, rel=1e-10)
        a = mf.allocate(cov=C4, costs=w, budget=budget, method=alg, select_models=False)
        if alg == "mfmc":
            assert list(a.samples) == ns
        assert a.variance <= res.variance * (1 + 1e-6)
