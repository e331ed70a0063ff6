"""A store's creation, as one transaction: built beside its place, renamed into it.

The whole store is written in a directory next to it (``.<name>.creating-<host>-<pid>-<token>``)
and renamed into place: the rename is the commit point, so a store either exists complete (born
locked by its creator) or not at all; the remains of a killed creation are removed by the next
run. :meth:`uqdrill.store.writer.Store.create` is the way in; the layout of what is written is
the :class:`~uqdrill.store.schema.Layout`'s (docs/store-format.md).
"""

from __future__ import annotations

import json
import os
import platform
import shutil
import time
import uuid
from pathlib import Path
from typing import Any, Iterable

import numpy as np

from . import faults
from .errors import StoreError
from .lock import _pid_alive, describe_lock, read_lock, siblings
from .schema import META_BY_NAME, REALIZATION, Attr, Layout, Role
from .writes import drain_zarr_io, writing

__all__ = ["create_store", "default_chunk_size", "chunk_codecs", "creation_dataset", "check_store_parent"]

_TARGET_CHUNK_BYTES = 2 * 2**20


def lost_creation(path: Path, resume: bool) -> str:
    """The message of a creation that lost the race to another driver (which holds the new store's lock)."""
    info = read_lock(path)
    who = f" ({describe_lock(info)})" if info and not info.get("unreadable") else ""
    msg = (f"store {str(path)!r} was created meanwhile by another driver{who}, which is creating/running it; "
           f"this driver wrote nothing: wait for it to finish or check `uqdrill status {path}`")
    return msg if resume else msg + ", then continue the store with --resume"


def creating_dir(store: Path, token: str) -> Path:
    """Where a new store is built before it is renamed into place: next to it, named by the
    host and pid of its creator (so that the remains of a killed creation are recognised)."""
    return store.parent / f".{store.name}.creating-{platform.node()}-{os.getpid()}-{token[:8]}"


def remove_creation(tmp: Path) -> None:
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


def _creator_gone(name: str, prefix: str, mtime: float) -> bool:
    rest = name[len(prefix):]
    try:
        host, pid, _ = rest.rsplit("-", 2)
        pid_i = int(pid)
    except ValueError:
        return time.time() - mtime > 3600
    if host == platform.node():
        return not _pid_alive(pid_i) or pid_i == os.getpid()
    return time.time() - mtime > 3600  # another host: an hour without being renamed


def remove_stale_creations(store: Path, echo=None) -> None:
    """Remove the remains of creations of ``store`` killed before their rename (``.<name>.creating-*``)
    whose process is gone."""
    for p, mtime in siblings(store, "creating"):
        if _creator_gone(p.name, f".{store.name}.creating-", mtime):
            shutil.rmtree(p, ignore_errors=True)
            if echo is not None:
                echo(f"removed the remains of an interrupted creation of {store} ({p.name})")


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


def creation_dataset(layout: Layout, sample, chunk: int, version: str):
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
        if layout.descriptions.get(name):
            attrs = {**attrs, "description": layout.descriptions[name]}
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
            add(m.name, (REALIZATION,), m.new_rows(n, sample), dict(m.attrs), fill=False)
    ds = xr.Dataset(data, coords=coords)
    ds.attrs.update(layout.attrs(chunk, version, time.strftime("%Y-%m-%dT%H:%M:%S%z")))
    ds.attrs[Attr.BLOCKS] = json.dumps([[0, n]])
    return ds, encoding


def create_store(path: Path, layout: Layout, sample, *, chunk: int, version: str, lock=None, echo=None,
                 resume: bool = False) -> None:
    """Write a new store at ``path`` (checked not to exist) holding the inputs of ``sample``."""
    with writing(f"creating the store {path}", "nothing was written; free space (or choose another "
                                                "--store) and run again"):
        ds, encoding = creation_dataset(layout, sample, chunk, version)  # in memory: nothing is written yet
        made = [p for p in (path.parent, *path.parent.parents) if not p.exists()]  # folders this creation makes
        try:
            path.parent.mkdir(parents=True, exist_ok=True)
        except BaseException:
            remove_folders(made)
            raise
        remove_stale_creations(path, echo)
        tmp = creating_dir(path, uuid.uuid4().hex)
        try:
            with faults.phase("create"):
                ds.to_zarr(tmp, mode="w-", compute=False, consolidated=False, zarr_format=3, encoding=encoding,
                           write_empty_chunks=True)
                if lock is not None:
                    lock.write_into(tmp)
                faults.point("create.rename")
                try:
                    os.rename(tmp, path)  # the commit point
                except OSError as exc:
                    if path.exists():
                        raise StoreError(lost_creation(path, resume)) from None
                    raise exc
                faults.point("create.renamed")
        except BaseException:
            if lock is not None:
                lock.held = False
            remove_creation(tmp)
            remove_folders(made)
            raise


def remove_folders(made: list[Path]) -> None:
    """Remove the (empty) parent folders a failed creation made, deepest first."""
    for p in made:
        try:
            p.rmdir()
        except OSError:
            return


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


def __getattr__(name: str):
    if name == "initial_rows":  # what a new row holds is the meta variable's own rule: defined beside it
        import warnings

        warnings.warn("uqdrill.store.creation.initial_rows(name, n, sample) is "
                      "uqdrill.store.schema.META_BY_NAME[name].new_rows(n, sample)", DeprecationWarning, stacklevel=2)
        return lambda name, n, sample: META_BY_NAME[name].new_rows(n, sample)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
