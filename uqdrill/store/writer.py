"""The study store as its one writer sees it: :class:`Store` (layout: docs/store-format.md).

Only the driver writes. A store is created with xarray (``to_zarr(compute=False)``:
metadata, coordinates and the inputs; result chunks are never written until a result
arrives, so they read as their fill value). Results are then written with region
writes on whole chunks along ``realization`` through zarr: the store keeps the chunks
it is filling in memory and rewrites a whole chunk (every result variable, ``status``
last) when it changed. zarr's LocalStore writes each chunk atomically (temporary file +
rename), so a killed driver leaves every chunk either old or new.
"""

from __future__ import annotations

import json
import time
from pathlib import Path
from typing import Any, Iterable

import numpy as np

from .schema import (FORMAT_VERSION, META_BY_NAME, REALIZATION, SALTELLI_META, Attr, Layout, Role, Status,
                     json_attr)

__all__ = ["Store", "default_chunk_size", "MAX_ERROR_CHARS"]

_TARGET_CHUNK_BYTES = 2 * 2**20
MAX_ERROR_CHARS = 4000
#: written for every result, in this order after the quantities and series: status last, so a
#: chunk whose status says ok has its values written before it
_RESULT_META = ("error", "warning", "wall_time", "worker", "attempts", "finished_at", "status")
#: meta variables a store of format 1 written before they existed may lack (read as their initial value)
_OPTIONAL_META = ("warning",)


def default_chunk_size(series_lengths: Iterable[int] = ()) -> int:
    """Rows per chunk along ``realization``: 512 for scalars, fewer for long series
    (about 2 MiB per series chunk), at least 16, a power of 2."""
    longest = max([1, *series_lengths])
    rows = _TARGET_CHUNK_BYTES // (8 * longest)
    rows = int(min(512, max(16, rows)))
    return 1 << (rows.bit_length() - 1)


def _dataset(layout: Layout, sample, chunk: int, version: str):
    """The xarray Dataset that creates the store (results as lazy fill values)."""
    import dask.array as da
    import xarray as xr

    n = len(sample.values)
    units = layout.units
    coords: dict[str, Any] = {REALIZATION: (REALIZATION, np.arange(n, dtype=np.int64),
                                            {"long_name": "realisation index"})}
    for s in layout.series.values():
        if s.dim not in coords:
            coords[s.dim] = (s.dim, np.asarray(s.grid, dtype=np.float64),
                             {"units": units[s.dim]} if units.get(s.dim) else {})
    data: dict[str, Any] = {}
    encoding: dict[str, dict] = {REALIZATION: {"chunks": (chunk,)}}

    def add(name, dims, values, attrs, fill=True):
        if units.get(name) and "units" not in attrs:
            attrs = {**attrs, "units": units[name]}
        data[name] = (dims, values, attrs)
        encoding[name] = {"chunks": (chunk,) + tuple(np.shape(values)[1:])}
        if not fill:
            encoding[name]["fill_value"] = None

    def placeholder(*shape):  # never computed: its chunks stay unwritten (fill value NaN)
        return da.full(shape, np.nan, chunks=(chunk,) + shape[1:], dtype=np.float64)

    for j, k in enumerate(layout.input_names):
        add(k, (REALIZATION,), sample.values[:, j].astype(np.float64),
            {"role": Role.INPUT.value, "long_name": f"random input {k}"})
    for k in layout.qoi_names:
        add(k, (REALIZATION,), placeholder(n), {"role": Role.QOI.value, "long_name": f"quantity of interest {k}"})
    for k, s in layout.series.items():
        long_name = f"time series {k}" if s.dim == "time" else f"series {k}"
        add(k, (REALIZATION, s.dim), placeholder(n, len(s.grid)), {"role": Role.SERIES.value, "long_name": long_name})
    for m in layout.meta:
        if m.is_result:
            add(m.name, (REALIZATION,), placeholder(n), dict(m.attrs))
        else:
            add(m.name, (REALIZATION,), _initial(m.name, n, sample), dict(m.attrs), fill=False)
    ds = xr.Dataset(data, coords=coords)
    ds.attrs.update(layout.attrs(chunk, version, time.strftime("%Y-%m-%dT%H:%M:%S%z")))
    return ds, encoding


def _initial(name: str, n: int, sample) -> np.ndarray:
    """New rows of a meta variable that is not a result."""
    m = META_BY_NAME[name]
    if m.initial == "sample":
        return np.asarray(getattr(sample, m.sample_field), dtype=m.dtype)
    return m.full(n)


