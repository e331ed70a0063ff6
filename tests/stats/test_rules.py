"""A sampling rule is declared once (uqdrill.store.rules); an unknown rule is an error, never iid."""

import numpy as np
import pytest
import xarray as xr
import zarr

from uqdrill.report.html import rule_note
from uqdrill.stats.estimators import mean_ci, required_n
from uqdrill.store import reader
from uqdrill.store.rules import (QMC_RULES, RULE_INFO, IntervalFamily, Rule, UnknownRule, check_complete, is_qmc,
                                 rule_info)
from uqdrill.store.synthetic import write_store
from uqdrill.study.sampling import DESIGNS


def test_every_rule_is_declared_once_with_its_uniforms():
    assert set(RULE_INFO) == set(Rule) == set(DESIGNS)
    for rule, info in RULE_INFO.items():
        assert info.rule is rule
        assert rule_info(rule.value) is info and rule_info(rule.value.upper()) is info
    assert QMC_RULES == ("sobol", "halton")
    assert [r for r in Rule if is_qmc(r)] == [Rule.SOBOL, Rule.HALTON]
    # Latin hypercubes cannot be extended as one; QMC replicates and pick-freeze tuples come in rounds
    assert not RULE_INFO[Rule.LATIN_HYPERCUBE].continues
    assert {r for r, i in RULE_INFO.items() if i.in_rounds} == {Rule.SOBOL, Rule.HALTON, Rule.SALTELLI}


def test_a_table_missing_a_rule_fails_at_import():
    table = dict(DESIGNS)
    table.pop(Rule.HALTON)
    with pytest.raises(RuntimeError, match="missing rules.*halton"):
        check_complete(table, "DESIGNS")
    with pytest.raises(RuntimeError, match="unknown.*bogus"):
        check_complete({**DESIGNS, "bogus": None}, "DESIGNS")


def test_the_report_note_is_the_declared_one():
    for rule, info in RULE_INFO.items():
        assert rule_note(rule, 4) == info.report_note(4)
    assert "fewer than 2 replicates" in rule_note("sobol", 1)
    assert "fewer than 2 replicates" not in rule_note("sobol", 8)
    assert "R = 8" in rule_note("halton", 8)
    assert "Stein 1987" in rule_note("latin_hypercube")
    assert "999 resamples" in rule_note("random")


def _store(tmp_path, rule="random", replicate=None):
    rng = np.random.default_rng(3)
    x = rng.normal(size=64)
    return write_store(tmp_path / f"{rule}.zarr", inputs={"x": x}, qois={"q": 2.0 + x}, rule=rule, replicate=replicate)


def test_an_unknown_rule_is_an_error_naming_the_known_rules(tmp_path):
    path = _store(tmp_path)
    zarr.open_group(path, mode="r+").attrs["sampling_rule"] = "orthogonal_array"
    ds = xr.open_zarr(path, consolidated=False)
    for call in (lambda: mean_ci(ds, "q"), lambda: required_n(ds, "q"), lambda: reader.sampling_info(ds),
                 lambda: rule_note("orthogonal_array")):
        with pytest.raises(UnknownRule, match="orthogonal_array.*'random', 'latin_hypercube', 'sobol'"):
            call()


@pytest.mark.parametrize("rule", [r.value for r in Rule if r is not Rule.SALTELLI])
def test_the_interval_of_the_mean_follows_the_declared_family(tmp_path, rule):
    replicate = np.repeat(np.arange(8), 8) if is_qmc(rule) else None
    ds = xr.open_zarr(_store(tmp_path, rule, replicate), consolidated=False)
    iv = mean_ci(ds, "q")
    q = ds["q"].values
    family = rule_info(rule).intervals
    if family is IntervalFamily.REPLICATES:
        means = np.array([q[replicate == r].mean() for r in range(8)])
        from scipy import stats
        h = stats.t.ppf(0.975, 7) * means.std(ddof=1) / np.sqrt(8)
        assert iv.extra["n_replicates"] == 8
    else:
        from scipy import stats
        h = stats.t.ppf(0.975, q.size - 1) * q.std(ddof=1) / np.sqrt(q.size)
    assert iv.high - iv.estimate == pytest.approx(h, rel=1e-9)
    if family is IntervalFamily.IID_CONSERVATIVE:
        assert iv.method == rule_info(rule).mean_method and "conservative" in iv.method
