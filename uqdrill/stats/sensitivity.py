"""Sobol' sensitivity indices from a pick-freeze (``saltelli``) design, with intervals.

For N base points the design evaluates the model on the matrices A, B (N x d, independent
samples of the inputs) and AB_i (A with column i taken from B), i = 1..d; with second order
also BA_i (B with column i from A). With f_A = f(A) etc., every value centred by the mean of
the pooled [f_A, f_B] (the first-order estimator is not invariant to a constant shift c: its
variance grows like c^2, which ruins it for a quantity whose mean is large against its
spread), and V the variance of the pooled [f_A, f_B] (ddof = 1):

* first order (Saltelli et al. 2010, Table 2 (b)):   S_i  = mean(f_B (f_ABi - f_A)) / V
* total effect (Jansen 1999; Saltelli 2010 (f)):     ST_i = mean((f_A - f_ABi)^2) / (2 V)
* second order (Saltelli 2002, closed index minus the first orders):
  S_ij = mean(f_BAi f_ABj - f_A f_B) / V - S_i - S_j

Estimates are not clipped: an unimportant input may get a slightly negative S_i, within its
interval. Intervals:

* bootstrap over base points (:func:`scipy.stats.bootstrap`, the tuples resampled together,
  ``paired=True``): BCa up to :data:`~uqdrill.stats.bootstrap.BCA_MAX_N` base points, percentile above (option
  ``method``). For Sobol' base points the resampling treats the points as independent, which
  makes the interval conservative;
* with R >= 2 independent scrambled replicates of the base points: a Student t(R - 1)
  interval of the R replicate estimates around the pooled estimate, reported beside the
  bootstrap one and used as the main interval.

Missing values (a failed, pending or non-finite realisation) make a pick-freeze tuple
incomplete. Option ``incomplete``:

* ``"drop_tuple"`` (default): complete-case analysis; a base point with any missing row is
  left out of every index of that quantity (A, B and every AB_i stay matched);
* ``"pairwise"``: index i uses every base point whose A, B and AB_i rows are present (and
  V from those points); more data when failures are rare, but the indices of different
  inputs then come from different subsets (no second order).

Either way the indices are those of the model restricted to where it succeeds: when failures
depend on the inputs, read them together with the failure accounting, which is always
reported (tuples affected, rows missing by cause).

Everything here is vectorised over leading axes, so repeated studies (coverage checks) run at
once: arrays ``f_A``, ``f_B`` of shape (..., N) and ``f_AB`` of shape (..., d, N).
"""

from __future__ import annotations

import math
import warnings
from typing import Any, Mapping, Sequence

import numpy as np
import xarray as xr
from scipy import stats as _st

from uqdrill.store import reader

# BCA_MAX_N (the bootstrap's, bootstrap.py) and the pick-freeze values (pickfreeze.py) were defined here
from .bootstrap import BCA_MAX_N, auto_method, resample_batch, resample_rng  # noqa: F401
from .pickfreeze import PickFreeze, pick_freeze_values  # noqa: F401

__all__ = [
    "first_order",
    "total_order",
    "second_order",
    "indices",
    "indices_ci",
    "replicate_indices_ci",
    "PickFreeze",
    "pick_freeze_values",
    "sobol_indices",
    "sensitivity_verdict",
    "INCOMPLETE_POLICIES",
    "BCA_MAX_N",
]

INCOMPLETE_POLICIES = ("drop_tuple", "pairwise")


# ---------------------------------------------------------------- the estimators
def _variance(fA, fB):
    return np.var(np.concatenate([fA, fB], axis=-1), axis=-1, ddof=1)


def first_order(fA, fB, fABi, axis: int = -1):
    """S_i = mean(f_B (f_ABi - f_A)) / V (Saltelli et al. 2010), values centred by the pooled mean of
    f_A and f_B; arrays along ``axis``."""
    fA, fB, fABi = (np.moveaxis(np.asarray(a, dtype=float), axis, -1) for a in (fA, fB, fABi))
    c = np.mean(np.concatenate([fA, fB], axis=-1), axis=-1, keepdims=True)
    fA, fB, fABi = fA - c, fB - c, fABi - c
    with np.errstate(all="ignore"):
        return np.mean(fB * (fABi - fA), axis=-1) / _variance(fA, fB)


