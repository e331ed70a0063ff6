"""Failure messages grouped by cause (re-exported by :mod:`uqdrill.store.reader`): the key of a
message has its numbers replaced, so that a worker's port or a realisation index does not split a cause.
"""

from __future__ import annotations

import re
from typing import Any

__all__ = ["message_key", "group_messages"]

_NUMBER = re.compile(r"[-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?")


def message_key(msg: str) -> tuple[str, str]:
    """(group key, example line) of a failure message: the "Type: message" line the runner writes first
    (a plain Python traceback: its last line), numbers replaced by <n> in the key (a worker's port, a
    realisation index, a time do not split a cause)."""
    lines = [ln for ln in str(msg).strip().splitlines() if ln.strip()]
    if not lines:
        return "(no message)", "(no message)"
    line = (lines[-1] if lines[0].startswith("Traceback") else lines[0])[:300]
    return _NUMBER.sub("<n>", line), line


def group_messages(messages, top: int | None = None) -> list[dict[str, Any]]:
    """Failure messages grouped by `message_key`: [{"message": example, "pattern": key, "count": k}],
    most frequent first (at most ``top``). Used by ``uqdrill run`` (fail fast), ``status`` and the report."""
    counts: dict[str, int] = {}
    example: dict[str, str] = {}
    for m in messages:
        key, line = message_key(m)
        counts[key] = counts.get(key, 0) + 1
        example.setdefault(key, line)
    ranked = sorted(counts.items(), key=lambda kv: -kv[1])
    if top is not None:
        ranked = ranked[:top]
    return [{"message": example[k], "pattern": k, "count": v} for k, v in ranked]
