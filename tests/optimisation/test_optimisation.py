"""Robust optimisation over design variables (issue 14): the design dimension of a store with common
random numbers, the estimates against closed forms, the optimum within its interval with a binding
probabilistic constraint, the CRN variance reduction, bad declarations refused before any work."""

from __future__ import annotations

import json

import chaospy
import numpy as np
import pytest
from opt_models import P_MAX, X1_STAR, X2_STAR, Y_STAR, analytic, mean_y, p_z

from uqdrill.stats.optimisation import Problem, design_estimates, design_matrix, optimise
from uqdrill.study import Study, run

OBJECTIVE = {"quantity": "y", "statistic": "mean", "sense": "max"}
CONSTRAINTS = [{"quantity": "z", "statistic": "exceedance", "threshold": 1.0, "upper": P_MAX},
               {"quantity": "w", "statistic": "mean", "upper": 0.9}]


def _study(n_per_point=200, grid=None, seed=3, **kw):
    grid = grid or {"x1": 9, "x2": 5}
    D = int(np.prod(list(grid.values())))
    args = dict(name="opt", model=analytic, random={"a": chaospy.Normal(0, 1)}, qois=["y", "z", "w"],
                design={"x1": (0.0, 1.0), "x2": (0.0, 1.0)}, design_grid=grid, objective=OBJECTIVE,
                constraints=CONSTRAINTS, n_samples=n_per_point * D, seed=seed)
    args.update(kw)
    return Study(**args)


@pytest.fixture(scope="module")
def store(tmp_path_factory):
    path = tmp_path_factory.mktemp("opt") / "opt.zarr"
    ds = run(_study(), store=path, scheduler="synchronous")
    return path, ds


def test_rows_are_sample_major_with_the_same_inputs_and_streams_at_every_design_point(store):
    _, ds = store
    D, n = 45, 200
    assert ds.sizes["realization"] == D * n and (ds.status.values == 1).all()
    a = ds.a.values.reshape(n, D)
    assert (a == a[:, :1]).all() and np.unique(a[:, 0]).size == n  # sample i's input at every point
    np.testing.assert_array_equal(ds.design_point.values, np.tile(np.arange(D), n))
    np.testing.assert_array_equal(ds.design_sample.values, np.repeat(np.arange(n), D))
    x1, x2 = ds.x1.values.reshape(n, D), ds.x2.values.reshape(n, D)
    meta = json.loads(ds.attrs["design"])
    pts = np.asarray(meta["points"])
    np.testing.assert_array_equal(x1, np.broadcast_to(pts[:, 0], (n, D)))
    np.testing.assert_array_equal(x2, np.broadcast_to(pts[:, 1], (n, D)))
    assert meta["variables"] == ["x1", "x2"] and meta["shape"] == [9, 5] and meta["objective"]["quantity"] == "y"
    assert ds.x1.attrs["role"] == "design"
    # the per-realisation stream is the sample's: the rng noise is the same at every design point
    y = ds.y.values.reshape(n, D)
    e = (y - mean_y(x1, x2) - 0.3 * a * (1 + x1)) / 0.05
    np.testing.assert_allclose(e, np.broadcast_to(e[:, :1], (n, D)), atol=1e-9)
    # the random inputs of sample i are realisation i of the same study without design variables
    plain = Study(name="plain", model=lambda v: {"y": v["a"]}, random={"a": chaospy.Normal(0, 1)}, qois=["y"],
                  n_samples=n, seed=3)
    from uqdrill.study.sampling import generate

    np.testing.assert_array_equal(generate(plain, 0, n).values[:, 0], a[:, 0])


