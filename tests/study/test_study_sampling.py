"""Input samples: driver-side generation from the root seed, extension per rule."""

from __future__ import annotations

import chaospy
import numpy as np
import pytest
import study_models as m
from scipy import stats

from uqdrill.study import Study
from uqdrill.study.sampling import generate, realisation_rng


def study(**kw):
    kw.setdefault("name", "s")
    kw.setdefault("model", m.quadratic)
    kw.setdefault("random", {"a": chaospy.Normal(1, 0.1), "b": chaospy.Uniform(0, 1)})
    kw.setdefault("qois", ["y"])
    kw.setdefault("seed", 2014)
    return Study(**kw)


def test_random_rule_is_the_root_seed_stream_mapped_through_inv():
    s = study(n_samples=20)
    smp = generate(s, 0, 20)
    u = np.random.default_rng(np.random.SeedSequence(2014)).random((20, 2))
    np.testing.assert_array_equal(smp.u, u)
    np.testing.assert_allclose(smp.values[:, 0], chaospy.Normal(1, 0.1).inv(u[:, 0]), rtol=1e-14)
    np.testing.assert_allclose(smp.values[:, 1], u[:, 1], rtol=1e-14)
    assert (smp.replicate == -1).all()


def test_random_rule_extension_continues_the_stream():
    s = study(n_samples=10)
    whole = generate(s, 0, 37)
    np.testing.assert_array_equal(generate(s, 0, 10).values, whole.values[:10])
    np.testing.assert_array_equal(generate(s, 10, 37).values, whole.values[10:])


@pytest.mark.parametrize("rule", ["sobol", "halton"])
def test_qmc_extension_continues_every_scrambled_replicate(rule):
    s = study(rule=rule, n_samples=16, n_replicates=4)
    whole = generate(s, 0, 64)
    np.testing.assert_array_equal(np.vstack([generate(s, 0, 16).values, generate(s, 16, 64).values]), whole.values)
    # realisation i is point i // R of replicate i % R
    np.testing.assert_array_equal(whole.replicate, np.tile(np.arange(4), 16))
    with pytest.raises(ValueError, match="multiples"):
        generate(s, 16, 18)


def test_sobol_replicates_are_independent_balanced_scrambles():
    s = study(rule="sobol", n_samples=64, n_replicates=4)
    smp = generate(s, 0, 64)
    per = [smp.u[smp.replicate == r] for r in range(4)]
    for u in per:  # 16 points of a scrambled Sobol' sequence: one per 1/16 stratum in each dim
        for j in range(2):
            assert sorted(np.floor(u[:, j] * 16).astype(int)) == list(range(16))
    assert not np.allclose(per[0], per[1])


def test_latin_hypercube_is_stratified_and_extensions_are_new_blocks():
    s = study(rule="latin_hypercube", n_samples=25)
    a = generate(s, 0, 25, block=0)
    for j in range(2):
        assert sorted(np.floor(a.u[:, j] * 25).astype(int)) == list(range(25))
    b = generate(s, 25, 35, block=1)
    for j in range(2):
        assert sorted(np.floor(b.u[:, j] * 10).astype(int)) == list(range(10))
    assert (b.block == 1).all() and (a.block == 0).all()
    np.testing.assert_array_equal(generate(s, 0, 25, block=0).values, a.values)


def test_gamma_input_follows_its_distribution():
    dist = chaospy.Gamma(25, scale=180 / 25)
    s = Study(name="g", random={"alpha_br": dist}, n_samples=2000, seed=7)
    x = generate(s, 0, 2000).values[:, 0]
    assert stats.kstest(x, lambda t: dist.fwd(t)).pvalue > 0.01
    assert abs(x.mean() - 180) < 3 * 36 / np.sqrt(2000)


def test_dependent_inputs_keep_their_dependence():
    a = chaospy.Normal(0, 1)
    s = study(random={"a": a, "b": chaospy.Normal(a, 0.1)}, n_samples=4000)
    x = generate(s, 0, 4000).values
    d = x[:, 1] - x[:, 0]
    assert abs(d.std() - 0.1) < 0.005 and abs(np.corrcoef(x.T)[0, 1] - 0.995) < 0.003


def test_sampling_does_not_use_numpy_global_state():
    np.random.seed(123)
    before = np.random.get_state()[1].copy()
    x1 = generate(study(n_samples=50), 0, 50).values
    np.random.seed(999)
    x2 = generate(study(n_samples=50), 0, 50).values
    np.testing.assert_array_equal(x1, x2)
    np.random.seed(123)
    np.testing.assert_array_equal(np.random.get_state()[1], before)


def test_realisation_stream_is_the_spawn_key_of_its_index():
    g = realisation_rng(5, 17)
    ref = np.random.default_rng(np.random.SeedSequence(5).spawn(18)[17])
    assert g.random() == ref.random()


def test_a_drillstring_row_out_of_range_is_refused_by_its_parameters_naming_the_range():
    from uqdrill.study.adapters import adapter_for

    a = adapter_for(None, {}, {}, "enoc2014")
    a.check_sample(["E"], np.array([[2.1e11]]), 0)
    for bad in (-1.0, np.nan):
        with pytest.raises(ValueError, match=r"realisation 11 gives invalid parameters: parameter 'E' = .* is out of "
                                             r"range; allowed: > 0"):
            a.check_sample(["E", "G"], np.array([[2e11, 8e10], [bad, 8e10]]), 10)


def test_the_rows_of_a_new_block_are_the_meta_variables_own():
    import warnings

    from uqdrill.store.schema import META_BY_NAME

    smp = generate(study(n_samples=4), 0, 4, block=3)
    np.testing.assert_array_equal(META_BY_NAME["sample_block"].new_rows(4, smp), np.full(4, 3, dtype=np.int32))
    np.testing.assert_array_equal(META_BY_NAME["attempts"].new_rows(4, smp), np.zeros(4, dtype=np.int16))
    assert list(META_BY_NAME["error"].new_rows(2, smp)) == ["", ""]
    with warnings.catch_warnings(record=True) as w:
        warnings.simplefilter("always")
        from uqdrill.store.creation import initial_rows  # the old name, with a warning
    assert any(issubclass(x.category, DeprecationWarning) for x in w)
    np.testing.assert_array_equal(initial_rows("sample_block", 4, smp), np.full(4, 3, dtype=np.int32))
