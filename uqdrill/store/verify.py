"""Reading every chunk of a store back: damaged (checksum mismatch, undecodable) or missing chunks.

``uqdrill status --verify`` prints what :func:`verify` finds; ``uqdrill run --resume`` runs it
first and makes the realisations of every damaged row chunk pending again (their inputs
regenerated from the study where an input chunk is damaged), so that they are run again.

What counts as missing follows the store format (docs/store-format.md): in format 2 every
chunk is written (also one equal to the fill value), so a missing chunk is damage, except a
chunk of a result variable whose realisations are all pending (never written yet). In format
1 chunks equal to the fill value were not written: a missing chunk is damage only for arrays
whose fill value is NaN that must hold numbers there (inputs, grids; results of a chunk with an
ok realisation). Format-1 chunks carry no checksum, so a flipped byte is found only when it
makes the chunk undecodable.
"""

from __future__ import annotations

import itertools
import math
import time
from dataclasses import dataclass, field

import numpy as np

from .schema import META_BY_NAME, REALIZATION, Role, Status
from .writer import Store

__all__ = ["Damage", "VerifyReport", "verify", "damage_error"]


@dataclass(frozen=True)
class Damage:
    """One damaged chunk."""

    name: str  # the variable
    chunk: tuple[int, ...]  # chunk coordinates
    rows: tuple[int, int] | None  # realisations [start, stop) of a chunk along `realization`
    kind: str  # "corrupt" or "missing"
    detail: str = ""

    def line(self) -> str:
        where = f"realisations {self.rows[0]}-{self.rows[1] - 1}" if self.rows else "the whole coordinate"
        what = "missing (the chunk file is gone)" if self.kind == "missing" else f"unreadable: {self.detail}"
        return f"{self.name} chunk {'.'.join(map(str, self.chunk))} ({where}): {what}"


@dataclass
class VerifyReport:
    path: str
    format: int
    n: int
    arrays: int = 0
    chunks: int = 0
    seconds: float = 0.0
    damage: list[Damage] = field(default_factory=list)

    @property
    def ok(self) -> bool:
        return not self.damage

    def row_chunks(self) -> list[int]:
        """Row chunks (index along ``realization``) with any damage."""
        return sorted({d.chunk[0] for d in self.damage if d.rows is not None})

    def rows_affected(self, chunk_size: int) -> int:
        return sum(min((c + 1) * chunk_size, self.n) - c * chunk_size for c in self.row_chunks())

    def summary(self) -> str:
        head = (f"verify: read {self.chunks} chunks of {self.arrays} arrays of {self.path} in {self.seconds:.2g} s "
                f"(store format {self.format}{', CRC-32C checksums' if self.format >= 2 else ', no checksums'}): ")
        return head + ("no damage" if self.ok else f"{len(self.damage)} damaged chunk(s)")

    def as_dict(self) -> dict:
        return {"path": self.path, "format": self.format, "n": self.n, "arrays": self.arrays, "chunks": self.chunks,
                "seconds": self.seconds, "ok": self.ok,
                "damage": [{"name": d.name, "chunk": list(d.chunk), "rows": list(d.rows) if d.rows else None,
                            "kind": d.kind, "detail": d.detail} for d in self.damage]}


def _placeholder(store: Store, name: str, role: str | None) -> bool:
    """Result arrays whose chunks are written only when a result arrives."""
    if role in (Role.QOI.value, Role.SERIES.value):
        return True
    m = META_BY_NAME.get(name)
    return bool(m is not None and m.is_result)


def _status_chunks(store: Store) -> dict[int, np.ndarray | None]:
    """Status of each row chunk (None where the status chunk cannot be read)."""
    out: dict[int, np.ndarray | None] = {}
    arr = store._arr("status")
    for c in range(math.ceil(store.n / store.chunk)):
        sl = store.chunk_rows(c)
        try:
            out[c] = np.asarray(arr[sl])
        except Exception:
            out[c] = None
    return out


def verify(store: Store) -> VerifyReport:
    """Read every chunk of ``store`` (committed rows only) and list the damaged or missing ones."""
    t0 = time.perf_counter()
    rep = VerifyReport(path=str(store.path), format=store.format, n=store.n)
    status = _status_chunks(store)
    for name in sorted(store._present):
        arr = store._arr(name)
        dims = arr.metadata.dimension_names or ()
        along = bool(dims) and dims[0] == REALIZATION
        role = arr.attrs.get("role")
        placeholder = along and _placeholder(store, name, role)
        fill = arr.metadata.fill_value
        nan_fill = isinstance(fill, (float, np.floating)) and math.isnan(float(fill))
        shape = tuple(arr.shape)
        if along:
            shape = (store.n,) + shape[1:]
        chunks = tuple(arr.chunks)
        rep.arrays += 1
        ranges = [range(math.ceil(s / c)) if s else range(0) for s, c in zip(shape, chunks)]
        for coords in itertools.product(*ranges):
            sel = tuple(slice(i * c, min((i + 1) * c, s)) for i, c, s in zip(coords, chunks, shape))
            rows = (sel[0].start, sel[0].stop) if along else None
            key = arr.metadata.encode_chunk_key(coords)
            if not (store.path / name / key).is_file():
                st = status.get(coords[0]) if along else None
                if placeholder:
                    if st is None:
                        damaged = True
                    elif store.format >= 2:
                        damaged = bool(np.any(st != Status.PENDING))
                    else:
                        damaged = bool(np.any(st == Status.OK))
                else:
                    damaged = store.format >= 2 or nan_fill
                if damaged:
                    rep.damage.append(Damage(name, coords, rows, "missing"))
                continue
            rep.chunks += 1
            try:
                np.asarray(arr[sel])
            except Exception as exc:  # checksum mismatch (ValueError), undecodable (zstd RuntimeError), ...
                rep.damage.append(Damage(name, coords, rows, "corrupt", f"{type(exc).__name__}: {exc}"[:300]))
    rep.seconds = time.perf_counter() - t0
    return rep


_DAMAGE_HINTS = ("checksum", "zstd", "decompress", "Decompression", "codec", "frame", "corrupt")


def damage_error(exc: BaseException, path) -> ValueError | None:
    """A one-line error for an exception raised while reading a damaged chunk (None: another error)."""
    text = f"{type(exc).__name__}: {exc}"
    if isinstance(exc, (ValueError, RuntimeError, OSError)) and any(h in text for h in _DAMAGE_HINTS):
        return ValueError(f"store {str(path)!r} has a damaged chunk ({text[:200]}); `uqdrill status --verify "
                          f"{path}` lists the damaged chunks and `uqdrill run STUDY.py --resume` runs their "
                          "realisations again")
    return None
