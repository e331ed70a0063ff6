"""Point estimators and confidence intervals.

Every function takes ``data`` and an optional ``name``:

* ``estimator(ds, "rop")`` with an opened store: only ok realisations
  (status 1) with a finite value are used, in realisation order, and the
  effect of missing ones (failed, or ok with a non-finite value) is available
  where it can be bounded (:func:`exceedance`, :func:`failure_bounds_mean`,
  :func:`quantile_failure_bounds`);
* ``estimator(x)`` with an array: non-finite entries are treated as missing
  and dropped.

The array form also accepts ``axis=``: ``x`` of shape (..., n) is reduced
along that axis (NaN = missing) and every output has the shape of the other
axes. That is how repeated studies are evaluated at once in the tests.

Intervals are two-sided at ``level`` (default 0.95) and returned as
:class:`~uqdrill.stats.arrays.Interval`; the bootstrap is :mod:`uqdrill.stats.bootstrap`.
"""

from __future__ import annotations

import math
from typing import Any, Callable

import numpy as np
import xarray as xr
from scipy import stats as _st

from uqdrill.store import reader
from uqdrill.store.rules import IntervalFamily, rule_info

# Interval and the moments (arrays.py), the input handling (interval.py), the bootstrap (bootstrap.py) were
# defined here
from .bootstrap import _STATISTICS, BCA_MAX_N, BOOTSTRAP_MEMORY, _st_warnings, bootstrap_ci  # noqa: F401
from .arrays import Interval, _count, _fin, _moments, _out, _py, _tq, replicate_interval, t_interval  # noqa: F401
from .interval import _prep, usable_values  # noqa: F401

__all__ = [
    "Interval",
    "usable_values",
    "mean",
    "std",
    "cv",
    "standard_error",
    "normal_ci",
    "bootstrap_ci",
    "quantile_ci",
    "binomial_ci",
    "exceedance",
    "replicate_ci",
    "mean_ci",
    "required_n",
    "failure_bounds_mean",
    "quantile_failure_bounds",
    "spearman",
    "rank_correlations",
]


# ----------------------------------------------------------------- moments
def mean(data, name: str | None = None, *, axis: int | None = None):
    """Sample mean."""
    x, sq = _prep(data, name, axis)
    return _fin(_moments(x)[1], sq)


def std(data, name: str | None = None, *, axis: int | None = None):
    """Sample standard deviation (ddof = 1)."""
    x, sq = _prep(data, name, axis)
    return _fin(_moments(x)[2], sq)


def cv(data, name: str | None = None, *, axis: int | None = None):
    """Coefficient of variation std / |mean| of the quantity (not of the mean)."""
    x, sq = _prep(data, name, axis)
    _, m, s = _moments(x)
    with np.errstate(invalid="ignore", divide="ignore"):
        return _fin(s / np.abs(m), sq)


def standard_error(data, name: str | None = None, *, axis: int | None = None):
    """Standard error of the mean s / sqrt(n) (iid sampling)."""
    x, sq = _prep(data, name, axis)
    n, _, s = _moments(x)
    with np.errstate(invalid="ignore", divide="ignore"):
        return _fin(s / np.sqrt(n), sq)


def normal_ci(
    data, name: str | None = None, *, level: float = 0.95, dist: str = "t", axis: int | None = None
) -> Interval:
    """CLT interval for the mean: mean +- q s/sqrt(n), q Student t(n-1) (or z with dist="z").

    Valid for independent sampling (rule ``random``); see :func:`mean_ci` for
    the rule-aware choice on a store.
    """
    x, sq = _prep(data, name, axis)
    return t_interval(x, level=level, dist=dist, squeeze=sq)


