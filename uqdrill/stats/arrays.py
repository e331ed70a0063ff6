"""Interval estimates from plain arrays, knowing no store.

:class:`Interval` is what every interval estimator of :mod:`uqdrill.stats` returns. The functions
here take NumPy arrays only (NaN marks a missing value): the NaN-aware moments the estimators
share, the Student t interval of a mean (:func:`t_interval`) and the interval over independent
randomised replicates (:func:`replicate_interval`). :func:`~uqdrill.stats.estimators.normal_ci` and
:func:`~uqdrill.stats.estimators.replicate_ci` are these with their input taken from a store or an
array (:mod:`uqdrill.stats.interval`); the stopping rule of a run calls them with the arrays it read
once from the store it writes.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Callable

import numpy as np
from scipy import stats as _st

__all__ = ["Interval", "t_interval", "replicate_interval"]


@dataclass(frozen=True)
class Interval:
    """A point estimate with a two-sided confidence interval.

    Fields are floats, or arrays when an ``axis`` was given. ``extra`` holds
    method-specific details (ranks and exact coverage of an order-statistic
    interval, replicate values, ...).
    """

    estimate: Any
    low: Any
    high: Any
    level: float
    method: str
    n: Any
    extra: dict = field(default_factory=dict)

    @property
    def half_width(self):
        return _out((np.asarray(self.high, dtype=float) - np.asarray(self.low, dtype=float)) / 2.0)

    def covers(self, value) -> Any:
        """True where ``low <= value <= high``."""
        return (np.asarray(self.low) <= value) & (value <= np.asarray(self.high))

    def to_dict(self) -> dict[str, Any]:
        d = {
            "estimate": _py(self.estimate),
            "low": _py(self.low),
            "high": _py(self.high),
            "level": self.level,
            "method": self.method,
            "n": _py(self.n),
        }
        d.update({k: _py(v) for k, v in self.extra.items()})
        return d


def _py(v):
    if isinstance(v, np.ndarray):
        return v.tolist()
    if isinstance(v, np.generic):
        return v.item()
    return v


def _out(a):
    a = np.asarray(a)
    return a.item() if a.ndim == 0 else a


def _fin(res, squeeze):
    res = np.asarray(res)
    if squeeze:
        res = res[0]
    return _out(res)


def _count(x):
    return np.sum(np.isfinite(x), axis=-1)


def _moments(x):
    """(n, mean, std ddof=1) along the last axis, NaN-aware, no warnings."""
    n = _count(x)
    with np.errstate(invalid="ignore", divide="ignore"):
        s1 = np.nansum(x, axis=-1)
        m = np.where(n > 0, s1 / np.maximum(n, 1), np.nan)
        d = np.where(np.isfinite(x), x - m[..., None], 0.0)
        ss = np.sum(d * d, axis=-1)
        sd = np.where(n > 1, np.sqrt(ss / np.maximum(n - 1, 1)), np.nan)
    return n, m, sd


def _tq(level, dof):
    with np.errstate(invalid="ignore"):
        return _st.t.ppf(0.5 + level / 2.0, np.where(dof >= 1, dof, np.nan))


def t_interval(x, *, level: float = 0.95, dist: str = "t", squeeze: bool = True) -> Interval:
    """CLT interval for the mean: mean +- q s/sqrt(n), q Student t(n-1) (or z with dist="z").

    ``x``: values along its last axis, NaN = missing. ``squeeze``: ``x`` holds one row (shape (1, n)),
    whose interval is returned in floats; else an interval per row, in arrays. A 1-d ``x`` is one
    row. Valid for independent sampling (rule ``random``).
    """
    x = np.asarray(x, dtype=float)
    if x.ndim == 1 and squeeze:
        x = x[None, :]
    n, m, s = _moments(x)
    q = _tq(level, n - 1) if dist == "t" else _st.norm.ppf(0.5 + level / 2.0)
    with np.errstate(invalid="ignore", divide="ignore"):
        h = q * s / np.sqrt(n)
    method = "Student t interval (iid)" if dist == "t" else "normal z interval (iid)"
    return Interval(_fin(m, squeeze), _fin(m - h, squeeze), _fin(m + h, squeeze), level, method, _fin(n, squeeze))


def replicate_interval(x, replicate, f: Callable = np.mean, *, level: float = 0.95) -> Interval:
    """Interval from independent randomised replicates (quasi-Monte Carlo): ``f`` (an array to a float)
    within each replicate (ids >= 0, NaN values dropped), the estimate the average of the R values and
    the interval a Student t(R-1) interval from their spread."""
    x = np.asarray(x, dtype=float)
    rep = np.asarray(replicate)
    keep = np.isfinite(x) & (rep >= 0)
    x, rep = x[keep], rep[keep]
    ids = np.unique(rep)
    vals = np.array([float(f(x[rep == r])) for r in ids]) if ids.size else np.zeros(0)
    sizes = np.array([int(np.sum(rep == r)) for r in ids], dtype=np.int64)
    R = int(ids.size)
    if R >= 2:
        est = float(np.mean(vals))
        se = float(np.std(vals, ddof=1) / math.sqrt(R))
        h = float(_st.t.ppf(0.5 + level / 2.0, R - 1)) * se
    else:
        est = float(vals[0]) if R else float("nan")
        se = h = float("nan")
    return Interval(
        est,
        est - h,
        est + h,
        level,
        f"Student t over {R} independent randomised replicates",
        int(x.size),
        {"n_replicates": R, "replicate_se": se, "replicate_values": vals.tolist(), "replicate_sizes": sizes.tolist()},
    )
