"""The errors of the store layer: each is a ValueError with a message that says what to do next.

The command line prints them as one ``uqdrill <command>: error: ...`` line (exit 2).
"""

from __future__ import annotations

__all__ = ["StoreError", "StoreLocked", "StoreLockLost", "StoreWriteError", "StoreDamaged"]


class StoreError(ValueError):
    """A store cannot be used as asked (the message names the store and the way out)."""


class StoreLocked(StoreError):
    """Another driver holds the store's lock."""


class StoreLockLost(StoreError):
    """This driver's lock was taken over by another driver (its heartbeat was too late)."""


class StoreWriteError(StoreError):
    """Writing the store failed (an OSError: disk full, read-only file system, permissions)."""

    def __init__(self, message: str, cause: OSError | None = None):
        super().__init__(message)
        self.cause = cause


class StoreDamaged(StoreError):
    """A chunk of the store cannot be read back (checksum mismatch, undecodable, missing)."""
