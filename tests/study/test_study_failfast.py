"""Fail fast: a model that always raises stops within its first few realisations, exit != 0, causes grouped."""

from __future__ import annotations

import textwrap

import chaospy
import numpy as np
import pytest
import xarray as xr

from uqdrill.cli import main
from uqdrill.study import Study, run
from uqdrill.study.failfast import FIRST_ALL_FAILED, FailureGuard, FailureStop, group_messages

TYPO = textwrap.dedent("""
    import chaospy
    from uqdrill.study import Study

    def model(v):
        return {"y": v["omgea"] * 2.0}   # a typo: KeyError on every row

    study = Study(name="typo", model=model, random={"omega": chaospy.Uniform(0, 1)}, qois=["y"], n_samples=200)
""")


def _always_raises(v):
    raise RuntimeError(f"diverged at a = {v['a']:.6f}")


def _half_fail(v):
    if v["a"] > 0.3:
        raise RuntimeError(f"solver diverged at a = {v['a']:.4f}")
    return {"y": v["a"]}


@pytest.mark.parametrize("scheduler", ["synchronous", "dask"])
def test_a_model_that_always_raises_stops_early_with_exit_2(tmp_path, capsys, scheduler):
    f = tmp_path / "typo.py"
    f.write_text(TYPO)
    store = tmp_path / "typo.zarr"
    argv = ["run", str(f), "--store", str(store), "--no-progress"]
    argv += ["--scheduler", "synchronous"] if scheduler == "synchronous" else ["--workers", "1"]
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert "stopped: its first" in err and "realisations all failed" in err
    assert "x KeyError: 'omgea'" in err and "--resume" in err and "--retry-failed" in err
    ds = xr.open_zarr(store, consolidated=False)
    finished = int((ds.status.values == 2).sum())
    assert FIRST_ALL_FAILED <= finished <= 20 and not (ds.status.values == 1).any()  # not all 200 rows
    # the run history records why it ended
    assert "failing" in ds.attrs["runs"]


def test_failure_rate_bound_after_a_minimum_count(tmp_path):
    study = Study(name="half", model=_half_fail, random={"a": chaospy.Uniform(0, 1)}, qois=["y"], n_samples=400,
                  seed=3)
    with pytest.raises(FailureStop, match=r"above --max-failure-rate 0.5.*x RuntimeError: solver diverged at a = "):
        run(study, store=str(tmp_path / "h.zarr"), scheduler="synchronous")
    ds = xr.open_zarr(tmp_path / "h.zarr", consolidated=False)
    assert 50 <= int((ds.status.values != 0).sum()) < 400
    # --max-failure-rate 1: runs on regardless (and warns at the end as before)
    with pytest.warns(RuntimeWarning, match="realisations failed"):
        run(study, store=str(tmp_path / "h1.zarr"), scheduler="synchronous", max_failure_rate=1.0)


def test_messages_that_differ_by_numbers_are_one_group():
    g = group_messages([f"RuntimeError: diverged at a = {a}\n  File ..." for a in np.linspace(0, 1, 7)]
                       + ["KeyError: 'x'"])
    assert g[0]["count"] == 7 and g[0]["pattern"] == "RuntimeError: diverged at a = <n>" and g[1]["count"] == 1
    guard = FailureGuard("s", 0.5)
    guard.add(1, [])
    for _ in range(10):  # a success first: the all-failed rule does not apply, the rate needs 50 rows
        guard.add(0, ["RuntimeError: x"])
    with pytest.raises(ValueError, match="max_failure_rate"):
        FailureGuard("s", 1.5)
