"""Cheap models with known output distributions, for the statistics tests.

Each maps an input dict to a dict of quantities; run through the real study
runner (or the synthetic fallback of conftest.py when it is not available).
"""

from __future__ import annotations

import numpy as np
from scipy import stats as st

GRID = np.array([0.0, 0.1, 0.25, 0.5, 0.6, 0.8, 1.0])  # non-uniform on purpose (trapezoid)


def known(values):
    """rop = a (Gamma input); n_shocks = Poisson(3) quantile of uniform u; curve = a sin(pi x) + b x."""
    a, u, b = float(values["a"]), float(values["u"]), float(values["b"])
    return {
        "rop": a,
        "n_shocks": float(st.poisson.ppf(u, 3.0)),
        "y": a + b,
        "curve": a * np.sin(np.pi * GRID) + b * GRID,
    }


def flaky(values):
    """rop = a; raises for the largest inputs (a > 2.6), like a solver that diverges."""
    a = float(values["a"])
    if a > 2.6:
        raise RuntimeError(f"solver diverged at a = {a:.3f}")
    return {"rop": a, "n_shocks": float(np.floor(a))}


def smooth(values):
    """A smooth integrand of two uniforms for the QMC tests: E[y] = 1 (exp(x1+x2)/(e-1)^2)."""
    x1, x2 = float(values["x1"]), float(values["x2"])
    return {"y": float(np.exp(x1 + x2) / (np.e - 1.0) ** 2)}