def total_order(fA, fB, fABi, axis: int = -1):
    """ST_i = mean((f_A - f_ABi)^2) / (2 V) (Jansen 1999); ``fB`` enters V only."""
    fA, fB, fABi = (np.moveaxis(np.asarray(a, dtype=float), axis, -1) for a in (fA, fB, fABi))
    with np.errstate(all="ignore"):
        return 0.5 * np.mean((fA - fABi) ** 2, axis=-1) / _variance(fA, fB)


def second_order(fA, fB, fABi, fABj, fBAi, axis: int = -1):
    """S_ij = mean(f_BAi f_ABj - f_A f_B) / V - S_i - S_j (Saltelli 2002), centred values."""
    fA, fB, fABi, fABj, fBAi = (np.moveaxis(np.asarray(a, dtype=float), axis, -1)
                                for a in (fA, fB, fABi, fABj, fBAi))
    c = np.mean(np.concatenate([fA, fB], axis=-1), axis=-1, keepdims=True)
    fA, fB, fABi, fABj, fBAi = fA - c, fB - c, fABi - c, fABj - c, fBAi - c
    with np.errstate(all="ignore"):
        closed = np.mean(fBAi * fABj - fA * fB, axis=-1) / _variance(fA, fB)
    return closed - first_order(fA, fB, fABi) - first_order(fA, fB, fABj)


def indices(fA, fB, fAB, fBA=None) -> dict[str, np.ndarray]:
    """First, total (and with ``fBA`` second-order) indices of every input.

    ``fA``, ``fB``: (..., N); ``fAB`` (and ``fBA``): (..., d, N). Returns ``first`` and
    ``total`` of shape (..., d), ``second`` (..., d, d) (NaN on the diagonal, symmetric) or
    None, and ``variance`` (...,).
    """
    fA, fB, fAB = (np.asarray(a, dtype=float) for a in (fA, fB, fAB))
    d = fAB.shape[-2]
    # centred by the pooled mean of f_A and f_B: the first-order estimator is not invariant to a
    # constant shift c (its variance grows like c^2), the others are unchanged in expectation
    c = np.mean(np.concatenate([fA, fB], axis=-1), axis=-1, keepdims=True)
    fA, fB, fAB = fA - c, fB - c, fAB - c[..., None, :]
    if fBA is not None:
        fBA = np.asarray(fBA, dtype=float) - c[..., None, :]
    A, B = fA[..., None, :], fB[..., None, :]
    with np.errstate(all="ignore"):
        V = _variance(fA, fB)
        first = np.mean(B * (fAB - A), axis=-1) / V[..., None]
        total = 0.5 * np.mean((A - fAB) ** 2, axis=-1) / V[..., None]
        second = None
        if fBA is not None:
            second = np.full(fA.shape[:-1] + (d, d), np.nan)
            for i in range(d):
                for j in range(i + 1, d):
                    closed = np.mean(fBA[..., i, :] * fAB[..., j, :] - fA * fB, axis=-1) / V
                    second[..., i, j] = second[..., j, i] = closed - first[..., i] - first[..., j]
    return {"first": first, "total": total, "second": second, "variance": V}


def _flat(res: Mapping[str, Any], d: int, with_second: bool) -> np.ndarray:
    """(..., 2d [+ d(d-1)/2]) vector of first, total, upper second-order indices."""
    parts = [res["first"], res["total"]]
    if with_second:
        iu = np.triu_indices(d, 1)
        parts.append(res["second"][..., iu[0], iu[1]])
    return np.concatenate(parts, axis=-1)


def _unflat(v: np.ndarray, d: int, with_second: bool) -> dict[str, np.ndarray]:
    out = {"first": v[..., :d], "total": v[..., d:2 * d], "second": None}
    if with_second:
        sec = np.full(v.shape[:-1] + (d, d), np.nan)
        iu = np.triu_indices(d, 1)
        sec[..., iu[0], iu[1]] = v[..., 2 * d:]
        sec[..., iu[1], iu[0]] = v[..., 2 * d:]
        out["second"] = sec
    return out


