"""Study specification: validation before any work, supports, hashing, study files."""

from __future__ import annotations

import json
import math

import chaospy
import numpy as np
import pytest
import study_models as m

from uqdrill.study import Study, load_study


def custom(**kw):
    kw.setdefault("name", "t")
    kw.setdefault("model", m.quadratic)
    kw.setdefault("random", {"a": chaospy.Normal(1, 0.1), "b": chaospy.Uniform(0, 1)})
    kw.setdefault("qois", ["y"])
    return Study(**kw)


# ------------------------------------------------------------------ drillstring inputs
def test_unbounded_normal_on_wall_stiffness_is_rejected_naming_variable_support_and_range():
    with pytest.raises(ValueError) as e:
        Study(name="bad", random={"k_fs1": chaospy.Normal(1e10, 1e9)})
    msg = str(e.value)
    assert "'k_fs1'" in msg and "Normal" in msg
    assert "(-inf" in msg  # the support
    assert "(0, inf)" in msg  # the allowed range
    assert "unbounded" in msg


def test_uniform_reaching_negative_friction_is_rejected():
    with pytest.raises(ValueError, match=r"'mu_fs'.*\[-0\.0001, 0\.001\].*\[0, inf\)"):
        Study(name="bad", random={"mu_fs": chaospy.Uniform(-1e-4, 1e-3)})


def test_positive_distributions_on_positive_parameters_are_accepted():
    s = Study(name="ok", random={"alpha_br": chaospy.Gamma(25, scale=180 / 25),
                                 "k_fs1": chaospy.LogNormal(math.log(1e10), 0.2),
                                 "mu_fs": chaospy.Uniform(1e-4, 1e-3),
                                 "mu_br": chaospy.Beta(2, 2, lower=0.02, upper=0.06)})
    sup = dict(zip(s.input_names, s.supports()))
    assert sup["alpha_br"] == (0.0, math.inf)
    assert sup["k_fs1"][0] == 0.0 and sup["k_fs1"][1] == math.inf
    assert sup["mu_br"] == pytest.approx((0.02, 0.06))


def test_unknown_parameter_name_is_rejected_with_suggestions():
    with pytest.raises(ValueError, match=r"'k_fs' is not a drillstring parameter \(did you mean 'k_fs\d'"):
        Study(name="bad", random={"k_fs": chaospy.Uniform(1e9, 2e10)})


def test_choice_parameter_cannot_be_random():
    with pytest.raises(ValueError, match="choice parameter"):
        Study(name="bad", random={"friction_sign": chaospy.Uniform(0, 1)})


def test_base_overrides_are_validated_by_parameters():
    with pytest.raises(ValueError, match=r"base parameters:.*'mu_fs'"):
        Study(name="bad", base={"mu_fs": -1.0})
    with pytest.raises(ValueError, match=r"base parameters: unknown parameter name 'mu_f'"):
        Study(name="bad", base={"mu_f": 1.0})
    with pytest.raises(ValueError, match="unknown preset"):
        Study(name="bad", preset="nope")


def test_cross_field_rules_are_checked_on_every_sample(tmp_path):
    # R_int below R_ext is a cross-field rule of Parameters: the sample itself is checked
    from uqdrill.study.sampling import generate

    s = Study(name="geom", random={"R_int": chaospy.Uniform(0.01, 0.09)}, n_samples=50)
    with pytest.raises(ValueError, match="R_int"):
        generate(s, 0, 50)


# ------------------------------------------------------------------ generic validation
@pytest.mark.parametrize("n", [0, -3, 2.5, True])
def test_n_samples_must_be_a_positive_integer(n):
    with pytest.raises(ValueError, match="n_samples"):
        custom(n_samples=n)


def test_unknown_rule_is_rejected_with_suggestion():
    with pytest.raises(ValueError, match=r"unknown sampling rule 'sobl' \(did you mean 'sobol'\?\)"):
        custom(rule="sobl")


@pytest.mark.parametrize("seed", [-1, 1.5, "x"])
def test_seed_must_be_a_non_negative_integer(seed):
    with pytest.raises(ValueError, match="seed"):
        custom(seed=seed)


def test_qmc_rules_need_a_multiple_of_the_replicates():
    with pytest.raises(ValueError, match="multiple of n_replicates = 8"):
        custom(rule="sobol", n_samples=20)
    s = custom(rule="halton", n_samples=20, n_replicates=4)
    assert s.n_replicates == 4
    with pytest.raises(ValueError, match="QMC rules"):
        custom(rule="random", n_replicates=4)


def test_custom_model_declaring_its_quantities_rejects_unknown_qoi():
    s = custom(model=m.declared, random={"a": chaospy.Uniform(0, 1)}, qois=["y", "v"])
    with pytest.raises(ValueError, match=r"unknown quantity of interest 'v'.*provides: y, w"):
        s.validate()
    assert custom(model=m.declared, random={"a": chaospy.Uniform(0, 1)}, qois=None).validate().qoi_names() == ("y", "w")


def test_custom_model_without_declared_quantities_needs_qois():
    with pytest.raises(ValueError, match="qois"):
        custom(qois=None).validate()


def test_custom_series_need_a_grid_and_shared_dims_a_shared_grid():
    with pytest.raises(ValueError, match="grid"):
        custom(series=["curve"])
    with pytest.raises(ValueError, match="share the grid"):
        custom(series={"c1": {"dim": "x", "grid": [0, 1]}, "c2": {"dim": "x", "grid": [0, 2]}}).series_specs()


