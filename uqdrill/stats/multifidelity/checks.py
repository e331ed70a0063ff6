"""Input checks, correlations and the MFMC closed forms of :mod:`uqdrill.stats.multifidelity`."""

from __future__ import annotations

from typing import Any, Sequence

import numpy as np

__all__ = ["METHODS", "pilot_covariance", "indicators", "mfmc_admissible", "mfmc_closed_form"]

METHODS = ("mfmc", "acvmf", "acvis")


# ----------------------------------------------------------------- input checks
def _as_costs(costs, m: int) -> np.ndarray:
    w = np.asarray(costs, dtype=float)
    if w.ndim != 1 or w.size != m:
        raise ValueError(f"costs: need one cost per model, {m} values (shape ({m},)); got shape {w.shape}")
    bad = np.flatnonzero(~(np.isfinite(w) & (w > 0)))
    if bad.size:
        raise ValueError(f"costs[{bad[0]}] = {float(w[bad[0]])!r}: every cost must be finite and > 0 "
                         "(the cost of one sample of that model, e.g. CPU seconds)")
    return w


def _as_pilot(pilot) -> np.ndarray:
    y = np.asarray(pilot, dtype=float)
    if y.ndim == 1:
        y = y[:, None]
    if y.ndim != 2 or y.shape[1] < 1:
        raise ValueError(f"pilot: need a 2-d array (n_pilot, M), column 0 the high-fidelity model; got shape {y.shape}")
    n, m = y.shape
    if n < m + 1:
        raise ValueError(f"pilot: {n} rows for M = {m} models; the covariance needs n_pilot >= M + 1 = {m + 1}")
    bad = np.flatnonzero(~np.all(np.isfinite(y), axis=1))
    if bad.size:
        raise ValueError(f"pilot: rows {bad[:5].tolist()} hold non-finite values; every model must have a value "
                         "at every pilot input (drop the failed inputs from all columns)")
    return y


def _as_cov(cov) -> np.ndarray:
    c = np.asarray(cov, dtype=float)
    if c.ndim != 2 or c.shape[0] != c.shape[1] or c.shape[0] < 1:
        raise ValueError(f"cov: need a square (M, M) covariance matrix; got shape {c.shape}")
    if not np.all(np.isfinite(c)):
        raise ValueError("cov: holds non-finite entries")
    if not np.allclose(c, c.T, rtol=1e-10, atol=1e-14 * max(1.0, float(np.max(np.abs(c))))):
        raise ValueError("cov: must be symmetric")
    if not c[0, 0] > 0:
        raise ValueError(f"cov[0, 0] = {c[0, 0]!r}: the high-fidelity variance must be > 0 "
                         "(a constant high-fidelity output needs no estimator)")
    if np.any(np.diag(c) < 0):
        raise ValueError("cov: negative variance on the diagonal")
    return 0.5 * (c + c.T)


def _correlations(c: np.ndarray) -> np.ndarray:
    """rho_0k; 0 for a constant low-fidelity model (it cannot help)."""
    s = np.sqrt(np.diag(c))
    with np.errstate(invalid="ignore", divide="ignore"):
        rho = c[0] / (s[0] * s)
    rho = np.where(s > 0, rho, 0.0)
    return np.clip(rho, -1.0, 1.0)


def pilot_covariance(pilot) -> np.ndarray:
    """Sample covariance (ddof = 1) of the pilot's columns, ``(M, M)``."""
    y = _as_pilot(pilot)
    return np.atleast_2d(np.cov(y, rowvar=False, ddof=1))


def indicators(outputs, thresholds) -> np.ndarray:
    """``outputs > thresholds`` as floats (0/1), column-wise: the exceedance probability P(Y_0 > t_0) is
    the mean of column 0 of the result, and every estimator of this module applies unchanged (each model
    may have its own threshold, e.g. a shifted one for a biased cheap model)."""
    y = np.asarray(outputs, dtype=float)
    t = np.asarray(thresholds, dtype=float)
    return np.where(np.isfinite(y), (y > t).astype(float), np.nan)


