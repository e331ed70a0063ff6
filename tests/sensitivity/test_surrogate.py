"""Polynomial chaos surrogates: Ishigami accuracy and indices, validation, save/load, the CLI."""

from __future__ import annotations

import json
import math

import chaospy
import numpy as np
import pytest
from sens_helpers import design_dataset, ishigami, ishigami_indices

from uqdrill import surrogate
from uqdrill.cli import main
from uqdrill.study import Study, run

PI = np.pi


def _ishigami_study(n, rule="saltelli", **kw):
    return Study(name="ishigami", model=lambda v: {"y": 0.0},
                 random={f"x{i}": chaospy.Uniform(-PI, PI) for i in (1, 2, 3)}, qois=["y"], rule=rule,
                 n_samples=n, seed=12, **kw)


@pytest.fixture(scope="module")
def ishigami_design():
    return design_dataset(_ishigami_study(2**12 * 5), ishigami)


@pytest.fixture(scope="module")
def small_design():
    return design_dataset(_ishigami_study(2**9 * 5), ishigami)


def test_ishigami_pce_of_degree_10_has_q2_above_0_99_and_indices_within_0_01(ishigami_design):
    study = _ishigami_study(5)
    pce = surrogate.fit(ishigami_design, "y", degree=10, study=study)
    first, total, _ = ishigami_indices()
    assert pce.degree == 10 and pce.n_terms == math.comb(13, 3) and pce.n_train == 20480
    assert pce.q2 > 0.99
    ind = pce.indices()
    for i, k in enumerate(("x1", "x2", "x3")):
        assert abs(ind["first"][k] - first[i]) < 0.01, (k, ind["first"][k], first[i])
        assert abs(ind["total"][k] - total[i]) < 0.01, (k, ind["total"][k], total[i])
    # mean and variance from the coefficients against the analytic ones (a/2 = 3.5; V = 13.8446)
    assert pce.mean == pytest.approx(3.5, abs=0.01)
    assert pce.variance == pytest.approx(0.5 * (1 + 0.1 * PI**4 / 5) ** 2 + 49 / 8 + 0.01 * PI**8 * 8 / 225, rel=0.01)
    # an independent check of the fit: the surrogate against the function at fresh points
    X = np.random.default_rng(9).uniform(-PI, PI, (2000, 3))
    err = pce.predict(X) - ishigami(*X.T)
    assert 1 - np.mean(err**2) / np.var(ishigami(*X.T)) > 0.99


def test_low_degrees_are_found_poor_by_their_validation_error(small_design):
    q2 = {p: surrogate.fit(small_design, "y", degree=p).q2 for p in (2, 4, 8)}
    assert q2[2] < 0.6 < q2[4] < q2[8] and q2[8] > 0.99  # the sin^2 term needs degree >= 4, sin^4 more
    kf = surrogate.fit(small_design, "y", degree=8, validation="kfold", k=5)
    assert kf.validation["method"].startswith("5-fold") and kf.q2 == pytest.approx(q2[8], abs=0.005)


def test_the_joint_is_rebuilt_from_the_store_and_equals_the_studys(small_design):
    a = surrogate.fit(small_design, "y", degree=5)
    b = surrogate.fit(small_design, "y", degree=5, study=_ishigami_study(5))
    np.testing.assert_allclose(a.coefficients, b.coefficients, rtol=1e-12, atol=1e-12)
    assert a.distribution == repr(_ishigami_study(5).joint)