def indices_ci(fA, fB, fAB, fBA=None, *, level: float = 0.95, n_resamples: int = 999, method: str = "auto",
               seed: int | np.random.Generator | None = 0) -> dict[str, Any]:
    """Indices with bootstrap intervals over base points (:func:`scipy.stats.bootstrap`).

    The N tuples (f_A, f_B, f_AB_1..d[, f_BA_1..d]) are resampled together (``paired``).
    ``method``: "auto" (BCa up to :data:`~uqdrill.stats.bootstrap.BCA_MAX_N` base points, percentile above), "BCa",
    "percentile" or "basic". Leading axes of the arrays are independent problems (one
    bootstrap each, vectorised). Returns the estimates (as :func:`indices`) and ``low``,
    ``high``, ``se`` dicts with the same keys, plus ``method``, ``n`` and ``level``.
    """
    fA, fB, fAB = (np.asarray(a, dtype=float) for a in (fA, fB, fAB))
    d, n = fAB.shape[-2], fA.shape[-1]
    with_second = fBA is not None
    est = indices(fA, fB, fAB, fBA)
    meth = auto_method(method, n)
    if meth not in ("BCa", "percentile", "basic"):
        raise ValueError(f"method = {method!r}: choose 'auto', 'BCa', 'percentile' or 'basic'")
    nan = {k: (None if v is None else np.full(np.shape(v), np.nan)) for k, v in est.items() if k != "variance"}
    out = {**est, "low": dict(nan), "high": dict(nan), "se": dict(nan), "method": f"bootstrap ({meth}) over "
           f"{n} base points, {n_resamples} resamples", "n": int(n), "level": level}
    if n < 4 or not np.all(np.isfinite(est["variance"])) or np.any(est["variance"] <= 0):
        return out
    cols = [fA, fB] + [fAB[..., i, :] for i in range(d)]
    if with_second:
        fBA = np.asarray(fBA, dtype=float)
        cols += [fBA[..., i, :] for i in range(d)]

    def statistic(*arrays, axis=-1):
        arrays = [np.moveaxis(a, axis, -1) for a in arrays]
        a, b = arrays[0], arrays[1]
        ab = np.stack(arrays[2:2 + d], axis=-2)
        ba = np.stack(arrays[2 + d:], axis=-2) if with_second else None
        return np.moveaxis(_flat(indices(a, b, ab, ba), d, with_second), -1, 0)

    rows = int(np.prod(fA.shape[:-1])) if fA.ndim > 1 else 1
    batch = resample_batch(n, rows, len(cols) + 2 * d + 1, n_resamples)
    rng = resample_rng(seed)
    with np.errstate(all="ignore"), warnings.catch_warnings():
        warnings.simplefilter("ignore", category=RuntimeWarning)
        warnings.filterwarnings("ignore", message=".*degenerate.*")
        res = _st.bootstrap(tuple(cols), statistic, paired=True, vectorized=True, axis=-1,
                            n_resamples=n_resamples, batch=batch, confidence_level=level,
                            method=meth, rng=rng)
    move = lambda x: np.moveaxis(np.asarray(x, dtype=float), 0, -1)  # noqa: E731
    out["low"] = _unflat(move(res.confidence_interval.low), d, with_second)
    out["high"] = _unflat(move(res.confidence_interval.high), d, with_second)
    out["se"] = _unflat(move(res.standard_error), d, with_second)
    return out


def replicate_indices_ci(fA, fB, fAB, replicate, fBA=None, *, level: float = 0.95) -> dict[str, Any]:
    """Student t(R - 1) interval over the R independent replicates of the base points.

    The indices are estimated within each replicate; the interval is centred on the pooled
    estimate with the standard error sd(replicate estimates) / sqrt(R). Needs R >= 2.
    """
    rep = np.asarray(replicate)
    ids = np.unique(rep[rep >= 0])
    d = np.shape(fAB)[-2]
    with_second = fBA is not None
    pooled = indices(fA, fB, fAB, fBA)
    R = int(ids.size)
    per = [
        _flat(indices(fA[..., rep == r], fB[..., rep == r], fAB[..., rep == r],
                      None if fBA is None else fBA[..., rep == r]), d, with_second)
        for r in ids
    ]
    center = _flat(pooled, d, with_second)
    if R >= 2:
        vals = np.stack(per, axis=0)
        se = np.std(vals, axis=0, ddof=1) / math.sqrt(R)
        h = float(_st.t.ppf(0.5 + level / 2.0, R - 1)) * se
    else:
        se = h = np.full_like(center, np.nan)
    return {**pooled, "low": _unflat(center - h, d, with_second), "high": _unflat(center + h, d, with_second),
            "se": _unflat(se, d, with_second), "method": f"Student t over {R} independent scrambled replicates",
            "n_replicates": R, "level": level,
            "replicate_values": [_unflat(p, d, with_second) for p in per]}


