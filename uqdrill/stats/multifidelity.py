"""Multifidelity estimators of the mean of a high-fidelity model: MFMC and approximate control variates.

Arrays in, arrays out, like :mod:`uqdrill.stats.timeaverage`: a study layer runs the models, this module
decides where to run them and combines what they returned (docs/multifidelity.md).

* :func:`allocate` takes a pilot (an ``(n_pilot, M)`` array of the M models' outputs at the same inputs,
  column 0 the high-fidelity model) or a known covariance, the cost of one sample of each model and a
  budget (the pilot's cost counted) or a target variance / interval half-width, and returns an
  :class:`Allocation`: the estimator, the models it uses, the number of samples per model, the
  control-variate weights, the predicted variance and the gain over plain Monte Carlo at the same cost,
  and the :class:`SampleStructure` (explicit input indices per model) the study layer has to run.
  When no model subset gains over plain Monte Carlo, the allocation is plain Monte Carlo and says so.
* :func:`evaluate` takes the outputs of those runs and returns the estimate, a bootstrap interval of
  the realised estimator (inputs resampled consistently across models, within the blocks of the sample
  structure) and the predicted and realised variances (:class:`MultifidelityEstimate`).

Estimators (sign convention of Peherstorfer et al.: the weights multiply ``larger set - smaller set``)::

    Q = mean_0(z_0) + sum_k alpha_k [mean_k(z_k) - mean_k(z_k*)]

* ``"mfmc"``: multifidelity Monte Carlo (Peherstorfer, Willcox, Gunzburger, SIAM J. Sci. Comput. 38(5)
  A3163, 2016): models ordered by decreasing |rho_0k|, nested prefixes, z_k* = z_{k-1}; closed-form
  ratios and weights (:func:`mfmc_closed_form`), only for admissible model orderings.
* ``"acvmf"``: ACV-MF (Gorodetsky, Geraci, Eldred, Jakeman, J. Comput. Phys. 408, 2020): z_k* = z_0,
  z_k the first N_k inputs of one shared sequence.
* ``"acvis"``: ACV-IS (same paper): z_k* = z_0, z_k = z_0 plus N_k - N inputs of model k alone.
* ``"best"``: all three, the lowest predicted variance kept.

The mean of any per-sample output is estimated; an exceedance probability P(Y_0 > t) is the mean of the
indicator (:func:`indicators`). The variance of Y_0 is not estimated here (it needs the fourth-moment
covariances of the sample variances; docs/multifidelity.md).
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass, field
from functools import cached_property
from typing import Any, Sequence

import numpy as np
from scipy import optimize as _opt
from scipy import stats as _st

from .bootstrap import _st_warnings, auto_method, resample_batch, resample_rng
from .interval import Interval

__all__ = [
    "METHODS",
    "SampleStructure",
    "Allocation",
    "MultifidelityEstimate",
    "pilot_covariance",
    "mfmc_closed_form",
    "mfmc_admissible",
    "acv_variance",
    "optimal_weights",
    "structure",
    "allocate",
    "evaluate",
    "indicators",
]

METHODS = ("mfmc", "acvmf", "acvis")
_R_MAX = 1e7  # largest sample ratio N_k / N the optimiser considers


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


# ----------------------------------------------------------------- sample structures
@dataclass(frozen=True)
class SampleStructure:
    """Where each model runs and which sets enter the estimator, as explicit input indices.

    The study layer draws ``n_inputs`` independent inputs (global indices 0 .. n_inputs-1), runs the
    model ``models[k]`` (a pilot column) at the inputs ``runs[k]``, and gives :func:`evaluate` those
    outputs in that order. The estimator is ``mean_0(hf) + sum_k alpha_k [mean_k(plain[k]) -
    mean_k(star[k])]`` (k >= 1; ``star[0]`` and ``plain[0]`` are empty). The counts define the structure;
    the index arrays are built when first asked for.
    """

    kind: str
    models: tuple
    n_hf: int
    n_lf: tuple

    @property
    def n_inputs(self) -> int:
        if self.kind == "acvis":
            return int(self.n_hf + sum(v - self.n_hf for v in self.n_lf))
        return int(max((self.n_hf,) + tuple(self.n_lf)))

    @cached_property
    def hf(self) -> np.ndarray:
        return np.arange(self.n_hf, dtype=np.int64)

    @cached_property
    def star(self) -> tuple:
        empty = np.zeros(0, dtype=np.int64)
        if self.kind == "mfmc":
            prev = (self.n_hf,) + tuple(self.n_lf[:-1])
            return (empty,) + tuple(np.arange(p, dtype=np.int64) for p in prev)
        return (empty,) + tuple(self.hf for _ in self.n_lf)

    @cached_property
    def plain(self) -> tuple:
        empty = np.zeros(0, dtype=np.int64)
        if self.kind != "acvis":
            return (empty,) + tuple(np.arange(v, dtype=np.int64) for v in self.n_lf)
        out, off = [empty], self.n_hf
        for v in self.n_lf:
            out.append(np.concatenate([self.hf, np.arange(off, off + v - self.n_hf, dtype=np.int64)]))
            off += v - self.n_hf
        return tuple(out)

    @property
    def runs(self) -> tuple:
        """Sorted input indices at which each model must be evaluated (z_k* is inside z_k here)."""
        return (self.hf,) + tuple(self.plain[1:])

    @property
    def samples(self) -> tuple:
        """Number of evaluations of each model."""
        return (int(self.n_hf),) + tuple(int(v) for v in self.n_lf)

    def sets(self) -> list[tuple[int, np.ndarray, str]]:
        """(position of the model in ``models``, input indices, role) of the 2K - 1 sets of the estimator."""
        out = [(0, self.hf, "hf")]
        for k in range(1, len(self.models)):
            out += [(k, self.star[k], "star"), (k, self.plain[k], "plain")]
        return out

    def membership(self) -> np.ndarray:
        """Boolean (n_sets, n_inputs): which inputs belong to which set."""
        s = self.sets()
        b = np.zeros((len(s), self.n_inputs), dtype=bool)
        for i, (_, idx, _) in enumerate(s):
            b[i, idx] = True
        return b

    def sizes(self) -> np.ndarray:
        """|S_a| of the 2K - 1 sets."""
        return _continuous_overlaps(self.kind, np.asarray(self.n_lf, dtype=float) / self.n_hf)[0] * self.n_hf

    def overlaps(self) -> np.ndarray:
        """|S_a intersect S_b| for every pair of sets (exact: the structures are prefixes or disjoint blocks)."""
        o = _continuous_overlaps(self.kind, np.asarray(self.n_lf, dtype=float) / self.n_hf)[1] * self.n_hf
        return np.rint(o)

    def to_dict(self) -> dict[str, Any]:
        return {"kind": self.kind, "models": list(self.models), "n_inputs": self.n_inputs,
                "samples": list(self.samples), "runs": [r.tolist() for r in self.runs], "hf": self.hf.tolist(),
                "star": [x.tolist() for x in self.star], "plain": [x.tolist() for x in self.plain]}


def structure(kind: str, models: Sequence[int], n_hf: int, n_lf: Sequence[int] = ()) -> SampleStructure:
    """The sample structure of estimator ``kind`` ("mc", "mfmc", "acvmf", "acvis") with ``n_hf`` samples
    of the high-fidelity model and ``n_lf[k-1]`` evaluations of low-fidelity model ``models[k]``.

    mc: z_0 = inputs 0..N-1. mfmc: nested prefixes, z_k = 0..N_k-1, z_k* = z_{k-1} (needs N_k >= N_{k-1}).
    acvmf: z_k = 0..N_k-1, z_k* = z_0. acvis: z_k* = z_0, z_k = z_0 plus N_k - N inputs used by model k only.
    """
    models = tuple(int(m) for m in models)
    n_lf = tuple(int(v) for v in n_lf)
    n = int(n_hf)
    if kind not in ("mc",) + METHODS:
        raise ValueError(f"kind = {kind!r}: one of 'mc', {', '.join(map(repr, METHODS))}")
    if n < 1:
        raise ValueError(f"n_hf = {n_hf}: at least one high-fidelity sample")
    if len(n_lf) != len(models) - 1:
        raise ValueError(f"n_lf: one count per low-fidelity model ({len(models) - 1}); got {len(n_lf)}")
    if kind == "mc" and len(models) != 1:
        raise ValueError("kind 'mc' uses the high-fidelity model alone")
    if any(v < n for v in n_lf):
        raise ValueError(f"n_lf = {list(n_lf)}: every low-fidelity model needs at least n_hf = {n} samples")
    if kind == "mfmc" and any(b < a for a, b in zip(n_lf, n_lf[1:])):
        raise ValueError(f"n_lf = {list(n_lf)}: MFMC needs non-decreasing counts")
    return SampleStructure(kind, models, n, n_lf)


def _continuous_overlaps(kind: str, r: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Set sizes and overlaps in units of N (the high-fidelity sample count) for ratios r_k = N_k / N."""
    k = len(r)
    if kind == "mfmc":
        prev = np.concatenate([[1.0], r[:-1]])
        sizes = np.concatenate([[1.0], np.ravel(np.column_stack([prev, r]))]) if k else np.ones(1)
        return sizes, np.minimum.outer(sizes, sizes)
    sizes = np.concatenate([[1.0], np.ravel(np.column_stack([np.ones(k), r]))]) if k else np.ones(1)
    if kind in ("acvmf", "mc"):
        return sizes, np.minimum.outer(sizes, sizes)
    if kind == "acvis":
        o = np.ones((2 * k + 1, 2 * k + 1))
        for i in range(k):
            o[2 + 2 * i, 2 + 2 * i] = r[i]
        return sizes, o
    raise ValueError(f"kind = {kind!r}")


