"""A study name with é or ü is refused saying the rule is ASCII (it said "must be letters",
which é and ü are) (issue 24)."""

import chaospy
import pytest

from uqdrill.study import Study


@pytest.mark.parametrize("name", ["bohrgestänge", "étude", "drill ü"])
def test_a_non_ascii_study_name_is_refused_naming_the_ascii_rule(name):
    with pytest.raises(ValueError, match=r"ASCII letters \(A-Z, a-z: no accents such as é or ü\)"):
        Study(name=name, model=lambda v: {"y": v["a"]}, random={"a": chaospy.Uniform(0, 1)}, qois=["y"],
              n_samples=4)
