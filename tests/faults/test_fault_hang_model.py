"""A model that never returns, with no time limit: the long-running realisations are reported
(one line each: realisation, worker, time, the rule) and the watchdog then stops the run,
resumable, naming them; the realisations that finished are in the store (issue 24, item 3)."""

from __future__ import annotations

import json
import time

import chaospy
import fault_models as fm
import numpy as np
import pytest
import zarr
from fault_helpers import make_client

from uqdrill.study import Study, run
from uqdrill.study import supervision
from uqdrill.study.driver import WatchdogStop
from uqdrill.study.sampling import generate


def study(n, seed, name):
    return Study(name=name, model=fm.never_returns, random={"a": chaospy.Uniform(0, 1)}, qois=["y"], n_samples=n,
                 seed=seed)


def test_a_realisation_that_never_returns_is_reported_and_the_watchdog_stops_the_run(tmp_path):
    s = study(20, 1, "sleepy")
    a = generate(s, 0, 20).values[:, 0]
    stuck = a > 0.8
    assert 1 <= stuck.sum() <= 8
    store = tmp_path / "h.zarr"
    lines: list[str] = []
    with make_client(2) as c:
        t0 = time.monotonic()
        with pytest.raises(WatchdogStop, match=r"watchdog = 3 s\): \d task\(s\) running far longer than the others "
                                               r"\((the task of )?realisation.*never returns.*--time-limit.*--resume"):
            run(s, store=store, scheduler=c, watchdog=3, echo=lines.append)
        assert time.monotonic() - t0 < 30
    long = [m for m in lines if "has been running for" in m]
    assert long and all("longer than 3 s = the larger of 20 x the median wall time" in m for m in long), lines
    g = zarr.open_group(store, mode="r")
    st, y = g["status"][:], g["y"][:]
    assert (st[stuck] == 0).all() and not (st == 2).any() and (st == 1).any()
    np.testing.assert_array_equal(y[st == 1], 2 * a[st == 1])
    assert json.loads(g.attrs["runs"])[-1]["outcome"] == "stalled"


def test_before_any_realisation_finished_the_documented_default_applies(tmp_path, monkeypatch):
    monkeypatch.setenv("UQDRILL_FAULT_HANG_ALL", "1")
    monkeypatch.setattr(supervision, "DEFAULT_LONG_RUNNING", 2.0)
    s = study(4, 1, "allhang")
    lines: list[str] = []
    with make_client(2) as c:
        t0 = time.monotonic()
        with pytest.raises(WatchdogStop, match=r"running far longer.*the 2 s allowed before any realisation has "
                                               r"finished"):
            run(s, store=tmp_path / "a.zarr", scheduler=c, watchdog=2, echo=lines.append)
        assert time.monotonic() - t0 < 30
    assert any("has been running for" in m for m in lines), lines
