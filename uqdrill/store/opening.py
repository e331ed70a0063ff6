"""Opening a study store lazily (:func:`open_store`, re-exported by :mod:`uqdrill.store.reader`).

A store whose lock is broken is refused with the lock's message; one with an extension under way
or interrupted is refused, or read as its committed rows (``pending="committed"``).
"""

from __future__ import annotations

from pathlib import Path

import xarray as xr

from .schema import REALIZATION, Attr, json_attr

__all__ = ["open_store"]


def open_store(path: str | Path, *, pending: str = "refuse") -> xr.Dataset:
    """Open a study store lazily (dask-backed, nothing loaded).

    Raises FileNotFoundError for a missing path and ValueError for a path that
    is not a uqdrill store (no ``status`` variable on a ``realization`` dim).

    A store with an extension under way or interrupted (attribute ``uqdrill_transaction``:
    some arrays may already have their new length, which plain ``xr.open_zarr`` refuses as
    conflicting sizes) is refused in one line with ``pending="refuse"`` (the default), or
    read as its committed rows (``n_from``) with ``pending="committed"``; the dataset then
    has the attribute ``uqdrill_pending_extension``.
    """
    if pending not in ("refuse", "committed"):
        raise ValueError(f"pending = {pending!r}: choose 'refuse' or 'committed'")
    p = Path(path)
    if not p.exists():
        raise FileNotFoundError(f"store not found: {p}")
    txn = _pending_transaction(p)
    if txn and pending == "refuse":
        raise ValueError(f"{p} has an unfinished extension (from {txn.get('n_from')} to {txn.get('n_to')} "
                         "realisations: under way, or interrupted); the next `uqdrill run STUDY.py --resume` rolls "
                         "an interrupted one back. Read it once the driver is done, or read its committed rows with "
                         "open_store(path, pending='committed')")
    if txn:
        return _open_committed(p, txn)
    from .lock import broken_lock

    broken = broken_lock(p)
    if broken:
        raise ValueError(broken)
    try:
        ds = xr.open_zarr(p, consolidated=False)
    except Exception as exc:  # zarr raises several types for a non-store
        from .lock import broken_lock

        broken = broken_lock(p)
        if broken:
            raise ValueError(broken) from None
        raise ValueError(f"{p} is not a readable zarr store ({type(exc).__name__}: {exc})") from exc
    if "status" not in ds.variables or REALIZATION not in ds.dims:
        raise ValueError(
            f"{p} is not a uqdrill study store: it has no 'status' variable on a "
            f"'{REALIZATION}' dimension (see docs/store-format.md)"
        )
    return ds


def _open_committed(p: Path, txn: dict) -> xr.Dataset:
    """The committed rows (``n_from``) of a store mid-extension: its arrays along ``realization``
    are opened in groups of equal length (each group is a consistent dataset for xarray), cut to
    ``n_from`` rows and merged."""
    import zarr

    from .lock import broken_lock

    broken = broken_lock(p)
    if broken:
        raise ValueError(broken)
    try:
        n0 = int(txn["n_from"])
        g = zarr.open_group(p, mode="r")
        by_len: dict[int, list[str]] = {}
        for name in g.array_keys():
            arr = g[name]
            dims = arr.metadata.dimension_names or ()
            if dims and dims[0] == REALIZATION:
                by_len.setdefault(int(arr.shape[0]), []).append(name)
        if not by_len:
            raise ValueError("no arrays along 'realization'")
        every = [n for names in by_len.values() for n in names]
        parts = []
        for _, names in sorted(by_len.items()):
            ds = xr.open_zarr(p, consolidated=False, drop_variables=[n for n in every if n not in names])
            parts.append(ds.isel({REALIZATION: slice(0, n0)}))
        out = xr.merge(parts, combine_attrs="override", join="exact", compat="override")
    except ValueError:
        raise
    except Exception as exc:
        raise ValueError(f"{p} is not a readable zarr store ({type(exc).__name__}: {exc})") from exc
    if "status" not in out.variables or out.sizes.get(REALIZATION, -1) != n0:
        raise ValueError(f"{p}: cannot read the {n0} committed realisations of its unfinished extension")
    out.attrs["uqdrill_pending_extension"] = (f"an extension from {n0} to {txn.get('n_to')} realisations is under "
                                              f"way or interrupted; these are the {n0} committed realisations")
    return out


def _pending_transaction(p: Path) -> dict | None:
    import json

    try:
        attrs = json.loads((p / "zarr.json").read_text()).get("attributes", {})
    except (OSError, ValueError, AttributeError):
        return None
    return json_attr(attrs, Attr.TRANSACTION)
