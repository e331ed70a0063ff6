"""Cheap models with known answers for the study-runner tests."""

from __future__ import annotations

import os
import time
from pathlib import Path

import numpy as np


def quadratic(v):
    """y = a^2 + b, z = 2 a (exact)."""
    return {"y": v["a"] ** 2 + v["b"], "z": 2.0 * v["a"]}


def with_rng(v, rng):
    """Uses the realisation's own stream: u is the first draw of SeedSequence(seed, spawn_key=(i,))."""
    return {"y": v["a"], "u": rng.random()}


def flaky(v):
    """Fails for a > 1.1 (known subset)."""
    if v["a"] > 1.1:
        raise RuntimeError(f"a = {v['a']:.3f} is too large")
    return {"y": 3.0 * v["a"]}


def curve(v):
    """A series on the grid x = linspace(0, 1, 5): a * x."""
    return {"y": v["a"], "curve": v["a"] * np.linspace(0.0, 1.0, 5)}


def bad_curve(v):
    return {"y": v["a"], "curve": np.zeros(3)}


def missing_qoi(v):
    return {"not_y": 1.0}


def busy(v, seconds=0.02):
    time.sleep(seconds)
    return {"y": 2.0 * v["a"]}


class Counting:
    """A model class: built once per worker (writes a file named by the process id on build)."""

    qoi_names = ("y",)
    units = {"y": "m"}

    def __init__(self, log_dir):
        self.log_dir = Path(log_dir)
        (self.log_dir / f"build-{os.getpid()}-{time.monotonic_ns()}").write_text("")

    def __call__(self, v):
        return {"y": v["a"] + v.get("offset", 0.0)}


class BrokenBuild:
    qoi_names = ("y",)

    def __init__(self):
        raise RuntimeError("cannot assemble the model")

    def __call__(self, v):  # pragma: no cover
        return {"y": 0.0}


def declared(v):
    return {"y": v["a"]}


declared.qoi_names = ("y", "w")


def crash_worker(v):
    """Kills its own process (a segfault-like loss of the worker) for a > 0.85."""
    if v["a"] > 0.85:
        os._exit(13)
    return {"y": 2.0 * v["a"]}


def hang(v):
    """Never returns for a > 0.8 (a stuck solver); 2 a otherwise."""
    if v["a"] > 0.8:
        while True:
            time.sleep(0.05)
    time.sleep(0.05)
    return {"y": 2.0 * v["a"]}


def ishigami_high(v, rng):
    """The Ishigami function with a little trajectory noise from the realisation's stream."""
    a, b, c = v["a"], v["b"], v["c"]
    return {"y": np.sin(a) + 7.0 * np.sin(b) ** 2 + 0.1 * c**4 * np.sin(a) + 0.01 * rng.standard_normal(),
            "noise": rng.standard_normal()}


def ishigami_low(v, rng):
    """A cheaper, perturbed Ishigami (correlation ~0.9 with the high one); the same stream."""
    a, b, c = v["a"], v["b"], v["c"]
    return {"y": np.sin(a) + 6.0 * np.sin(b) ** 2 + 0.05 * c**4 * np.sin(a) + 0.01 * rng.standard_normal(),
            "noise": rng.standard_normal()}


def unrelated(v, rng):
    """A cheap model that knows nothing of the inputs: the subset search must leave it out."""
    return {"y": rng.standard_normal(), "noise": rng.standard_normal()}
