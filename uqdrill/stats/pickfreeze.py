"""The values of one quantity of a ``saltelli`` store, arranged by pick-freeze tuple.

:func:`pick_freeze_values` reads the store's status, replicate and ``saltelli_matrix`` /
``saltelli_point`` variables and the quantity, checks that they form whole tuples and returns a
:class:`PickFreeze`: the values (NaN where a realisation failed, is pending or is not finite)
with one row per base point in design order, the columns f_A, f_B, f_AB_i (f_BA_i) that the
index estimators of :mod:`uqdrill.stats.sensitivity` take, and the failure accounting.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import xarray as xr

from uqdrill.store import reader
from uqdrill.store.schema import Status

__all__ = ["PickFreeze", "pick_freeze_values"]


class PickFreeze:
    """The values of one quantity arranged by pick-freeze tuple (rows: base points in design order).

    ``values``: (n_points, k) with NaN where the realisation is not usable; ``status``:
    (n_points, k); ``replicate``: (n_points,); ``point``: the base point ids; ``d``; ``second_order``;
    ``matrices``: the k labels.
    """

    def __init__(self, ds: xr.Dataset, name: str):
        info = reader.saltelli_info(ds)
        if info is None:
            raise ValueError(f"Sobol' indices by pick-freeze need a store of the 'saltelli' design; this store's "
                             f"rule is {reader.sampling_info(ds)['rule']!r} (fit a surrogate instead: "
                             "uqdrill surrogate STORE --qoi NAME)")
        k = info["tuple_size"]
        st = reader.status_codes(ds)
        v = reader.column(ds, name)
        n = st.size
        if n % k:
            raise ValueError(f"the store has {n} realisations, not a whole number of tuples of {k}")
        m, p = info["matrix"], info["point"]
        order = np.lexsort((m, p))
        if not (np.array_equal(m[order], np.tile(np.arange(k), n // k))
                and np.array_equal(p[order], np.repeat(np.arange(n // k), k))):
            raise ValueError("the store's saltelli_matrix / saltelli_point variables do not form whole tuples")
        self.name = name
        self.k = k
        self.second_order = info["second_order"]
        self.d = (k - 2) // (2 if self.second_order else 1)
        self.matrices = info["matrices"]
        self.base = info["base"]
        self.status = st[order].reshape(-1, k)
        vals = v[order].reshape(-1, k)
        usable = (self.status == Status.OK) & np.isfinite(vals)
        self.values = np.where(usable, vals, np.nan)
        self.point = np.arange(n // k)
        self.replicate = info["replicate"][order].reshape(-1, k)[:, 0]
        self.n_replicates = info["n_replicates"]

    @property
    def n_points(self) -> int:
        return int(self.values.shape[0])

    def columns(self, rows: np.ndarray | slice = slice(None)):
        """(f_A, f_B, f_AB (d, n), f_BA (d, n) or None) of the selected base points."""
        v = self.values[rows]
        d = self.d
        fBA = v[:, 2 + d:2 + 2 * d].T if self.second_order else None
        return v[:, 0], v[:, 1], v[:, 2:2 + d].T, fBA

    def complete(self) -> np.ndarray:
        return np.all(np.isfinite(self.values), axis=1)

    def accounting(self) -> dict[str, Any]:
        """Tuples affected by missing rows, and rows missing by cause."""
        st = self.status
        finite = np.isfinite(self.values)
        ok = st == Status.OK
        failed, pending = st == Status.FAILED, st == Status.PENDING
        nonfinite = ok & ~finite
        return {
            "n_tuples": self.n_points,
            "tuple_size": self.k,
            "n_complete": int(np.sum(self.complete())),
            "n_incomplete": int(np.sum(~self.complete())),
            "n_tuples_with_failed": int(np.sum(failed.any(axis=1))),
            "n_tuples_with_pending": int(np.sum(pending.any(axis=1))),
            "n_tuples_with_nonfinite": int(np.sum(nonfinite.any(axis=1))),
            "n_rows_failed": int(failed.sum()),
            "n_rows_pending": int(pending.sum()),
            "n_rows_nonfinite": int(nonfinite.sum()),
            "missing_by_matrix": {lab: int(np.sum(~finite[:, j])) for j, lab in enumerate(self.matrices)
                                  if np.any(~finite[:, j])},
        }


def pick_freeze_values(ds: xr.Dataset, name: str) -> PickFreeze:
    """The values of quantity ``name`` of a saltelli store, arranged by tuple."""
    if name not in reader.quantity_names(ds):
        reader.check_quantities(ds, [name])
        raise ValueError(f"{name!r} is a series; Sobol' indices are computed for scalar quantities")
    return PickFreeze(reader.load_columns(ds, ["status", "replicate", "saltelli_matrix", "saltelli_point", name]),
                      name)