# ----------------------------------------------------------------- MFMC closed forms
def mfmc_admissible(rho, costs) -> tuple[bool, str]:
    """Admissibility of an ordered MFMC model sequence (Peherstorfer et al. 2016, Thm. 3.4).

    ``rho``: correlations rho_0k with the high-fidelity model, in the estimator's order (rho[0] = 1);
    ``costs``: the per-sample costs in the same order. Admissible iff |rho_0| > |rho_1| > ... and
    w_{k-1} / w_k > (rho_{k-1}^2 - rho_k^2) / (rho_k^2 - rho_{k+1}^2) for k = 1..K-1 (rho_K = 0).
    """
    r2 = np.append(np.asarray(rho, dtype=float) ** 2, 0.0)
    w = np.asarray(costs, dtype=float)
    for k in range(1, len(w)):
        if not r2[k - 1] > r2[k]:
            return False, f"|rho| not strictly decreasing at model position {k}"
        if not r2[k] > r2[k + 1] or not w[k - 1] / w[k] > (r2[k - 1] - r2[k]) / (r2[k] - r2[k + 1]):
            return False, f"cost ratio condition fails at model position {k}"
    return True, "admissible"


def mfmc_closed_form(cov, costs, models: Sequence[int] | None = None) -> dict[str, Any]:
    """The MFMC estimator of Peherstorfer et al. (2016) for the models ``models`` (default all) of ``cov``.

    The models are put in order of decreasing |rho_0k| (model 0 first). Returns a dict: ``order`` (model
    indices in estimator order), ``rho``, ``admissible``, ``reason``, ``ratios`` r_k = N_k / N_0 =
    sqrt(w_0 (rho_k^2 - rho_{k+1}^2) / (w_k (1 - rho_1^2))), ``weights`` alpha_k = rho_0k sigma_0 / sigma_k,
    ``variance_factor`` = predicted variance x budget = sigma_0^2 (sum_k sqrt(w_k (rho_k^2 - rho_{k+1}^2)))^2
    (so the variance at a budget B spent on the estimator is variance_factor / B), and
    ``reduction`` = (variance at B) / (plain MC variance at B) = variance_factor / (sigma_0^2 w_0).
    ``ratios``, ``variance_factor`` and ``reduction`` are those of the formulas even when the ordering is
    not admissible (they are then not the optimum).
    """
    c = _as_cov(cov)
    w_all = _as_costs(costs, c.shape[0])
    rho_all = _correlations(c)
    models = list(range(c.shape[0])) if models is None else [int(k) for k in models]
    if not models or models[0] != 0 or len(set(models)) != len(models):
        raise ValueError(f"models: distinct indices starting with 0 (the high-fidelity model); got {models}")
    lf = sorted(models[1:], key=lambda k: -abs(rho_all[k]))
    order = [0] + lf
    rho, w = rho_all[order], w_all[order]
    sig = np.sqrt(np.diag(c))[order]
    r2 = np.append(rho**2, 0.0)
    ok, why = mfmc_admissible(rho, w)
    d = np.maximum(r2[:-1] - r2[1:], 0.0)
    with np.errstate(divide="ignore", invalid="ignore"):
        ratios = np.sqrt(w[0] * d / (w * (1.0 - r2[1]))) if len(order) > 1 else np.ones(1)
        weights = np.where(sig[1:] > 0, rho[1:] * sig[0] / sig[1:], 0.0)
    factor = c[0, 0] * float(np.sum(np.sqrt(w * d))) ** 2
    return {"order": order, "rho": rho, "admissible": ok, "reason": why, "ratios": ratios,
            "weights": weights, "variance_factor": factor, "reduction": factor / (c[0, 0] * w[0])}