def test_save_and_load_give_the_same_surrogate(tmp_path, small_design):
    pce = surrogate.fit(small_design, "y", degree="auto", max_degree=7)
    assert pce.degree == 7 and "chosen by validation" in pce.validation["selection"]
    path = pce.save(tmp_path / "p.json")
    back = surrogate.load(path)
    X = np.random.default_rng(1).uniform(-PI, PI, (50, 3))
    np.testing.assert_array_equal(back.predict(X), pce.predict(X))
    assert back.indices() == pce.indices() and back.q2 == pce.q2
    np.testing.assert_array_equal(back.predict({"x1": X[:, 0], "x2": X[:, 1], "x3": X[:, 2]}), pce.predict(X))
    with pytest.raises(ValueError, match=r"missing input\(s\) \['x3'\]"):
        pce.predict({"x1": [0.0], "x2": [0.0]})
    (tmp_path / "bad.json").write_text(json.dumps({"format": "other"}))
    with pytest.raises(ValueError, match="not a uqdrill PCE file"):
        surrogate.load(tmp_path / "bad.json")


def test_non_uniform_inputs_get_their_own_orthonormal_basis():
    """y = 2 a + b^2 with a ~ Gamma(4, scale 0.5), b ~ Normal(1, 0.5): exact at degree 2, exact indices."""
    s = Study(name="gn", model=lambda v: {"y": 0.0},
              random={"a": chaospy.Gamma(4.0, scale=0.5), "b": chaospy.Normal(1.0, 0.5)}, qois=["y"],
              rule="latin_hypercube", n_samples=200, seed=3)
    ds = design_dataset(s, lambda a, b: 2 * a + b**2)
    pce = surrogate.fit(ds, "y", degree=2)
    va, vb = 4 * 4 * 0.25, 4 * 1.0 * 0.25 + 2 * 0.5**4  # Var(2a) = 4 k theta^2; Var(b^2) = 4 mu^2 s^2 + 2 s^4
    assert pce.q2 == pytest.approx(1.0, abs=1e-9)
    assert pce.indices()["first"]["a"] == pytest.approx(va / (va + vb), rel=1e-6)
    assert pce.indices()["total"]["b"] == pytest.approx(vb / (va + vb), rel=1e-6)


def test_bad_requests_are_refused_with_the_reason(ishigami_design):
    small = design_dataset(_ishigami_study(20, rule="random"), ishigami)
    with pytest.raises(ValueError, match="a degree-3 PCE of 3 inputs has 20 terms, more than the 20 usable"):
        surrogate.fit(small, "y", degree=3)
    with pytest.raises(ValueError, match="validation = 'cv'"):
        surrogate.fit(small, "y", validation="cv")
    with pytest.raises(ValueError, match="degree = 0"):
        surrogate.fit(small, "y", degree=0)
    with pytest.raises(ValueError, match="unknown quantity 'z'"):
        surrogate.fit(small, "z")
    U = chaospy.Uniform(0, 1)
    with pytest.raises(ValueError, match="dependent"):
        surrogate.fit(small, "y", joint=chaospy.J(U, chaospy.Normal(U, 1), chaospy.Uniform(0, 1)))


def test_uqdrill_surrogate_prints_q2_and_indices_and_saves_the_fit(tmp_path, capsys):
    s = Study(name="lin", model=lambda v: {"y": v["a"] + 3 * v["b"]},
              random={"a": chaospy.Uniform(0, 1), "b": chaospy.Uniform(0, 1)}, qois=["y"], n_samples=64, seed=1)
    run(s, store=tmp_path / "lin.zarr", scheduler="synchronous", echo=lambda m: None)
    assert main(["surrogate", str(tmp_path / "lin.zarr"), "--qoi", "y", "--degree", "1"]) == 0
    out = capsys.readouterr().out
    assert "PCE of y: degree 1, 3 terms, 64 training points, Q^2 = 1.0000" in out
    assert "a                  0.1000   0.1000" in out and "b                  0.9000   0.9000" in out
    saved = tmp_path / "lin_report" / "pce_y.json"
    assert f"saved: {saved}" in out and surrogate.load(saved).degree == 1
    assert main(["surrogate", str(tmp_path / "lin.zarr"), "--qoi", "y", "--degree", "10"]) == 2
    assert "more than the 64 usable realisations" in capsys.readouterr().err
