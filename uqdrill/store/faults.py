"""Named points on the store's write path, where the fault suite (tests/faults/) stops a driver.

The writer, the lock and the driver call :func:`point` at the moments a crash matters
(inside a creation, an extension, a flush, a lock take-over); :func:`phase` says which
transaction is under way. Nothing happens unless a test installs a hook with
:func:`set_hook` (a subprocess that SIGKILLs itself at the n-th occurrence of a point, or
that starts failing writes with ENOSPC). The cost in normal runs is one global lookup.
"""

from __future__ import annotations

import contextlib
from typing import Callable, Iterator

__all__ = ["point", "phase", "current_phase", "set_hook"]

_hook: Callable[[str, str], None] | None = None
_phase = "idle"


def set_hook(fn: Callable[[str, str], None] | None) -> None:
    """``fn(name, detail)`` is called at every point (None: remove the hook)."""
    global _hook
    _hook = fn


def point(name: str, detail: str = "") -> None:
    """A named moment on the write path (no-op without a hook)."""
    if _hook is not None:
        _hook(name, detail)


def current_phase() -> str:
    """``create``, ``extend``, ``flush``, ``recover``, ``repair`` or ``idle`` (between them: a run)."""
    return _phase


@contextlib.contextmanager
def phase(name: str) -> Iterator[None]:
    global _phase
    old, _phase = _phase, name
    point(f"{name}.begin")
    try:
        yield
    finally:
        _phase = old