# ----------------------------------------------------------------- quantiles
def quantile_ci(
    data, name: str | None = None, *, p: float = 0.5, level: float = 0.95, axis: int | None = None
) -> Interval:
    """Quantile with a distribution-free order-statistic interval.

    With B ~ Binomial(n, p) the number of values below the true p-quantile,
    ``[x_(l), x_(u)]`` covers it with probability P(l <= B <= u-1) >= level,
    where l = F^-1(alpha/2) and u = F^-1(1-alpha/2) + 1 (1-based ranks). When
    n is too small for a rank, the bound is -inf / +inf. The exact coverage
    (discrete, hence >= level) is in ``extra["coverage"]``. The point estimate
    is numpy's default (linear) sample quantile. Assumes iid sampling.
    """
    if not 0.0 < p < 1.0:
        raise ValueError(f"quantile level p must be in (0, 1), got {p}")
    x, sq = _prep(data, name, axis)
    if x.shape[-1] == 0:
        x = np.full(x.shape[:-1] + (1,), np.nan)  # no value at all: NaN interval
    n = _count(x)
    xs = np.sort(x, axis=-1)  # NaN last
    a = 1.0 - level
    lo_rank = _st.binom.ppf(a / 2.0, n, p).astype(np.int64)  # l (1-based)
    hi_rank = _st.binom.ppf(1.0 - a / 2.0, n, p).astype(np.int64) + 1  # u (1-based)
    cover = _st.binom.cdf(hi_rank - 1, n, p) - _st.binom.cdf(lo_rank - 1, n, p)
    lo_i = np.clip(lo_rank - 1, 0, max(x.shape[-1] - 1, 0))
    hi_i = np.clip(hi_rank - 1, 0, max(x.shape[-1] - 1, 0))
    with np.errstate(invalid="ignore"):
        low = np.where(lo_rank >= 1, np.take_along_axis(xs, lo_i[..., None], -1)[..., 0], -np.inf)
        high = np.where(hi_rank <= n, np.take_along_axis(xs, hi_i[..., None], -1)[..., 0], np.inf)
        est = _nanquantile(xs, p, n)
    low = np.where(n > 0, low, np.nan)
    high = np.where(n > 0, high, np.nan)
    return Interval(
        _fin(est, sq),
        _fin(low, sq),
        _fin(high, sq),
        level,
        "order statistics (binomial, distribution-free)",
        _fin(n, sq),
        {"p": p, "rank_low": _fin(lo_rank, sq), "rank_high": _fin(hi_rank, sq), "coverage": _fin(cover, sq)},
    )


def _nanquantile(xs, p, n):
    """Linear-interpolation quantile of sorted rows with NaN at the end."""
    h = (np.maximum(n, 1) - 1) * p
    j = np.floor(h).astype(np.int64)
    g = h - j
    j1 = np.minimum(j + 1, np.maximum(n - 1, 0))
    a = np.take_along_axis(xs, j[..., None], -1)[..., 0]
    b = np.take_along_axis(xs, j1[..., None], -1)[..., 0]
    return np.where(n > 0, a + g * (b - a), np.nan)


# ----------------------------------------------------------------- probabilities
def binomial_ci(k, n, *, level: float = 0.95, method: str = "clopper-pearson"):
    """Interval for a binomial proportion k/n: "clopper-pearson" (exact, conservative) or "wilson".

    Vectorised over k and n; returns (low, high).
    """
    k = np.asarray(k, dtype=float)
    n = np.asarray(n, dtype=float)
    a = 1.0 - level
    with np.errstate(invalid="ignore", divide="ignore"):
        if method in ("clopper-pearson", "cp", "exact"):
            lo = np.where(k > 0, _st.beta.ppf(a / 2.0, np.maximum(k, 1e-300), n - k + 1), 0.0)
            hi = np.where(k < n, _st.beta.ppf(1 - a / 2.0, k + 1, np.maximum(n - k, 1e-300)), 1.0)
        elif method == "wilson":
            z = _st.norm.ppf(1 - a / 2.0)
            c = (k + z * z / 2.0) / (n + z * z)
            h = z / (n + z * z) * np.sqrt(k * (n - k) / n + z * z / 4.0)
            with np.errstate(invalid="ignore", divide="ignore"):
                ph = k / n
            # the Wilson interval contains k/n; guard against round-off at k = 0 or k = n
            lo, hi = np.clip(np.fmin(c - h, ph), 0, 1), np.clip(np.fmax(c + h, ph), 0, 1)
        else:
            raise ValueError(f"unknown binomial interval method {method!r} (clopper-pearson, wilson)")
        bad = n <= 0
        lo, hi = np.where(bad, np.nan, lo), np.where(bad, np.nan, hi)
    return _out(lo), _out(hi)