def _f(x) -> float | None:
    x = float(x)
    return x if math.isfinite(x) else None


def _powers_of_two(n: int, start: int = 16) -> list[int]:
    out, m = [], start
    while m < n:
        out.append(m)
        m *= 2
    return out + [n] if n >= 1 else []


def _estimate(pf: PickFreeze, rows: np.ndarray, policy: str, *, level, n_resamples, method, seed, second: bool,
              replicates: bool) -> dict[str, Any]:
    """Indices of base points ``rows`` (ascending) under ``policy``; intervals included."""
    d = pf.d
    fA, fB, fAB, fBA = pf.columns(rows)
    if policy == "drop_tuple":
        keep = np.all(np.isfinite(pf.values[rows]), axis=1)
        sub = (fA[keep], fB[keep], fAB[:, keep], None if (fBA is None or not second) else fBA[:, keep])
        boot = indices_ci(*sub, level=level, n_resamples=n_resamples, method=method, seed=seed)
        boot["n_used"] = [int(keep.sum())] * d
        rep = None
        if replicates:
            rep = replicate_indices_ci(*sub[:3], pf.replicate[rows][keep], sub[3], level=level)
        return {"boot": boot, "rep": rep}
    # pairwise: each input from the base points whose A, B and AB_i are present
    first, total = np.full(d, np.nan), np.full(d, np.nan)
    lo = {"first": np.full(d, np.nan), "total": np.full(d, np.nan)}
    hi = {"first": np.full(d, np.nan), "total": np.full(d, np.nan)}
    se = {"first": np.full(d, np.nan), "total": np.full(d, np.nan)}
    used, meth = [], ""
    rep_out = None
    rlo = {"first": np.full(d, np.nan), "total": np.full(d, np.nan)}
    rhi = {"first": np.full(d, np.nan), "total": np.full(d, np.nan)}
    for i in range(d):
        keep = np.isfinite(fA) & np.isfinite(fB) & np.isfinite(fAB[i])
        r = indices_ci(fA[keep], fB[keep], fAB[i:i + 1, keep], level=level, n_resamples=n_resamples,
                       method=method, seed=seed)
        first[i], total[i] = r["first"][0], r["total"][0]
        for key in ("first", "total"):
            lo[key][i], hi[key][i], se[key][i] = r["low"][key][0], r["high"][key][0], r["se"][key][0]
        used.append(int(keep.sum()))
        meth = r["method"].split(" over ")[0] + " over the base points complete for each input"
        if replicates:
            rr = replicate_indices_ci(fA[keep], fB[keep], fAB[i:i + 1, keep], pf.replicate[rows][keep], level=level)
            for key in ("first", "total"):
                rlo[key][i], rhi[key][i] = rr["low"][key][0], rr["high"][key][0]
            rep_out = {"method": rr["method"], "n_replicates": rr["n_replicates"]}
    boot = {"first": first, "total": total, "second": None, "low": {**lo, "second": None},
            "high": {**hi, "second": None}, "se": {**se, "second": None}, "method": meth, "n_used": used,
            "level": level}
    if rep_out is not None:
        rep_out.update(first=first, total=total, second=None, low={**rlo, "second": None},
                       high={**rhi, "second": None})
    return {"boot": boot, "rep": rep_out}


