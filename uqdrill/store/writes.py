"""Writing to a store's disk: OS errors named, zarr's pending writes drained, every chunk written.

Shared by the store's creation (:mod:`uqdrill.store.creation`) and its writer
(:mod:`uqdrill.store.writer`).
"""

from __future__ import annotations

import contextlib
from typing import Iterator

from .errors import StoreWriteError

__all__ = ["os_message", "drain_zarr_io", "writing", "zarr_config"]


def os_message(exc: OSError) -> str:
    text = exc.strerror or str(exc) or type(exc).__name__
    return f"{text} ({exc.filename})" if getattr(exc, "filename", None) else text


def drain_zarr_io(timeout: float = 10.0) -> None:
    """Wait until the writes still under way in zarr's I/O loop are over. When one chunk write of a
    batch fails (ENOSPC), zarr raises at once but the batch's other writes go on, and each creates its
    folder again: what is removed right after the failure comes back (1.4 MB were seen left behind)."""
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


@contextlib.contextmanager
def writing(what: str, after: str) -> Iterator[None]:
    """Turn an OSError of a write (disk full, read-only file system) into a StoreWriteError."""
    try:
        yield
    except OSError as exc:
        raise StoreWriteError(f"{what} failed: {os_message(exc)}; {after}", exc) from exc


def zarr_config():
    """Every chunk is written, even one equal to the fill value (so that a missing chunk is damage)."""
    import zarr

    return zarr.config.set({"array.write_empty_chunks": True})
