"""Time averages of one sampled trajectory: their error, the spin-up, the window they need.

Every quantity of a drillstring realisation is a time average of a signal x(t) over a window of
one chaotic trajectory. This module gives that average its own error bar and the diagnostics of
its window, for a signal sampled on a uniform grid t_i = t0 + i dt, i = 0..n-1 (NumPy/SciPy only,
arrays in, plain results out; nothing here knows about the model, a study or a store).

Conventions: a window ``(a, b)`` selects the samples with a <= t_i < b (half-open, so adjacent
windows are disjoint); the time average of a window is the mean of its samples (rectangle rule);
"samples" counts grid points and "seconds" multiplies by dt. Non-finite samples are refused.

Estimators (docs/time-averages.md gives the assumptions and references):

* :func:`integrated_time`: the integrated autocorrelation time tau_int = 1 + 2 sum_{k>=1} rho(k)
  in samples, with the autocorrelation from the FFT (zero-padded, :func:`autocorrelation`) and
  Sokal's automatic window: the sum stops at the smallest M with M >= c tau(M), c = 5 (Sokal
  1997; as in emcee's ``autocorr``, Foreman-Mackey et al. 2013). The estimate is trusted when the
  series holds at least :data:`MIN_TAU_MULTIPLE` = 50 tau_int samples (emcee's rule).
* :func:`batch_means`: non-overlapping batch means. Rule ``"fixed"`` (default): B = 25 batches
  (Schmeiser 1982's 10-30), fewer when a batch would hold fewer than ``min_batch_length``
  samples; rule ``"sqrt"``: batch length b = floor(sqrt(n)) and B = floor(n / b) batches (Flegal
  & Jones 2010). The last n - B b samples are left out of the batches (not out of the mean).
* :func:`time_average`: the mean with both standard errors, se_tau = sqrt(var tau_int / n)
  (var the lag-0 autocovariance) with a normal interval, and se_batch = sd(batch means) / sqrt(B)
  with a Student t(B - 1) interval; the effective sample size n / tau_int; the batch means.
* :func:`mser`: spin-up by MSER-5 (White 1997; White, Cobb & Spratt 2000): the series is reduced
  to means of 5 consecutive samples y_j, and the truncation d* minimises
  MSER(d) = sum_{j>=d} (y_j - mean_{j>=d} y)^2 / (m - d)^2 over d = 0..floor(m / 2) (the search
  is capped at the first half of the series). A minimum at the cap (``settled`` False) means the
  series is too short to tell where the transient ends.
* :func:`required_window`: n* = tau_int var / se*^2 samples for a target standard error se*
  (absolute, or relative to |mean|), the CLT scaling se^2 ~ var tau_int / n.
* :func:`window_bias`: the difference of a short window's average and a long one's with an
  interval: over K >= 2 trajectories from the spread of the K differences (t(K - 1)); on one
  trajectory from the two standard errors and, for overlapping windows, the covariance
  sigma^2_inf n_overlap / (n_s n_l) with sigma^2_inf = var tau_int of the long window.
* :func:`running_average`: the running mean with a pointwise band +- z sigma_inf / sqrt(k).
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from typing import Any, Sequence

import numpy as np
from scipy import stats as _st

# the estimators a simulation records beside its quantities live in the physics (a NumPy/SciPy
# leaf the physics may import); re-exported here unchanged (docs/architecture.md)
from uqdrill.physics.window_stats import (MIN_BATCH_LENGTH, N_BATCHES, SOKAL_C, autocorrelation,  # noqa: F401
                                          as_series as _series, batch_means, batch_se, integrated_time, window_error)

__all__ = [
    "TimeAverage",
    "MSER",
    "autocorrelation",
    "integrated_time",
    "batch_means",
    "time_average",
    "mser",
    "required_window",
    "window_bias",
    "running_average",
    "batch_se",
    "window_error",
    "window_slice",
    "SOKAL_C",
    "N_BATCHES",
    "MIN_BATCH_LENGTH",
    "MIN_TAU_MULTIPLE",
    "MSER_BATCH",
]

MIN_TAU_MULTIPLE = 50.0  #: tau_int is trusted when n >= 50 tau_int
MSER_BATCH = 5  #: MSER-5


def window_slice(n: int, dt: float, window: Sequence[float] | None, t0: float = 0.0) -> slice:
    """Indices of the samples t_i = t0 + i dt with a <= t_i < b (all if ``window`` is None)."""
    if window is None:
        return slice(0, n)
    a, b = (float(v) for v in window)
    if not b > a:
        raise ValueError(f"window {window}: the end must follow the start")
    eps = 1e-9
    i0 = max(0, int(math.ceil((a - t0) / dt - eps)))
    i1 = min(n, int(math.ceil((b - t0) / dt - eps)))
    if i1 <= i0:
        raise ValueError(f"window {window} holds no sample of the grid t0 = {t0}, dt = {dt}, n = {n}")
    return slice(i0, i1)


# ------------------------------------------------------------------ the time average
@dataclass(frozen=True)
class TimeAverage:
    """The time average of one window and its error (fields are plain floats and a tuple).

    ``se`` / ``low`` / ``high``: from tau_int (normal interval); ``se_batch`` / ``low_batch`` /
    ``high_batch``: from the batch means (t(B - 1) interval). ``variance`` is the lag-0
    autocovariance of the samples, ``sigma2_inf`` = variance tau_int (the asymptotic variance:
    se^2 = sigma2_inf / n). ``reliable`` is n >= MIN_TAU_MULTIPLE tau_int.
    """

    mean: float
    n: int
    dt: float
    t_start: float
    duration: float
    variance: float
    tau_int: float
    tau_int_seconds: float
    sokal_window: int
    ess: float
    sigma2_inf: float
    se: float
    low: float
    high: float
    n_batches: int
    batch_length: int
    batch_means: tuple
    se_batch: float
    low_batch: float
    high_batch: float
    level: float
    reliable: bool

    def to_dict(self) -> dict[str, Any]:
        d = asdict(self)
        d["batch_means"] = list(self.batch_means)
        return d


def time_average(x, dt: float = 1.0, *, t0: float = 0.0, window: Sequence[float] | None = None,
                 level: float = 0.95, c: float = SOKAL_C, n_batches: int = N_BATCHES, batch_rule: str = "fixed",
                 min_batch_length: int = MIN_BATCH_LENGTH) -> TimeAverage:
    """Time average of ``x`` (samples at t0 + i dt) over ``window`` (a, b) with its standard errors.

    Returns a :class:`TimeAverage`: the mean, tau_int (samples and seconds), the effective
    sample size n / tau_int, se from tau_int, the batch means and se from them, and their
    intervals at ``level``. Assumes the window is past the spin-up (see :func:`mser`).
    """
    x = _series(x)
    dt = float(dt)
    if not dt > 0:
        raise ValueError("dt must be positive")
    sl = window_slice(x.size, dt, window, t0)
    y = x[sl]
    n = y.size
    m = float(y.mean())
    var = float(np.mean((y - m) ** 2))
    if n >= 2:
        tau, M = integrated_time(y, c=c)
    else:
        tau, M = float("nan"), 0
    s2 = var * tau
    se = math.sqrt(s2 / n) if n >= 2 else float("nan")
    z = float(_st.norm.ppf(0.5 + level / 2.0))
    bm, b = batch_means(y, n_batches=n_batches, rule=batch_rule, min_batch_length=min_batch_length)
    B = bm.size
    if B >= 2:
        se_b = float(np.std(bm, ddof=1) / math.sqrt(B))
        h = float(_st.t.ppf(0.5 + level / 2.0, B - 1)) * se_b
    else:
        se_b = h = float("nan")
    return TimeAverage(
        mean=m, n=int(n), dt=dt, t_start=t0 + sl.start * dt, duration=n * dt, variance=var,
        tau_int=tau, tau_int_seconds=tau * dt, sokal_window=int(M), ess=n / tau if tau > 0 else float("nan"),
        sigma2_inf=s2, se=se, low=m - z * se, high=m + z * se, n_batches=int(B), batch_length=int(b),
        batch_means=tuple(float(v) for v in bm), se_batch=se_b, low_batch=m - h, high_batch=m + h,
        level=float(level), reliable=bool(n >= MIN_TAU_MULTIPLE * tau),
    )


# ------------------------------------------------------------------ spin-up
@dataclass(frozen=True)
class MSER:
    """MSER truncation: ``index`` samples to drop (a multiple of ``batch``), ``time`` = t0 + index dt.

    ``statistic`` is MSER(d) for d = 0..cap (in units of batches); ``settled`` is False when the
    minimum lies at the cap (the last batch searched), i.e. the transient may not be over.
    """

    index: int
    time: float
    batch: int
    cap: int
    settled: bool
    statistic: np.ndarray


def mser(x, dt: float = 1.0, *, t0: float = 0.0, batch: int = MSER_BATCH, max_fraction: float = 0.5) -> MSER:
    """Spin-up by MSER-``batch`` (default MSER-5, White 1997): the truncation minimising the
    squared standard error of the remaining mean, searched over the first ``max_fraction`` of the series.

    The trailing n mod ``batch`` samples are left out of the search.
    """
    x = _series(x)
    m = x.size // int(batch)
    if m < 4:
        raise ValueError(f"MSER-{batch} needs at least {4 * batch} samples, got {x.size}")
    y = x[: m * batch].reshape(m, batch).mean(axis=1)
    y = y - y.mean()  # shift for round-off; MSER is shift invariant
    s1 = np.cumsum(y[::-1])[::-1]  # sum_{j>=d}
    s2 = np.cumsum((y * y)[::-1])[::-1]
    k = np.arange(m, 0, -1, dtype=float)  # m - d
    stat = np.maximum(s2 - s1 * s1 / k, 0.0) / k**2
    cap = int(math.floor(max_fraction * m))
    d = int(np.argmin(stat[: cap + 1]))
    return MSER(index=d * int(batch), time=float(t0 + d * batch * dt), batch=int(batch), cap=cap,
                settled=bool(d < cap), statistic=stat[: cap + 1])


# ------------------------------------------------------------------ window for a target error
def required_window(ta: TimeAverage | None = None, *, target_se: float | None = None,
                    target_rel: float | None = None, sigma2_inf: float | None = None, mean: float | None = None,
                    dt: float | None = None) -> dict[str, float]:
    """Window n* = sigma2_inf / se*^2 samples (and n* dt seconds) for a target standard error.

    ``target_se`` absolute, or ``target_rel`` relative to |mean| (se* = target_rel |mean|).
    sigma2_inf = var tau_int, mean and dt come from ``ta`` or are given. Returns n_samples,
    seconds and factor = n* / n (with ``ta``: how much longer the window must be).
    """
    if ta is not None:
        sigma2_inf = ta.sigma2_inf if sigma2_inf is None else sigma2_inf
        mean = ta.mean if mean is None else mean
        dt = ta.dt if dt is None else dt
    if sigma2_inf is None:
        raise ValueError("give a TimeAverage or sigma2_inf")
    dt = 1.0 if dt is None else float(dt)
    if (target_se is None) == (target_rel is None):
        raise ValueError("give exactly one of target_se and target_rel")
    if target_se is None:
        if mean is None:
            raise ValueError("target_rel needs the mean")
        target_se = float(target_rel) * abs(float(mean))
    with np.errstate(divide="ignore"):
        n_star = float(sigma2_inf) / float(target_se) ** 2 if target_se > 0 else float("inf")
    out = {"n_samples": n_star, "seconds": n_star * dt, "target_se": float(target_se)}
    if ta is not None:
        out["factor"] = n_star / ta.n
    return out


# ------------------------------------------------------------------ short against long window
def window_bias(x, dt: float, short: Sequence[float], long: Sequence[float], *, t0: float = 0.0,
                level: float = 0.95, c: float = SOKAL_C) -> dict[str, Any]:
    """Bias of the ``short`` window's average against the ``long`` one's, with an interval.

    ``x``: one trajectory (n,) or K trajectories (K, n) on the same grid (independent, e.g.
    perturbed twins). With K >= 2 the bias is the mean of the K differences and its interval a
    t(K - 1) one from their spread (no model of the noise needed). With one trajectory the se
    of the difference is sqrt(se_s^2 + se_l^2 - 2 cov), se_l from tau_int of the long window,
    se_s the larger of the short window's own and sqrt(sigma2_inf(long) / n_s), and
    cov = sigma2_inf(long) n_overlap / (n_s n_l) (asymptotic, stationary noise); a transient in
    the short window counts as noise in its own se, so this interval is conservative then. Returns
    bias, se, low, high, rel_bias (bias / |long mean|) with rel_low, rel_high (the long mean
    taken as exact), short_mean, long_mean, n_traj, method.
    """
    X = np.asarray(x, dtype=float)
    X = X[None, :] if X.ndim == 1 else X
    if X.ndim != 2:
        raise ValueError("x: one trajectory (n,) or K trajectories (K, n)")
    K, n = X.shape
    ss, sl = window_slice(n, dt, short, t0), window_slice(n, dt, long, t0)
    ms = X[:, ss].mean(axis=1)
    ml = X[:, sl].mean(axis=1)
    diff = ms - ml
    if K >= 2:
        bias = float(diff.mean())
        se = float(diff.std(ddof=1) / math.sqrt(K))
        q = float(_st.t.ppf(0.5 + level / 2.0, K - 1))
        method = f"spread of {K} trajectories, t({K - 1})"
    else:
        a_s = time_average(X[0, ss], dt, c=c)
        a_l = time_average(X[0, sl], dt, c=c)
        overlap = max(0, min(ss.stop, sl.stop) - max(ss.start, sl.start))
        cov = a_l.sigma2_inf * overlap / (a_s.n * a_l.n)
        bias = float(diff[0])
        var_s = max(a_s.se**2, a_l.sigma2_inf / a_s.n)  # a short window is often too short for its own tau
        se = math.sqrt(max(var_s + a_l.se**2 - 2.0 * cov, 0.0))
        q = float(_st.norm.ppf(0.5 + level / 2.0))
        method = "one trajectory, se from tau_int of each window"
    lm = float(ml.mean())
    scale = abs(lm) if lm != 0 else float("nan")
    return {"bias": bias, "se": se, "low": bias - q * se, "high": bias + q * se,
            "rel_bias": bias / scale, "rel_low": (bias - q * se) / scale, "rel_high": (bias + q * se) / scale,
            "short_mean": float(ms.mean()), "long_mean": lm, "n_traj": int(K), "level": float(level),
            "method": method}


# ------------------------------------------------------------------ running average
def running_average(x, dt: float = 1.0, *, t0: float = 0.0, start: float | None = None, n_points: int = 200,
                    level: float = 0.95, c: float = SOKAL_C) -> dict[str, np.ndarray]:
    """Running time average from ``start`` (default t0) with a pointwise band +- z sqrt(sigma2_inf / k).

    sigma2_inf = var tau_int is estimated once on the whole series after ``start``; the band at
    k samples is pointwise (not simultaneous) and is trusted where k >= MIN_TAU_MULTIPLE tau_int
    (key ``reliable``). About ``n_points`` log-spaced end points. Keys: time (end of the window),
    n, mean, se, low, high, reliable; and tau_int (samples).
    """
    x = _series(x)
    i0 = 0 if start is None else window_slice(x.size, dt, (start, t0 + (x.size + 1) * dt), t0).start
    y = x[i0:]
    ta = time_average(y, dt, c=c)
    k = np.unique(np.round(np.geomspace(1, y.size, max(2, int(n_points)))).astype(np.int64))
    csum = np.cumsum(y - ta.mean)
    mean = ta.mean + csum[k - 1] / k
    se = np.sqrt(ta.sigma2_inf / k)
    z = float(_st.norm.ppf(0.5 + level / 2.0))
    return {"time": t0 + (i0 + k) * dt, "n": k, "mean": mean, "se": se, "low": mean - z * se,
            "high": mean + z * se, "reliable": k >= MIN_TAU_MULTIPLE * ta.tau_int, "tau_int": ta.tau_int}