def _set_covariance(c_models: np.ndarray, sizes: np.ndarray, overlaps: np.ndarray) -> np.ndarray:
    """Cov[mean_a(S_a), mean_b(S_b)] = C_ab |S_a n S_b| / (|S_a| |S_b|) for iid inputs; ``c_models`` is the
    model covariance expanded to the sets ((K) models -> (2K-1) sets)."""
    return c_models * overlaps / np.outer(sizes, sizes)


def _expand(c: np.ndarray) -> np.ndarray:
    k = c.shape[0]
    idx = np.array([0] + [m for m in range(1, k) for _ in (0, 1)])
    return c[np.ix_(idx, idx)]


def _weights_and_variance(kcov: np.ndarray) -> tuple[np.ndarray, float]:
    """Optimal weights and the variance of Q = e_0 + D alpha (set-covariance ``kcov``)."""
    n_lf = (kcov.shape[0] - 1) // 2
    if n_lf == 0:
        return np.zeros(0), float(kcov[0, 0])
    d = np.zeros((kcov.shape[0], n_lf))
    for k in range(n_lf):
        d[1 + 2 * k, k], d[2 + 2 * k, k] = -1.0, 1.0
    g_mat = d.T @ kcov @ d
    g = d.T @ kcov[:, 0]
    scale = max(float(np.max(np.abs(np.diag(g_mat)))), 1e-300)
    live = np.flatnonzero(np.diag(g_mat) > 1e-12 * scale)  # Delta_k = 0 (N_k = N): weight 0
    alpha = np.zeros(n_lf)
    if live.size:
        gl = g_mat[np.ix_(live, live)]
        a, *_ = np.linalg.lstsq(gl, -g[live], rcond=1e-12)
        alpha[live] = a
    var = float(kcov[0, 0] + 2 * alpha @ g + alpha @ g_mat @ alpha)
    return alpha, max(var, 0.0)


