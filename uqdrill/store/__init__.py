"""The study store: one zarr v3 group per study, read with xarray (docs/store-format.md).

* :mod:`~uqdrill.store.schema`: the contract (dimensions, statuses, rules, meta variables,
  attribute keys, format version);
* :mod:`~uqdrill.store.writer`: :class:`Store`, the one writer (create, open, extend,
  record, flush);
* :mod:`~uqdrill.store.reader`: lazy reading for statistics and reports (opening a store:
  :mod:`~uqdrill.store.opening`; failure messages by cause: :mod:`~uqdrill.store.messages`);
* :mod:`~uqdrill.store.status`: a store's progress for people (`uqdrill status`).

The study runner and the statistics reach a store only through this package. It imports
nothing else of uqdrill.
"""

from .schema import FORMAT_VERSION, QMC_RULES, REALIZATION, RULES, Attr, Rule, Status
from .writer import Store  # light: zarr, xarray and dask are imported when a store is opened or created

__all__ = ["FORMAT_VERSION", "REALIZATION", "RULES", "QMC_RULES", "Attr", "Rule", "Status", "Store"]
