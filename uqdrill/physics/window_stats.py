"""The within-window error of a time average: the estimators a simulation records beside its quantities.

A NumPy leaf of the physics (it imports nothing of uqdrill): ``collect_outputs`` computes
``<name>_se`` and ``<name>_tau`` of its time-average quantities with it, and
:mod:`uqdrill.stats.timeaverage` re-exports these functions (one implementation; the physics may
not import the stochastic side, whose package pulls in the store layer; docs/architecture.md).

* :func:`autocorrelation`, :func:`integrated_time`: rho(k) by FFT and tau_int = 1 + 2 sum rho(k)
  with Sokal's automatic window (c = 5), in samples.
* :func:`batch_means`: non-overlapping batch means, rule ``"fixed"`` (25 batches, none shorter
  than 10 samples) or ``"sqrt"`` (batch length floor(sqrt(n))).
* :func:`batch_se`: sd(batch means) / sqrt(B) of one series (the standard error of its mean).
* :func:`window_error`: (se by batch means, tau_int in seconds) of one series on a grid of step
  dt: what a simulation records as ``<name>_se`` and ``<name>_tau``.

docs/time-averages.md gives the estimators, their assumptions and their verification.

The FFT is NumPy's (pocketfft, as SciPy's: the same values bit for bit, tests/dynamics/test_window_fft.py):
importing ``scipy.fft`` costs a simulation process about 45 ms (it imports ``scipy.special``).
"""

from __future__ import annotations

import math

import numpy as np

__all__ = ["autocorrelation", "integrated_time", "batch_means", "batch_se", "window_error", "as_series",
           "SOKAL_C", "N_BATCHES", "MIN_BATCH_LENGTH", "BATCH_RULE"]

SOKAL_C = 5.0  #: Sokal's window constant c
N_BATCHES = 25  #: batches of the "fixed" rule
MIN_BATCH_LENGTH = 10  #: the "fixed" rule uses fewer batches rather than batches shorter than this
BATCH_RULE = "fixed"  #: the batch rule of the recorded standard errors


def as_series(x) -> np.ndarray:
    """One trajectory as a finite 1-d float array (ValueError otherwise)."""
    x = np.asarray(x, dtype=float)
    if x.ndim != 1:
        raise ValueError(f"expected one trajectory (a 1-d array), got shape {x.shape}")
    if not np.all(np.isfinite(x)):
        raise ValueError("the series has non-finite samples")
    return x


# ------------------------------------------------------------------ autocorrelation time
def fast_length(n: int) -> int:
    """The smallest m >= n whose prime factors are all at most 11 (pocketfft's fast lengths: what
    ``scipy.fft.next_fast_len(n)`` gives)."""
    m = max(int(n), 1)
    while True:
        r = m
        for p in (2, 3, 5, 7, 11):
            while r % p == 0:
                r //= p
        if r == 1:
            return m
        m += 1


def autocorrelation(x) -> np.ndarray:
    """Normalised autocorrelation rho(k), k = 0..n-1, of one series (FFT, zero-padded; biased 1/n form).

    A constant series has rho = [1, 0, 0, ...].
    """
    x = as_series(x)
    n = x.size
    y = x - x.mean()
    m = fast_length(2 * n)
    f = np.fft.rfft(y, n=m)
    acov = np.fft.irfft(f * np.conj(f), n=m)[:n]
    if not acov[0] > 0:
        out = np.zeros(n)
        out[0] = 1.0
        return out
    return acov / acov[0]


def integrated_time(x, *, c: float = SOKAL_C) -> tuple[float, int]:
    """(tau_int in samples, window M): tau(M) = 1 + 2 sum_{k=1}^M rho(k), M the smallest with M >= c tau(M).

    If no lag satisfies the rule (a series much shorter than c tau_int) the window is the last
    lag and the estimate is a lower bound; check n >= MIN_TAU_MULTIPLE tau_int. An
    anti-correlated series can give tau_int < 1; it is floored at 1 / n.
    """
    rho = autocorrelation(x)
    taus = 2.0 * np.cumsum(rho) - 1.0
    ok = np.arange(taus.size) >= c * taus
    M = int(np.argmax(ok)) if ok.any() else taus.size - 1
    return float(max(taus[M], 1.0 / taus.size)), M


# ------------------------------------------------------------------ batch means
def batch_means(x, *, n_batches: int = N_BATCHES, rule: str = "fixed",
                min_batch_length: int = MIN_BATCH_LENGTH) -> tuple[np.ndarray, int]:
    """(batch means, batch length b) of non-overlapping consecutive batches.

    ``rule="fixed"``: B = min(n_batches, n // min_batch_length) batches of b = n // B samples;
    ``rule="sqrt"``: b = floor(sqrt(n)), B = n // b (Flegal & Jones 2010). The trailing
    n - B b samples are not batched. Fewer than 2 batches gives an empty array.
    """
    x = as_series(x)
    n = x.size
    if rule == "fixed":
        B = min(int(n_batches), n // max(1, int(min_batch_length)))
        b = n // B if B > 0 else 0
    elif rule == "sqrt":
        b = max(1, int(math.isqrt(n)))
        B = n // b
    else:
        raise ValueError(f"rule = {rule!r}: 'fixed' or 'sqrt'")
    if B < 2:
        return np.zeros(0), int(b)
    return x[: B * b].reshape(B, b).mean(axis=1), int(b)


def batch_se(x, *, n_batches: int = N_BATCHES, rule: str = BATCH_RULE,
             min_batch_length: int = MIN_BATCH_LENGTH) -> float:
    """Batch-means standard error of the mean of ``x``: sd(batch means, ddof 1) / sqrt(B).

    NaN when the series holds fewer than 2 batches (``rule="fixed"``: fewer than
    2 ``min_batch_length`` samples).
    """
    bm, _ = batch_means(x, n_batches=n_batches, rule=rule, min_batch_length=min_batch_length)
    if bm.size < 2:
        return float("nan")
    return float(np.std(bm, ddof=1) / math.sqrt(bm.size))


def window_error(x, dt: float, *, n_batches: int = N_BATCHES, rule: str = BATCH_RULE,
                 min_batch_length: int = MIN_BATCH_LENGTH, c: float = SOKAL_C) -> tuple[float, float]:
    """(standard error of the mean of ``x`` by batch means, tau_int of ``x`` in seconds).

    ``x`` is the series whose mean is the quantity (or, for a smooth function of means such as a
    ratio, its linearised influence series, whose mean is 0 and whose batch means give the
    delta-method standard error). ``dt``: the grid step [s]. Both NaN for fewer than 2 samples;
    the se NaN for fewer than 2 batches. A constant series gives se 0 and tau_int one step.
    """
    x = as_series(x)
    if x.size < 2:
        return float("nan"), float("nan")
    tau, _ = integrated_time(x, c=c)
    se = batch_se(x, n_batches=n_batches, rule=rule, min_batch_length=min_batch_length)
    return se, float(tau) * float(dt)