def test_estimates_at_the_grid_points_match_the_closed_forms(store):
    _, ds = store
    est = design_estimates(ds, n_bootstrap=300, seed=1)
    assert est.sizes["design"] == 45 and list(est.attrs["variables"]) == ["x1", "x2"]
    x1, x2 = est.x1.values, est.x2.values
    # mean of y: within 4 bootstrap standard errors at every point
    z = np.abs(est.objective.values - mean_y(x1, x2)) / est.objective_se.values
    assert z.max() < 4.0, z.max()
    p = p_z(x1)
    se = np.sqrt(np.maximum(p * (1 - p), 1e-4) / 200)
    assert np.all(np.abs(est.constraint_0.values - p) < 4 * se + 1e-12)
    np.testing.assert_allclose(est.constraint_1.values, x2, atol=4 * 0.1 / np.sqrt(200))
    assert (est.n_ok.values == 200).all() and (est.n_failed.values == 0).all()
    assert (est.objective_half_width.values > 0).all()


def test_the_optimiser_finds_the_known_optimum_within_its_interval_with_a_binding_probabilistic_constraint(store):
    _, ds = store
    r = optimise(ds, n_bootstrap=200, seed=0)
    assert r.feasible and r.names == ["x1", "x2"]
    (lo1, hi1), (lo2, hi2) = r.x_interval
    assert lo1 <= X1_STAR <= hi1, (r.x, r.x_interval)
    assert lo2 <= X2_STAR <= hi2, (r.x, r.x_interval)
    assert hi1 - lo1 < 0.1 and hi2 - lo2 < 0.05  # informative intervals
    assert r.value_interval[0] <= Y_STAR <= r.value_interval[1]
    # the exceedance constraint binds (estimated P = 0.1 at the optimum), the mean constraint does not
    assert r.binding == [True, False] and r.active[0] and not r.active[1]
    assert r.constraints[0] == pytest.approx(P_MAX, abs=1e-4)
    d = r.as_dict()
    assert d["constraints"][0]["label"] == "P(z > 1) <= 0.1" and d["n_samples"] == 200
    assert json.dumps(d)  # JSON-ready
    # the surrogate check: the quadratic mean is reproduced exactly, the probability within its interval
    loo = d["surrogate"]["leave_one_out"]
    assert loo["objective"]["ratio"] < 1e-6 and loo["constraint_0"]["ratio"] < 1.0
    # the grid optimum is the best feasible grid point
    assert r.grid_index >= 0 and p_z(r.grid_x[0]) <= P_MAX + 0.05


def test_crn_variance_of_a_difference_between_nearby_design_points_is_10x_smaller(tmp_path):
    """The estimated difference E[y](x1 = 0.5 + h) - E[y](x1 = 0.5), over 24 independent repetitions: with
    common random numbers (one design store per seed) and with independent samples at the two points."""
    h, n, reps = 0.05, 40, 24
    crn, ind = [], []
    for r in range(reps):
        st = Study(name="crn", model=analytic, random={"a": chaospy.Normal(0, 1)}, qois=["y", "z", "w"],
                   design={"x1": (0.5, 0.5 + h)}, design_grid=2, base={"x2": 0.4}, objective=OBJECTIVE,
                   n_samples=2 * n, seed=100 + r)
        ds = run(st, store=tmp_path / f"crn{r}.zarr", scheduler="synchronous")
        Y = design_matrix(ds, "y")
        crn.append(Y[:, 1].mean() - Y[:, 0].mean())
        means = []
        for k, x1 in enumerate((0.5, 0.5 + h)):  # independent samples: another seed at each point
            s2 = Study(name="ind", model=analytic, random={"a": chaospy.Normal(0, 1)}, qois=["y"],
                       base={"x1": x1, "x2": 0.4}, n_samples=n, seed=1000 + 2 * r + k)
            means.append(float(run(s2, store=tmp_path / f"ind{r}_{k}.zarr", scheduler="synchronous").y.mean()))
        ind.append(means[1] - means[0])
    true = mean_y(0.5 + h, 0.4) - mean_y(0.5, 0.4)
    v_crn, v_ind = np.var(crn, ddof=1), np.var(ind, ddof=1)
    # closed forms: (0.3 h)^2 / n with CRN; (0.09 ((1 + x)^2 + (1 + x + h)^2) + 2 0.05^2) / n without
    assert v_crn == pytest.approx((0.3 * h) ** 2 / n, rel=0.8)
    assert v_ind == pytest.approx((0.09 * (1.5 ** 2 + 1.55 ** 2) + 2 * 0.05 ** 2) / n, rel=0.8)
    assert v_ind >= 10 * v_crn, (v_ind, v_crn)
    assert abs(np.mean(crn) - true) < 4 * np.sqrt(v_crn / reps)


