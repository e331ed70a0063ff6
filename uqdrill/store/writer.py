"""The study store as its one writer sees it: :class:`Store` (layout: docs/store-format.md).

Only the driver writes, holding the store's lock (:mod:`uqdrill.store.lock`). Every change
of the store's shape is a transaction:

* **creation** (:mod:`uqdrill.store.creation`) builds the whole store in a directory next to it
  and renames it into place: the rename is the commit point;
* **extension** first writes the attribute ``uqdrill_transaction`` (from, to), then resizes
  every realisation array and writes the new inputs, then commits by rewriting the group
  attributes once without it (and with the new ``sample_blocks``). A store opened with a
  transaction pending reads as its committed size, and the next writer rolls the extension
  back (:meth:`Store.recover`): shrinking the arrays deletes the new chunks.

Results are written with region writes on whole chunks along ``realization``, from the
chunks held in memory (:mod:`uqdrill.store.buffer`), ``status`` last. zarr's LocalStore writes each chunk atomically (temporary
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
import time
from pathlib import Path
from typing import Any, Iterable

import numpy as np

from . import faults, provenance
from .errors import StoreError, StoreWriteError
from .buffer import MAX_ERROR_CHARS, ResultBuffer
from .creation import check_store_parent, chunk_codecs, create_store, default_chunk_size
from .writes import os_message as _os_message, writing, zarr_config as _zarr_config
from .schema import (DESIGN_META, FORMAT_VERSION, META, REALIZATION, REPLICATE_META, SALTELLI_META, Attr, Layout,
                     Status, json_attr)

__all__ = ["Store", "default_chunk_size", "MAX_ERROR_CHARS", "chunk_codecs", "writing", "check_store_parent"]

#: written for every result, in this order after the quantities and series: status last, so a
#: chunk whose status says ok has its values written before it
_RESULT_META = ("error", "warning", "wall_time", "worker", "environment", "attempts", "finished_at", "status")
#: meta variables a store written before they existed may lack (read as their initial value)
_OPTIONAL_META = ("warning", "environment")
#: meta variables that are not results: written whole at creation and at each extension
_ROW_META = tuple(m for m in META + SALTELLI_META + DESIGN_META + REPLICATE_META
                  if not m.is_result)  # those present in a store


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
        self.buffer = ResultBuffer(self.chunk, self._result_vars, lambda v, sl: self._arr(v)[sl], max_buffer_bytes)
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
        create_store(path, layout, sample, chunk=chunk, version=version, lock=lock, echo=echo, resume=resume)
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
        envs = provenance.noted(self.json_attr(Attr.ENVIRONMENTS, {}), kind, info, host)
        if envs is not None:
            self.set_json_attr(Attr.ENVIRONMENTS, envs)
        return envs is not None

    def set_attrs(self, **attrs: Any) -> None:
        self._put_attrs(attrs)

    def _put_attrs(self, changes: dict[str, Any], remove: Iterable[str] = ()) -> None:
        """Rewrite the group attributes once (one atomic write of the group's zarr.json) from this copy:
        never once another driver took the lock over (its attributes would be written back)."""
        self._still_held()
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

    def _still_held(self) -> None:
        """Before every write: :class:`~uqdrill.store.errors.StoreLockLost` once another driver took the
        lock over (:meth:`StoreLock.check <uqdrill.store.lock.StoreLock.check>`); no lock, no check."""
        if self.lock is not None:
            self.lock.check()

    # ------------------------------------------------------------ transactions
    def recover(self, echo=None) -> bool:
        """Roll back an interrupted extension (needs the lock); True if there was one."""
        txn = self.transaction
        if not txn:
            return False
        self._still_held()  # the extension may be the new holder's, made after it rolled this one back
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
        self.buffer.drop()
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
            self._still_held()  # a driver stalled mid-extension and taken over writes no more rows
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
                    self._still_held()
                    arr = self._arr(name)
                    arr.resize((n1,) + tuple(arr.shape[1:]))
                    faults.point("extend.resized", name)
                write(REALIZATION, np.arange(n0, n1, dtype=np.int64))
                for j, name in enumerate(self.input_names):
                    write(name, sample.values[:, j])
                for j, name in enumerate(self.design_names):
                    write(name, sample.design[:, j])
                for m in _ROW_META:
                    if m.name in self._present:
                        write(m.name, m.new_rows(n1 - n0, sample))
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
    def chunk_rows(self, c: int) -> slice:
        """The realisations of row chunk ``c``."""
        return self.buffer.rows(c, self.n)

    def add_attempt(self, indices: Iterable[int]) -> None:
        """Count a submission; written with the next flush of its chunk (it does not trigger one)."""
        for i in indices:
            self.buffer.add_attempt(i, self.n)

    def record(self, i: int, status: int, qoi: np.ndarray | None, series: dict[str, np.ndarray] | None,
               error: str, wall_time: float, worker: str, finished_at: float, warning: str = "",
               environment: str = "") -> None:
        """Buffer the result of realisation ``i`` (written by the next `flush`)."""
        self.buffer.record(i, self.n, self.qoi_names, self.series_names, status, qoi, series, error, wall_time,
                           worker, finished_at, warning, environment)

    @property
    def dirty(self) -> bool:
        return self.buffer.dirty

    def flush(self, final: bool = False) -> int:
        """Rewrite every changed chunk (``final``: also those with only new attempt counts);
        returns the number of chunks written."""
        chunks = self.buffer.to_write(final)
        if not chunks:
            return 0
        self._still_held()
        with faults.phase("flush"), writing(
                f"writing results to {self.path}",
                "the realisations written before are in the store; free space and continue with --resume"):
            for c in chunks:
                sl = self.chunk_rows(c)
                b = self.buffer.values(c)
                for v in self._result_vars:  # status last
                    faults.point("flush.write", f"{v}:{c}")
                    self._arr(v)[sl] = b[v]
                self.buffer.written(c)
                self.rows_written += sl.stop - sl.start
        self.flushes += 1
        self.buffer.trim()
        return len(chunks)

    # ------------------------------------------------------------ repairs (uqdrill.store.verify)
    def reset_rows(self, c: int, rewrite: dict[str, np.ndarray] | None = None) -> None:
        """Make every realisation of row chunk ``c`` pending again: ``status`` 0 first, then every
        result variable rewritten empty (NaN, ""), ``attempts`` kept where readable. ``rewrite``:
        regenerated values of damaged input-side arrays of the chunk (written before)."""
        self._still_held()
        sl = self.chunk_rows(c)
        k = sl.stop - sl.start
        self.buffer.drop(c)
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
        self._still_held()
        with faults.phase("repair"), writing(f"repairing {self.path}", "free space and run again"):
            self._arr(name)[:] = values
