"""Digests of Python files by their syntax tree (``ast.dump``), for the code identity (:mod:`uqdrill.study.code`).

Comments and formatting do not count, anything Python executes (code, constants, docstrings) does.
A study file is digested with the values of the ``Study(...)`` keywords that do not change the
results blanked (:func:`study_file_digest`). Digests are cached by (path, mtime, size).
"""

from __future__ import annotations

import ast
import hashlib
import threading
from pathlib import Path

__all__ = ["file_digest", "study_file_digest", "NON_RESULT_KEYWORDS"]

_DIGESTS: dict[tuple[str, int, int], str] = {}
_PARSE_LOCK = threading.Lock()


def _parse(source: bytes, filename: str) -> ast.Module:
    """``ast.parse`` that survives CPython's spurious "AST constructor recursion depth mismatch"
    SystemError (python/cpython#106905: the AST state's depth counter is shared between threads,
    so a parse racing another thread's, e.g. in an in-process Dask cluster, can trip it). Our
    own parses are serialised; a parse tripped by another thread's is retried."""
    for attempt in range(5):
        try:
            with _PARSE_LOCK:
                return ast.parse(source, filename=filename)
        except SystemError as exc:
            if "recursion depth mismatch" not in str(exc) or attempt == 4:
                raise
    raise AssertionError("unreachable")


def file_digest(path: str | Path) -> str:
    """sha256 of a Python file's syntax tree (its bytes if it does not parse)."""
    p = Path(path)
    st = p.stat()
    key = (str(p.resolve()), st.st_mtime_ns, st.st_size)
    d = _DIGESTS.get(key)
    if d is None:
        raw = p.read_bytes()
        try:
            text = ast.dump(_parse(raw, str(p)), annotate_fields=True, include_attributes=False)
            d = hashlib.sha256(text.encode()).hexdigest()
        except (SyntaxError, ValueError):
            d = hashlib.sha256(raw).hexdigest()
        _DIGESTS[key] = d
    return d


#: keywords of ``Study(...)`` that do not change the results (not in the study hash either): a
#: study file that edits only them is the same code
NON_RESULT_KEYWORDS = ("n_samples", "description", "objective", "constraints")


def study_file_digest(path: str | Path) -> str:
    """:func:`file_digest` of a study file whose ``Study(...)`` calls have the values of
    :data:`NON_RESULT_KEYWORDS` blanked, and so have the module-level assignments of names used
    only there (``objective=OBJECTIVE``): editing them is not a change of the model."""
    p = Path(path)
    st = p.stat()
    key = ("study", str(p.resolve()), st.st_mtime_ns, st.st_size)
    d = _DIGESTS.get(key)  # type: ignore[call-overload]
    if d is None:
        raw = p.read_bytes()
        try:
            tree = _parse(raw, str(p))
        except (SyntaxError, ValueError):
            return file_digest(p)
        names: list[str] = []
        for node in ast.walk(tree):
            if isinstance(node, ast.Call) and (getattr(node.func, "id", None) == "Study"
                                               or getattr(node.func, "attr", None) == "Study"):
                for kw in node.keywords:
                    if kw.arg in NON_RESULT_KEYWORDS:
                        if isinstance(kw.value, ast.Name):
                            names.append(kw.value.id)
                        kw.value = ast.Constant(value=None)
        loads = {}
        for node in ast.walk(tree):
            if isinstance(node, ast.Name) and isinstance(node.ctx, ast.Load):
                loads[node.id] = loads.get(node.id, 0) + 1
        only_there = {n for n in names if loads.get(n, 0) == 0}  # their one use was just blanked
        for node in tree.body:
            if isinstance(node, ast.Assign) and len(node.targets) == 1 and isinstance(node.targets[0], ast.Name) \
                    and node.targets[0].id in only_there:
                node.value = ast.Constant(value=None)
            elif isinstance(node, ast.AnnAssign) and isinstance(node.target, ast.Name) \
                    and node.target.id in only_there and node.value is not None:
                node.value = ast.Constant(value=None)
        text = ast.dump(tree, annotate_fields=True, include_attributes=False)
        d = hashlib.sha256(text.encode()).hexdigest()
        _DIGESTS[key] = d  # type: ignore[index]
    return d
