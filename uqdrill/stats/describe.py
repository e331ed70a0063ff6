"""All statistics of one quantity of a store, as a JSON-friendly dict, and the verdict line.

:func:`describe` is what ``uqdrill report`` puts in summary.json. It picks the
intervals that are valid for the store's sampling rule:

* ``random``: Student t interval of the mean, bootstrap intervals,
  order-statistic quantile intervals, Clopper-Pearson exceedance intervals,
  batch means in index order.
* ``latin_hypercube``: the same iid formulas; for the mean they are
  conservative (LHS does not increase the variance of the mean). Quantile and
  exceedance intervals are the iid ones (approximate for LHS).
* ``sobol`` / ``halton``: the pooled sample is not iid, so every interval
  (mean, std, quantiles, exceedance) is a Student t interval over the R
  independent scrambled replicates; no bootstrap, no index batch means (the
  replicates play that role); the split-half KS check splits the replicates.
"""

from __future__ import annotations

import math
from typing import Any, Iterable, Mapping

import numpy as np
import xarray as xr

from uqdrill.store import reader

from . import catalogue as _catalogue
from .catalogue import default_thresholds
from .density import is_count
from .estimators import mean_ci, normal_ci, rank_correlations

__all__ = ["describe", "describe_series", "default_thresholds", "verdict", "DEFAULT_TARGET_REL_ERROR"]

DEFAULT_TARGET_REL_ERROR = 0.05
DEFAULT_QUANTILES = (0.05, 0.5, 0.95)


def _pct(level: float) -> str:
    return f"{100 * level:g} %"


def verdict(d: Mapping[str, Any], *, target_rel_error: float = DEFAULT_TARGET_REL_ERROR) -> str:
    """One line: "mean known to ±x % at 95 %" or "... about N more realisations needed for ±y %"."""
    name, n, lvl = d["name"], d["n"], _pct(d["level"])
    if n < 2:
        extra = (f"; {d['n_nonfinite']} ok realisations have no finite value" if d.get("n_nonfinite") else "")
        return f"{name}: not enough realisations (n = {n}) to estimate the mean{extra}"
    lo, hi, m = d["ci_low"], d["ci_high"], d["mean"]
    if lo is None or hi is None or not (np.isfinite(lo) and np.isfinite(hi)):
        return f"{name}: no valid interval for the mean ({d['ci_method']})"
    h = (hi - lo) / 2.0
    tgt = f"{100 * target_rel_error:g} %"
    if m == 0:
        line = f"{name}: mean 0 known to ±{h:.3g} (absolute) at {lvl}; relative error undefined"
    else:
        rel = h / abs(m)
        if rel <= target_rel_error:
            line = f"{name}: mean known to ±{100 * rel:.2g} % at {lvl} (n = {n}), within the ±{tgt} target"
        else:
            add = d.get("additional_n")
            more = (
                f"about {add:,} more realisations needed for ±{tgt}"
                if isinstance(add, int)
                else f"the number of realisations needed for ±{tgt} cannot be estimated"
            )
            line = f"{name}: mean known to ±{100 * rel:.2g} % at {lvl} (n = {n}); {more}"
    notes = []
    if d.get("n_missing"):
        fb = d.get("failure_bounds_mean") or {}
        notes.append(
            f"{d['n_missing']} failed/missing excluded"
            + (f", mean in [{fb['low']:.4g}, {fb['high']:.4g}] if they lie in the observed range"
               if fb.get("low") is not None and np.isfinite(fb.get("low", np.nan)) else "")
        )
    if d.get("n_pending"):
        notes.append(f"{d['n_pending']} pending")
    bm = d.get("batch_means") or {}
    if bm.get("consistent") is False:
        notes.append(f"warning: batch means disagree with iid (p = {bm['pvalue']:.2g})")
    ks = d.get("ks_split_half") or {}
    if ks.get("pvalue") is not None and np.isfinite(ks["pvalue"]) and ks["pvalue"] < 0.01:
        notes.append(f"warning: split halves differ (KS p = {ks['pvalue']:.2g})")
    return line + (f" [{'; '.join(notes)}]" if notes else "")


def _f(v):
    """float or None (for JSON)."""
    if v is None:
        return None
    v = float(v)
    return v if np.isfinite(v) else (None if np.isnan(v) else v)