def exceedance(
    data,
    name: str | None = None,
    *,
    threshold: float,
    level: float = 0.95,
    method: str = "clopper-pearson",
    n_missing: int | None = None,
    axis: int | None = None,
) -> Interval:
    """P(Q > threshold) = m/n with a binomial interval.

    ``n_missing`` (taken from the store when ``data`` is one: failed + ok
    with a non-finite value) bounds the effect of missing realisations:
    whatever they would have given, the proportion over all n + f attempted
    lies in ``[m/(n+f), (m+f)/(n+f)]`` (``extra["bound_low"/"bound_high"]``),
    and ``extra["ci_low_with_missing"]``/``["ci_high_with_missing"]`` widen the
    interval accordingly.
    """
    x, sq = _prep(data, name, axis)
    if n_missing is None:
        n_missing = reader.accounting(data, name)["n_missing"] if isinstance(data, xr.Dataset) else 0
    n = _count(x)
    with np.errstate(invalid="ignore"):
        k = np.sum(np.isfinite(x) & (x > threshold), axis=-1)
        pe = np.where(n > 0, k / np.maximum(n, 1), np.nan)
    lo, hi = binomial_ci(k, n, level=level, method=method)
    f = n_missing
    tot = n + f
    with np.errstate(invalid="ignore", divide="ignore"):
        b_lo, b_hi = k / tot, (k + f) / tot
    w_lo, _ = binomial_ci(k, tot, level=level, method=method)
    _, w_hi = binomial_ci(k + f, tot, level=level, method=method)
    return Interval(
        _fin(pe, sq),
        _fin(lo, sq),
        _fin(hi, sq),
        level,
        f"binomial {method}",
        _fin(n, sq),
        {
            "threshold": threshold,
            "count": _fin(k, sq),
            "n_missing": int(f),
            "bound_low": _fin(b_lo, sq),
            "bound_high": _fin(b_hi, sq),
            "ci_low_with_missing": _fin(w_lo, sq),
            "ci_high_with_missing": _fin(w_hi, sq),
        },
    )


# ----------------------------------------------------------------- QMC replicates
def replicate_ci(
    x,
    replicate,
    *,
    statistic: str | Callable = "mean",
    level: float = 0.95,
) -> Interval:
    """Interval from independent randomised replicates (quasi-Monte Carlo).

    ``statistic`` ("mean", "std", "median", or f(x) -> float, e.g. a quantile
    or an exceedance fraction) is computed within each replicate (ids >= 0);
    the estimate is the average of the R replicate values and the interval a
    Student t(R-1) interval from their spread. This is valid for scrambled
    Sobol/Halton replicates, where the pooled CLT interval is not. NaN values
    are dropped within each replicate.
    """
    f = _STATISTICS[statistic] if isinstance(statistic, str) else statistic
    return replicate_interval(x, replicate, f, level=level)


def mean_ci(ds: xr.Dataset, name: str, *, level: float = 0.95) -> Interval:
    """The interval for the mean that is valid for the store's sampling rule.

    The rule's :class:`~uqdrill.store.rules.IntervalFamily` decides (an unknown rule is an
    :class:`~uqdrill.store.rules.UnknownRule` error, never an iid fall-back):

    * ``iid`` (``random``) and ``pick_freeze`` (``saltelli``): Student t interval (CLT).
    * ``iid_conservative`` (``latin_hypercube``): the same iid-formula interval; for LHS the
      variance of the mean is asymptotically no larger than for iid sampling (Stein 1987), so
      the interval is conservative (method string says so).
    * ``replicates`` (``sobol`` / ``halton``): the pooled CLT interval is not valid; a t
      interval over the R scrambled replicates (:func:`replicate_ci`). With fewer than 2
      replicates there is no valid interval (NaN).
    """
    info = reader.sampling_info(ds)
    rule = rule_info(info["rule"])
    if rule.intervals is IntervalFamily.REPLICATES:
        v = reader.column(ds, name)
        keep = reader.ok_mask(ds) & np.isfinite(v)
        rep = info["replicate"] if info["replicate"] is not None else np.zeros(v.size, np.int64)
        iv = replicate_ci(v[keep], rep[keep], level=level)
        if iv.extra["n_replicates"] < 2:
            return Interval(
                iv.estimate, float("nan"), float("nan"), level,
                f"{info['rule']} (QMC) without independent replicates: no valid interval",
                iv.n, iv.extra,
            )
        return Interval(iv.estimate, iv.low, iv.high, level, f"{info['rule']} (QMC): " + iv.method, iv.n, iv.extra)
    iv = normal_ci(ds, name, level=level)
    return Interval(iv.estimate, iv.low, iv.high, level, rule.mean_method, iv.n)  # the method the rule declares


