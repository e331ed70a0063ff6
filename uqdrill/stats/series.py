"""Lazy reductions of kept series (realization x grid) with dask.

A store with 1e5 realisations and kept series need not fit in memory: the
series are reduced chunk by chunk. Quantiles need every realisation of a grid
point at once, so the data are rechunked into blocks of all realisations by a
few grid points, each block at most ``block_bytes`` (64 MB by default).
"""

from __future__ import annotations

import dask
import numpy as np
import xarray as xr

from . import store as _store
from .convergence import _trapezoid_weights

__all__ = ["grid_dim", "series_norm2", "series_envelope"]

BLOCK_BYTES = 64 * 2**20


def grid_dim(ds: xr.Dataset, name: str) -> str:
    """The non-realisation dimension of series ``name``."""
    da = ds[name]
    if da.ndim != 2 or _store.REALIZATION not in da.dims:
        raise ValueError(f"{name!r} is not a kept series (dims {da.dims})")
    return [d for d in da.dims if d != _store.REALIZATION][0]


def _grid(ds: xr.Dataset, dim: str) -> np.ndarray:
    if dim in ds.coords:
        return np.asarray(ds[dim].values, dtype=float)
    return np.arange(ds.sizes[dim], dtype=float)


def series_norm2(ds: xr.Dataset, name: str) -> np.ndarray:
    """int Q_n(t)^2 dt (trapezoid on the grid coordinate) of each ok realisation, index order.

    Computed lazily chunk by chunk; realisations with a non-finite value
    anywhere in the series are excluded.
    """
    dim = grid_dim(ds, name)
    w = xr.DataArray(_trapezoid_weights(_grid(ds, dim)), dims=(dim,))
    da = ds[name]
    norm2 = ((da * da) * w).sum(dim, skipna=False)
    v = np.asarray(norm2.values, dtype=float)
    keep = _store.ok_mask(ds) & np.isfinite(v)
    return v[keep]


def series_envelope(
    ds: xr.Dataset,
    name: str,
    *,
    quantiles: tuple[float, ...] = (0.05, 0.95),
    block_bytes: int = BLOCK_BYTES,
    n_examples: int = 0,
) -> xr.Dataset:
    """Mean, standard deviation, count and quantiles over ok realisations at each grid point.

    Returns a small in-memory Dataset on the series' grid with variables
    ``mean``, ``std``, ``count`` and ``q<100 p>`` (e.g. ``q05``, ``q95``), and
    with ``n_examples`` > 0 also ``examples`` (the first ok realisations).
    Non-finite values are skipped point by point.
    """
    dim = grid_dim(ds, name)
    ok = ds["status"] == _store.STATUS_OK
    da = ds[name].where(ok)
    n_real = ds.sizes[_store.REALIZATION]
    tchunk = int(max(1, min(ds.sizes[dim], block_bytes // max(1, 8 * n_real))))
    lazy = {
        "mean": da.mean(_store.REALIZATION, skipna=True),
        "std": da.std(_store.REALIZATION, skipna=True, ddof=1),
        "count": da.count(_store.REALIZATION),
    }
    if quantiles:
        blocks = da.chunk({_store.REALIZATION: -1, dim: tchunk}) if da.chunks else da
        q = blocks.quantile(list(quantiles), dim=_store.REALIZATION, skipna=True)
        lazy["_q"] = q
    computed = dict(zip(lazy, dask.compute(*lazy.values())))
    out = xr.Dataset({k: v for k, v in computed.items() if k != "_q"})
    if quantiles:
        qd = computed["_q"]
        for p in quantiles:
            out[f"q{round(100 * p):02d}"] = qd.sel(quantile=p).drop_vars("quantile")
    if n_examples:
        idx = np.flatnonzero(_store.ok_mask(ds))[:n_examples]
        out["examples"] = ds[name].isel({_store.REALIZATION: idx}).load()
    out.attrs["n_realizations"] = int(_store.ok_mask(ds).sum())
    out.attrs["grid_dim"] = dim
    return out