def describe(
    ds: xr.Dataset,
    name: str,
    *,
    level: float = 0.95,
    target_rel_error: float = DEFAULT_TARGET_REL_ERROR,
    quantiles: Iterable[float] = DEFAULT_QUANTILES,
    thresholds: Iterable[float] | None = None,
    bootstrap: bool = True,
    n_resamples: int = 999,
    seed: int | None = None,
    correlations: bool = True,
) -> dict[str, Any]:
    """Every statistic of scalar quantity ``name`` of store ``ds`` (JSON-friendly).

    Keys include n, mean, std, cv, se, ci_low, ci_high, ci_method, rel_half_width,
    required_n, additional_n, quantiles, exceedance, batch_means, ks_split_half,
    failure_bounds_mean, (counts) pmf and dispersion, rank_correlations, verdict.
    Infinite interval bounds stay +-inf in Python (``null`` is written only
    for NaN).
    """
    if name not in reader.quantity_names(ds):
        reader.check_quantities(ds, [name])
    ds = reader.load_columns(ds, ["status", "replicate", name] + reader.input_names(ds))
    acc = reader.accounting(ds, name)
    info = reader.sampling_info(ds)
    v, idx = reader.ok_values(ds, name, return_index=True)
    n = int(v.size)
    count = is_count(v)
    seed = int(reader.provenance(ds)["seed"] or 0) if seed is None else seed
    qmc = info["qmc"]
    rep = info["replicate"][idx] if (qmc and info["replicate"] is not None) else None
    ci = mean_ci(ds, name, level=level)
    clt = normal_ci(v, level=level)
    sd = float(np.std(v, ddof=1)) if n > 1 else float("nan")
    m = float(ci.estimate) if n else float("nan")
    d: dict[str, Any] = {
        "name": name,
        "kind": "count" if count else "continuous",
        "units": ds[name].attrs.get("units", ""),
        "level": level,
        "sampling_rule": info["rule"],
        "n": n,
        "n_ok": acc["n_ok"],
        "n_failed": acc["n_failed"],
        "n_pending": acc["n_pending"],
        "n_nonfinite": acc["n_nonfinite"],
        "n_missing": acc["n_missing"],
        "failure_rate": _f(acc["failure_rate"]),
    }
    # every reported statistic, as the catalogue declares it (uqdrill/stats/catalogue.py)
    sample = _catalogue.Sample(
        ds=ds, name=name, v=v, idx=idx, acc=acc, info=info, count=count, qmc=qmc, rep=rep, ci=ci, clt=clt, sd=sd,
        m=m, level=level, target_rel_error=target_rel_error, quantiles=tuple(quantiles),
        thresholds=list(thresholds) if thresholds is not None else None, bootstrap=bootstrap,
        n_resamples=n_resamples, seed=seed)
    for stat in _catalogue.statistics():
        d.update(stat.compute(sample, d))

    if correlations:
        d["rank_correlations"] = {
            k: {kk: _f(vv) if isinstance(vv, float) else vv for kk, vv in r.items()}
            for k, r in rank_correlations(ds, name).items()
        }
    d["verdict"] = verdict(d, target_rel_error=target_rel_error)
    return d


def describe_series(ds: xr.Dataset, name: str) -> dict[str, Any]:
    """Summary of kept series ``name``: n, grid, conv(N) final value."""
    from .series import grid_dim, series_norm2

    dim = grid_dim(ds, name)
    norm2 = series_norm2(ds, name)
    acc = reader.accounting(ds)
    g = np.asarray(ds[dim].values, dtype=float) if dim in ds.coords else np.arange(ds.sizes[dim], dtype=float)
    return {
        "name": name,
        "kind": "series",
        "units": ds[name].attrs.get("units", ""),
        "grid_dim": dim,
        "grid_units": ds[dim].attrs.get("units", "") if dim in ds.coords else "",
        "n_grid": int(g.size),
        "grid_min": _f(g.min()) if g.size else None,
        "grid_max": _f(g.max()) if g.size else None,
        "n": int(norm2.size),
        "n_ok": acc["n_ok"],
        "n_failed": acc["n_failed"],
        "n_pending": acc["n_pending"],
        "n_nonfinite": int(acc["n_ok"] - norm2.size),
        "conv_final": _f(np.sqrt(np.mean(norm2))) if norm2.size else None,
    }
