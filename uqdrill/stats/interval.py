"""The handling of the estimators' input (stores or arrays).

:func:`usable_values` and the private helpers below turn ``data`` (an opened store with a
quantity name, or an array, reduced along ``axis=``) into float arrays with NaN for missing
values. Shared by :mod:`~uqdrill.stats.estimators` and :mod:`~uqdrill.stats.bootstrap`.
:class:`Interval`, the result type, and the statistics of plain arrays are in
:mod:`uqdrill.stats.arrays` (importable from here as before).
"""

from __future__ import annotations

import numpy as np
import xarray as xr

from uqdrill.store import reader

# Interval and the moments of arrays were defined here
from .arrays import Interval, _count, _fin, _moments, _out, _py  # noqa: F401

__all__ = ["Interval", "usable_values"]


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
