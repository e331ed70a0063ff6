"""Sequential stopping rule: run batches until the mean of one quantity is precise enough.

After each batch the 95 % confidence interval of the mean of the chosen quantity is
computed from the finished (status ok) realisations:

* ``random`` and ``latin_hypercube``: a Student t interval, mean +- t(0.975, n-1) s / sqrt(n)
  (for LHS this treats the blocks as iid, which overstates the error);
* ``sobol`` and ``halton``: the R replicate means are iid, so the interval is the t interval
  of those R means (t with R - 1 degrees of freedom); a CLT interval over all points would
  not be valid for quasi-Monte Carlo.

The study stops when the half-width is <= target * |mean|, or when ``max_samples`` is
reached. Optional stopping: checking an interval repeatedly and stopping when it is small
enough makes its actual coverage somewhat lower than the nominal 95 %; the checks are done in
a few batches (growing geometrically) rather than after every realisation, and every check
is reported (store attribute ``stopping``) so that a reader can judge it.

Batch sizes: iid rules aim at the size the current estimate says is needed (x 1.1), at
least the initial ``n_samples`` more and at most doubling; QMC rules double (so Sobol'
replicates keep powers of 2).
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np

__all__ = ["Check", "check", "next_total", "default_max_samples"]

LEVEL = 0.95


@dataclass
class Check:
    batch: int
    n: int  # realisations in the store
    n_ok: int
    n_failed: int
    qoi: str
    mean: float
    half_width: float
    rel_half_width: float
    target: float
    met: bool
    method: str  # "t" or "replicate-t"
    dof: int

    def as_dict(self) -> dict:
        d = asdict(self)
        for k, v in d.items():
            if isinstance(v, float) and not math.isfinite(v):
                d[k] = None if math.isnan(v) else (1e308 if v > 0 else -1e308)
        return d


def _t_half_width(x: np.ndarray) -> tuple[float, float, int]:
    from scipy import stats

    n = x.size
    if n == 0:
        return math.nan, math.inf, 0
    m = float(np.mean(x))
    if n < 2:
        return m, math.inf, 0
    s = float(np.std(x, ddof=1))
    return m, float(stats.t.ppf(0.5 + LEVEL / 2, n - 1)) * s / math.sqrt(n), n - 1


def check(values: np.ndarray, status: np.ndarray, replicate: np.ndarray, rule: str, qoi: str,
          target: float, batch: int) -> Check:
    """The interval of the mean of ``values`` over realisations with status ok (1)."""
    ok = (status == 1) & np.isfinite(values)
    n_failed = int(np.sum(status == 2))
    if rule in ("sobol", "halton"):
        reps = np.unique(replicate[ok])
        means = np.array([np.mean(values[ok & (replicate == r)]) for r in reps])
        mean, hw, dof = _t_half_width(means)
        method = "replicate-t"
    else:
        mean, hw, dof = _t_half_width(values[ok])
        method = "t"
    rel = hw / abs(mean) if (mean and math.isfinite(mean)) else (0.0 if hw == 0 else math.inf)
    met = bool(math.isfinite(hw) and hw <= target * abs(mean)) if math.isfinite(mean) else False
    return Check(batch=batch, n=int(values.size), n_ok=int(ok.sum()), n_failed=n_failed, qoi=qoi,
                 mean=mean, half_width=hw, rel_half_width=rel, target=float(target), met=met,
                 method=method, dof=dof)


def default_max_samples(n_samples: int) -> int:
    return 16 * n_samples


def next_total(n: int, n0: int, c: Check, rule: str, n_replicates: int, max_samples: int) -> int:
    """Store size for the next batch (<= n when nothing more is to be run)."""
    if rule in ("sobol", "halton"):
        nxt = 2 * n
        nxt = min(nxt, (max_samples // n_replicates) * n_replicates)
        return nxt
    if c.n_ok >= 2 and math.isfinite(c.half_width) and c.mean:
        # n_ok needed for the target, scaled to the store size by the failure fraction
        need_ok = c.n_ok * (c.half_width / (c.target * abs(c.mean))) ** 2
        need = math.ceil(1.1 * need_ok * n / max(c.n_ok, 1))
    else:
        need = 2 * n
    nxt = min(max(need, n + n0), 2 * n)
    return min(nxt, max_samples)