def acv_variance(kind: str, cov, ratios, n_hf: float = 1.0, weights=None) -> tuple[float, np.ndarray]:
    """Predicted variance of estimator ``kind`` for the models of ``cov`` (in estimator order, model 0
    first) at ``n_hf`` high-fidelity samples and ratios r_k = N_k / N (continuous), with the optimal
    control-variate weights alpha = -G^{-1} g (G = Cov[Delta, Delta], g = Cov[Delta, Q_0]) or the given
    ``weights``. Returns (variance, weights)."""
    c = _as_cov(cov)
    r = np.asarray(ratios, dtype=float).ravel()
    if r.size != c.shape[0] - 1:
        raise ValueError(f"ratios: one per low-fidelity model ({c.shape[0] - 1}); got {r.size}")
    if np.any(~np.isfinite(r)) or np.any(r < 1):
        raise ValueError(f"ratios = {r.tolist()}: every ratio N_k / N must be finite and >= 1")
    if kind == "mfmc" and np.any(np.diff(np.concatenate([[1.0], r])) < 0):
        raise ValueError("ratios: MFMC needs non-decreasing ratios")
    if not (np.isfinite(n_hf) and n_hf > 0):
        raise ValueError(f"n_hf = {n_hf!r}: must be > 0")
    return _acv_var(kind, c, r, float(n_hf), weights)


def _acv_var(kind, c, r, n_hf=1.0, weights=None):
    sizes, o = _continuous_overlaps(kind, r)
    kcov = _set_covariance(_expand(c), sizes, o) / n_hf
    return _variance_with(kcov, weights)


def _variance_with(kcov, weights):
    if weights is None:
        a, v = _weights_and_variance(kcov)
        return v, a
    a = np.asarray(weights, dtype=float)
    e = np.zeros(kcov.shape[0])
    e[0] = 1.0
    for k, ak in enumerate(a):
        e[1 + 2 * k], e[2 + 2 * k] = -ak, ak
    return float(e @ kcov @ e), a


def optimal_weights(st: SampleStructure, cov) -> tuple[np.ndarray, float]:
    """Optimal control-variate weights and the predicted variance for the integer sample structure ``st``
    with the covariance ``cov`` of the pilot columns (indexed by ``st.models``)."""
    c = _as_cov(cov)[np.ix_(st.models, st.models)]
    kcov = _set_covariance(_expand(c), st.sizes(), st.overlaps())
    a, v = _weights_and_variance(kcov)
    return a, v


def _structure_variance(st: SampleStructure, c_sub: np.ndarray, weights) -> float:
    kcov = _set_covariance(_expand(c_sub), st.sizes(), st.overlaps())
    return _variance_with(kcov, weights)[0]


