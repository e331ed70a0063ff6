"""The results a store's writer holds in memory: whole row chunks, rewritten whole when changed.

Results are written with region writes on whole chunks along ``realization``: the writer keeps
the chunks it is filling here and :meth:`uqdrill.store.writer.Store.flush` rewrites a whole chunk
(every result variable, ``status`` last) when it changed. A chunk with only new attempt counts is
*soft*: written at the next flush of its chunk or at the final flush, never a flush by itself.
Clean chunks are dropped once the buffer holds more than its byte budget.
"""

from __future__ import annotations

from typing import Callable

import numpy as np

from .schema import META_BY_NAME

__all__ = ["ResultBuffer", "MAX_ERROR_CHARS"]

#: longest error or warning message kept per realisation
MAX_ERROR_CHARS = 4000


class ResultBuffer:
    """Row chunks of the result variables, loaded on first use by ``load(variable, rows)``."""

    def __init__(self, chunk: int, variables: list[str], load: Callable[[str, slice], np.ndarray], max_bytes: int):
        self.chunk = chunk
        self.variables = variables  # status last
        self._load = load
        self._max_bytes = max_bytes
        self._bufs: dict[int, dict[str, np.ndarray]] = {}
        self._dirty: set[int] = set()  # chunks with new results
        self._soft: set[int] = set()  # chunks with only new attempt counts

    def rows(self, c: int, n: int) -> slice:
        """The realisations of row chunk ``c`` of a store of ``n``."""
        return slice(c * self.chunk, min((c + 1) * self.chunk, n))

    def _chunk(self, c: int, n: int) -> dict[str, np.ndarray]:
        b = self._bufs.get(c)
        if b is None:
            sl = self.rows(c, n)
            b = {}
            for v in self.variables:
                a = np.asarray(self._load(v, sl))
                b[v] = a.astype(object) if META_BY_NAME.get(v) and META_BY_NAME[v].dtype == "str" else a.copy()
            self._bufs[c] = b
        return b

    def add_attempt(self, i: int, n: int) -> None:
        c, r = divmod(int(i), self.chunk)
        self._chunk(c, n)["attempts"][r] += 1
        self._soft.add(c)

    def record(self, i: int, n: int, qoi_names, series_names, status: int, qoi, series, error: str,
               wall_time: float, worker: str, finished_at: float, warning: str, environment: str) -> None:
        c, r = divmod(int(i), self.chunk)
        b = self._chunk(c, n)
        for j, k in enumerate(qoi_names):
            b[k][r] = np.nan if qoi is None else qoi[j]
        for k in series_names:
            row = None if series is None else series.get(k)
            b[k][r] = np.nan if row is None else row
        b["error"][r] = error[:MAX_ERROR_CHARS]
        if "warning" in b:
            b["warning"][r] = warning[:MAX_ERROR_CHARS]
        b["wall_time"][r] = wall_time
        b["worker"][r] = worker
        if "environment" in b:
            b["environment"][r] = environment
        b["finished_at"][r] = finished_at
        b["status"][r] = status
        self._dirty.add(c)

    @property
    def dirty(self) -> bool:
        return bool(self._dirty)

    def to_write(self, final: bool) -> list[int]:
        """The chunks a flush writes: changed ones (``final``: also those with only new attempts)."""
        if not self._dirty and not (final and self._soft):
            return []
        return sorted(self._dirty | self._soft)

    def values(self, c: int) -> dict[str, np.ndarray]:
        return self._bufs[c]

    def written(self, c: int) -> None:
        self._dirty.discard(c)
        self._soft.discard(c)

    def drop(self, c: int | None = None) -> None:
        """Forget chunk ``c`` (every chunk when None): it is re-read from the store when next used."""
        if c is None:
            self._bufs.clear()
            self._dirty.clear()
            self._soft.clear()
            return
        self._bufs.pop(c, None)
        self.written(c)

    def trim(self) -> None:
        """Drop clean chunks once the buffer is over its byte budget."""
        total = sum(a.nbytes for b in self._bufs.values() for a in b.values())
        if total <= self._max_bytes:
            return
        for c in list(self._bufs):
            if c not in self._dirty and c not in self._soft:
                del self._bufs[c]
