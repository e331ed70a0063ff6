"""The intrinsic / parametric split of the variance of each quantity of a store with replicate trajectories.

A store of ``Study(replicates=R)`` (R >= 2) holds R trajectories per input sample (rows sample-major,
meta variables ``trajectory`` and ``input_sample``: docs/store-format.md). Per quantity, the (N, R)
table of its ok values goes to :func:`uqdrill.stats.intrinsic.variance_split`: Var[Q] = E[Var(Q|X)]
(intrinsic: the trajectory noise no input explains) + Var(E[Q|X]) (parametric), with bootstrap
intervals over input samples. The report states one line per quantity; summary.json carries the split.

Beside it, where the inputs are independent and there are enough input samples, a least-squares PCE
of the conditional mean E[Q|X] fitted to the R-trajectory means
(:func:`uqdrill.stats.intrinsic.fit_conditional_mean_pce`, the largest degree <= 3 with at least
twice as many samples as terms): its leave-one-out Q^2 against the means set against the largest
Q^2 the intrinsic share allows, and its first-order Sobol' indices over the total variance with the
intrinsic share as their own entry (:func:`~uqdrill.stats.intrinsic.with_intrinsic`). Sparse
(LARS / OMP) regression is not used.
"""

from __future__ import annotations

import math
from typing import Any, Iterable

__all__ = ["intrinsic_summary", "intrinsic_line", "intrinsic_lines"]


def _pct(x: float) -> str:
    return "nan" if x != x else f"{100 * x:.3g}"


def intrinsic_line(name: str, split: dict[str, Any]) -> str:
    """``rop: 12 % of its variance is intrinsic (no input explains it) [8, 17] % at 95 % (N = 40 input
    samples x R = 4 trajectories)``."""
    e, lo, hi = split["intrinsic_share"]
    r0, r1 = split["replicates"]
    r = f"{r0}" if r0 == r1 else f"{r0}-{r1}"
    return (f"{name}: {_pct(e)} % of its variance is intrinsic (no input explains it) [{_pct(lo)}, {_pct(hi)}] % "
            f"at {100 * split['level']:g} % (N = {split['n_inputs']} input samples x R = {r} trajectories)")


#: largest degree of the PCE of the conditional mean
PCE_MAX_DEGREE = 3


def _pce_of_means(ds, info, Y, name: str, split, joint) -> dict[str, Any]:
    """The PCE of E[Q|X] fitted to the trajectory means of ``Y`` (N, R), or ``{"note": why not}``."""
    import numpy as np

    from uqdrill import surrogate as SG
    from uqdrill.stats.intrinsic import fit_conditional_mean_pce
    from uqdrill.store import reader

    names = reader.input_names(ds)
    samples, first_row = np.unique(info["input_sample"], return_index=True)  # every trajectory has the inputs
    if len(samples) != Y.shape[0]:
        return {"note": f"{name}: the rows do not cover the input samples 0 .. {Y.shape[0] - 1}"}
    X = np.column_stack([reader.column(ds, k)[first_row] for k in names])
    n = int(np.isfinite(Y).any(axis=1).sum())
    degree = 0
    for deg in range(1, PCE_MAX_DEGREE + 1):
        if SG.MIN_OVERSAMPLING * math.comb(len(names) + deg, deg) <= n:
            degree = deg
    if degree == 0:
        return {"note": f"{name}: too few input samples ({n}) for a PCE of the conditional mean"}
    try:
        fit = fit_conditional_mean_pce(X, Y, joint, degree, input_names=names, qoi=name, split=split)
    except ValueError as exc:
        return {"note": f"{name}: no PCE of the conditional mean ({exc})"}
    p = fit["pce"]
    return {"degree": p.degree, "n_terms": p.n_terms, "n_train": p.n_train, "fitted_to": "trajectory means",
            "q2": fit["q2"], "q2_bound": fit["q2_bound"], "q2_conditional_mean": fit["q2_conditional_mean"],
            "first": {k: float(v) for k, v in fit["first"].items()},
            "line": (f"{name}: PCE of E[{name}|X] (degree {p.degree}, {p.n_train} input samples): Q² = {fit['q2']:.3g} "
                     f"against the trajectory means, at most {fit['q2_bound']:.3g} reachable given the intrinsic "
                     "share; first-order indices over the total variance: "
                     + ", ".join(f"{k} {v:.2g}" for k, v in fit["first"].items()))}


