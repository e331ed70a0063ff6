"""A study resolved once, before any work: :class:`ResolvedStudy` and :func:`resolve_study`.

They are defined in :mod:`uqdrill.study.resolve`, beside the functions that resolve a study's outputs
with its model, and importable from here as before.
"""

from __future__ import annotations

from .resolve import ResolvedStudy, resolve_study

__all__ = ["ResolvedStudy", "resolve_study"]
