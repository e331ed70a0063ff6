"""Outputs that are not finite real numbers where a number is declared fail their realisation
with the quantity named; ``Study(allow_nonfinite=[...])`` lets NaN and inf through for the
quantities that legitimately have them; strings and booleans are never converted."""

from __future__ import annotations

import chaospy
import fault_models as fm
import numpy as np
import pytest

from uqdrill.study import Study, run

GRID = {"curve": {"dim": "x", "grid": np.linspace(0.0, 1.0, 3)}}
EXPECTED = {  # k -> first line of the error ("" for ok)
    0: "ValueError: quantity 'y' is nan (not finite) (an output that may legitimately be NaN or inf is listed in "
       "Study(allow_nonfinite=[...]))",
    1: "ValueError: quantity 'y' is inf (not finite)",
    2: "TypeError: quantity 'y' is None, expected a number",
    3: "TypeError: quantity 'y' is a string ('0.5'), expected a number (convert it in the model if it is one)",
    4: "TypeError: quantity 'y' is a boolean (True), expected a number",
    5: "TypeError: quantity 'y' is a boolean (np.False_), expected a number",
    6: "ValueError: series 'curve' has 1 non-finite value(s), the first at index 1: nan",
    7: "TypeError: series 'curve' has dtype object (None or strings in it?), expected real numbers",
    8: "", 9: "",
}


def _study(**kw):
    return Study(name="outputs", model=fm.outputs, random={"k": chaospy.DiscreteUniform(0, 9)}, qois=["y"],
                 series=GRID, n_samples=80, seed=1, **kw)


def test_non_finite_none_string_and_boolean_outputs_fail_naming_the_quantity(tmp_path):
    ds = run(_study(), store=tmp_path / "o.zarr", scheduler="synchronous", echo=lambda m: None,
             max_failure_rate=1.0)
    k = ds.k.values.astype(int)
    assert set(k) == set(range(10))
    for i, ki in enumerate(k):
        first = str(ds.error.values[i]).split("\n")[0]
        if EXPECTED[ki]:
            assert ds.status.values[i] == 2 and first.startswith(EXPECTED[ki]), (ki, first)
            assert np.isnan(ds.y.values[i])
        else:
            assert ds.status.values[i] == 1 and first == ""
    np.testing.assert_array_equal(ds.y.values[k == 8], 3.5)  # numpy scalars and ints are numbers
    np.testing.assert_array_equal(ds.y.values[k == 9], 4.0)


def test_allow_nonfinite_lets_nan_and_inf_through_for_the_named_quantities(tmp_path):
    ds = run(_study(allow_nonfinite=["y", "curve"]), store=tmp_path / "a.zarr", scheduler="synchronous",
             echo=lambda m: None, max_failure_rate=1.0)
    k = ds.k.values.astype(int)
    st = ds.status.values
    assert (st[np.isin(k, [0, 1, 6, 8, 9])] == 1).all() and (st[np.isin(k, [2, 3, 4, 5, 7])] == 2).all()
    assert np.isnan(ds.y.values[k == 0]).all() and np.isposinf(ds.y.values[k == 1]).all()
    assert np.isnan(ds.curve.values[k == 6][:, 1]).all()
    assert ds.attrs["uqdrill_study_hash"] != _study().hash  # a different study: other realisations fail


def test_allow_nonfinite_names_are_checked_and_a_name_in_base_and_random_is_refused():
    with pytest.raises(ValueError, match=r"allow_nonfinite: 'yy' is not a kept quantity or series \(did you mean 'y'"):
        _study(allow_nonfinite=["yy"]).validate()
    with pytest.raises(ValueError, match="must be a list of quantity or series names"):
        _study(allow_nonfinite="y")
    with pytest.raises(ValueError, match=r"'a' is both in base and in random"):
        Study(name="both", model=fm.double, base={"a": 1.0}, random={"a": chaospy.Uniform(0, 1)}, qois=["y"])
    with pytest.raises(ValueError, match=r"'mu_fs' is both in base and in random"):
        Study(name="both", base={"mu_fs": 5e-4}, random={"mu_fs": chaospy.Uniform(2e-4, 6e-4)})