def test_reserved_and_clashing_names_are_rejected():
    with pytest.raises(ValueError, match="reserved"):
        custom(random={"status": chaospy.Uniform(0, 1)})
    with pytest.raises(ValueError, match="also a random variable"):
        custom(qois=["a"])


def test_joint_distribution_needs_names_of_matching_length():
    joint = chaospy.MvNormal([0, 1], [[1, 0.5], [0.5, 1]])
    with pytest.raises(ValueError, match="names"):
        custom(random=joint)
    with pytest.raises(ValueError, match="2 components"):
        custom(random=joint, names=["a"])
    s = custom(random=joint, names=["a", "b"])
    assert s.input_names == ("a", "b")


def test_dependent_variables_and_copulas_have_correct_supports():
    a = chaospy.Normal(0, 1)
    s = custom(random={"a": a, "b": chaospy.Normal(a, 0.1)})
    assert s.supports()[0][0] == -math.inf
    u = chaospy.Uniform(1, 2)
    s = custom(random={"a": u, "b": chaospy.Uniform(u, u + 1)})
    assert s.supports() == [(1.0, 2.0), (1.0, 3.0)]
    cop = chaospy.Nataf(chaospy.J(chaospy.Gamma(2), chaospy.Uniform(1, 2)), [[1, 0.5], [0.5, 1]])
    s = custom(random=cop, names=["a", "b"])
    assert s.supports() == [(0.0, math.inf), (1.0, 2.0)]
    # a multivariate component next to a univariate one
    s = custom(random={("a", "b"): chaospy.MvNormal([0, 1], [[1, 0.5], [0.5, 1]]), "c": chaospy.Beta(2, 2)})
    assert s.input_names == ("a", "b", "c")
    assert s.supports()[2] == (0.0, 1.0)


def test_undeclared_dependency_is_reported():
    with pytest.raises(ValueError, match="must itself be declared"):
        custom(random={"a": chaospy.Normal(chaospy.Uniform(0, 1), 0.1)})


# ------------------------------------------------------------------ identity
def test_hash_ignores_name_size_and_description_but_not_what_defines_the_inputs():
    s = custom()
    h = s.hash
    assert custom(name="other", n_samples=7, description="x").hash == h
    assert custom(seed=1).hash != h
    assert custom(rule="latin_hypercube").hash != h
    assert custom(random={"a": chaospy.Normal(1, 0.2), "b": chaospy.Uniform(0, 1)}).hash != h
    assert custom(model=m.flaky).hash != h
    assert custom(qois=["y", "z"]).hash != h
    assert custom(base={"c": 1.0}).hash != h


def test_study_serialises_to_json_with_supports():
    d = json.loads(custom(series={"curve": {"dim": "x", "grid": np.linspace(0, 1, 5), "units": "m"}}).to_json())
    assert d["random"][0] == {"names": ["a"], "distribution": "Normal(mu=1, sigma=0.1)", "support": [["-inf", "inf"]],
                              "chaospy": {"type": "Normal", "args": [], "kwargs": {"mu": 1, "sigma": 0.1}}}
    assert d["series"]["curve"]["grid"] == [0.0, 0.25, 0.5, 0.75, 1.0]
    assert d["model"] == "quadratic" and len(d["model_source_sha256"]) == 16


# ------------------------------------------------------------------ study files
def test_syntax_error_in_study_file_reports_file_and_line(tmp_path):
    p = tmp_path / "broken.py"
    p.write_text("import chaospy\nfrom uqdrill.study import Study\nstudy = Study(name='x',\n    n_samples=3 +)\n")
    with pytest.raises(ValueError) as e:
        load_study(p)
    assert f"{p}:4: syntax error" in str(e.value)


def test_exception_in_study_file_reports_file_and_line(tmp_path):
    p = tmp_path / "bad.py"
    p.write_text("import chaospy\nfrom uqdrill.study import Study\n\nstudy = Study(name='x', n_samples=0)\n")
    with pytest.raises(ValueError, match=rf"{p}:4: error in study file: ValueError: .*n_samples = 0"):
        load_study(p)


def test_study_file_must_define_study(tmp_path):
    p = tmp_path / "empty.py"
    p.write_text("x = 1\n")
    with pytest.raises(ValueError, match="must define a module-level `study"):
        load_study(p)
    with pytest.raises(FileNotFoundError):
        load_study(tmp_path / "missing.py")


def test_study_file_models_are_pickled_by_value(tmp_path):
    import cloudpickle

    p = tmp_path / "ok.py"
    p.write_text("import chaospy\nfrom uqdrill.study import Study\n"
                 "def f(v):\n    return {'y': 2 * v['a']}\n"
                 "study = Study(name='ok', model=f, random={'a': chaospy.Uniform(0, 1)}, qois=['y'])\n")
    s = load_study(p)
    blob = cloudpickle.dumps(s.model)
    # unpickling does not need the study file's module
    import sys

    del sys.modules[s.model.__module__]
    assert cloudpickle.loads(blob)({"a": 2.0}) == {"y": 4.0}


def test_a_study_that_keeps_nothing_is_refused():
    with pytest.raises(ValueError, match=r"qois = \[\] and no series: the study would keep nothing"):
        custom(qois=[])
    assert custom(qois=[], series={"c": {"dim": "x", "grid": [0.0, 1.0]}}).qoi_names() == ()
