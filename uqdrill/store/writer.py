"""The study store as its one writer sees it: :class:`Store` (layout: docs/store-format.md).

Only the driver writes, holding the store's lock (:mod:`uqdrill.store.lock`). Every change
of the store's shape is a transaction:

* **creation** builds the whole store in a directory next to it
  (``.<name>.creating-<host>-<pid>-<token>``) and renames it into place: the rename is the
  commit point, so a store either exists complete (born locked by its creator) or not at all;
  the remains of a killed creation are removed by the next run;
* **extension** first writes the attribute ``uqdrill_transaction`` (from, to), then resizes
  every realisation array and writes the new inputs, then commits by rewriting the group
  attributes once without it (and with the new ``sample_blocks``). A store opened with a
  transaction pending reads as its committed size, and the next writer rolls the extension
  back (:meth:`Store.recover`): shrinking the arrays deletes the new chunks.

Results are written with region writes on whole chunks along ``realization``: the store
keeps the chunks it is filling in memory and rewrites a whole chunk (every result variable,
``status`` last) when it changed. zarr's LocalStore writes each chunk atomically (temporary
file + rename), so a killed driver leaves every chunk either old or new. Chunks of stores of
format 2 carry a CRC-32C checksum; :mod:`uqdrill.store.verify` reads them all back.
"""

from __future__ import annotations

import contextlib
import errno
import itertools
import json
import os
import platform
import shutil
import time
import uuid
from pathlib import Path
from typing import Any, Iterable, Iterator

import numpy as np

from . import faults
from .errors import StoreError, StoreWriteError
from .lock import creating_dir, remove_stale_siblings
from .schema import (
    FORMAT_VERSION,
    META,
    META_BY_NAME,
    REALIZATION,
    DESIGN_META,
    REPLICATE_META,
    SALTELLI_META,
    Attr,
    Layout,
    Role,
    Status,
    json_attr,
)

__all__ = ["Store", "default_chunk_size", "MAX_ERROR_CHARS", "chunk_codecs", "writing", "check_store_parent"]

_TARGET_CHUNK_BYTES = 2 * 2**20
MAX_ERROR_CHARS = 4000
#: written for every result, in this order after the quantities and series: status last, so a
#: chunk whose status says ok has its values written before it
_RESULT_META = ("error", "warning", "wall_time", "worker", "environment", "attempts", "finished_at", "status")
#: meta variables a store written before they existed may lack (read as their initial value)
_OPTIONAL_META = ("warning", "environment")
#: meta variables that are not results: written whole at creation and at each extension
_ROW_META = tuple(m.name for m in META + SALTELLI_META + DESIGN_META + REPLICATE_META
                  if not m.is_result)  # those present in a store


def default_chunk_size(series_lengths: Iterable[int] = ()) -> int:
    """Rows per chunk along ``realization``: 512 for scalars, fewer for long series
    (about 2 MiB per series chunk), at least 16, a power of 2."""
    longest = max([1, *series_lengths])
    rows = _TARGET_CHUNK_BYTES // (8 * longest)
    rows = int(min(512, max(16, rows)))
    return 1 << (rows.bit_length() - 1)


def chunk_codecs() -> tuple:
    """The bytes-to-bytes codecs of every array of a new store: zstd, then a CRC-32C checksum
    of the compressed chunk (format 2)."""
    from zarr.codecs import Crc32cCodec, ZstdCodec

    return (ZstdCodec(level=0), Crc32cCodec())


