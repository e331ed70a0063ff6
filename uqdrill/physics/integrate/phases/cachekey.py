"""Numba's cache of the kernel, keyed by the kernel's sources.

Numba checks a cached function against its own source file only (the file's time stamp and size,
and the function's bytecode). A kernel function that inlines or calls functions of other files
(`newmark.run` calls the phases, the step control and the force laws) is therefore loaded from the
cache after one of those files changed: the old kernel runs, silently, and a store's code identity
names code that did not run. Seen on this project: an edit of `phases/solve.py` left `newmark.run`
compiled from the previous `solve.py` until the cache was deleted by hand.

So the kernel's dispatchers are created with ``numba.config.CACHE_DIR`` set, for the time of their
creation only (numba binds a function's cache directory when it is decorated), to a directory
named by the hash of every source file of the compiled code (`SOURCE_DIRS`): a change to any of
them is a new directory, hence a fresh compile, and two installations of different code never
share a cache entry. The base directory is ``NUMBA_CACHE_DIR`` when the user sets it, else
``$XDG_CACHE_HOME/uqdrill/numba`` (``~/.cache/uqdrill/numba``); when it cannot be written, numba's
own choice is left (the source tree's ``__pycache__``, without the cross-file check). Each
directory holds one compiled kernel (a few tens of MB); old ones can be deleted at any time.

With `LINKING`, the same dispatchers get `linking.KernelCache` as their cache (numba's, loaded without
numba's compiler set-up; `linking`), also for the time of their creation only (numba creates a
function's cache when it is decorated).
"""

from __future__ import annotations

import contextlib
import hashlib
import os
import tempfile
from pathlib import Path

import filelock
import numba
import numba.core.dispatcher

_PHYSICS = Path(__file__).resolve().parents[2]
#: the packages and files whose functions the kernel compiles (`jit` compiles the force laws, the step
#: control and the constant load `rom.operators.lifted_load`)
SOURCE_DIRS = (_PHYSICS / "integrate", _PHYSICS / "forces", _PHYSICS / "rom" / "operators.py")


def source_hash(dirs=SOURCE_DIRS) -> str:
    """SHA-256 (16 hex digits) of every ``*.py`` file under ``dirs`` (each a directory, or one file),
    with its path relative to them (a file: its name)."""
    h = hashlib.sha256()
    for d in dirs:
        d = Path(d)
        files = [(d.name, d)] if d.is_file() else \
            [(f"{d.name}/{f.relative_to(d).as_posix()}", f) for f in sorted(d.rglob("*.py"))]
        for name, f in files:
            h.update(f"{name}\0".encode())
            h.update(f.read_bytes())
            h.update(b"\0")
    return h.hexdigest()[:16]


def base_dir() -> Path:
    """Where the kernels' caches live (module docstring)."""
    user = os.environ.get("NUMBA_CACHE_DIR")
    if user:
        return Path(user)
    xdg = os.environ.get("XDG_CACHE_HOME")
    return (Path(xdg) if xdg else Path.home() / ".cache") / "uqdrill" / "numba"


def _writable(path: Path) -> bool:
    try:
        path.mkdir(parents=True, exist_ok=True)
        tempfile.TemporaryFile(dir=path).close()
        return True
    except OSError:
        return False


#: the numba versions whose internals `linking` was written against and tested with
LINKING_NUMBA = ("0.68.",)
#: whether the kernel's compiled-only functions are linked into their entry as LLVM IR (`linking`): not on
#: other numba versions (numba's own pipelines then, each function compiled and cached on its own), nor
#: with UQDRILL_NUMBA_LINKING=0; the two compile the same machine arithmetic, each into its own cache
LINKING = numba.__version__.startswith(LINKING_NUMBA) and os.environ.get("UQDRILL_NUMBA_LINKING", "1") != "0"

KERNEL_HASH = source_hash()
#: this code's kernel cache, or None when it cannot be written (numba's default then)
CACHE_DIR: Path | None = base_dir() / f"kernel-{KERNEL_HASH}{'' if LINKING else '-unlinked'}"
if not _writable(CACHE_DIR):
    CACHE_DIR = None


#: seconds a process waits for another one's compile of the kernel (`compile_lock`) before it compiles itself
COMPILE_WAIT = 900.0


@contextlib.contextmanager
def compile_lock(directory: Path | None = None, timeout: float = COMPILE_WAIT):
    """Within: this code's kernel cache locked against the compiles of other processes (a file lock,
    ``compile.lock`` in the cache directory; `jit.CompileOnce`). The workers of a machine (or of
    nodes sharing a home directory) that start at once with an empty cache compile the kernel once:
    the first compiles and saves it, the others wait, then load it. Without a cache directory, on a
    file system without locks, or after ``timeout`` seconds, the process goes on without the lock
    (it compiles the kernel itself, as numba alone would)."""
    directory = CACHE_DIR if directory is None else directory
    lock = None if directory is None else filelock.FileLock(directory / "compile.lock", timeout=timeout)
    try:
        if lock is not None:
            lock.acquire()
    except (filelock.Timeout, OSError):
        lock = None
    try:
        yield
    finally:
        if lock is not None:
            lock.release()


def covers(path) -> bool:
    """Whether the file ``path`` is one of the sources the hash covers."""
    p = Path(path).resolve()
    return any(p == d or (d.is_dir() and d in p.parents) for d in SOURCE_DIRS)


@contextlib.contextmanager
def kernel_cache(fn):
    """Within: numba functions decorated with ``cache=True`` get this code's cache directory (and, with
    `LINKING`, `linking.KernelCache` as their cache).

    ``fn`` is the function about to be compiled: its source file must be one the hash covers
    (`SOURCE_DIRS`), else an edit of it would not reach its compiled callers; RuntimeError at
    import time names the file to add."""
    if not covers(fn.__code__.co_filename):
        raise RuntimeError(f"{fn.__module__}.{fn.__qualname__} is compiled into the kernel from "
                           f"{fn.__code__.co_filename}, which the kernel cache's hash does not cover: add it to "
                           "uqdrill.physics.integrate.phases.cachekey.SOURCE_DIRS")
    old, old_cache = numba.config.CACHE_DIR, numba.core.dispatcher.FunctionCache
    if CACHE_DIR is not None:
        numba.config.CACHE_DIR = str(CACHE_DIR)
    if LINKING:
        from . import linking

        numba.core.dispatcher.FunctionCache = linking.KernelCache  # what numba's enable_caching() creates
    try:
        yield
    finally:
        numba.config.CACHE_DIR, numba.core.dispatcher.FunctionCache = old, old_cache
