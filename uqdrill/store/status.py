"""Progress of a study store, for people: counts by status, failures, rate, ETA, stopping checks.

Safe to call while ``uqdrill run`` writes the store (it only reads).
"""

from __future__ import annotations

import math
import time
from pathlib import Path
from typing import Any

import numpy as np

from . import provenance
from .lock import describe_lock, is_stale, read_lock
from .schema import Attr, Status
from .writer import Store

__all__ = ["status", "format_status", "format_check", "format_verify"]


def status(path: str | Path, verify: bool = False) -> dict[str, Any]:
    """Summary of a store: counts by status, failure rate, rate and ETA of the last run, its lock;
    with ``verify`` the damaged chunks (:func:`uqdrill.store.verify.verify`)."""
    store = Store.open(path, writable=False)
    damaged: list[str] = []
    st = _read_tolerant(store, "status", -1, damaged)
    fin = _read_tolerant(store, "finished_at", np.nan, damaged)
    counts = {s.label: int(np.sum(st == s)) for s in Status}
    n = int(st.size)
    done = counts["ok"] + counts["failed"]
    runs = store.json_attr(Attr.RUNS, [])
    last = runs[-1] if runs else None
    now = time.time()
    rate = None
    eta = None
    active = False
    last_result = float(np.nanmax(fin)) if np.isfinite(fin).any() else None
    lock = read_lock(store.path)
    lock_info = None
    if lock is not None:
        stale, why = is_stale(lock)
        lock_info = {"holder": describe_lock(lock), "stale": stale, "why": why}
    if last is not None:
        t0 = float(last.get("started_unix", math.nan))
        in_run = np.isfinite(fin) & (fin >= t0)
        k = int(in_run.sum())
        end = last.get("ended_unix")
        active = end is None and not (lock_info and lock_info["stale"])
        t_end = float(end) if end is not None else (now if active else last_result or now)
        if k and t_end > t0:
            rate = k / (t_end - t0)
        if active and rate and counts["pending"]:
            eta = counts["pending"] / rate
    errors: dict[str, int] = {}
    if counts["failed"]:
        from uqdrill.store.reader import group_messages  # grouped as in the report: numbers do not split

        for g in group_messages(str(m) for m in _read_tolerant(store, "error", "", damaged)[st == Status.FAILED]):
            errors[g["message"]] = g["count"]
    env_counts: dict[str, int] = {}
    if "environment" in store._present:
        env = _read_tolerant(store, "environment", "", damaged)
        env_counts = provenance.count_kinds(env[st == Status.OK])
    a = store.attrs
    if store.transaction:
        txn = store.transaction
        lock_info = lock_info or {}
        lock_info["transaction"] = (f"an extension from {txn.get('n_from')} to {txn.get('n_to')} realisations is "
                                    + ("under way" if lock is not None and not lock_info.get("stale") else
                                       "unfinished (interrupted): the next `uqdrill run --resume` rolls it back"))
    verify_report = None
    if verify:
        from .verify import verify as verify_store

        verify_report = verify_store(store).as_dict()
        verify_report["rows_affected"] = sum(
            min((c + 1) * store.chunk, store.n) - c * store.chunk
            for c in sorted({d["chunk"][0] for d in verify_report["damage"] if d["rows"] is not None}))
    return {
        "path": str(store.path),
        "study": store.study_dict.get("name"),
        "rule": a.get(Attr.RULE),
        "seed": a.get(Attr.SEED),
        "n_replicates": a.get(Attr.N_REPLICATES),
        "hash": store.study_hash,
        "version": a.get(Attr.VERSION),
        "n": n,
        "counts": counts,
        "failure_rate": counts["failed"] / done if done else 0.0,
        "rate": rate,
        "eta_seconds": eta,
        "running": active,
        "last_run": last,
        "last_result_unix": last_result,
        "errors": dict(sorted(errors.items(), key=lambda kv: -kv[1])),
        "stopping": store.json_attr(Attr.STOPPING, []),
        "format": store.format,
        "unreadable": damaged,
        "lock": lock_info,
        **({"verify": verify_report} if verify_report is not None else {}),
        "saltelli": store.json_attr(Attr.SALTELLI, None),
        "design": _design_brief(store.json_attr(Attr.DESIGN, None)),
        **({"replicates": store.json_attr(Attr.REPLICATES, None)} if store.json_attr(Attr.REPLICATES, None) else {}),
        "code_changes": code_changes(runs),
        "environments": env_counts,
        "environment_lines": provenance.describe_kinds(
            {k: v for k, v in (store.json_attr(Attr.ENVIRONMENTS, {}) or {}).items() if k in env_counts}),
        "mixed_machines": provenance.mixed_message(env_counts),
    }


