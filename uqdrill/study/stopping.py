"""Sequential stopping rule: run batches until the mean of one quantity is precise enough.

After each batch the 95 % confidence interval of the mean of the chosen quantity is
computed from the finished (status ok) realisations, read once from the store, with the
interval functions of plain arrays of :mod:`uqdrill.stats.arrays`:

* ``random`` and ``latin_hypercube``: the Student t interval, mean +- t(0.975, n-1) s / sqrt(n)
  (:func:`~uqdrill.stats.arrays.t_interval`, as :func:`~uqdrill.stats.estimators.normal_ci`; for LHS this treats the blocks as iid,
  which overstates the error);
* ``sobol`` and ``halton``: the R replicate means are iid, so the interval is the t interval
  of those R means (t with R - 1 degrees of freedom,
  :func:`~uqdrill.stats.arrays.replicate_interval`, as :func:`~uqdrill.stats.estimators.replicate_ci`); a CLT interval over all points would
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

from uqdrill.stats.arrays import replicate_interval, t_interval
from uqdrill.store.status import format_check
from uqdrill.store.schema import Status, is_qmc

__all__ = ["Check", "StoppingRule", "default_max_samples"]

LEVEL = 0.95


@dataclass
class Check:
    """One evaluation of the stopping rule (an entry of the store attribute ``stopping``)."""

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

    @classmethod
    def compute(cls, values: np.ndarray, status: np.ndarray, replicate: np.ndarray, rule: str, qoi: str,
                target: float, batch: int) -> "Check":
        """The interval of the mean of ``values`` over the ok realisations, against ``target``."""
        ok = (status == Status.OK) & np.isfinite(values)
        if is_qmc(rule):
            iv = replicate_interval(values[ok], replicate[ok], level=LEVEL)
            dof, method = iv.extra["n_replicates"] - 1, "replicate-t"
        else:
            iv = t_interval(values[ok], level=LEVEL)
            dof, method = int(iv.n) - 1, "t"
        mean = float(iv.estimate)
        # no interval (fewer than 2 values or replicates): an infinite half-width
        hw = float(iv.half_width) if dof >= 1 else math.inf
        rel = hw / abs(mean) if (mean and math.isfinite(mean)) else (0.0 if hw == 0 else math.inf)
        met = bool(math.isfinite(hw) and hw <= target * abs(mean)) if math.isfinite(mean) else False
        return cls(batch=batch, n=int(values.size), n_ok=int(ok.sum()), n_failed=int(np.sum(status == Status.FAILED)),
                   qoi=qoi, mean=mean, half_width=hw, rel_half_width=rel, target=float(target), met=met,
                   method=method, dof=max(dof, 0))

    def as_dict(self) -> dict:
        d = asdict(self)
        for k, v in d.items():
            if isinstance(v, float) and not math.isfinite(v):
                d[k] = None if math.isnan(v) else (1e308 if v > 0 else -1e308)
        return d

    def line(self) -> str:
        return format_check(self.as_dict())


def default_max_samples(n_samples: int) -> int:
    return 16 * n_samples


class StoppingRule:
    """``--target-rel-error E --qoi NAME [--max-samples N]``: checked before any work."""

    def __init__(self, study, target_rel_error: float, qoi: str | None, max_samples: int | None = None):
        self._setup(study.name, study.qoi_names(), study.rule, study.n_replicates, target_rel_error, qoi, max_samples)

    @classmethod
    def of(cls, study, target_rel_error: float, qoi: str | None, max_samples: int | None = None) -> "StoppingRule":
        """The rule for a study resolved already (:class:`~uqdrill.study.resolve.ResolvedStudy`)."""
        rule = cls.__new__(cls)
        rule._setup(study.name, study.outputs.qoi_names, study.sampling.rule, study.sampling.n_replicates,
                    target_rel_error, qoi, max_samples)
        return rule

    def _setup(self, name: str, kept, rule: str, n_replicates: int, target_rel_error: float, qoi: str | None,
               max_samples: int | None) -> None:
        if not (isinstance(target_rel_error, (int, float)) and target_rel_error > 0):
            raise ValueError(f"target_rel_error = {target_rel_error!r} must be a positive number")
        if qoi is None:
            raise ValueError("target_rel_error needs qoi=NAME (the quantity whose mean is controlled)")
        if qoi not in kept:
            raise ValueError(f"qoi {qoi!r} is not a kept quantity of study {name!r}; kept: {', '.join(kept)}")
        self.target = float(target_rel_error)
        self.qoi = qoi
        self.max_samples = max_samples
        self.rule = rule
        self.n_replicates = n_replicates
        self.n_first = 0

    def begin(self, n_first: int, store=None) -> None:
        """The first batch fills the store to ``n_first``; ``store`` is an existing store. Checked by the
        store plan before any work (:func:`~uqdrill.study.store_plan.plan_resolved`: before an existing
        store's interrupted extension is rolled back and its damaged chunks repaired)."""
        if store is not None and self.qoi not in store.qoi_names:
            raise ValueError(f"qoi {self.qoi!r} is not in the store {str(store.path)!r} "
                             f"(it keeps: {', '.join(store.qoi_names)})")
        self.n_first = n_first
        self.max_samples = int(self.max_samples) if self.max_samples is not None else default_max_samples(n_first)
        if self.max_samples < n_first:
            raise ValueError(f"max_samples = {self.max_samples} is below the {n_first} realisations of the first batch")

    def check(self, store, batch: int) -> tuple[Check, int]:
        """Evaluate the rule on the store's finished realisations: the :class:`Check`, and the store size
        for the next batch (<= the store's size when nothing more is to be run)."""
        n = store.n
        c = Check.compute(store.read(self.qoi), store.read("status"), store.read("replicate"), self.rule, self.qoi,
                          self.target, batch)
        if is_qmc(self.rule):
            return c, min(2 * n, (self.max_samples // self.n_replicates) * self.n_replicates)
        if c.n_ok >= 2 and math.isfinite(c.half_width) and c.mean:
            # n_ok needed for the target, scaled to the store size by the failure fraction
            need_ok = c.n_ok * (c.half_width / (c.target * abs(c.mean))) ** 2
            need = math.ceil(1.1 * need_ok * n / max(c.n_ok, 1))
        else:
            need = 2 * n
        return c, min(min(max(need, n + self.n_first), 2 * n), self.max_samples)