# ----------------------------------------------------------------- allocation
@dataclass(frozen=True)
class Allocation:
    """The estimator chosen by :func:`allocate`: what to run, the weights, the predicted variance.

    ``models`` are pilot columns in the estimator's order (model 0 first); ``samples`` the number of
    evaluations of each; ``weights`` alpha_k of the low-fidelity models (Peherstorfer's sign: they
    multiply mean(larger set) - mean(smaller set)); ``variance`` the predicted variance of the rounded
    allocation; ``variance_mc`` that of plain Monte Carlo spending the same total (pilot included) on
    the high-fidelity model, ``variance_reduction`` = variance_mc / variance (> 1: a gain, the pilot
    counted), ``mc_cost`` the total cost plain Monte Carlo needs for ``variance``; ``candidates`` every
    estimator and model subset considered (method, models, admissible, variance, cost).
    """

    method: str
    requested: str
    fell_back: bool
    reason: str
    models: tuple
    samples: tuple
    ratios: tuple
    weights: tuple
    structure: SampleStructure
    variance: float
    variance_continuous: float
    cost: float
    pilot_cost: float
    total_cost: float
    budget: float | None
    target_variance: float | None
    variance_mc: float
    variance_reduction: float
    mc_cost: float
    cov: np.ndarray
    costs: np.ndarray
    rho: np.ndarray
    candidates: tuple = field(default_factory=tuple)

    @property
    def n_hf(self) -> int:
        return int(self.samples[0])

    @property
    def cost_ratio(self) -> float:
        """Total cost (pilot included) over the cost of plain Monte Carlo for the same variance."""
        return self.total_cost / self.mc_cost

    def to_dict(self) -> dict[str, Any]:
        return {"method": self.method, "requested": self.requested, "fell_back": self.fell_back,
                "reason": self.reason, "models": list(self.models), "samples": list(self.samples),
                "ratios": list(self.ratios), "weights": list(self.weights), "variance": self.variance,
                "variance_continuous": self.variance_continuous, "cost": self.cost,
                "pilot_cost": self.pilot_cost, "total_cost": self.total_cost, "budget": self.budget,
                "target_variance": self.target_variance, "variance_mc": self.variance_mc,
                "variance_reduction": self.variance_reduction, "mc_cost": self.mc_cost,
                "cost_ratio": self.cost_ratio, "rho": self.rho.tolist(), "costs": self.costs.tolist(),
                "candidates": [dict(c) for c in self.candidates]}


def _optimise_ratios(kind: str, c: np.ndarray, w: np.ndarray, r_max: np.ndarray, spend: float | None,
                     starts: list[np.ndarray]) -> tuple[np.ndarray, float]:
    """Continuous relaxation: minimise V_1(r) * (w_0 + sum_k w_k r_k) (the variance x the budget spent)
    over 1 <= r_k <= r_max_k, with w_0 + sum_k w_k r_k <= spend (N >= 1) when a budget is given; SLSQP on
    log r from several starts, the best kept."""
    k = c.shape[0] - 1
    ub = np.log(np.maximum(r_max, 1.0))

    def ratios(y):
        r = np.exp(np.clip(y, 0.0, ub))
        return np.maximum.accumulate(r) if kind == "mfmc" else r

    def obj(y):
        r = ratios(y)
        v, _ = _acv_var(kind, c, r)
        return math.log(max(v * (w[0] + float(w[1:] @ r)), 1e-300))

    cons = ()
    if spend is not None:
        cons = ({"type": "ineq", "fun": lambda y: (spend - w[0] - float(w[1:] @ np.exp(y))) / spend},)
    best_y, best_f = np.zeros(k), obj(np.zeros(k))
    for s in starts:
        y0 = np.clip(np.log(np.maximum(s, 1.0)), 0.0, ub)
        with np.errstate(all="ignore"):
            res = _opt.minimize(obj, y0, method="SLSQP", bounds=list(zip(np.zeros(k), ub)), constraints=cons,
                                options={"maxiter": 300, "ftol": 1e-12})
        y = np.clip(res.x, 0.0, ub)
        if spend is not None and w[0] + float(w[1:] @ ratios(y)) > spend * (1 + 1e-9):
            continue  # infeasible end point
        f = obj(y)
        if f < best_f:
            best_y, best_f = y, f
    return ratios(best_y), math.exp(best_f)