def _dataset(layout: Layout, sample, chunk: int, version: str):
    """The xarray Dataset that creates the store (results as lazy fill values)."""
    import dask.array as da
    import xarray as xr

    n = len(sample.values)
    units = layout.units
    coords: dict[str, Any] = {REALIZATION: (REALIZATION, np.arange(n, dtype=np.int64),
                                            {"long_name": "realisation index"})}
    encoding: dict[str, dict] = {REALIZATION: {"chunks": (chunk,), "compressors": chunk_codecs()}}
    for s in layout.series.values():
        if s.dim not in coords:
            coords[s.dim] = (s.dim, np.asarray(s.grid, dtype=np.float64),
                             {"units": units[s.dim]} if units.get(s.dim) else {})
            encoding[s.dim] = {"compressors": chunk_codecs()}
    data: dict[str, Any] = {}

    def add(name, dims, values, attrs, fill=True):
        if units.get(name) and "units" not in attrs:
            attrs = {**attrs, "units": units[name]}
        data[name] = (dims, values, attrs)
        encoding[name] = {"chunks": (chunk,) + tuple(np.shape(values)[1:]), "compressors": chunk_codecs()}
        if not fill:
            encoding[name]["fill_value"] = None

    def placeholder(*shape):  # never computed: its chunks stay unwritten (fill value NaN)
        return da.full(shape, np.nan, chunks=(chunk,) + shape[1:], dtype=np.float64)

    for j, k in enumerate(layout.input_names):
        add(k, (REALIZATION,), sample.values[:, j].astype(np.float64),
            {"role": Role.INPUT.value, "long_name": f"random input {k}"})
    if layout.design is not None:  # the design variables: columns of the row, like the inputs
        for j, k in enumerate(layout.design.names):
            add(k, (REALIZATION,), np.asarray(sample.design[:, j], dtype=np.float64),
                {"role": Role.DESIGN.value, "long_name": f"design variable {k} (the value of the row's design point)"})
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
    ds.attrs[Attr.BLOCKS] = json.dumps([[0, n]])
    return ds, encoding


def _initial(name: str, n: int, sample) -> np.ndarray:
    """New rows of a meta variable that is not a result."""
    m = META_BY_NAME[name]
    if m.initial == "sample":
        return np.asarray(getattr(sample, m.sample_field), dtype=m.dtype)
    return m.full(n)


def _os_message(exc: OSError) -> str:
    text = exc.strerror or str(exc) or type(exc).__name__
    return f"{text} ({exc.filename})" if getattr(exc, "filename", None) else text


def drain_zarr_io(timeout: float = 10.0) -> None:
    """Wait until the writes still under way in zarr's I/O loop are over. When one chunk write of a
    batch fails (ENOSPC), zarr raises at once but the batch's other writes go on, and each creates its
    folder again: what is removed right after the failure comes back (1.4 MB left behind, issue 24)."""
    import asyncio

    try:
        from zarr.core import sync as zsync
    except ImportError:  # pragma: no cover
        return
    loop = zsync.loop[0]
    if loop is None or not loop.is_running() or loop.is_closed():
        return

    async def others_done():
        me = asyncio.current_task()
        others = [t for t in asyncio.all_tasks() if t is not me and not t.done()]
        if others:
            await asyncio.wait(others, timeout=timeout)

    with contextlib.suppress(Exception):
        asyncio.run_coroutine_threadsafe(others_done(), loop).result(timeout + 1.0)


def _remove_creation(tmp: Path) -> None:
    """Remove a failed creation's directory once no write into it is under way, so that "nothing
    was written" is true."""
    drain_zarr_io()
    for _ in range(20):
        shutil.rmtree(tmp, ignore_errors=True)
        if not tmp.exists():
            time.sleep(0.05)  # a write still in a worker thread of zarr would show up again
            if not tmp.exists():
                return
        drain_zarr_io(1.0)


def _remove_folders(made: list[Path]) -> None:
    """Remove the (empty) parent folders a failed creation made, deepest first."""
    for p in made:
        try:
            p.rmdir()
        except OSError:
            return


def _lost_creation(path: Path, resume: bool) -> str:
    """The message of a creation that lost the race to another driver (which holds the new store's lock)."""
    from .lock import describe_lock, read_lock

    info = read_lock(path)
    who = f" ({describe_lock(info)})" if info and not info.get("unreadable") else ""
    msg = (f"store {str(path)!r} was created meanwhile by another driver{who}, which is creating/running it; "
           f"this driver wrote nothing: wait for it to finish or check `uqdrill status {path}`")
    return msg if resume else msg + ", then continue the store with --resume"