def test_the_hash_of_a_study_without_design_variables_has_no_design_part():
    s = Study(name="plain", model=analytic, random={"a": chaospy.Normal(0, 1)}, qois=["y"], n_samples=4)
    ident = s.identity()
    assert "design" not in ident and "design_grid" not in ident and not s.is_design and s.sample_round == 1
    d = _study(n_per_point=2)
    assert d.identity()["design"] == {"x1": [0.0, 1.0], "x2": [0.0, 1.0]}
    # the objective and constraints are not the store's identity
    other = _study(n_per_point=2, objective={"quantity": "y", "statistic": "quantile", "q": 0.2, "sense": "max"},
                   constraints=[])
    assert other.hash == d.hash
    assert _study(n_per_point=2, grid={"x1": 9, "x2": 4}).hash != d.hash


BAD = {
    "bounds reversed": (dict(design={"x1": (1.0, 0.0), "x2": (0.0, 1.0)}),
                        r"design\['x1'\] = \(1.0, 0.0\): the bounds are reversed or equal; the allowed range is lower < upper"),
    "design variable also random": (dict(design={"a": (0.0, 1.0)}, design_grid=3),
                                    r"design variable 'a' is also in random"),
    "constraint on an unknown quantity": (
        dict(constraints=[{"quantity": "zz", "statistic": "mean", "upper": 1.0}]),
        r"constraints\[0\]: unknown quantity 'zz'; the kept quantities are: y, z, w"),
    "unknown objective statistic": (dict(objective={"quantity": "y", "statistic": "median"}),
                                    r"objective: unknown statistic 'median'; allowed: mean, std, mean_minus_k_std"),
    "probability bound outside [0, 1]": (
        dict(constraints=[{"quantity": "z", "statistic": "exceedance", "threshold": 1.0, "upper": 1.5}]),
        r"constraints\[0\]: upper = 1.5 bounds a probability \(statistic 'exceedance'\): it must be in \[0, 1\]"),
    "objective sense": (dict(objective={"quantity": "y", "sense": "maximise"}),
                        r"objective: sense = 'maximise' must be 'max' or 'min'"),
    "exceedance without threshold": (dict(objective={"quantity": "y", "statistic": "exceedance"}),
                                     r"objective: statistic 'exceedance' needs 'threshold'"),
    "grid of one point": (dict(design_grid={"x1": 1, "x2": 5}), r"design_grid\['x1'\] = 1 must be an integer >= 2"),
    "n_samples not whole samples": (dict(n_samples=46), r"n_samples = 46 must be a multiple of 45 for a design study"),
    "no objective": (dict(objective=None), r"objective: a design study needs an objective"),
    "objective without design": (dict(design=None, design_grid=None, constraints=()),
                                 r"objective is given but no design variables"),
}


@pytest.mark.parametrize("case", list(BAD))
def test_bad_declarations_fail_with_a_clear_message_before_any_work(case, tmp_path):
    kw, pattern = BAD[case]
    with pytest.raises(ValueError, match=pattern):
        _study(n_per_point=2, **kw)
    assert not list(tmp_path.iterdir())


def test_bad_drillstring_design_variables_are_refused():
    with pytest.raises(ValueError, match=r"design variable 'omegaa' is not a drillstring parameter \(did you mean 'omega'"):
        Study(name="d", design={"omegaa": (4.7, 6.3)}, objective={"quantity": "rop"}, n_samples=5)
    with pytest.raises(ValueError, match=r"design\['v0'\] = \(-0\.001, 0\.008\) leaves the allowed range of 'v0'"):
        Study(name="d", design={"v0": (-1e-3, 8e-3)}, objective={"quantity": "rop"}, n_samples=5)
    s = Study(name="d", design={"omega": (4.7, 6.3)}, objective={"quantity": "ropp"}, n_samples=5)
    with pytest.raises(ValueError, match=r"objective: unknown quantity 'ropp'"):
        s.validate()


