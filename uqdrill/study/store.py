"""The study store: one zarr v3 group, read with xarray (layout: docs/store-format.md).

Only the driver writes. The store is created with xarray (``to_zarr(compute=False)``:
metadata, coordinates and the inputs; result chunks are never written until a result
arrives, so they read as their fill value). Results are then written with region
writes on whole chunks along ``realization`` through zarr: :class:`StoreWriter` keeps
the chunks it is filling in memory and rewrites a whole chunk (every result variable,
``status`` last) when it changed. zarr's LocalStore writes each chunk atomically
(temporary file + rename), so a killed driver leaves every chunk either old or new.
"""

from __future__ import annotations

import json
import math
import time
from pathlib import Path
from typing import Any, Iterable

import numpy as np

__all__ = [
    "FORMAT_VERSION",
    "PENDING",
    "OK",
    "FAILED",
    "STATUS_NAMES",
    "create_store",
    "extend_store",
    "open_existing",
    "StoreWriter",
    "StoreInfo",
    "status",
    "format_status",
    "default_chunk_size",
]

FORMAT_VERSION = 1
PENDING, OK, FAILED = 0, 1, 2
STATUS_NAMES = {PENDING: "pending", OK: "ok", FAILED: "failed"}
_TARGET_CHUNK_BYTES = 2 * 2**20
_MAX_ERROR_CHARS = 4000


def default_chunk_size(series_lengths: Iterable[int] = ()) -> int:
    """Rows per chunk along ``realization``: 512 for scalars, fewer for long series
    (about 2 MiB per series chunk), at least 16, a power of 2."""
    longest = max([1, *series_lengths])
    rows = _TARGET_CHUNK_BYTES // (8 * longest)
    rows = int(min(512, max(16, rows)))
    return 1 << (rows.bit_length() - 1)


def _result_variables(qoi_names, series_names) -> list[str]:
    # status last: a chunk whose status says ok has its values written before it
    return [*qoi_names, *series_names, "error", "wall_time", "worker", "attempts", "finished_at", "status"]


def _dataset(study, sample, chunk: int, version: str):
    """The xarray Dataset that creates the store (results as lazy fill values)."""
    import dask.array as da
    import xarray as xr

    n = len(sample.values)
    qois = study.qoi_names()
    specs = study.series_specs()
    units = study.output_units()
    coords: dict[str, Any] = {"realization": ("realization", np.arange(n, dtype=np.int64),
                                              {"long_name": "realisation index"})}
    for k, spec in specs.items():
        dim = spec["dim"]
        if dim not in coords:
            attrs = {"units": "s"} if (dim == "time" and study.is_drillstring) else {}
            if units.get(dim):
                attrs["units"] = units[dim]
            coords[dim] = (dim, np.asarray(spec["grid"], dtype=np.float64), attrs)
    data: dict[str, Any] = {}
    encoding: dict[str, dict] = {"realization": {"chunks": (chunk,)}}

    def add(name, dims, values, attrs, fill=None):
        data[name] = (dims, values, attrs)
        enc = {"chunks": (chunk,) + tuple(np.shape(values)[1:])}
        if fill is False:
            enc["fill_value"] = None
        encoding[name] = enc

    for j, k in enumerate(study.input_names):
        a = {"role": "input", "long_name": f"random input {k}"}
        if units.get(k):
            a["units"] = units[k]
        add(k, ("realization",), sample.values[:, j].astype(np.float64), a)
    for k in qois:
        a = {"role": "qoi", "long_name": f"quantity of interest {k}"}
        if units.get(k):
            a["units"] = units[k]
        add(k, ("realization",), da.full(n, np.nan, chunks=chunk, dtype=np.float64), a)
    for k, spec in specs.items():
        a = {"role": "series", "long_name": f"time series {k}" if spec["dim"] == "time" else f"series {k}"}
        if units.get(k):
            a["units"] = units[k]
        m = len(spec["grid"])
        add(k, ("realization", spec["dim"]), da.full((n, m), np.nan, chunks=(chunk, m), dtype=np.float64), a)
    add("status", ("realization",), np.zeros(n, dtype=np.int8),
        {"role": "meta", "long_name": "realisation status", "flag_values": [PENDING, OK, FAILED],
         "flag_meanings": "pending ok failed"}, fill=False)
    add("error", ("realization",), np.full(n, "", dtype=object),
        {"role": "meta", "long_name": "error of a failed realisation: first line 'Type: message', "
         "then a shortened traceback"}, fill=False)
    add("wall_time", ("realization",), da.full(n, np.nan, chunks=chunk, dtype=np.float64),
        {"role": "meta", "units": "s", "long_name": "seconds spent in the model call"})
    add("worker", ("realization",), np.full(n, "", dtype=object),
        {"role": "meta", "long_name": "address of the worker that ran the realisation"}, fill=False)
    add("attempts", ("realization",), np.zeros(n, dtype=np.int16),
        {"role": "meta", "long_name": "times the realisation was submitted"}, fill=False)
    add("replicate", ("realization",), sample.replicate.astype(np.int32),
        {"role": "meta", "long_name": "independent scrambled QMC replicate (-1: not QMC)"}, fill=False)
    add("sample_block", ("realization",), sample.block.astype(np.int32),
        {"role": "meta", "long_name": "sampling block: 0 at creation, +1 per extension"}, fill=False)
    add("finished_at", ("realization",), da.full(n, np.nan, chunks=chunk, dtype=np.float64),
        {"role": "meta", "units": "seconds since 1970-01-01T00:00:00", "calendar": "proleptic_gregorian", "long_name": "time the driver received the result"})
    ds = xr.Dataset({k: v for k, v in data.items()}, coords=coords)
    ds.attrs.update({
        "title": f"uqdrill study {study.name}",
        "uqdrill_store_format": FORMAT_VERSION,
        "uqdrill_study": study.to_json(indent=None),
        "uqdrill_study_hash": study.hash,
        "uqdrill_version": version,
        "study_name": study.name,
        "seed": study.seed,
        "sampling_rule": study.rule,
        "n_replicates": study.n_replicates,
        "input_names": json.dumps(list(study.input_names)),
        "qoi_names": json.dumps(list(qois)),
        "series_names": json.dumps(list(specs)),
        "chunk_size": chunk,
        "created": _now_iso(),
        "runs": "[]",
        "stopping": "[]",
    })
    return ds, encoding