def _mean_by_sample(Y, level: float) -> dict[str, Any]:
    """The mean of the trajectory means of the input samples with its Student t interval over the samples:
    the interval of the mean that accounts for the trajectories of one sample sharing its inputs."""
    import numpy as np
    from scipy import stats as st

    from uqdrill.stats.intrinsic import replicate_means

    ybar, r = replicate_means(Y)
    ybar = ybar[r > 0]
    n = int(ybar.size)
    mean = float(ybar.mean()) if n else float("nan")
    se = float(ybar.std(ddof=1) / math.sqrt(n)) if n > 1 else float("nan")
    t = float(st.t.ppf(0.5 + level / 2, n - 1)) if n > 1 else float("nan")
    return {"mean": mean, "se": se, "ci_low": mean - t * se, "ci_high": mean + t * se, "n_inputs": n,
            "method": "Student t over the means of the input samples' trajectories (stored units)"}


def intrinsic_summary(ds, names: Iterable[str], *, level: float = 0.95, n_resamples: int = 999,
                      seed: int = 0) -> dict[str, Any] | None:
    """The split of every quantity of ``names`` of a replicate store (None for any other store):
    ``replicates``, ``perturbation`` (how the trajectories of a sample differ), ``quantities``: {name:
    VarianceSplit.to_dict() plus ``line``, or ``{"note": why not}``}."""
    from uqdrill.stats.intrinsic import VarianceSplit, variance_split
    from uqdrill.store import reader

    info = reader.replicate_info(ds)
    if info is None:
        return None
    joint, why = None, "no random input"
    if reader.input_names(ds):
        try:
            from uqdrill.surrogate import check_independent, joint_from_store

            joint = joint_from_store(ds)
            check_independent(joint, reader.input_names(ds))
        except ValueError as exc:
            joint, why = None, str(exc)
    out: dict[str, Any] = {"replicates": info["replicates"], "perturbation": info["perturbation"],
                           "estimator": "uqdrill.stats.intrinsic.variance_split: one-way random-effects moments, "
                                        "bootstrap percentile intervals over input samples",
                           "quantities": {}}
    for n in names:
        Y = reader.replicate_table(ds, n, info)
        try:
            vs: VarianceSplit = variance_split(Y, level=level, n_resamples=n_resamples, seed=seed)
        except ValueError as exc:
            out["quantities"][n] = {"note": f"{n}: no intrinsic / parametric split ({exc})"}
            continue
        split = vs.to_dict()
        split["line"] = intrinsic_line(n, split)
        split["mean_by_sample"] = _mean_by_sample(Y, level)
        split["pce"] = (_pce_of_means(ds, info, Y, n, vs, joint) if joint is not None
                        else {"note": f"{n}: no PCE of the conditional mean ({why})"})
        out["quantities"][n] = split
    return out


def intrinsic_lines(s: dict[str, Any] | None) -> list[str]:
    """The one-line statements of a summary's split (the line, or the note of a quantity without one)."""
    if not s:
        return []
    return [d.get("line") or d.get("note", "") for d in (s.get("quantities") or {}).values()]


def intrinsic_pce_lines(s: dict[str, Any] | None) -> list[str]:
    """The line of the PCE of each quantity's conditional mean (where one was fitted)."""
    if not s:
        return []
    return [d["pce"]["line"] for d in (s.get("quantities") or {}).values() if (d.get("pce") or {}).get("line")]