def _round_budget(kind, models, r, w, budget, max_samples):
    """Integer allocation within ``budget``: with the continuous N_c = B / (w_0 + sum w_k r_k), N = floor(N_c)
    and N_k = max(N, floor(r_k N_c)) (each count rounded down, so the cost stays within B), N_k at most
    max(N, max_samples)."""
    unit = w[0] + float(w[1:] @ r)
    n_c = budget / unit * (1 + 1e-12)
    n = int(math.floor(n_c))
    if n < 1:
        return None
    n_lf = [max(n, min(max_samples, int(math.floor(rk * n_c)))) for rk in r]
    if kind == "mfmc":
        n_lf = list(np.maximum.accumulate([n] + n_lf)[1:])
    while n * w[0] + float(w[1:] @ np.array(n_lf, dtype=float)) > budget * (1 + 1e-9):  # pragma: no cover
        n_lf = [max(n, v - 1) for v in n_lf]
    return structure(kind, models, n, n_lf)


def _round_target(kind, models, r, v1, target, c_sub, weights_fn, max_samples):
    """Integer allocation reaching ``target``: N = ceil(V_1 / target), N_k = ceil(r_k N), N grown until the
    predicted variance of the integer allocation (optimal weights) is below the target."""
    n = max(1, int(math.ceil(v1 / target * (1 - 1e-12))))
    for _ in range(200):
        n_lf = [max(n, min(max_samples, int(math.ceil(rk * n)))) for rk in r]
        if kind == "mfmc":
            n_lf = list(np.maximum.accumulate([n] + n_lf)[1:])
        st = structure(kind, models, n, n_lf)
        a = weights_fn(st)
        v = _structure_variance(st, c_sub, a)
        if v <= target * (1 + 1e-12):
            return st, a, v
        n = n + max(1, int(math.ceil(0.01 * n)))
    raise RuntimeError("target variance not reached while growing N")  # pragma: no cover


def _mc_candidate(c, w, spend, target):
    s2 = float(c[0, 0])
    if target is None:
        n = int(math.floor(spend / w[0] * (1 + 1e-12)))
        if n < 1:
            return None
    else:
        n = max(1, int(math.ceil(s2 / target * (1 - 1e-12))))
    st = structure("mc", (0,), n)
    return {"method": "mc", "models": (0,), "admissible": True, "reason": "plain Monte Carlo",
            "structure": st, "weights": np.zeros(0), "ratios": np.zeros(0), "variance": s2 / n,
            "variance_continuous": s2 * w[0] / spend if target is None else target, "cost": n * float(w[0])}


def _candidate(kind, c, w, models, spend, target, max_samples):
    """Best allocation of estimator ``kind`` on the model subset ``models`` (model 0 first)."""
    sub = list(models)
    if kind == "mfmc":
        cf = mfmc_closed_form(c, w, sub)
        order = cf["order"]
        base = {"method": kind, "models": tuple(order), "admissible": cf["admissible"], "reason": cf["reason"]}
        if not cf["admissible"]:
            return base
        r = np.maximum.accumulate(np.maximum(cf["ratios"][1:], 1.0))
        alpha = cf["weights"]
        c_sub = c[np.ix_(order, order)]
        w_sub = w[order]
        factor = cf["variance_factor"]
        weights_fn = lambda st: alpha  # noqa: E731  (the closed-form weights are optimal for any N_k)
    else:
        order = sorted(sub)
        base = {"method": kind, "models": tuple(order), "admissible": True, "reason": "optimised"}
        c_sub = c[np.ix_(order, order)]
        w_sub = w[order]
        k = len(order) - 1
        if target is None:
            r_max = np.minimum(_R_MAX, np.maximum(1.0, (spend - w_sub[0]) / w_sub[1:]))
        else:
            r_max = np.full(k, _R_MAX)
        rho = _correlations(c_sub)[1:]
        with np.errstate(divide="ignore", invalid="ignore"):
            cv_r = 1.0 + np.sqrt(w_sub[0] * rho**2 / (w_sub[1:] * np.maximum(1 - rho**2, 1e-12)))
        starts = [np.full(k, 2.0), np.minimum(cv_r, r_max), np.minimum(np.sqrt(cv_r * r_max), r_max)]
        cf = mfmc_closed_form(c_sub, w_sub)
        if cf["admissible"]:
            inv = np.argsort(cf["order"][1:])  # closed-form ratios back to the sorted order
            starts.append(np.minimum(np.maximum(cf["ratios"][1:][inv], 1.0), r_max))
        r, factor = _optimise_ratios(kind, c_sub, w_sub, r_max, spend, starts)
        weights_fn = lambda st: optimal_weights(st, c)[0]  # noqa: E731
    if target is None:
        st = _round_budget(kind, base["models"], r, w_sub, spend, max_samples)
        if st is None:
            return {**base, "admissible": False, "reason": "budget too small for one sample of every model"}
        a = weights_fn(st)
        v = _structure_variance(st, c_sub, a)
        vc = factor / spend
    else:
        v1 = factor / (w_sub[0] + float(w_sub[1:] @ r))
        st, a, v = _round_target(kind, base["models"], r, v1, target, c_sub, weights_fn, max_samples)
        vc = target
    cost = float(np.dot(w[list(st.models)], st.samples))
    return {**base, "structure": st, "weights": np.asarray(a, dtype=float), "ratios": np.asarray(r),
            "variance": v, "variance_continuous": vc, "cost": cost}


