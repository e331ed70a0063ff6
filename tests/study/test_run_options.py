"""A run's flags are checked once (uqdrill.study.options), named as the caller spelled them."""

import pytest

from uqdrill.study.driver import ExecutionOptions
from uqdrill.study.options import OptionError, check_option, check_run_flags


@pytest.mark.parametrize("field,bad,good", [
    ("workers", 0, 2), ("workers", 1.5, 1), ("workers", True, 3), ("batch_size", -1, 8), ("n_samples", 0, 16),
    ("max_samples", 0, 64), ("time_limit", 0, 0.5), ("time_limit", float("inf"), 60), ("watchdog", -1, 0),
    ("watchdog", float("nan"), 120), ("max_failure_rate", 1.5, 1.0), ("max_failure_rate", -0.1, 0.0),
    ("max_attempts", 0, 1), ("flush_interval", -1.0, 0.0),
])
def test_each_flag_has_one_range_named_in_either_spelling(field, bad, good):
    check_option(field, good)
    check_option(field, None)
    with pytest.raises(OptionError, match=rf"^{field} = {bad!r} must be") as info:
        check_option(field, bad)
    assert info.value.field == field
    flag = "--" + field.replace("_", "-")
    with pytest.raises(OptionError, match=rf"^{flag} must be .*, got {bad}$"):
        check_option(field, bad, "cli")


def test_the_execution_options_use_the_same_ranges():
    with pytest.raises(OptionError, match=r"^time_limit = -2 must be a positive number of seconds"):
        ExecutionOptions(time_limit=-2)
    with pytest.raises(OptionError, match=r"^max_failure_rate = 2 must be a fraction in \[0, 1\]"):
        ExecutionOptions(max_failure_rate=2)
    assert ExecutionOptions(time_limit=1.0, watchdog=None).time_limit == 1.0


@pytest.mark.parametrize("flags,python,cli", [
    ({"store": "  "}, "store is empty", "--store is empty"),
    ({"qoi": "rop"}, "qoi and max_samples belong to the stopping rule: give target_rel_error too",
     "--qoi and --max-samples belong to the stopping rule: give --target-rel-error too"),
    ({"scheduler": "tcp://h:8786", "cluster": "slurm"}, "cluster starts a cluster of its own: give it or scheduler",
     "--cluster starts a cluster of its own: give it or --scheduler"),
    ({"scheduler": "tcp://h:8786", "workers": 2}, "workers applies to the local cluster",
     "--workers applies to the local cluster"),
    ({"retry_failed": True, "resume": False}, "retry_failed needs resume", "--retry-failed needs --resume"),
])
def test_combinations_are_refused_in_either_spelling(flags, python, cli):
    with pytest.raises(OptionError, match=python):
        check_run_flags(**flags)
    with pytest.raises(OptionError, match=cli):
        check_run_flags("cli", **flags)
    check_run_flags(store="results/x.zarr", scheduler="tcp://h:8786", resume=True, retry_failed=True,
                    target_rel_error=0.05, qoi="rop", max_samples=100)
