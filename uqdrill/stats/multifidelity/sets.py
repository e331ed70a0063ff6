"""Sample structures (explicit input index sets) and the covariance of the estimators over them."""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property
from typing import Any, Sequence

import numpy as np

from .checks import METHODS, _as_cov

__all__ = ["SampleStructure", "structure", "acv_variance", "optimal_weights", "structure_variance"]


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


def structure_variance(st: SampleStructure, cov, weights) -> float:
    """Variance of the estimator on the integer sample structure ``st`` with the given ``weights`` (alpha_k)
    under the covariance ``cov`` of the pilot columns (indexed by ``st.models``): e.g. the true variance
    of an estimator whose weights came from a pilot."""
    c = _as_cov(cov)[np.ix_(st.models, st.models)]
    return _structure_variance(st, c, np.asarray(weights, dtype=float))