def allocate(pilot=None, costs=None, *, cov=None, budget: float | None = None,
             target_variance: float | None = None, half_width: float | None = None, level: float = 0.95,
             method: str = "acvmf", select_models: bool = True, pilot_cost: float | None = None,
             max_samples: int = 10**7) -> Allocation:
    """The multifidelity allocation for a budget or a target.

    pilot: ``(n_pilot, M)`` outputs of the M models at the same n_pilot inputs (column 0 high fidelity;
    n_pilot >= M + 1), or ``cov=`` a known ``(M, M)`` covariance instead. costs: the cost of one sample of
    each model (> 0). Exactly one of ``budget`` (total, the pilot's cost included), ``target_variance``
    (of the estimate) or ``half_width`` (of the normal interval at ``level``: target variance
    (half_width / z)^2). pilot_cost: default n_pilot * sum(costs) with a pilot, 0 with ``cov``; pass the
    measured one when the models share work. method: "mfmc", "acvmf", "acvis" or "best" (all three).
    select_models: search every model subset containing model 0 and keep the best admissible one;
    False: all models (MFMC falls back to plain Monte Carlo if that ordering is not admissible).
    max_samples: the most evaluations of one low-fidelity model (the counts are clipped there and the
    weights and variance are those of the clipped allocation).
    Plain Monte Carlo is always a candidate: when it wins, the allocation is plain Monte Carlo,
    ``fell_back`` is True and ``reason`` says why.
    """
    if (pilot is None) == (cov is None):
        raise ValueError("give either pilot= (n_pilot, M) outputs or cov= an (M, M) covariance, not both/neither")
    if pilot is not None:
        y = _as_pilot(pilot)
        c = np.atleast_2d(np.cov(y, rowvar=False, ddof=1))
        if not c[0, 0] > 0:
            raise ValueError("pilot: column 0 (the high-fidelity model) is constant; its variance must be > 0")
        n_pilot = y.shape[0]
    else:
        c = _as_cov(cov)
        n_pilot = 0
    m = c.shape[0]
    w = _as_costs(costs, m)
    if method not in METHODS + ("best",):
        raise ValueError(f"method = {method!r}: one of {', '.join(map(repr, METHODS + ('best',)))}")
    if not (isinstance(level, (float, int)) and 0 < level < 1):
        raise ValueError(f"level = {level!r}: must be in (0, 1)")
    if pilot_cost is None:
        p_cost = float(n_pilot * np.sum(w))
    else:
        p_cost = float(pilot_cost)
        if not (math.isfinite(p_cost) and p_cost >= 0):
            raise ValueError(f"pilot_cost = {pilot_cost!r}: must be finite and >= 0")
    given = [k for k, v in (("budget", budget), ("target_variance", target_variance), ("half_width", half_width))
             if v is not None]
    if len(given) != 1:
        raise ValueError(f"give exactly one of budget, target_variance, half_width; got {given or 'none'}")
    target = None
    if budget is not None:
        b = float(budget)
        if not math.isfinite(b) or b < p_cost + w[0]:
            raise ValueError(f"budget = {budget!r}: must be >= pilot cost + one high-fidelity sample = "
                             f"{p_cost:g} + {w[0]:g} = {p_cost + w[0]:g}")
        spend = b - p_cost
    else:
        if half_width is not None:
            h = float(half_width)
            if not (math.isfinite(h) and h > 0):
                raise ValueError(f"half_width = {half_width!r}: must be finite and > 0")
            target = (h / _st.norm.ppf(0.5 + level / 2)) ** 2
        else:
            target = float(target_variance)
            if not (math.isfinite(target) and target > 0):
                raise ValueError(f"target_variance = {target_variance!r}: must be finite and > 0")
        spend = None
    if not (isinstance(max_samples, (int, np.integer)) and max_samples >= 1):
        raise ValueError(f"max_samples = {max_samples!r}: an integer >= 1")
    rho = _correlations(c)

    kinds = list(METHODS) if method == "best" else [method]
    lf = [k for k in range(1, m) if rho[k] != 0.0]
    if select_models:
        subsets = [(0,) + s for n in range(1, len(lf) + 1) for s in itertools.combinations(lf, n)]
    else:
        subsets = [tuple(range(m))] if m > 1 else []
    cands = [_mc_candidate(c, w, spend, target)]
    for kind in kinds:
        for s in subsets:
            cands.append(_candidate(kind, c, w, s, spend, target, max_samples))
    usable = [cd for cd in cands if cd is not None and cd.get("structure") is not None]
    key = (lambda cd: cd["variance"]) if target is None else (lambda cd: cd["cost"])
    best = min(usable, key=lambda cd: (key(cd), cd["method"] != "mc"))  # ties: plain MC
    fell_back = best["method"] == "mc" and m > 1
    if fell_back:
        reason = ("no model subset reduces the variance below plain Monte Carlo's at the same budget"
                  if target is None else "no model subset reaches the target for less than plain Monte Carlo")
        if not subsets:
            reason = "no low-fidelity model is correlated with the high-fidelity one"
        elif not any(cd.get("structure") is not None for cd in cands[1:]):
            reason = "no admissible model subset (" + "; ".join(sorted({cd["reason"] for cd in cands[1:]})) + ")"
    else:
        reason = "plain Monte Carlo (one model)" if best["method"] == "mc" else (
            f"{best['method']} on models {list(best['models'])}")
    st = best["structure"]
    total = p_cost + best["cost"]
    s2w = float(c[0, 0] * w[0])
    var = float(best["variance"])
    summary = tuple({"method": cd["method"], "models": list(cd["models"]), "admissible": bool(cd["admissible"]),
                     "reason": cd["reason"], "variance": cd.get("variance"), "cost": cd.get("cost")}
                    for cd in cands if cd is not None)
    return Allocation(
        method=best["method"], requested=method, fell_back=fell_back, reason=reason, models=tuple(st.models),
        samples=st.samples, ratios=tuple(float(x) for x in best["ratios"]),
        weights=tuple(float(x) for x in best["weights"]), structure=st, variance=var,
        variance_continuous=float(best["variance_continuous"]), cost=float(best["cost"]), pilot_cost=p_cost,
        total_cost=total, budget=None if budget is None else float(budget), target_variance=target,
        variance_mc=s2w / total, variance_reduction=(s2w / total) / var if var > 0 else math.inf,
        mc_cost=s2w / var if var > 0 else 0.0, cov=c, costs=w, rho=rho, candidates=summary)