def _now_iso() -> str:
    return time.strftime("%Y-%m-%dT%H:%M:%S%z")


def create_store(path: str | Path, study, sample, chunk: int | None = None) -> None:
    """Create a new store holding the inputs of ``sample`` (rows 0..N-1); fails if it exists."""
    from uqdrill import __version__

    path = Path(path)
    if chunk is None:
        chunk = default_chunk_size(len(s["grid"]) for s in study.series_specs().values())
    ds, encoding = _dataset(study, sample, chunk, __version__)
    path.parent.mkdir(parents=True, exist_ok=True)
    ds.to_zarr(path, mode="w-", compute=False, consolidated=False, zarr_format=3, encoding=encoding)


class StoreInfo:
    """What the driver needs from an existing store."""

    def __init__(self, path: str | Path):
        import zarr

        self.path = Path(path)
        try:
            self.group = zarr.open_group(self.path, mode="r+", zarr_format=3)
        except Exception as exc:
            raise ValueError(f"{self.path} is not a zarr v3 study store ({type(exc).__name__}: {exc})") from None
        a = dict(self.group.attrs)
        if "uqdrill_study_hash" not in a:
            raise ValueError(f"{self.path} is a zarr store but not a uqdrill study store "
                             "(no uqdrill_study_hash attribute)")
        self.attrs = a
        self.hash = a["uqdrill_study_hash"]
        self.study_json = json.loads(a["uqdrill_study"])
        self.input_names = json.loads(a["input_names"])
        self.qoi_names = json.loads(a["qoi_names"])
        self.series_names = json.loads(a["series_names"])
        self.chunk = int(a["chunk_size"])
        self.n = int(self.group["status"].shape[0])

    def read(self, name: str, sl: slice = slice(None)) -> np.ndarray:
        return np.asarray(self.group[name][sl])

    def set_attrs(self, **attrs: Any) -> None:
        self.group.attrs.update(attrs)
        self.attrs.update(attrs)

    def json_attr(self, key: str, default: Any = None) -> Any:
        raw = self.attrs.get(key)
        if raw is None:
            return default
        return json.loads(raw) if isinstance(raw, str) else raw


