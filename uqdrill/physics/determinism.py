"""One BLAS thread for everything that produces numbers, whatever the environment.

The dynamics is chaotic: a different summation order in the last bit (a multi-threaded BLAS
splits its sums by thread count) grows into a different trajectory within seconds. The eigen
solution of the reduced basis, the modal tensors, the time integration and the post-processing
therefore run with one BLAS thread (`threadpoolctl`), so the same inputs give bit-identical
results with any OPENBLAS_NUM_THREADS / OMP_NUM_THREADS (tests/dynamics, separate processes).
"""

from __future__ import annotations

import functools

from threadpoolctl import threadpool_limits

__all__ = ["one_blas_thread", "single_blas_thread"]


def one_blas_thread():
    """Context manager: one BLAS / OpenMP thread inside (the previous limits are restored after)."""
    return threadpool_limits(limits=1)


def single_blas_thread(fn):
    """Decorator form of `one_blas_thread`."""

    @functools.wraps(fn)
    def wrapper(*args, **kwargs):
        with threadpool_limits(limits=1):
            return fn(*args, **kwargs)

    return wrapper