def sobol_indices(
    ds: xr.Dataset,
    name: str,
    *,
    level: float = 0.95,
    n_resamples: int = 999,
    method: str = "auto",
    incomplete: str = "drop_tuple",
    seed: int | None = None,
    convergence: bool = True,
) -> dict[str, Any]:
    """Sobol' indices of quantity ``name`` of a saltelli store, JSON-friendly (what summary.json holds).

    Keys: ``inputs``; ``first`` / ``total``: {input: {"value", "low", "high", "se"}} with the
    main interval (replicates when R >= 2, else bootstrap); ``bootstrap`` and (R >= 2)
    ``replicates``: the same from each method; ``second`` (second-order designs):
    {"a:b": {...}}; ``sum_first``; ``variance`` (of the pooled A, B values); ``accounting``
    (tuples affected by failures, by cause); ``incomplete`` and ``treatment`` (how incomplete
    tuples were handled, in words); ``convergence`` (indices and intervals against the number
    of base points, prefixes in design order); ``verdict``.
    """
    if incomplete not in INCOMPLETE_POLICIES:
        raise ValueError(f"incomplete = {incomplete!r}: choose one of {', '.join(map(repr, INCOMPLETE_POLICIES))}")
    if not 0.0 < level < 1.0:
        raise ValueError(f"level = {level!r} must lie in (0, 1)")
    pf = pick_freeze_values(ds, name)
    inputs = reader.input_names(ds)
    if len(inputs) != pf.d:
        raise ValueError(f"the store has {len(inputs)} inputs but tuples of {pf.k} rows")
    seed = int(reader.provenance(ds)["seed"] or 0) if seed is None else int(seed)
    acc = pf.accounting()
    second = pf.second_order and incomplete == "drop_tuple"
    replicates = pf.base == "sobol" and pf.n_replicates >= 2
    all_rows = np.arange(pf.n_points)
    res = _estimate(pf, all_rows, incomplete, level=level, n_resamples=n_resamples, method=method, seed=seed,
                    second=second, replicates=replicates)
    boot, rep = res["boot"], res["rep"]
    main = rep if rep is not None else boot

    def table(r, key):
        if r is None or r.get(key) is None:
            return None
        return {k: {"value": _f(r[key][i]), "low": _f(r["low"][key][i]), "high": _f(r["high"][key][i]),
                    **({"se": _f(r["se"][key][i])} if r.get("se") and r["se"].get(key) is not None else {})}
                for i, k in enumerate(inputs)}

    pairs = {}
    if second and boot.get("second") is not None:
        for i in range(pf.d):
            for j in range(i + 1, pf.d):
                pairs[f"{inputs[i]}:{inputs[j]}"] = {
                    "value": _f(main["second"][i, j]), "low": _f(main["low"]["second"][i, j]),
                    "high": _f(main["high"]["second"][i, j])}
    V = _f(_variance(*[c[np.all(np.isfinite(pf.values), axis=1)] for c in pf.columns()[:2]])) \
        if acc["n_complete"] > 1 else None
    if incomplete == "drop_tuple":
        treatment = (f"complete-case: {acc['n_incomplete']} of {acc['n_tuples']} pick-freeze tuples have a failed, "
                     f"pending or non-finite realisation and are left out of every index; indices from "
                     f"{acc['n_complete']} complete tuples")
    else:
        treatment = (f"pairwise: index i uses the base points whose A, B and AB_i realisations are usable "
                     f"({min(boot['n_used']) if boot['n_used'] else 0} to {max(boot['n_used']) if boot['n_used'] else 0}"
                     f" of {acc['n_tuples']}); {acc['n_incomplete']} tuples are incomplete")
    out: dict[str, Any] = {
        "name": name,
        "inputs": inputs,
        "level": level,
        "base": pf.base,
        "n_base_points": acc["n_tuples"],
        "n_used": boot["n_used"],
        "first": table(main, "first"),
        "total": table(main, "total"),
        "second": pairs or None,
        "sum_first": _f(np.nansum(main["first"])) if np.any(np.isfinite(main["first"])) else None,
        "variance": V,
        "ci_method": main["method"],
        "bootstrap": {"first": table(boot, "first"), "total": table(boot, "total"), "method": boot["method"]},
        "replicates": (None if rep is None else {"first": table(rep, "first"), "total": table(rep, "total"),
                                                 "method": rep["method"], "n_replicates": rep["n_replicates"]}),
        "estimators": {"first": "Saltelli et al. (2010): mean(f_B (f_ABi - f_A)) / V",
                       "total": "Jansen (1999): mean((f_A - f_ABi)^2) / (2 V)",
                       **({"second": "Saltelli (2002): mean(f_BAi f_ABj - f_A f_B) / V - S_i - S_j"}
                          if second else {}),
                       "variance": "V: variance (ddof 1) of the pooled f_A and f_B"},
        "accounting": acc,
        "incomplete": incomplete,
        "treatment": treatment,
    }
    if convergence:
        out["convergence"] = _convergence(pf, incomplete, level=level, seed=seed, inputs=inputs)
    out["verdict"] = sensitivity_verdict(out)
    return out