def check_store_parent(path: str | Path) -> None:
    """Refuse a store path below something that is not a folder (``--store somefile/x.zarr``),
    naming it, before anything is written (it used to fail as a write error: "free space")."""
    path = Path(path)
    for up in path.parents:
        if up.is_dir():
            return
        if up.exists() or up.is_symlink():
            kind = "a file" if up.is_file() else ("a broken symbolic link" if not up.exists() else "not a folder")
            raise ValueError(f"store path {str(path)!r}: {str(up)!r} is {kind}, not a folder, so the store cannot "
                             "be made below it; choose another --store")


@contextlib.contextmanager
def writing(what: str, after: str) -> Iterator[None]:
    """Turn an OSError of a write (disk full, read-only file system) into a StoreWriteError."""
    try:
        yield
    except OSError as exc:
        raise StoreWriteError(f"{what} failed: {_os_message(exc)}; {after}", exc) from exc


def _zarr_config():
    """Every chunk is written, even one equal to the fill value (so that a missing chunk is damage)."""
    import zarr

    return zarr.config.set({"array.write_empty_chunks": True})


class Store:
    """A study store: its layout and attributes, and the only way to write it.

    ``Store.create`` writes a new store, ``Store.open`` opens an existing one; ``recover``
    rolls back an interrupted extension, ``extend`` grows the store, ``record`` /
    ``add_attempt`` buffer results per chunk and ``flush`` rewrites the changed chunks;
    ``reset_rows`` makes realisations pending again (damaged chunks).
    """

    def __init__(self, path: str | Path, *, writable: bool = True, max_buffer_bytes: int = 256 * 2**20):
        self.path = Path(path)
        self.writable = writable
        from .lock import broken_lock

        broken = broken_lock(self.path)  # before zarr reads every member's metadata
        if broken:
            raise ValueError(broken)
        self._open_group()
        a = dict(self.group.attrs)
        if Attr.STUDY_HASH not in a:
            raise ValueError(f"{self.path} is a zarr store but not a uqdrill study store "
                             f"(no {Attr.STUDY_HASH} attribute)")
        fmt = a.get(Attr.FORMAT, 1)  # every store uqdrill writes says; one without the attribute predates format 2
        if not isinstance(fmt, int) or fmt > FORMAT_VERSION:
            raise ValueError(f"{self.path} has store format {fmt!r}; this uqdrill reads format "
                             f"{FORMAT_VERSION} and older: upgrade uqdrill to continue it")
        self.format = int(fmt)
        self.attrs = a
        self.study_hash: str = a[Attr.STUDY_HASH]
        self.study_dict: dict = json_attr(a, Attr.STUDY, {})
        self.input_names: list[str] = json_attr(a, Attr.INPUT_NAMES, [])
        self.qoi_names: list[str] = json_attr(a, Attr.QOI_NAMES, [])
        self.series_names: list[str] = json_attr(a, Attr.SERIES_NAMES, [])
        design = json_attr(a, Attr.DESIGN, None)
        #: the design variables of an optimisation store (columns of each row), [] otherwise
        self.design_names: list[str] = list(design.get("variables", [])) if isinstance(design, dict) else []
        self.chunk = int(a[Attr.CHUNK_SIZE])
        try:
            present = set(self.group.array_keys())
        except ValueError as exc:  # the metadata of a member is not JSON (zarr reads them all)
            from .lock import broken_lock

            raise ValueError(broken_lock(self.path)
                             or f"{self.path}: the metadata of an array is unreadable ({type(exc).__name__}: {exc})"
                             ) from None
        if "status" not in present:
            raise StoreError(f"{self.path} is a damaged study store: it has no 'status' array")
        self.transaction: dict | None = json_attr(a, Attr.TRANSACTION)
        # a pending extension: the store is its committed size until `recover` rolls it back
        self.n = int(self.transaction["n_from"]) if self.transaction else int(self._arr("status").shape[0])
        self._result_vars = [*self.qoi_names, *self.series_names,
                             *(v for v in _RESULT_META if v in present or v not in _OPTIONAL_META)]
        self._present = present
        self._bufs: dict[int, dict[str, np.ndarray]] = {}
        self._dirty: set[int] = set()  # chunks with new results
        self._soft: set[int] = set()  # chunks with only new attempt counts
        self._max_bytes = max_buffer_bytes
        self.rows_written = 0
        self.flushes = 0
        self.lock = None  # the StoreLock held by the driver (checked at each flush)

    def _open_group(self) -> None:
        import zarr

        try:
            with _zarr_config():
                self.group = zarr.open_group(self.path, mode="r+" if self.writable else "r", zarr_format=3)
        except OSError as exc:
            raise StoreError(f"cannot open the store {self.path}: {_os_message(exc)}") from None
        except Exception as exc:
            from .lock import broken_lock

            raise ValueError(broken_lock(self.path)
                             or f"{self.path} is not a zarr v3 study store ({type(exc).__name__}: {exc})") from None
        self._arrays: dict[str, Any] = {}

    def _arr(self, name: str):
        """The zarr array ``name``, opened to write every chunk (also those equal to the fill value)."""
        a = self._arrays.get(name)
        if a is None:
            with _zarr_config():
                a = self.group[name]
            self._arrays[name] = a
        return a

    def realization_arrays(self) -> list[str]:
        """Names of every array along ``realization`` (the coordinate included)."""
        out = []
        for name in sorted(self._present):
            dims = self._arr(name).metadata.dimension_names
            if dims and dims[0] == REALIZATION:
                out.append(name)
        return out

    # ------------------------------------------------------------ create / open
    @classmethod
    def create(cls, path: str | Path, layout: Layout, sample, *, version: str, chunk: int | None = None,
               lock=None, echo=None, resume: bool = False) -> "Store":
        """Create a new store holding the inputs of ``sample`` (rows 0..N-1); fails if it exists.
        ``version``: the uqdrill version writing it (attribute ``uqdrill_version``); ``lock``: a
        :class:`~uqdrill.store.lock.StoreLock` the new store is born with."""
        path = Path(path)
        if path.exists():
            raise FileExistsError(f"store {str(path)!r} already exists")
        check_store_parent(path)
        if chunk is None:
            chunk = default_chunk_size(len(s.grid) for s in layout.series.values())
        with writing(f"creating the store {path}", "nothing was written; free space (or choose another "
                                                    "--store) and run again"):
            made = [p for p in (path.parent, *path.parent.parents) if not p.exists()]  # folders this creation makes
            try:
                path.parent.mkdir(parents=True, exist_ok=True)
            except BaseException:
                _remove_folders(made)
                raise
            remove_stale_siblings(path, "creating", echo)
            tmp = creating_dir(path, uuid.uuid4().hex)
            try:
                with faults.phase("create"):
                    ds, encoding = _dataset(layout, sample, chunk, version)
                    ds.to_zarr(tmp, mode="w-", compute=False, consolidated=False, zarr_format=3, encoding=encoding,
                               write_empty_chunks=True)
                    if lock is not None:
                        lock.write_into(tmp)
                    faults.point("create.rename")
                    try:
                        os.rename(tmp, path)  # the commit point
                    except OSError as exc:
                        if path.exists():
                            raise StoreError(_lost_creation(path, resume)) from None
                        raise exc
                    faults.point("create.renamed")
            except BaseException:
                if lock is not None:
                    lock.held = False
                _remove_creation(tmp)
                _remove_folders(made)
                raise
        if lock is not None:
            lock.held = True
        return cls(path)

    @classmethod
    def open(cls, path: str | Path, *, writable: bool = True) -> "Store":
        return cls(path, writable=writable)

    # ------------------------------------------------------------ reading
    def read(self, name: str, sl: slice | None = None) -> np.ndarray:
        """Rows ``sl`` (default: every committed row) of variable ``name``."""
        return np.asarray(self._arr(name)[slice(0, self.n) if sl is None else sl])

    def status(self) -> np.ndarray:
        return self.read("status")

    def inputs(self) -> np.ndarray:
        """Every stored input, (n, d) in the order of ``input_names``."""
        if not self.input_names:
            return np.zeros((self.n, 0))
        return np.column_stack([self.read(k) for k in self.input_names])

    def model_inputs(self) -> np.ndarray:
        """What the model receives per row: the random inputs, then the design variables (n, d + p)."""
        names = [*self.input_names, *self.design_names]
        if not names:
            return np.zeros((self.n, 0))
        return np.column_stack([self.read(k) for k in names])

    def unfinished(self, include_failed: bool = False) -> np.ndarray:
        """Indices (ascending) of the realisations still to run."""
        st = self.status()
        todo = st == Status.PENDING
        if include_failed:
            todo |= st == Status.FAILED
        return np.flatnonzero(todo).astype(np.int64)

    @property
    def series_lengths(self) -> dict[str, int]:
        return {k: int(self._arr(k).shape[1]) for k in self.series_names}

    def last_block(self) -> int:
        """The most recent sampling block (0 at creation, +1 per extension; -1 for an empty store)."""
        return int(np.max(self.read("sample_block"))) if self.n else -1

    def blocks(self) -> list[tuple[int, int]]:
        """``(start, stop)`` of every sampling block, in block order (attribute ``sample_blocks``;
        derived from ``sample_block`` for stores written before it existed)."""
        listed = self.json_attr(Attr.BLOCKS)
        if listed:
            return [(int(a), int(b)) for a, b in listed]
        sb = self.read("sample_block")
        out = []
        for b in range(int(sb.max()) + 1 if sb.size else 0):
            rows = np.flatnonzero(sb == b)
            if rows.size:
                out.append((int(rows[0]), int(rows[-1]) + 1))
        return out

    # ------------------------------------------------------------ attributes
    def json_attr(self, key: str, default: Any = None) -> Any:
        return json_attr(self.attrs, key, default)

    def set_json_attr(self, key: str, value: Any) -> None:
        self.set_attrs(**{key: json.dumps(value)})

    def note_environment(self, kind: str, info: dict, host: str) -> bool:
        """Add machine kind ``kind`` (and its host) to attribute ``environments``; True when that
        changed the store (a new kind or a new host: rare, so the attribute write is cheap)."""
        if not kind:
            return False
        envs = self.json_attr(Attr.ENVIRONMENTS, {})
        envs = envs if isinstance(envs, dict) else {}
        entry = envs.get(kind)
        if isinstance(entry, dict) and host in entry.get("hosts", []):
            return False
        if not isinstance(entry, dict):
            entry = {k: v for k, v in info.items() if k != "host"}
            entry["hosts"] = []
        entry["hosts"] = sorted({*entry.get("hosts", []), host})[:64]
        envs[kind] = entry
        self.set_json_attr(Attr.ENVIRONMENTS, envs)
        return True

    def set_attrs(self, **attrs: Any) -> None:
        self._put_attrs(attrs)

    def _put_attrs(self, changes: dict[str, Any], remove: Iterable[str] = ()) -> None:
        """Rewrite the group attributes once (one atomic write of the group's zarr.json)."""
        new = {k: v for k, v in self.attrs.items() if k not in set(remove)}
        new.update(changes)
        try:
            with writing(f"writing the attributes of {self.path}",
                          "free space and continue with --resume"):
                self.group.attrs.put(new)
        except BaseException:
            self._open_group()  # zarr cleared its copy of the attributes before the failed write
            raise
        self.attrs = new

    # ------------------------------------------------------------ transactions
    def recover(self, echo=None) -> bool:
        """Roll back an interrupted extension (needs the lock); True if there was one."""
        txn = self.transaction
        if not txn:
            return False
        n0, n1 = int(txn["n_from"]), int(txn["n_to"])
        with faults.phase("recover"), writing(f"rolling back the interrupted extension of {self.path}",
                                               "free space and run again"):
            # the extension's chunk files first: on a full disk that frees the space the metadata
            # rewrites below need (a resize writes zarr.json before it deletes chunks)
            for attempt in range(6):
                try:
                    for name in self.realization_arrays():
                        self._delete_chunks_beyond(name, n0)
                    for name in self.realization_arrays():
                        arr = self._arr(name)
                        if arr.shape[0] != n0:
                            arr.resize((n0,) + tuple(arr.shape[1:]))  # deletes the new chunks
                            faults.point("recover.resized", name)
                    break
                except OSError as exc:
                    # right after a failed extension, chunk writes still under way may fill the
                    # space the deletions freed: delete again once they are over
                    if exc.errno != errno.ENOSPC or attempt == 5:
                        raise
                    time.sleep(0.1 * (attempt + 1))
            self._put_attrs({}, remove=[Attr.TRANSACTION])
        self.transaction = None
        self.n = n0
        if echo is not None:
            echo(f"rolled back an interrupted extension of {self.path} from {n0} to {n1} realisations "
                 f"(started {txn.get('started', '?')} by pid {txn.get('pid', '?')} on {txn.get('host', '?')}); "
                 f"the store has its {n0} realisations as before")
        return True

    def _delete_chunks_beyond(self, name: str, n0: int) -> None:
        """Delete the chunk files of array ``name`` that hold only rows >= ``n0``."""
        arr = self._arr(name)
        n1 = int(arr.shape[0])
        ch = tuple(arr.chunks)
        first = -(-n0 // ch[0])
        rest = [range(-(-int(s) // c)) for s, c in zip(arr.shape[1:], ch[1:])]
        for c in range(first, -(-n1 // ch[0])):
            for coords in itertools.product(*rest):
                f = self.path / name / arr.metadata.encode_chunk_key((c, *coords))
                try:
                    f.unlink()
                except FileNotFoundError:
                    pass

    def extend(self, sample) -> None:
        """Grow every realisation array to ``sample.stop`` rows and write the new inputs (a
        transaction: complete, or rolled back by :meth:`recover`)."""
        if self.transaction:
            raise StoreError(f"{self.path}: an interrupted extension must be rolled back first")
        self.flush(final=True)
        self._bufs.clear()
        n0, n1 = self.n, sample.stop
        if sample.start != n0:
            raise ValueError(f"extension must start at {n0}, got {sample.start}")
        txn = {"op": "extend", "n_from": n0, "n_to": n1, "block": int(sample.block[0]) if len(sample.block) else 0,
               "started": time.strftime("%Y-%m-%dT%H:%M:%S%z"), "host": platform.node(), "pid": os.getpid()}
        names = self.realization_arrays()
        # written in chunk-aligned pieces: the chunk that held the old end is rewritten whole
        lo = (n0 // self.chunk) * self.chunk
        keep = n0 - lo

        def write(name, new_values):
            arr = self._arr(name)
            old = np.asarray(arr[lo:n0])
            new_values = np.asarray(new_values, dtype=old.dtype if old.dtype != object else object)
            arr[lo:n1] = np.concatenate([old, new_values]) if keep else new_values
            faults.point("extend.written", name)

        with faults.phase("extend"), writing(
                f"extending {self.path} from {n0} to {n1} realisations",
                f"the store keeps its {n0} realisations (the next run rolls the extension back); free space "
                "and run the same command again"):
            self._put_attrs({Attr.TRANSACTION: json.dumps(txn)})
            self.transaction = txn
            try:
                for name in names:
                    arr = self._arr(name)
                    arr.resize((n1,) + tuple(arr.shape[1:]))
                    faults.point("extend.resized", name)
                write(REALIZATION, np.arange(n0, n1, dtype=np.int64))
                for j, name in enumerate(self.input_names):
                    write(name, sample.values[:, j])
                for j, name in enumerate(self.design_names):
                    write(name, sample.design[:, j])
                for name in _ROW_META:
                    if name in self._present:
                        write(name, _initial(name, n1 - n0, sample))
                faults.point("extend.commit")
                blocks = [list(b) for b in self.blocks()] + [[n0, n1]]
                self._put_attrs({Attr.BLOCKS: json.dumps(blocks)}, remove=[Attr.TRANSACTION])  # the commit point
            except BaseException as exc:
                rolled = False
                with contextlib.suppress(BaseException):
                    rolled = self.recover()  # at once if it can; else the next run does it
                if rolled and isinstance(exc, OSError):
                    raise StoreWriteError(
                        f"extending {self.path} from {n0} to {n1} realisations failed: {_os_message(exc)}; rolled "
                        f"back at once: the store has its {n0} realisations and the extension's chunks are deleted; "
                        "free space and run the same command again", exc) from exc
                raise
            self.transaction = None
        faults.point("extend.committed")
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
                a = np.asarray(self._arr(v)[sl])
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
               error: str, wall_time: float, worker: str, finished_at: float, warning: str = "",
               environment: str = "") -> None:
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
        if "environment" in b:
            b["environment"][r] = environment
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
        if self.lock is not None:
            self.lock.check()
        chunks = sorted(self._dirty | self._soft)
        with faults.phase("flush"), writing(
                f"writing results to {self.path}",
                "the realisations written before are in the store; free space and continue with --resume"):
            for c in chunks:
                sl = self._bounds(c)
                b = self._bufs[c]
                for v in self._result_vars:  # status last
                    faults.point("flush.write", f"{v}:{c}")
                    self._arr(v)[sl] = b[v]
                self._dirty.discard(c)
                self._soft.discard(c)
                self.rows_written += sl.stop - sl.start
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

    # ------------------------------------------------------------ repairs (uqdrill.store.verify)
    def reset_rows(self, c: int, rewrite: dict[str, np.ndarray] | None = None) -> None:
        """Make every realisation of row chunk ``c`` pending again: ``status`` 0 first, then every
        result variable rewritten empty (NaN, ""), ``attempts`` kept where readable. ``rewrite``:
        regenerated values of damaged input-side arrays of the chunk (written before)."""
        sl = self._bounds(c)
        k = sl.stop - sl.start
        self._bufs.pop(c, None)
        self._dirty.discard(c)
        self._soft.discard(c)
        with faults.phase("repair"), writing(f"repairing {self.path}", "free space and run again"):
            self._arr("status")[sl] = np.zeros(k, dtype=np.int8)
            faults.point("repair.status", str(c))
            for name, values in (rewrite or {}).items():
                self._arr(name)[sl] = values
            for v in self._result_vars:
                if v == "status":
                    continue
                arr = self._arr(v)
                shape = (k,) + tuple(arr.shape[1:])
                if v == "attempts":
                    try:
                        values = np.asarray(arr[sl])
                    except Exception:
                        values = np.zeros(shape, dtype=np.int16)
                elif arr.dtype.kind in "fc":
                    values = np.full(shape, np.nan, dtype=arr.dtype)
                else:
                    values = np.full(shape, "", dtype=object)
                arr[sl] = values
                faults.point("repair.write", f"{v}:{c}")

    def rewrite_coordinate(self, name: str, values: np.ndarray) -> None:
        """Rewrite a grid coordinate (not along ``realization``) whole."""
        with faults.phase("repair"), writing(f"repairing {self.path}", "free space and run again"):
            self._arr(name)[:] = values