class Store:
    """A study store: its layout and attributes, and the only way to write it.

    ``Store.create`` writes a new store, ``Store.open`` opens an existing one;
    ``extend`` grows it, ``record`` / ``add_attempt`` buffer results per chunk and
    ``flush`` rewrites the changed chunks.
    """

    def __init__(self, path: str | Path, *, writable: bool = True, max_buffer_bytes: int = 256 * 2**20):
        import zarr

        self.path = Path(path)
        try:
            self.group = zarr.open_group(self.path, mode="r+" if writable else "r", zarr_format=3)
        except Exception as exc:
            raise ValueError(f"{self.path} is not a zarr v3 study store ({type(exc).__name__}: {exc})") from None
        a = dict(self.group.attrs)
        if Attr.STUDY_HASH not in a:
            raise ValueError(f"{self.path} is a zarr store but not a uqdrill study store "
                             f"(no {Attr.STUDY_HASH} attribute)")
        fmt = a.get(Attr.FORMAT, FORMAT_VERSION)
        if not isinstance(fmt, int) or fmt > FORMAT_VERSION:
            raise ValueError(f"{self.path} has store format {fmt!r}; this uqdrill reads format "
                             f"{FORMAT_VERSION} and older: upgrade uqdrill to continue it")
        self.attrs = a
        self.study_hash: str = a[Attr.STUDY_HASH]
        self.study_dict: dict = json_attr(a, Attr.STUDY, {})
        self.input_names: list[str] = json_attr(a, Attr.INPUT_NAMES, [])
        self.qoi_names: list[str] = json_attr(a, Attr.QOI_NAMES, [])
        self.series_names: list[str] = json_attr(a, Attr.SERIES_NAMES, [])
        self.chunk = int(a[Attr.CHUNK_SIZE])
        self.n = int(self.group["status"].shape[0])
        present = set(self.group.array_keys())
        self._result_vars = [*self.qoi_names, *self.series_names,
                             *(v for v in _RESULT_META if v in present or v not in _OPTIONAL_META)]
        self._bufs: dict[int, dict[str, np.ndarray]] = {}
        self._dirty: set[int] = set()  # chunks with new results
        self._soft: set[int] = set()  # chunks with only new attempt counts
        self._max_bytes = max_buffer_bytes
        self.rows_written = 0
        self.flushes = 0

    # ------------------------------------------------------------ create / open
    @classmethod
    def create(cls, path: str | Path, layout: Layout, sample, *, version: str, chunk: int | None = None) -> "Store":
        """Create a new store holding the inputs of ``sample`` (rows 0..N-1); fails if it exists.
        ``version``: the uqdrill version writing it (attribute ``uqdrill_version``)."""
        path = Path(path)
        if chunk is None:
            chunk = default_chunk_size(len(s.grid) for s in layout.series.values())
        ds, encoding = _dataset(layout, sample, chunk, version)
        path.parent.mkdir(parents=True, exist_ok=True)
        ds.to_zarr(path, mode="w-", compute=False, consolidated=False, zarr_format=3, encoding=encoding)
        return cls(path)

    @classmethod
    def open(cls, path: str | Path, *, writable: bool = True) -> "Store":
        return cls(path, writable=writable)

    # ------------------------------------------------------------ reading
    def read(self, name: str, sl: slice = slice(None)) -> np.ndarray:
        return np.asarray(self.group[name][sl])

    def status(self) -> np.ndarray:
        return self.read("status")

    def inputs(self) -> np.ndarray:
        """Every stored input, (n, d) in the order of ``input_names``."""
        if not self.input_names:
            return np.zeros((self.n, 0))
        return np.column_stack([self.read(k) for k in self.input_names])

    def unfinished(self, include_failed: bool = False) -> np.ndarray:
        """Indices (ascending) of the realisations still to run."""
        st = self.status()
        todo = st == Status.PENDING
        if include_failed:
            todo |= st == Status.FAILED
        return np.flatnonzero(todo).astype(np.int64)

    @property
    def series_lengths(self) -> dict[str, int]:
        return {k: int(self.group[k].shape[1]) for k in self.series_names}

    def last_block(self) -> int:
        """The most recent sampling block (0 at creation, +1 per extension; -1 for an empty store)."""
        return int(np.max(self.read("sample_block"))) if self.n else -1

    # ------------------------------------------------------------ attributes
    def json_attr(self, key: str, default: Any = None) -> Any:
        return json_attr(self.attrs, key, default)

    def set_json_attr(self, key: str, value: Any) -> None:
        self.set_attrs(**{key: json.dumps(value)})

    def set_attrs(self, **attrs: Any) -> None:
        self.group.attrs.update(attrs)
        self.attrs.update(attrs)

    # ------------------------------------------------------------ extension
    def extend(self, sample) -> None:
        """Grow every realisation array to ``sample.stop`` rows and write the new inputs."""
        self.flush(final=True)
        self._bufs.clear()
        g = self.group
        n0, n1 = self.n, sample.stop
        if sample.start != n0:
            raise ValueError(f"extension must start at {n0}, got {sample.start}")
        for name in g.array_keys():
            arr = g[name]
            dims = arr.metadata.dimension_names
            if dims and dims[0] == REALIZATION:
                arr.resize((n1,) + arr.shape[1:])
        # written in chunk-aligned pieces: the chunk that held the old end is rewritten whole
        lo = (n0 // self.chunk) * self.chunk
        keep = n0 - lo

        def write(name, new_values):
            old = np.asarray(g[name][lo:n0])
            g[name][lo:n1] = np.concatenate([old, np.asarray(new_values, dtype=old.dtype)]) if keep else new_values

        write(REALIZATION, np.arange(n0, n1, dtype=np.int64))
        for j, name in enumerate(self.input_names):
            write(name, sample.values[:, j])
        sampled = [m.name for m in SALTELLI_META if m.name in g.array_keys()]
        for name in ("replicate", "sample_block", *sampled, "status", "attempts"):
            write(name, _initial(name, n1 - n0, sample))
        self.n = n1

    # ------------------------------------------------------------ results
    def _bounds(self, c: int) -> slice:
        return slice(c * self.chunk, min((c + 1) * self.chunk, self.n))

    def _buf(self, c: int) -> dict[str, np.ndarray]:
        b = self._bufs.get(c)
        if b is None:
            sl = self._bounds(c)
            b = {}
            for v in self._result_vars:
                a = np.asarray(self.group[v][sl])
                b[v] = a.astype(object) if META_BY_NAME.get(v) and META_BY_NAME[v].dtype == "str" else a.copy()
            self._bufs[c] = b
        return b

    def add_attempt(self, indices: Iterable[int]) -> None:
        """Count a submission; written with the next flush of its chunk (it does not trigger one)."""
        for i in indices:
            c, r = divmod(int(i), self.chunk)
            self._buf(c)["attempts"][r] += 1
            self._soft.add(c)

    def record(self, i: int, status: int, qoi: np.ndarray | None, series: dict[str, np.ndarray] | None,
               error: str, wall_time: float, worker: str, finished_at: float, warning: str = "") -> None:
        """Buffer the result of realisation ``i`` (written by the next `flush`)."""
        c, r = divmod(int(i), self.chunk)
        b = self._buf(c)
        for j, k in enumerate(self.qoi_names):
            b[k][r] = np.nan if qoi is None else qoi[j]
        for k in self.series_names:
            row = None if series is None else series.get(k)
            b[k][r] = np.nan if row is None else row
        b["error"][r] = error[:MAX_ERROR_CHARS]
        if "warning" in b:
            b["warning"][r] = warning[:MAX_ERROR_CHARS]
        b["wall_time"][r] = wall_time
        b["worker"][r] = worker
        b["finished_at"][r] = finished_at
        b["status"][r] = status
        self._dirty.add(c)

    @property
    def dirty(self) -> bool:
        return bool(self._dirty)

    def flush(self, final: bool = False) -> int:
        """Rewrite every changed chunk (``final``: also those with only new attempt counts);
        returns the number of chunks written."""
        if not self._dirty and not (final and self._soft):
            return 0
        chunks = sorted(self._dirty | self._soft)
        for c in chunks:
            sl = self._bounds(c)
            b = self._bufs[c]
            for v in self._result_vars:  # status last
                self.group[v][sl] = b[v]
            self.rows_written += sl.stop - sl.start
        self._dirty.clear()
        self._soft.clear()
        self.flushes += 1
        self._trim()
        return len(chunks)

    def _trim(self) -> None:
        total = sum(a.nbytes for b in self._bufs.values() for a in b.values())
        if total <= self._max_bytes:
            return
        for c in list(self._bufs):
            if c not in self._dirty and c not in self._soft:
                del self._bufs[c]