# ----------------------------------------------------------------- evaluation
@dataclass(frozen=True)
class MultifidelityEstimate:
    """The realised estimator: ``estimate``, the bootstrap ``interval`` (an
    :class:`~uqdrill.stats.interval.Interval`), ``predicted_variance`` (pilot covariance, the allocation's),
    ``realised_variance`` (unbiased, from the realised samples: sum over the blocks of inputs with the same
    set membership of n_b times the sample variance of the inputs' contributions),
    ``bootstrap_variance`` (the squared bootstrap standard error), and the allocation it came from."""

    estimate: float
    interval: Interval
    predicted_variance: float
    realised_variance: float
    bootstrap_variance: float
    method: str
    models: tuple
    samples: tuple
    weights: tuple
    cost: float
    total_cost: float

    def to_dict(self) -> dict[str, Any]:
        return {"estimate": self.estimate, "interval": self.interval.to_dict(),
                "predicted_variance": self.predicted_variance, "realised_variance": self.realised_variance,
                "bootstrap_variance": self.bootstrap_variance, "method": self.method,
                "models": list(self.models), "samples": list(self.samples), "weights": list(self.weights),
                "cost": self.cost, "total_cost": self.total_cost}


def _gather(st: SampleStructure, outputs) -> np.ndarray:
    """(n_models, n_inputs) with NaN where a model does not run."""
    runs = st.runs
    y = np.full((len(st.models), st.n_inputs), np.nan)
    if isinstance(outputs, np.ndarray) and outputs.ndim == 2:
        if outputs.shape[0] != st.n_inputs or outputs.shape[1] <= max(st.models):
            raise ValueError(f"outputs: a 2-d array must be (n_inputs, M) = ({st.n_inputs}, >= {max(st.models) + 1})"
                             f" indexed by input and pilot column; got {outputs.shape}")
        vals = [outputs[r, m] for r, m in zip(runs, st.models)]
    elif isinstance(outputs, dict):
        missing = [m for m in st.models if m not in outputs]
        if missing:
            raise ValueError(f"outputs: no values for models {missing} (keys are pilot columns {list(st.models)})")
        vals = [np.asarray(outputs[m], dtype=float) for m in st.models]
    else:
        vals = [np.asarray(v, dtype=float) for v in outputs]
        if len(vals) != len(st.models):
            raise ValueError(f"outputs: one array per model of the allocation ({len(st.models)}); got {len(vals)}")
    for k, (v, r) in enumerate(zip(vals, runs)):
        v = np.asarray(v, dtype=float).ravel()
        if v.size != r.size:
            raise ValueError(f"outputs for model {st.models[k]}: {v.size} values, the structure runs it at "
                             f"{r.size} inputs (structure.runs[{k}])")
        if not np.all(np.isfinite(v)):
            raise ValueError(f"outputs for model {st.models[k]}: non-finite values at positions "
                             f"{np.flatnonzero(~np.isfinite(v))[:5].tolist()}; the sample structure needs every value")
        y[k, r] = v
    return y