def _convergence(pf: PickFreeze, policy: str, *, level: float, seed: int, inputs: Sequence[str]) -> dict[str, Any]:
    """Indices on the first n base points (design order; powers of 2 from 16, then all), with percentile
    bootstrap intervals (499 resamples)."""
    R = max(1, pf.n_replicates if pf.base == "sobol" else 1)
    sizes = [n for n in _powers_of_two(pf.n_points // R) if n >= 8]
    pts = sorted({min(pf.n_points, n * R) for n in sizes})
    rows: dict[str, list] = {"n": [], **{f"{key}_{s}": [] for key in ("first", "total") for s in ("value", "low", "high")}}
    for n in pts:
        r = _estimate(pf, np.arange(n), policy, level=level, n_resamples=499, method="percentile", seed=seed,
                      second=False, replicates=False)["boot"]
        rows["n"].append(int(n))
        for key in ("first", "total"):
            rows[f"{key}_value"].append([_f(x) for x in r[key]])
            rows[f"{key}_low"].append([_f(x) for x in r["low"][key]])
            rows[f"{key}_high"].append([_f(x) for x in r["high"][key]])
    return {"inputs": list(inputs), **rows, "method": "percentile bootstrap, 499 resamples, first n base points"}


def sensitivity_verdict(d: Mapping[str, Any]) -> str:
    """One line: the input that carries most of the variance, its first and total index."""
    name = d["name"]
    first, total = d.get("first") or {}, d.get("total") or {}
    acc = d.get("accounting") or {}
    lvl = f"{100 * d.get('level', 0.95):g} %"
    vals = {k: v["value"] for k, v in first.items() if v.get("value") is not None}
    if d.get("variance") is not None and d["variance"] <= 0:
        return f"{name}: no variance over the design (constant); Sobol' indices undefined"
    if not vals:
        return f"{name}: no Sobol' index could be estimated ({acc.get('n_complete', 0)} complete tuples)"

    def hw(v):
        return (v["high"] - v["low"]) / 2 if v.get("low") is not None and v.get("high") is not None else float("nan")

    top = max(total, key=lambda k: total[k]["value"] if total[k]["value"] is not None else -np.inf)
    t = total[top]
    line = (f"{name} variance: {100 * max(vals.get(top, 0.0), 0.0):.0f} % from {top} alone "
            f"(first order {vals.get(top, float('nan')):.2f} ± {hw(first[top]):.2f}, total {t['value']:.2f} "
            f"± {hw(t):.2f})")
    rest = sorted((k for k in total if k != top and total[k]["value"] is not None),
                  key=lambda k: -total[k]["value"])
    if rest:
        k = rest[0]
        line += f"; next {k} (total {total[k]['value']:.2f} ± {hw(total[k]):.2f})"
    s = d.get("sum_first")
    if s is not None:
        line += f"; interactions {100 * min(1.0, max(0.0, 1.0 - s)):.0f} %"
    line += f" ({lvl}, {acc.get('n_complete', d.get('n_base_points'))} base points)"
    if acc.get("n_incomplete"):
        line += (f" [{acc['n_incomplete']} of {acc['n_tuples']} tuples incomplete "
                 f"({acc['n_rows_failed']} failed, {acc['n_rows_pending']} pending, "
                 f"{acc['n_rows_nonfinite']} non-finite realisations): {d.get('incomplete')}]")
    return line
