"""Intrinsic (trajectory) against parametric (input) variance from replicated realisations.

A stochastic simulator gives Q = m(X) + e with m(X) = E[Q|X] and Var(e|X) = s^2(X): for a
drillstring, X the random inputs and e the trajectory noise of a finite window of a chaotic
path. With R replicate trajectories per input sample, an (N, R) array Y (row n: input sample
n, NaN = missing replicate), the law of total variance

    Var[Q] = E[Var(Q|X)] + Var(E[Q|X]) = V_i (intrinsic) + V_p (parametric)

is estimated by one-way random-effects ANOVA moments (NumPy/SciPy only; nothing here knows
about a study or a store). With R_n >= 1 finite replicates in row n, ybar_n their mean:

* V_i = sum_n sum_r (y_nr - ybar_n)^2 / sum_n (R_n - 1), the pooled within-row variance
  (rows with R_n = 1 add nothing); unbiased for E[s^2(X)] also when s depends on X;
* V_p = var_n(ybar_n) (ddof 1, rows with R_n >= 1) - V_i mean_n(1 / R_n), since
  Var(ybar_n) = V_p + E[s^2(X) / R_n]; unbiased when the missing replicates do not depend on X.
  With equal R this is the ANOVA estimator (MSB - MSW) / R; for unequal R it is the
  unweighted-means form, which stays unbiased when s depends on X (the weighted ANOVA with
  Searle's n0 does not). V_p can come out negative (a small V_p estimated with noise): it is
  not clipped;
* V_T = V_p + V_i and the intrinsic share eta = V_i / V_T.

Intervals (``method``):

* ``"bootstrap"`` (default): :func:`scipy.stats.bootstrap` over input samples (rows resampled
  whole, replicates kept together), percentile or BCa; valid for iid input samples, no normality
  needed (conservative for QMC or Latin-hypercube inputs);
* ``"anova-f"``: the normal-theory formulas of the balanced one-way model (Searle, Casella &
  McCulloch 1992, ch. 3): V_i from chi^2(sum(R_n - 1)) (exact), eta from the F(N - 1, sum(R_n - 1))
  interval of the intraclass correlation (exact for equal R), V_p and V_T by Satterthwaite's
  approximation. They assume m(X) and e normal and s constant, and use n0 = (M - sum R_n^2 / M) /
  (N - 1) (M = sum R_n) when R is unequal (approximate).

The best any surrogate f(X) of m can do (:func:`q2_bound`): validated against single
replicates, E[(Q - f(X))^2] >= E[(Q - m(X))^2] = V_i, so Q^2 = 1 - MSE / Var[Q] <= 1 - eta;
validated against means of R replicates, whose variance is V_p + V_i / R and whose noise is
V_i / R, Q^2 <= V_p / (V_p + V_i / R) = (1 - eta) / (1 - eta + eta / R), with 1 / R replaced by
mean_n(1 / R_n) for unequal R. :func:`conditional_mean_q2` turns a Q^2 measured against noisy
means into the Q^2 against m itself.

Sobol' indices: E[Q|X_i] = E[m(X)|X_i], so the first-order index of input i over the total
variance is S_i^m (1 - eta), S_i^m that of m (:func:`with_intrinsic`); eta is its own entry.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Any, Mapping

import numpy as np
from scipy import stats as _st

__all__ = [
    "VarianceSplit",
    "components",
    "variance_split",
    "q2_bound",
    "conditional_mean_q2",
    "with_intrinsic",
    "replicate_means",
    "fit_conditional_mean_pce",
    "METHODS",
]

METHODS = ("bootstrap", "anova-f")
_KEYS = ("parametric", "intrinsic", "total", "intrinsic_share")


def _table(Y) -> np.ndarray:
    Y = np.asarray(Y, dtype=float)
    if Y.ndim != 2:
        raise ValueError(f"expected an (N input samples, R replicates) array, got shape {Y.shape}")
    Y = np.where(np.isfinite(Y), Y, np.nan)
    return Y[np.isfinite(Y).any(axis=1)]


def replicate_means(Y) -> tuple[np.ndarray, np.ndarray]:
    """(ybar_n, R_n): the mean and the number of finite replicates of each row (NaN, 0 for an empty row)."""
    Y = np.asarray(Y, dtype=float)
    fin = np.isfinite(Y)
    r = fin.sum(axis=-1)
    with np.errstate(invalid="ignore", divide="ignore"):
        m = np.where(fin, Y, 0.0).sum(axis=-1) / r
    return np.where(r > 0, m, np.nan), r


def components(Y) -> dict[str, np.ndarray]:
    """Moment estimates of V_p, V_i, V_T and eta from Y of shape (..., N, R), NaN = missing.

    Vectorised over the leading axes (the bootstrap and repeated experiments). Every row of
    the last two axes must hold at least one finite value. Keys: parametric, intrinsic, total,
    intrinsic_share, mean (of the row means), mean_inv_r (mean of 1 / R_n), dof_within.
    """
    Y = np.asarray(Y, dtype=float)
    fin = np.isfinite(Y)
    r = fin.sum(axis=-1)
    ybar, _ = replicate_means(Y)
    dev = np.where(fin, Y - ybar[..., None], 0.0)
    dof_w = (r - 1).sum(axis=-1)
    with np.errstate(invalid="ignore", divide="ignore"):
        vi = (dev * dev).sum(axis=(-1, -2)) / dof_w
        inv_r = (1.0 / r).mean(axis=-1)
        vp = np.var(ybar, axis=-1, ddof=1) - vi * inv_r
        vt = vp + vi
        share = vi / vt
    return {"parametric": vp, "intrinsic": vi, "total": vt, "intrinsic_share": share,
            "mean": ybar.mean(axis=-1), "mean_inv_r": inv_r, "dof_within": dof_w}


@dataclass(frozen=True)
class VarianceSplit:
    """Estimates and intervals of the split. Each of parametric, intrinsic, total and
    intrinsic_share is a (estimate, low, high) tuple; q2_single / q2_means are the Q^2
    bounds (:func:`q2_bound`) for single replicates and for the R_n-replicate means, as
    (estimate, low, high) from the share's interval. Nothing is clipped: a negative V_p
    estimate (no detectable input effect) gives a share above 1."""

    parametric: tuple
    intrinsic: tuple
    total: tuple
    intrinsic_share: tuple
    q2_single: tuple
    q2_means: tuple
    mean: float
    n_inputs: int
    n_values: int
    replicates: tuple  # (min, max) R_n
    mean_inv_r: float
    level: float
    method: str
    f_pvalue: float  # ANOVA F test of V_p = 0 (normal theory)

    def to_dict(self) -> dict[str, Any]:
        return {k: (list(v) if isinstance(v, tuple) else v) for k, v in asdict(self).items()}

    def line(self, name: str = "Q") -> str:
        """The one-line statement for a report: how much of the variance no input explains."""
        e, lo, hi = self.intrinsic_share
        return (f"{name}: {100 * e:.0f} % of its variance [{100 * lo:.0f}, {100 * hi:.0f}] at "
                f"{100 * self.level:.0f} % is trajectory noise that no input explains "
                f"(N = {self.n_inputs} inputs, R = {self.replicates[0]}-{self.replicates[1]} replicates)")


def _anova_f(Y: np.ndarray, est: Mapping[str, Any], level: float) -> dict[str, tuple]:
    fin = np.isfinite(Y)
    r = fin.sum(axis=1).astype(float)
    N, M = r.size, r.sum()
    ybar, _ = replicate_means(Y)
    grand = np.nansum(Y) / M
    df_b, df_w = N - 1, float(est["dof_within"])
    msb = float(np.sum(r * (ybar - grand) ** 2) / df_b)
    msw = float(est["intrinsic"])
    n0 = (M - np.sum(r * r) / M) / df_b
    a = 1.0 - level
    # V_i: SSW / V_i ~ chi2(df_w)
    vi = (df_w * msw / _st.chi2.ppf(1 - a / 2, df_w), df_w * msw / _st.chi2.ppf(a / 2, df_w))
    # intraclass correlation rho = V_p / V_T from F = MSB / MSW ~ (1 + n0 rho / (1 - rho)) F(df_b, df_w)
    F = msb / msw
    fl, fu = F / _st.f.ppf(1 - a / 2, df_b, df_w), F / _st.f.ppf(a / 2, df_b, df_w)
    icc = ((fl - 1) / (fl + n0 - 1), (fu - 1) / (fu + n0 - 1))
    share = (float(np.clip(1 - icc[1], 0, 1)), float(np.clip(1 - icc[0], 0, 1)))

    def satterthwaite(coef_b, coef_w):  # interval of coef_b MSB + coef_w MSW
        v = coef_b * msb + coef_w * msw
        den = (coef_b * msb) ** 2 / df_b + (coef_w * msw) ** 2 / df_w
        nu = v * v / den if den > 0 else float("nan")
        if not v > 0:
            return (float("nan"), float("nan"))
        return (nu * v / _st.chi2.ppf(1 - a / 2, nu), nu * v / _st.chi2.ppf(a / 2, nu))

    out = {"intrinsic": vi, "intrinsic_share": share, "parametric": satterthwaite(1 / n0, -1 / n0),
           "total": satterthwaite(1 / n0, 1 - 1 / n0)}
    out = {k: tuple(float(t) for t in v) for k, v in out.items()}
    out["_p"] = float(_st.f.sf(F, df_b, df_w))
    return out


def variance_split(Y, *, level: float = 0.95, method: str = "bootstrap", n_resamples: int = 999,
                   bootstrap_method: str = "percentile", seed: int | np.random.Generator | None = 0) -> VarianceSplit:
    """Var[Q] = E[Var(Q|X)] + Var(E[Q|X]) from Y (N, R), NaN = missing, with intervals at ``level``.

    ``method``: "bootstrap" over input samples (``bootstrap_method`` "percentile" or "BCa",
    ``n_resamples``, ``seed``) or "anova-f" (normal-theory formulas; see the module). Rows
    without a finite value are dropped; at least 2 rows and one row with 2 replicates are needed.
    """
    if method not in METHODS:
        raise ValueError(f"method = {method!r}: one of {METHODS}")
    Y = _table(Y)
    est = components(Y)
    N = Y.shape[0]
    if N < 2 or not est["dof_within"] > 0:
        raise ValueError("need at least 2 input samples and one with 2 finite replicates")
    point = {k: float(est[k]) for k in _KEYS}
    f = _anova_f(Y, est, level)
    if method == "anova-f":
        iv = {k: f[k] for k in _KEYS}
    else:
        def stat(idx, axis=-1):
            c = components(Y[np.asarray(idx, dtype=np.int64)])
            return np.stack([c[k] for k in _KEYS])

        rng = seed if isinstance(seed, np.random.Generator) else np.random.default_rng(seed)
        batch = max(1, int(2**24 // max(1, Y.size)))
        with np.errstate(all="ignore"):
            res = _st.bootstrap((np.arange(N),), stat, vectorized=True, n_resamples=n_resamples,
                                confidence_level=level, method=bootstrap_method, rng=rng,
                                batch=min(batch, n_resamples))
        lo, hi = res.confidence_interval
        iv = {k: (float(lo[i]), float(hi[i])) for i, k in enumerate(_KEYS)}
        method = f"bootstrap {bootstrap_method} over input samples ({n_resamples} resamples)"
    trip = {k: (point[k], *iv[k]) for k in _KEYS}
    h = float(est["mean_inv_r"])
    e, slo, shi = trip["intrinsic_share"]
    _, r = replicate_means(Y)
    return VarianceSplit(
        **trip,
        q2_single=(q2_bound(e), q2_bound(shi), q2_bound(slo)),
        q2_means=(q2_bound(e, mean_inv_r=h), q2_bound(shi, mean_inv_r=h), q2_bound(slo, mean_inv_r=h)),
        mean=float(est["mean"]), n_inputs=int(N), n_values=int(r.sum()), replicates=(int(r.min()), int(r.max())),
        mean_inv_r=h, level=float(level), method=method, f_pvalue=f["_p"],
    )


def q2_bound(intrinsic_share, replicates=1, *, mean_inv_r: float | None = None):
    """Largest expected Q^2 of any predictor f(X), validated against means of ``replicates`` replicates.

    (1 - eta) / (1 - eta + eta h) with h = 1 / R, or h = mean_n(1 / R_n) (``replicates`` an array
    of counts, or ``mean_inv_r`` given). R = 1 (single replicates) gives 1 - eta. Reached by
    f = m in the limit of many training points; an estimate, not a strict bound, on a finite
    validation sample.
    """
    eta = np.asarray(intrinsic_share, dtype=float)
    h = float(mean_inv_r) if mean_inv_r is not None else float(np.mean(1.0 / np.asarray(replicates, dtype=float)))
    with np.errstate(invalid="ignore", divide="ignore"):
        out = (1 - eta) / (1 - eta + eta * h)
    return out.item() if out.ndim == 0 else out


def conditional_mean_q2(q2, intrinsic_share, replicates=1, *, mean_inv_r: float | None = None):
    """Q^2 of a surrogate against m(X) = E[Q|X], from its Q^2 against noisy R-replicate means.

    With data variance V_p + V_i h and validation noise V_i h (independent of a leave-one-out
    fit): Q^2_m = 1 - [(1 - Q^2)(1 - eta + eta h) - eta h] / (1 - eta); 1 at the bound.
    """
    eta = np.asarray(intrinsic_share, dtype=float)
    h = float(mean_inv_r) if mean_inv_r is not None else float(np.mean(1.0 / np.asarray(replicates, dtype=float)))
    with np.errstate(invalid="ignore", divide="ignore"):
        out = 1 - ((1 - np.asarray(q2, dtype=float)) * (1 - eta + eta * h) - eta * h) / (1 - eta)
    return out.item() if out.ndim == 0 else out


def with_intrinsic(first: Mapping[str, Any], intrinsic_share) -> dict[str, Any]:
    """First-order indices over the total variance: S_i (1 - eta) per input, plus "intrinsic": eta.

    ``first``: input -> S_i of the conditional mean (a float, or an (estimate, low, high)
    tuple, e.g. from :func:`uqdrill.stats.sensitivity.indices_ci` or a PCE of the replicate
    means); ``intrinsic_share``: eta as a float or (estimate, low, high). With intervals the
    result is (S e, S_low (1 - eta_high), S_high (1 - eta_low)) (clipped at 0): each endpoint
    interval at its own level, so the product is conservative rather than exact.
    """
    def trip(v):
        return (float(v), float(v), float(v)) if np.ndim(v) == 0 else tuple(float(t) for t in v)

    e, elo, ehi = trip(intrinsic_share)
    scalar = np.ndim(intrinsic_share) == 0 and all(np.ndim(v) == 0 for v in first.values())
    out: dict[str, Any] = {}
    for k, v in first.items():
        s, lo, hi = trip(v)
        t = (s * (1 - e), lo * (1 - ehi) if lo >= 0 else lo * (1 - elo), hi * (1 - elo) if hi >= 0 else hi * (1 - ehi))
        out[k] = t[0] if scalar else t
    if "intrinsic" in out:
        raise ValueError("an input is named 'intrinsic'")
    out["intrinsic"] = e if scalar else (e, elo, ehi)
    return out


def fit_conditional_mean_pce(X, Y, joint, degree: int = 2, *, input_names=None, qoi: str = "Q",
                             level: float = 0.95, split: VarianceSplit | None = None) -> dict[str, Any]:
    """Least-squares PCE of E[Q|X] fitted to the replicate means, its Q^2 set against the bound.

    ``X`` (N, d) inputs, ``Y`` (N, R) replicates (NaN = missing), ``joint`` the chaospy
    distribution of X (independent components). Reuses :mod:`uqdrill.surrogate` (orthonormal
    basis, QR least squares, closed-form leave-one-out Q^2) on (X_n, ybar_n); the means are
    fitted unweighted. Returns pce (a :class:`uqdrill.surrogate.PCE`), q2 (leave-one-out,
    against the means), q2_bound (:func:`q2_bound` at the share estimate, for these means;
    pass ``split`` from more replicates when Y has a single column),
    q2_conditional_mean (:func:`conditional_mean_q2`), first (with_intrinsic of the PCE's
    first-order indices) and split (:func:`variance_split`, bootstrap, unless given).
    Sparse (LARS / OMP) regression is not provided.
    """
    from uqdrill import surrogate as _sg  # lazy: chaospy

    X = np.asarray(X, dtype=float)
    Y = np.asarray(Y, dtype=float)
    if X.ndim != 2 or X.shape[0] != Y.shape[0]:
        raise ValueError("X must be (N, d) with the rows of Y")
    ybar, r = replicate_means(Y)
    keep = r > 0
    Xk, yk = X[keep], ybar[keep]
    n, d = Xk.shape
    names = list(input_names) if input_names is not None else [f"x{i}" for i in range(d)]
    if _sg._n_terms(d, int(degree)) >= n:
        raise ValueError(f"a degree-{degree} PCE of {d} inputs needs more than {n} input samples")
    from threadpoolctl import threadpool_limits

    polys = _sg._polys(_sg._basis(joint, int(degree)), d)
    Phi = _sg._design_matrix(polys, Xk)
    with threadpool_limits(1):  # small QR factorisations, as in surrogate.fit
        val = _sg._validate(Phi, yk, "loo", 10, 0)
    c = val.pop("_c")
    pce = _sg.PCE(input_names=names, qoi=qoi, degree=int(degree), multi_indices=_sg._multi_indices(polys, d),
                  coefficients=c, polys=polys, validation={**val, "how": "loo", "fitted_to": "replicate means"},
                  n_train=n, distribution=repr(joint), y_mean=float(yk.mean()), y_var=float(yk.var()))
    split = split if split is not None else variance_split(Y, level=level)
    eta, h = split.intrinsic_share[0], float(np.mean(1.0 / r[keep]))  # h of the means fitted here
    return {"pce": pce, "q2": pce.q2, "q2_bound": q2_bound(eta, mean_inv_r=h),
            "q2_conditional_mean": conditional_mean_q2(pce.q2, eta, mean_inv_r=h),
            "first": with_intrinsic(pce.indices()["first"], eta), "split": split}