def code_changes(runs: list) -> list[dict[str, Any]]:
    """The accepted code changes of the store's runs (``--accept-code-change``): one
    ``{"started", "text"}`` per run that continued the store with changed code."""
    out = []
    for r in runs if isinstance(runs, list) else []:
        cc = r.get("code_change") if isinstance(r, dict) else None
        if not isinstance(cc, dict) or not cc.get("accepted"):
            continue
        items = [f"{c.get('name', '?')} {c.get('change', 'changed')}" for c in cc.get("changes") or []
                 if isinstance(c, dict)]
        text = ", ".join(items[:6]) + (f" and {len(items) - 6} more" if len(items) > 6 else "")
        out.append({"started": str(r.get("started", "?")), "text": text or "the code changed"})
    return out


def _design_brief(design: Any) -> dict[str, Any] | None:
    """The design grid of an optimisation store without its points (None for other stores)."""
    if not isinstance(design, dict):
        return None
    return {k: design.get(k) for k in ("variables", "bounds", "shape", "n_points")}


def _read_tolerant(store: Store, name: str, fill, damaged: list[str]) -> np.ndarray:
    """Every committed row of ``name``; the rows of a chunk that cannot be read hold ``fill``."""
    try:
        return store.read(name)
    except Exception:
        pass
    parts = []
    for c in range(math.ceil(store.n / store.chunk)):
        sl = store.chunk_rows(c)
        try:
            parts.append(np.asarray(store.read(name, sl)))
        except Exception:
            damaged.append(f"{name} realisations {sl.start}-{sl.stop - 1}")
            parts.append(np.full(sl.stop - sl.start, fill, dtype=object if isinstance(fill, str) else None))
    return np.concatenate(parts) if parts else np.zeros(0)


def _fmt_duration(s: float | None) -> str:
    if s is None or not math.isfinite(s):
        return "-"
    s = int(round(s))
    h, rem = divmod(s, 3600)
    m, sec = divmod(rem, 60)
    return f"{h}h{m:02d}m{sec:02d}s" if h else (f"{m}m{sec:02d}s" if m else f"{sec}s")


