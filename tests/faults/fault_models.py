"""Cheap models of the fault suite (each with a known answer where it does not fail)."""

from __future__ import annotations

import os
import time

import numpy as np

_LEAK: list = []


def double(v):
    return {"y": 2.0 * v["a"]}


def system_exit(v):
    """SystemExit for a > 0.7 (a model that calls sys.exit)."""
    if v["a"] > 0.7:
        raise SystemExit(3)
    return {"y": 2.0 * v["a"]}


def keyboard_interrupt(v):
    if v["a"] > 0.7:
        raise KeyboardInterrupt("the model raised KeyboardInterrupt")
    return {"y": 2.0 * v["a"]}


class Stop(BaseException):
    """A BaseException that is neither Exception, SystemExit nor KeyboardInterrupt."""


def base_exception(v):
    if v["a"] > 0.7:
        raise Stop("the model raised a BaseException")
    return {"y": 2.0 * v["a"]}


def crash(v):
    """Kills its worker process (a segfault in compiled code, os._exit) for a > 0.83 (~17 %)."""
    time.sleep(0.02)
    if v["a"] > 0.83:
        os._exit(1)
    return {"y": 2.0 * v["a"]}


def slow(v):
    time.sleep(float(os.environ.get("UQDRILL_FAULT_SLEEP", "0.05")))
    return {"y": 2.0 * v["a"]}


def leak_until_paused(v):
    """Keeps memory until its worker passes the pause threshold, then stays there (80-90 %)."""
    from distributed import get_worker

    import psutil

    limit = get_worker().memory_manager.memory_limit
    proc = psutil.Process()
    while proc.memory_info().rss < 0.86 * limit:
        _LEAK.append(np.ones(4 * 2**20 // 8))
    time.sleep(0.3)  # the memory monitor pauses the worker meanwhile
    return {"y": 2.0 * v["a"]}


def leak_to_death(v):
    """For a > 0.8: allocates until its nanny kills the worker for memory; 2 a otherwise."""
    if v["a"] > 0.8:
        hog = []
        while True:
            hog.append(np.ones(8 * 2**20 // 8))
            time.sleep(0.01)
    time.sleep(0.02)
    return {"y": 2.0 * v["a"]}


def outputs(v):
    """Bad outputs by input: NaN, inf, None, a string, a boolean, a bad series."""
    k = int(v["k"])
    y = [float("nan"), float("inf"), None, "0.5", True, np.bool_(False), 1.5, 2.5, np.float32(3.5), 4][k]
    curve = np.linspace(0, 1, 3)
    if k == 6:
        curve = np.array([0.0, np.nan, 1.0])
    if k == 7:
        curve = np.array([None, 1.0, 2.0], dtype=object)
    return {"y": y, "curve": curve}


def never_returns(v):
    """For a > 0.8 (all with UQDRILL_FAULT_HANG_ALL=1): does not return (sleeps, for at most 120 s
    so that a test's worker is not kept forever); 2 a otherwise."""
    if v["a"] > 0.8 or os.environ.get("UQDRILL_FAULT_HANG_ALL") == "1":
        t0 = time.monotonic()
        while time.monotonic() - t0 < 120:
            time.sleep(0.05)
    return {"y": 2.0 * v["a"]}