def open_existing(path: str | Path, study) -> StoreInfo:
    """Open a store for ``study``; refuse a store made by another study."""
    info = StoreInfo(path)
    if info.hash != study.hash:
        theirs = info.study_json
        mine = study.to_dict()
        diffs = [k for k in ("model", "model_source_sha256", "preset", "base", "random", "rule", "n_replicates",
                             "seed", "qois", "series", "simulation")
                 if json.dumps(theirs.get(k), sort_keys=True) != json.dumps(mine.get(k), sort_keys=True)]
        what = ", ".join(diffs) if diffs else "the random-variable definitions"
        raise ValueError(
            f"store {str(info.path)!r} was made by another study ({theirs.get('name')!r}, hash "
            f"{info.hash[:12]}) than {study.name!r} (hash {study.hash[:12]}); they differ in: {what}. "
            "Use another --store, or delete the old store to start again")
    return info


def extend_store(info: StoreInfo, sample) -> None:
    """Grow every realisation array to ``sample.stop`` rows and write the new inputs."""
    g = info.group
    n0, n1 = info.n, sample.stop
    if sample.start != n0:
        raise ValueError(f"extension must start at {n0}, got {sample.start}")
    for name in g.array_keys():
        arr = g[name]
        dims = arr.metadata.dimension_names
        if dims and dims[0] == "realization":
            arr.resize((n1,) + arr.shape[1:])
    sl = slice(n0, n1)
    # written in chunk-aligned pieces: the chunk that held the old end is rewritten whole
    c = info.chunk
    lo = (n0 // c) * c
    whole = slice(lo, n1)
    k = n0 - lo

    def write(name, new_values):
        old = np.asarray(g[name][lo:n0])
        g[name][whole] = np.concatenate([old, np.asarray(new_values, dtype=old.dtype)]) if k else new_values

    write("realization", np.arange(n0, n1, dtype=np.int64))
    for j, name in enumerate(info.input_names):
        write(name, sample.values[:, j])
    write("replicate", sample.replicate)
    write("sample_block", sample.block)
    write("status", np.zeros(n1 - n0, np.int8))
    write("attempts", np.zeros(n1 - n0, np.int16))
    info.n = n1
    del sl


class StoreWriter:
    """Buffers results per chunk and rewrites whole chunks on `flush` (driver only)."""

    def __init__(self, info: StoreInfo, max_buffer_bytes: int = 256 * 2**20):
        self.info = info
        self.group = info.group
        self.chunk = info.chunk
        self.n = info.n
        self.vars = _result_variables(info.qoi_names, info.series_names)
        self.qoi_names = list(info.qoi_names)
        self.series_names = list(info.series_names)
        self._bufs: dict[int, dict[str, np.ndarray]] = {}
        self._dirty: set[int] = set()  # chunks with new results
        self._soft: set[int] = set()  # chunks with only new attempt counts
        self._max_bytes = max_buffer_bytes
        self.rows_written = 0
        self.flushes = 0

    def _bounds(self, c: int) -> slice:
        return slice(c * self.chunk, min((c + 1) * self.chunk, self.n))

    def _buf(self, c: int) -> dict[str, np.ndarray]:
        b = self._bufs.get(c)
        if b is None:
            sl = self._bounds(c)
            b = {}
            for v in self.vars:
                a = np.asarray(self.group[v][sl])
                if v in ("error", "worker"):
                    a = a.astype(object)
                else:
                    a = a.copy()
                b[v] = a
            self._bufs[c] = b
        return b

    def add_attempt(self, indices: Iterable[int]) -> None:
        """Count a submission; written with the next flush of its chunk (it does not trigger one)."""
        for i in indices:
            c, r = divmod(int(i), self.chunk)
            b = self._buf(c)
            b["attempts"][r] += 1
            self._soft.add(c)

    def record(self, i: int, status: int, qoi: np.ndarray | None, series: dict[str, np.ndarray] | None,
               error: str, wall_time: float, worker: str, finished_at: float) -> None:
        c, r = divmod(int(i), self.chunk)
        b = self._buf(c)
        for j, k in enumerate(self.qoi_names):
            b[k][r] = np.nan if qoi is None else qoi[j]
        for k in self.series_names:
            row = None if series is None else series.get(k)
            b[k][r] = np.nan if row is None else row
        b["error"][r] = error[:_MAX_ERROR_CHARS]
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
            for v in self.vars:  # status last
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


# ---------------------------------------------------------------- status report
def status(path: str | Path) -> dict[str, Any]:
    """Summary of a store: counts by status, failure rate, rate and ETA of the last run."""
    info = StoreInfo(path)
    st = info.read("status")
    fin = info.read("finished_at")
    counts = {name: int(np.sum(st == code)) for code, name in STATUS_NAMES.items()}
    n = int(st.size)
    done = counts["ok"] + counts["failed"]
    runs = info.json_attr("runs", [])
    last = runs[-1] if runs else None
    now = time.time()
    rate = None
    eta = None
    active = False
    last_result = float(np.nanmax(fin)) if np.isfinite(fin).any() else None
    if last is not None:
        t0 = float(last.get("started_unix", math.nan))
        in_run = np.isfinite(fin) & (fin >= t0)
        k = int(in_run.sum())
        end = last.get("ended_unix")
        active = end is None
        t_end = float(end) if end is not None else (now if active else last_result or now)
        if k and t_end > t0:
            rate = k / (t_end - t0)
        if active and rate and counts["pending"]:
            eta = counts["pending"] / rate
    errors: dict[str, int] = {}
    if counts["failed"]:
        msgs = info.read("error")[st == FAILED]
        for m in msgs:
            first = str(m).splitlines()[0] if str(m) else "(no message)"
            errors[first] = errors.get(first, 0) + 1
    return {
        "path": str(info.path),
        "study": info.study_json.get("name"),
        "rule": info.attrs.get("sampling_rule"),
        "seed": info.attrs.get("seed"),
        "n_replicates": info.attrs.get("n_replicates"),
        "hash": info.hash,
        "version": info.attrs.get("uqdrill_version"),
        "n": n,
        "counts": counts,
        "failure_rate": counts["failed"] / done if done else 0.0,
        "rate": rate,
        "eta_seconds": eta,
        "running": active,
        "last_run": last,
        "last_result_unix": last_result,
        "errors": dict(sorted(errors.items(), key=lambda kv: -kv[1])),
        "stopping": info.json_attr("stopping", []),
    }


def _fmt_duration(s: float | None) -> str:
    if s is None or not math.isfinite(s):
        return "-"
    s = int(round(s))
    h, rem = divmod(s, 3600)
    m, sec = divmod(rem, 60)
    return f"{h}h{m:02d}m{sec:02d}s" if h else (f"{m}m{sec:02d}s" if m else f"{sec}s")


def format_status(st: dict[str, Any]) -> str:
    c = st["counts"]
    n = st["n"]
    pct = lambda k: (100.0 * k / n) if n else 0.0  # noqa: E731
    lines = [
        f"store    {st['path']}",
        f"study    {st['study']}  (rule {st['rule']}, seed {st['seed']}"
        + (f", {st['n_replicates']} replicates" if st.get("n_replicates") else "") + f", uqdrill {st['version']})",
        f"total    {n}",
        f"ok       {c['ok']:>8}  {pct(c['ok']):5.1f} %",
        f"failed   {c['failed']:>8}  {pct(c['failed']):5.1f} %   (failure rate {100 * st['failure_rate']:.1f} % of finished)",
        f"pending  {c['pending']:>8}  {pct(c['pending']):5.1f} %",
    ]
    last = st["last_run"]
    if last:
        state = "running (or its driver was killed)" if st["running"] else f"ended: {last.get('outcome', '?')}"
        lines.append(f"last run started {last.get('started', '?')}, {last.get('workers', '?')} worker thread(s), {state}")
        if st["last_result_unix"]:
            ago = time.time() - st["last_result_unix"]
            lines.append(f"last result {_fmt_duration(ago)} ago")
    rate = st["rate"]
    lines.append(f"rate     {rate:.3g} realisations/s (last run)" if rate else "rate     -")
    if st["running"] and c["pending"]:
        lines.append(f"ETA      {_fmt_duration(st['eta_seconds'])}")
    if st["errors"]:
        lines.append("failures by message:")
        for msg, k in list(st["errors"].items())[:5]:
            lines.append(f"  {k:>6} x {msg[:160]}")
    if st["stopping"]:
        lines.append("stopping rule checks:")
        for b in st["stopping"]:
            lines.append("  " + _fmt_check(b))
    return "\n".join(lines)


def _fmt_check(b: dict[str, Any]) -> str:
    return (f"N = {b['n']:>6} (ok {b['n_ok']}): mean {b['qoi']} = {b['mean']:.6g} +- {b['half_width']:.3g} "
            f"(95 %, rel {b['rel_half_width']:.3g}; target {b['target']:g}) -> {'met' if b['met'] else 'not met'}")