def required_n(
    data,
    name: str | None = None,
    *,
    target_rel_error: float = 0.05,
    level: float = 0.95,
) -> float:
    """Total number of realisations for a half-width of ``target_rel_error * |mean|``.

    iid: n* = (z s / (e |mean|))^2. On a QMC store: replicates are iid, so the
    number of replicates is scaled, R* = (t s_R / (e |mean|))^2, times the
    points per replicate (conservative: it ignores the faster QMC rate within
    a replicate). Returns inf when the mean is 0, NaN when it cannot be
    estimated.
    """
    z = _st.norm.ppf(0.5 + level / 2.0)
    if isinstance(data, xr.Dataset) and reader.sampling_info(data)["qmc"]:
        iv = mean_ci(data, name, level=level)
        R = iv.extra.get("n_replicates", 0)
        if R < 2:
            return float("nan")
        m = abs(iv.estimate)
        if m == 0:
            return math.inf
        s_r = iv.extra["replicate_se"] * math.sqrt(R)
        r_req = math.ceil(max(2.0, (float(_st.t.ppf(0.5 + level / 2.0, R - 1)) * s_r / (target_rel_error * m)) ** 2))
        per = float(np.mean(iv.extra["replicate_sizes"]))
        return float(math.ceil(r_req * per))
    x = usable_values(data, name)
    if x.size < 2:
        return float("nan")
    m, s = abs(float(np.mean(x))), float(np.std(x, ddof=1))
    if m == 0:
        return math.inf if s > 0 else float(x.size)
    return float(max(2, math.ceil((z * s / (target_rel_error * m)) ** 2)))


# ----------------------------------------------------------------- missing values
def failure_bounds_mean(
    data,
    name: str | None = None,
    *,
    n_missing: int | None = None,
    lower: float | None = None,
    upper: float | None = None,
) -> dict[str, Any]:
    """Bounds on the mean over all attempted realisations, missing ones included.

    If the f missing values lie in [lower, upper], the mean over n + f is in
    [(S + f lower)/(n + f), (S + f upper)/(n + f)], S the sum of the n used
    values. Without ``lower``/``upper`` the observed range is used; that is an
    assumption (failures could lie outside it), reported in ``assumption``.
    """
    x = usable_values(data, name)
    if n_missing is None:
        n_missing = reader.accounting(data, name)["n_missing"] if isinstance(data, xr.Dataset) else 0
    f = int(n_missing)
    assumption = "given bounds"
    if lower is None or upper is None:
        assumption = "missing values assumed within the observed range"
    lo = float(np.min(x)) if (lower is None and x.size) else lower
    hi = float(np.max(x)) if (upper is None and x.size) else upper
    n = x.size
    if n + f == 0 or lo is None:
        return {"low": float("nan"), "high": float("nan"), "n_missing": f, "assumption": assumption}
    s = float(np.sum(x))
    return {
        "low": (s + f * lo) / (n + f),
        "high": (s + f * hi) / (n + f),
        "n_missing": f,
        "value_low": lo,
        "value_high": hi,
        "assumption": assumption,
    }


def quantile_failure_bounds(
    data, name: str | None = None, *, p: float = 0.5, n_missing: int | None = None
) -> tuple[float, float]:
    """Range of the empirical p-quantile over all n + f attempted realisations.

    The full-sample order statistic of rank k = ceil(p (n + f)) lies between
    the used sample's order statistics of ranks k - f and k, whatever the f
    missing values are (distribution-free; -inf/+inf when a rank is out of
    range).
    """
    x = np.sort(usable_values(data, name))
    if n_missing is None:
        n_missing = reader.accounting(data, name)["n_missing"] if isinstance(data, xr.Dataset) else 0
    f, n = int(n_missing), x.size
    if n == 0:
        return float("nan"), float("nan")
    k = max(1, math.ceil(p * (n + f)))
    lo = float(x[k - f - 1]) if k - f >= 1 else -math.inf
    hi = float(x[k - 1]) if k <= n else math.inf
    return lo, hi


# ----------------------------------------------------------------- rank correlations
def spearman(x, y) -> dict[str, float]:
    """Spearman rank correlation of paired samples (pairs with a non-finite member dropped)."""
    x = np.asarray(x, dtype=float)
    y = np.asarray(y, dtype=float)
    k = np.isfinite(x) & np.isfinite(y)
    x, y = x[k], y[k]
    if x.size < 3 or np.ptp(x) == 0 or np.ptp(y) == 0:
        return {"rho": float("nan"), "pvalue": float("nan"), "n": int(x.size)}
    r = _st.spearmanr(x, y)
    return {"rho": float(r.statistic), "pvalue": float(r.pvalue), "n": int(x.size)}


def rank_correlations(ds: xr.Dataset, name: str) -> dict[str, dict[str, float]]:
    """Spearman correlation of quantity ``name`` with each random input (ok realisations)."""
    v, idx = reader.ok_values(ds, name, return_index=True)
    out = {}
    for inp in reader.input_names(ds):
        out[inp] = spearman(np.asarray(ds[inp].values, dtype=float)[idx], v)
    return out