def format_status(st: dict[str, Any]) -> str:
    """The text `uqdrill status` prints for a :func:`status` summary."""
    c = st["counts"]
    n = st["n"]
    pct = lambda k: (100.0 * k / n) if n else 0.0  # noqa: E731
    lines = [
        f"store    {st['path']}",
        f"study    {st['study']}  (rule {st['rule']}, seed {st['seed']}"
        + (f", {st['n_replicates']} replicates" if st.get("n_replicates") else "") + f", uqdrill {st['version']})",
        f"total    {n}" + (f"  ({n // st['saltelli']['tuple_size']} base points x {st['saltelli']['tuple_size']}: "
                           f"{', '.join(st['saltelli']['matrices'][:3])}, ...; {st['saltelli']['base']} base points)"
                           if isinstance(st.get("saltelli"), dict) and st["saltelli"].get("tuple_size") else "")
        + (f"  ({n // st['design']['n_points']} common-random-numbers samples x {st['design']['n_points']} design "
           f"points: {' x '.join(map(str, st['design']['shape']))} grid over {', '.join(st['design']['variables'])})"
           if isinstance(st.get("design"), dict) and st["design"].get("n_points") else "")
        + (f"  ({n // st['replicates']['replicates']} input samples x {st['replicates']['replicates']} trajectories)"
           if isinstance(st.get("replicates"), dict) and st["replicates"].get("replicates") else ""),
        f"ok       {c['ok']:>8}  {pct(c['ok']):5.1f} %",
        f"failed   {c['failed']:>8}  {pct(c['failed']):5.1f} %   (failure rate {100 * st['failure_rate']:.1f} % of finished)",
        f"pending  {c['pending']:>8}  {pct(c['pending']):5.1f} %",
    ]
    last = st["last_run"]
    lock = st.get("lock") or {}
    if last:
        if last.get("ended_unix") is not None:
            state = f"ended: {last.get('outcome', '?')}"
        elif lock.get("holder") and not lock.get("stale"):
            state = "running"
        elif lock.get("holder"):
            state = "its driver is gone (killed?); continue with --resume"
        else:
            state = "running (or its driver was killed)"
        lines.append(f"last run started {last.get('started', '?')}, {last.get('workers', '?')} worker thread(s), {state}")
        if st["last_result_unix"]:
            ago = time.time() - st["last_result_unix"]
            lines.append(f"last result {_fmt_duration(ago)} ago")
    if st.get("unreadable"):
        lines.append(f"damaged  unreadable chunks ({', '.join(st['unreadable'][:4])}"
                     + (" ..." if len(st["unreadable"]) > 4 else "") + "): see `uqdrill status --verify`")
    if lock.get("holder"):
        lines.append(f"lock     {lock['holder']}" + (f" - stale: {lock['why']}; the next run takes it over"
                                                     if lock.get("stale") else ""))
    if lock.get("transaction"):
        lines.append(f"note     {lock['transaction']}")
    for cc in st.get("code_changes") or []:
        lines.append(f"code     the run of {cc['started']} continued with changed code (--accept-code-change): "
                     f"{cc['text']}; rows before and after it come from two versions of the model")
    for line in st.get("environment_lines") or []:
        lines.append(f"machine  {line}")
    if st.get("mixed_machines"):
        lines.append(f"warning  {st['mixed_machines']}")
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
            lines.append("  " + format_check(b))
    return "\n".join(lines)


def format_check(b: dict[str, Any]) -> str:
    """One stored stopping-rule check (an entry of the ``stopping`` attribute) as a line."""
    return (f"N = {b['n']:>6} (ok {b['n_ok']}): mean {b['qoi']} = {b['mean']:.6g} +- {b['half_width']:.3g} "
            f"(95 %, rel {b['rel_half_width']:.3g}; target {b['target']:g}) -> {'met' if b['met'] else 'not met'}")


def format_verify(v: dict[str, Any]) -> str:
    """The lines of ``uqdrill status --verify``."""
    sums = "CRC-32C checksums" if v["format"] >= 2 else "no checksums: only undecodable or missing chunks are found"
    head = (f"verify   read {v['chunks']} chunks of {v['arrays']} arrays in {v['seconds']:.2g} s "
            f"(store format {v['format']}, {sums})")
    if v["ok"]:
        return head + ": no damage"
    lines = [head + f": {len(v['damage'])} damaged chunk(s)"]
    for d in v["damage"][:20]:
        where = f"realisations {d['rows'][0]}-{d['rows'][1] - 1}" if d["rows"] else "the whole coordinate"
        what = "missing" if d["kind"] == "missing" else f"unreadable: {d['detail'][:120]}"
        lines.append(f"  {d['name']} chunk {'.'.join(map(str, d['chunk']))} ({where}): {what}")
    if len(v["damage"]) > 20:
        lines.append(f"  ... and {len(v['damage']) - 20} more")
    lines.append(f"`uqdrill run STUDY.py --resume --store {v['path']}` runs the {v.get('rows_affected', '?')} "
                 "realisation(s) of the damaged chunks again")
    return "\n".join(lines)