def test_a_failed_row_is_missing_at_its_design_point_only(tmp_path):
    def sometimes(v, rng):
        if v["x1"] > 0.9 and v["a"] > 1.0:
            raise RuntimeError("fails here")
        return analytic(v, rng)

    st = _study(n_per_point=30, grid={"x1": 3, "x2": 2}, model=sometimes)
    ds = run(st, store=tmp_path / "f.zarr", scheduler="synchronous")
    est = design_estimates(ds, n_bootstrap=20)
    failed = est.n_failed.values
    assert failed.sum() == (ds.status.values == 2).sum() > 0
    assert (failed[est.x1.values < 0.9] == 0).all() and (est.n_ok.values + failed == 30).all()
    assert np.isfinite(est.objective.values).all()
    r = optimise(ds, n_bootstrap=10)
    assert r.feasible


def test_problem_round_trips_and_labels():
    p = Problem.from_spec({"quantity": "rop", "statistic": "mean_minus_k_std", "k": 2, "sense": "max"},
                          [{"quantity": "stick_slip_severity", "statistic": "exceedance", "threshold": 2,
                            "upper": 0.1}, {"quantity": "max_impact_speed", "statistic": "quantile", "q": 0.9,
                                            "upper": 1.5}])
    assert Problem.from_dict(p.to_dict()) == p
    assert p.objective.label() == "E[rop] - 2 std"
    assert [c.label() for c in p.constraints] == ["P(stick_slip_severity > 2) <= 0.1", "q0.9[max_impact_speed] <= 1.5"]


def test_the_stopping_rule_is_refused_for_a_design_study_and_replace_keeps_the_design(tmp_path):
    s = _study(n_per_point=2)
    with pytest.raises(ValueError, match="not available for a design study"):
        run(s, store=tmp_path / "s.zarr", scheduler="synchronous", target_rel_error=0.1, qoi="y")
    assert not (tmp_path / "s.zarr").exists()
    t = s.replace(n_samples=45 * 3)
    assert t.hash == s.hash and t.design == s.design and t.n_design == 45 and t.problem == s.problem
    assert "9 x 5 grid = 45 points, 3 samples each" in t.summary()


def test_a_quantile_objective_over_one_design_variable_finds_the_closed_form_optimum(tmp_path):
    """max q_0.2[y](x1) at x2 = 0.4: y is normal with mean -(x1 - 0.8)^2 and variance 0.09 (1 + x1)^2 + 0.05^2, so
    q_0.2 = mean + z_0.2 sd; the optimum is interior (x1* ~ 0.675) and the exceedance constraint is slack there."""
    from scipy.optimize import minimize_scalar
    from scipy.stats import norm

    def q(x):
        return mean_y(x, 0.4) + norm.ppf(0.2) * np.sqrt(0.09 * (1 + x) ** 2 + 0.05 ** 2)

    x_star = minimize_scalar(lambda x: -q(x), bounds=(0, 1), method="bounded", options={"xatol": 1e-10}).x
    assert p_z(x_star) < P_MAX
    st = Study(name="oned", model=analytic, random={"a": chaospy.Normal(0, 1)}, qois=["y", "z", "w"],
               design={"x1": (0.0, 1.0)}, design_grid=7, base={"x2": 0.4},
               objective={"quantity": "y", "statistic": "quantile", "q": 0.2, "sense": "max"},
               constraints=[CONSTRAINTS[0]], n_samples=7 * 60, seed=1)
    ds = run(st, store=tmp_path / "oned.zarr", scheduler="synchronous")
    r = optimise(ds, n_bootstrap=100)
    assert r.feasible and r.x_interval[0, 0] <= x_star <= r.x_interval[0, 1], (x_star, r.x, r.x_interval)
    assert r.value_interval[0] <= q(x_star) <= r.value_interval[1]
