"""Bootstrap intervals, and the constants and helpers every bootstrap of :mod:`uqdrill.stats` shares.

:func:`bootstrap_ci` is the bootstrap interval of a statistic of one quantity
(:func:`scipy.stats.bootstrap`). :func:`auto_method` (BCa up to :data:`BCA_MAX_N` resampled
units, percentile above), :func:`resample_rng` and :func:`resample_batch` (batches bounded by
:data:`BOOTSTRAP_MEMORY`) are also used by the Sobol' index intervals
(:mod:`uqdrill.stats.sensitivity`), so that every bootstrap here picks its method, its
generator and its batches the same way.
"""

from __future__ import annotations

from typing import Callable

import numpy as np
from scipy import stats as _st

from .interval import Interval, _out, _py, usable_values

__all__ = ["bootstrap_ci", "BCA_MAX_N", "BOOTSTRAP_MEMORY", "auto_method", "resample_rng", "resample_batch"]

_STATISTICS: dict[str, Callable] = {
    "mean": lambda x, axis=-1: np.mean(x, axis=axis),
    "std": lambda x, axis=-1: np.std(x, axis=axis, ddof=1),
    "median": lambda x, axis=-1: np.median(x, axis=axis),
}

BCA_MAX_N = 5000  # BCa needs a jackknife: O(n^2); above this the percentile method is used
BOOTSTRAP_MEMORY = 64 * 2**20  # bytes per vectorised batch of resamples


def auto_method(method: str, n: int) -> str:
    """The interval method of ``method="auto"`` for ``n`` resampled units: BCa up to
    :data:`BCA_MAX_N`, percentile above; any other ``method`` as given."""
    if method == "auto":
        return "BCa" if n <= BCA_MAX_N else "percentile"
    return method


def resample_rng(seed: int | np.random.Generator | None) -> np.random.Generator:
    """The generator of the resamples: ``seed`` itself when it is one, else ``default_rng(seed)``."""
    return seed if isinstance(seed, np.random.Generator) else np.random.default_rng(seed)


def resample_batch(n: int, rows: int, arrays: int, n_resamples: int) -> int:
    """Resamples per vectorised batch (``batch=`` of :func:`scipy.stats.bootstrap`): at most
    :data:`BOOTSTRAP_MEMORY` bytes for ``rows`` problems of ``arrays`` float64 arrays of ``n``."""
    return min(max(1, int(BOOTSTRAP_MEMORY // (8 * n * rows * arrays))), n_resamples)


def bootstrap_ci(
    data,
    name: str | None = None,
    *,
    statistic: str | Callable | tuple = "mean",
    level: float = 0.95,
    n_resamples: int = 999,
    method: str = "auto",
    seed: int | np.random.Generator | None = 0,
    axis: int | None = None,
) -> Interval:
    """Bootstrap interval (scipy.stats.bootstrap) of ``statistic``.

    ``statistic``: "mean", "std", "median" or a vectorised callable
    ``f(x, axis)``; a tuple of those gives a list of intervals from the same
    resamples (one bootstrap for several statistics). ``method="auto"``: BCa up to n = 5000, percentile above
    (the BCa jackknife is O(n^2); at large n the corrections are negligible).
    Resamples are processed in batches of at most 64 MB, so memory stays
    bounded at n = 1e5. The seed makes the interval reproducible.
    """
    multi = isinstance(statistic, (tuple, list))
    stats_ = list(statistic) if multi else [statistic]
    fs = [_STATISTICS[s] if isinstance(s, str) else s for s in stats_]
    snames = [s if isinstance(s, str) else getattr(s, "__name__", "statistic") for s in stats_]
    if multi:
        def f(x, axis=-1):
            return np.stack([g(x, axis=axis) for g in fs])
    else:
        f = fs[0]
    if axis is None:
        x = usable_values(data, name)
        if x.size < 2:
            nan = [Interval(float("nan"), float("nan"), float("nan"), level, "bootstrap", int(x.size))
                   for _ in fs]
            return nan if multi else nan[0]
        rows = 1
    else:
        x = np.moveaxis(np.asarray(data, dtype=float), axis, -1)
        if not np.all(np.isfinite(x)):
            raise ValueError("bootstrap_ci with axis= needs complete (finite) data")
        rows = int(np.prod(x.shape[:-1]))
    n = x.shape[-1]
    meth = auto_method(method, n)
    rng = resample_rng(seed)
    est = f(x, axis=-1)
    with np.errstate(all="ignore"), _st_warnings():
        res = _st.bootstrap(
            (x,),
            f,
            n_resamples=n_resamples,
            batch=resample_batch(n, rows, 1 + len(fs), n_resamples),
            vectorized=True,
            axis=-1,
            confidence_level=level,
            method=meth,
            rng=rng,
        )
    lows, highs, ses = (np.asarray(a) for a in (res.confidence_interval.low, res.confidence_interval.high,
                                                 res.standard_error))
    est = np.asarray(est)
    if not multi:
        lows, highs, ses, est = lows[None], highs[None], ses[None], est[None]
    out = [
        Interval(
            _out(est[i]),
            _out(lows[i]),
            _out(highs[i]),
            level,
            f"bootstrap {meth} ({n_resamples} resamples) of the {snames[i]}",
            n,
            {"bootstrap_se": _py(_out(ses[i]))},
        )
        for i in range(len(fs))
    ]
    return out if multi else out[0]


class _st_warnings:
    """Silence scipy's degenerate-distribution warnings inside bootstrap."""

    def __enter__(self):
        import warnings

        self._cm = warnings.catch_warnings()
        self._cm.__enter__()
        warnings.simplefilter("ignore")
        return self

    def __exit__(self, *exc):
        return self._cm.__exit__(*exc)