def evaluate(allocation: Allocation, outputs, *, level: float = 0.95, n_resamples: int = 999,
             method: str = "auto", seed: int | np.random.Generator | None = 0) -> MultifidelityEstimate:
    """Estimate, bootstrap interval and variances of the realised estimator of ``allocation``.

    outputs: the values of each model at ``allocation.structure.runs[k]`` (a sequence in the order of
    ``allocation.models``, or a dict pilot column -> values), or an ``(n_inputs, M)`` array indexed by
    input and pilot column. The weights are the allocation's (from the pilot, so the estimate is
    unbiased). The bootstrap resamples inputs with replacement within each block of inputs that belong
    to the same sets (so every model keeps its own value of a resampled input and every set its size);
    "auto" is BCa up to 5000 inputs and percentile above, as :func:`uqdrill.stats.bootstrap_ci`;
    ``n_resamples=0`` skips the bootstrap (NaN interval). Blocks of a single input are held fixed.
    """
    if not isinstance(allocation, Allocation):
        raise ValueError("allocation: the result of allocate()")
    if not (isinstance(level, (float, int)) and 0 < level < 1):
        raise ValueError(f"level = {level!r}: must be in (0, 1)")
    if not (isinstance(n_resamples, (int, np.integer)) and n_resamples >= 0):
        raise ValueError(f"n_resamples = {n_resamples!r}: an integer >= 0 (0: no bootstrap, the interval is NaN)")
    st = allocation.structure
    y = _gather(st, outputs)
    sets = st.sets()
    alpha = np.asarray(allocation.weights, dtype=float)
    coef = [1.0] + [s * a for a in alpha for s in (-1.0, 1.0)]
    # per-input contribution v(x) = sum over the sets S containing x of coef_S y_{m(S)}(x) / |S|
    d = np.zeros((len(st.models), st.n_inputs))  # d[k, x]: the multiplier of y_k(x) in the estimate
    for cf, (k, idx, _) in zip(coef, sets):
        if cf != 0.0 and idx.size:
            d[k, idx] += cf / idx.size
    v = np.sum(np.where(d != 0.0, d * np.nan_to_num(y), 0.0), axis=0)
    est = float(np.sum(v))
    # blocks: inputs with the same set membership; Q = sum_b sum_{x in b} v(x), blocks independent
    memb = st.membership()
    code = np.zeros(st.n_inputs, dtype=np.int64)
    for i in range(memb.shape[0]):
        code |= memb[i].astype(np.int64) << i
    order = np.argsort(code, kind="stable")
    cuts = np.flatnonzero(np.diff(code[order])) + 1
    groups = np.split(order, cuts)
    resampled = tuple(v[g] * g.size for g in groups if g.size >= 2)
    fixed = float(sum(v[g].sum() for g in groups if g.size < 2))
    # realised variance: sum_b n_b s^2(v on b); a block of one input uses the covariance of the inputs
    # where every model ran (z_0)
    realised = 0.0
    for g in groups:
        if g.size >= 2:
            realised += g.size * float(np.var(v[g], ddof=1))
        else:
            if st.n_hf < 2:
                realised = float("nan")
                break
            c0 = np.atleast_2d(np.cov(y[:, st.hf], ddof=1))
            realised += float(d[:, g[0]] @ c0 @ d[:, g[0]])
    if resampled and n_resamples > 0:
        meth = auto_method(method, st.n_inputs)

        def stat(*gs, axis=-1):
            return fixed + sum(np.mean(g, axis=axis) for g in gs)

        with np.errstate(all="ignore"), _st_warnings():
            res = _st.bootstrap(resampled, stat, n_resamples=n_resamples, vectorized=True, axis=-1,
                                confidence_level=level, method=meth, rng=resample_rng(seed),
                                batch=resample_batch(st.n_inputs, 1, 2, n_resamples))
        lo, hi, se = (float(res.confidence_interval.low), float(res.confidence_interval.high),
                      float(res.standard_error))
    else:
        meth, lo, hi, se = "none", float("nan"), float("nan"), float("nan")
    z = _st.norm.ppf(0.5 + level / 2)
    sd = math.sqrt(allocation.variance)
    interval = Interval(
        est, lo, hi, level,
        f"{allocation.method} estimator, stratified bootstrap {meth} ({n_resamples} resamples)",
        int(st.n_inputs),
        {"bootstrap_se": se, "predicted_se": sd, "normal_low": est - z * sd, "normal_high": est + z * sd,
         "samples": list(st.samples)})
    return MultifidelityEstimate(est, interval, float(allocation.variance), float(realised), se * se,
                                 allocation.method, tuple(st.models), tuple(st.samples), tuple(allocation.weights),
                                 allocation.cost, allocation.total_cost)
