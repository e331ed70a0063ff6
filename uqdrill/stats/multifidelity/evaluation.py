"""The realised estimator: estimate, stratified bootstrap interval, realised variance."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from scipy import stats as _st

from ..bootstrap import _st_warnings, auto_method, resample_batch, resample_rng
from ..interval import Interval
from .allocation import Allocation
from .sets import SampleStructure

__all__ = ["MultifidelityEstimate", "evaluate"]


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
