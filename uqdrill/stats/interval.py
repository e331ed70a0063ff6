"""The result type of the estimators and the handling of their input (stores or arrays).

:class:`Interval` is what every interval estimator of :mod:`uqdrill.stats` returns;
:func:`usable_values` and the private helpers below turn ``data`` (an opened store with a
quantity name, or an array, reduced along ``axis=``) into float arrays with NaN for missing
values. Shared by :mod:`~uqdrill.stats.estimators` and :mod:`~uqdrill.stats.bootstrap`.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np
import xarray as xr

from uqdrill.store import reader

__all__ = ["Interval", "usable_values"]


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


# ----------------------------------------------------------------- input handling
def usable_values(data, name: str | None = None) -> np.ndarray:
    """1-d float array of usable values.

    Dataset + name: finite values of ok realisations (index order).
    DataArray / array-like: flattened, non-finite entries dropped.
    """
    if isinstance(data, xr.Dataset):
        if name is None:
            raise ValueError("a quantity name is needed with a Dataset")
        return reader.ok_values(data, name)
    if name is not None:
        raise ValueError("name is only meaningful with a Dataset (store)")
    x = np.asarray(data.values if isinstance(data, xr.DataArray) else data, dtype=float).ravel()
    return x[np.isfinite(x)]


def _prep(data, name, axis):
    """Return (x, squeeze) with the reduction axis last; NaN marks missing."""
    if axis is None:
        return usable_values(data, name)[None, :], True
    if isinstance(data, xr.Dataset):
        raise ValueError("axis= is for arrays; with a store use name=")
    x = np.asarray(data, dtype=float)
    x = np.where(np.isfinite(x), x, np.nan)
    return np.moveaxis(x, axis, -1), False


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
