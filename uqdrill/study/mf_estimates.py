"""The stores of a multifidelity study as the estimator sees them: the pilot's outputs and costs, the
allocation, each model's store plan and the estimates (:mod:`uqdrill.study.multifidelity` runs them).

Row i of every store is input sample i of one sequence; a nested window's values are read from the
high-fidelity rows below the size of its store and from its own store (which starts there) beyond.
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
from pathlib import Path
from typing import Any

import numpy as np

# the functions take the MultifidelityStudy of uqdrill.study.multifidelity (which imports this module: its
# name in the annotations is not imported, so that no import ties the two back)

__all__ = ["HIGH", "Columns", "ALLOCATION_FILE", "ESTIMATES_FILE", "NESTED_METHODS", "folder", "pilot", "measured_costs", "allocate",
           "store_plan", "estimates", "measured_cost", "write_json"]

#: the name of the high-fidelity model's store in the study's folder
HIGH = "high"
ALLOCATION_FILE = "allocation.json"
ESTIMATES_FILE = "estimates.json"
#: estimators whose sample sets are nested prefixes of one sequence (what the stores hold)
NESTED_METHODS = ("mfmc", "acvmf")


def folder(mf: MultifidelityStudy, directory: str | os.PathLike | None = None) -> Path:
    return Path(directory) if directory is not None else Path("results") / f"{mf.name}.mf"


class Columns:
    """The stores of one folder as one phase reads them: each store opened once, each column read once, and a
    realisation's status checked on the rows a phase uses (a store may hold pending rows beyond them: a run
    killed while it grew the store for a target that has changed since)."""

    def __init__(self, d: Path):
        self.d = d
        self._open: dict[str, tuple[Any, np.ndarray, dict[str, np.ndarray]]] = {}

    def _store(self, store: str):
        if store not in self._open:
            import xarray as xr

            ds = xr.open_zarr(self.d / f"{store}.zarr", consolidated=False, chunks=None)
            self._open[store] = (ds, np.asarray(ds["status"].values), {})
        return self._open[store]

    def exists(self, store: str) -> bool:
        return (self.d / f"{store}.zarr").exists()

    def size(self, store: str) -> int:
        return len(self._store(store)[1])

    def wall_time(self, store: str) -> np.ndarray:
        """Every row's recorded wall time [s] (NaN where none was recorded)."""
        return self.rows(store, "wall_time", 0, self.size(store), check=False)

    def rows(self, store: str, var: str, start: int, stop: int, *, check: bool = True) -> np.ndarray:
        """Rows start .. stop-1 of ``var``; with ``check``, each of them must be an ok realisation."""
        from uqdrill.store.schema import Status

        ds, status, cache = self._store(store)
        if stop > len(status):
            raise RuntimeError(f"{self.d / store}.zarr: holds {len(status)} realisations, the estimator needs "
                               f"{stop}: run the study again (uqdrill run) to finish its stores")
        if check:
            bad = start + np.nonzero(status[start:stop] != Status.OK)[0]
            if bad.size:
                raise RuntimeError(f"{self.d / store}.zarr: realisations {bad[:10].tolist()} are not ok (failed or "
                                   "pending); the estimator needs every model at each of its samples: rerun with "
                                   "--resume --retry-failed")
        if var not in cache:
            cache[var] = np.asarray(ds[var].values, dtype=float)
        return cache[var][start:stop]


def _values(mf: MultifidelityStudy, cols: Columns, model: str, q: str, start: int, stop: int,
            n_high: int) -> np.ndarray:
    """``quantity`` of ``model`` at input samples start .. stop-1 (nested windows: from the high-fidelity
    rows below ``n_high``, then from their own store, which starts at sample n_high)."""
    store, var = mf.column(model, q)
    if store == HIGH and mf.nested(model):
        a = cols.rows(HIGH, var, start, min(stop, n_high))
        if stop <= n_high:
            return a
        b = cols.rows(model, q, max(start, n_high) - n_high, stop - n_high)
        return np.concatenate([a, b])
    return cols.rows(store, var, start, stop)


def measured_costs(mf: MultifidelityStudy, d: Path, cols: Columns | None = None) -> tuple[np.ndarray, float]:
    """(the measured wall time per sample of each model on the pilot [s], the pilot's total wall time [s]).
    The median: the first call of a worker may compile (numba) or build, a cost per worker, not per sample;
    a nested window costs the high-fidelity run's share t1 / t_end."""
    n = mf.pilot
    cols = cols or Columns(d)
    wall = {m: cols.rows(m, "wall_time", 0, n) for m in mf.models if not mf.nested(m)}
    t_end = mf.study.adapter.face.settings(mf.study.simulation).t_end if mf._stops else math.nan
    costs = np.array([float(np.median(wall[HIGH])) * mf._stops[m] / t_end if mf.nested(m) else float(np.median(wall[m]))
                      for m in mf.models])
    return costs, float(sum(np.sum(w) for w in wall.values()))


def pilot(mf: MultifidelityStudy, d: Path, cols: Columns | None = None) -> tuple[dict[str, np.ndarray], np.ndarray, float]:
    """({quantity: (pilot, M) outputs}, cost per sample of each model the allocation uses, the pilot's cost):
    the measured costs (`measured_costs`), or the declared ones with the pilot counted in their unit."""
    n = mf.pilot
    cols = cols or Columns(d)
    outputs = {q: np.column_stack([_values(mf, cols, m, q, 0, n, n) for m in mf.models]) for q in mf.quantities}
    if mf.costs is not None:
        declared = np.array([float(mf.costs[m]) for m in mf.models])
        return outputs, declared, float(n * declared[[j for j, m in enumerate(mf.models) if not mf.nested(m)]].sum())
    return (outputs, *measured_costs(mf, d, cols))


def _hf_costs(mf: MultifidelityStudy, costs: np.ndarray) -> np.ndarray:
    """The costs the allocation optimises: a nested window is free on the high-fidelity samples, so the
    high-fidelity model costs its run less the windows' (every set contains the high-fidelity one)."""
    c = costs.copy()
    c[0] = max(costs[0] - sum(costs[j] for j, m in enumerate(mf.models) if mf.nested(m)), 0.05 * costs[0])
    return c


def allocate(mf: MultifidelityStudy, d: Path) -> dict[str, Any]:
    """The allocation of the first quantity from the pilot (both nested estimators when method is "best")."""
    from uqdrill.stats import multifidelity as mfs

    cols = Columns(d)
    outputs, costs, pilot_cost = pilot(mf, d, cols)
    q0 = mf.quantities[0]
    y = outputs[q0]
    target = {}
    if mf.budget is not None:
        target["budget"] = float(mf.budget)
    else:
        target["half_width"] = float(mf.half_width) * abs(float(np.mean(y[:, 0])))
    methods = NESTED_METHODS if mf.method == "best" else (mf.method,)
    cands = {m: mfs.allocate(y, _hf_costs(mf, costs), method=m, pilot_cost=pilot_cost, level=mf.level, **target)
             for m in methods}
    best = min(cands, key=lambda m: cands[m].variance)
    return {"quantity": q0, "chosen": best, "costs": costs.tolist(), "measured_costs": measured_costs(mf, d, cols)[0].tolist(),
            "pilot_cost": pilot_cost,
            "models": list(mf.models), "target": target, "pilot": mf.pilot,
            "allocations": {m: a.to_dict() for m, a in cands.items()}}


def _allocation(mf: MultifidelityStudy, d: Path, record: dict[str, Any], cols: Columns):
    """The chosen allocation again (the optimiser is deterministic: the same pilot gives the same one),
    checked against the record that set the stores' sizes."""
    from uqdrill.stats import multifidelity as mfs

    outputs, costs, pilot_cost = pilot(mf, d, cols)
    a = mfs.allocate(outputs[record["quantity"]], _hf_costs(mf, np.asarray(record["costs"])),
                     method=record["chosen"], pilot_cost=record["pilot_cost"], level=mf.level, **record["target"])
    if list(a.samples) != record["allocations"][record["chosen"]]["samples"]:
        raise RuntimeError(f"{d / ALLOCATION_FILE}: the pilot no longer gives the recorded allocation "
                           f"({list(a.samples)} against {record['allocations'][record['chosen']]['samples']}); "
                           "the pilot stores changed after the allocation was made")
    return a, outputs


def store_plan(mf: MultifidelityStudy, d: Path, record: dict[str, Any] | None) -> list[tuple[str, Study, Path]]:
    """(model, study, store path) of every store to run: the pilot's, or the allocation's."""
    n0 = mf.pilot
    cols = Columns(d)
    samples = {m: n0 for m in mf.models}
    if record is not None:
        a = record["allocations"][record["chosen"]]
        for col, n in zip(a["models"], a["samples"]):
            samples[mf.models[col]] = n0 + int(n)
    for m in mf.models:  # a store never shrinks (a lower target than before): the estimator reads its prefix
        if not mf.nested(m) and cols.exists(m):
            samples[m] = max(samples[m], cols.size(m))
    n_high = samples[HIGH]
    out = [(HIGH, mf.high_study(n_high))]
    for m in mf.fidelities:
        if mf.nested(m):
            if samples[m] > n_high:
                out.append((m, mf.fidelity_study(m, n_high, samples[m] - n_high)))
        else:
            out.append((m, mf.fidelity_study(m, 0, samples[m])))
    return [(m, s, d / f"{m}.zarr") for m, s in out]


def write_json(path: Path, obj: Any) -> None:
    tmp = path.with_suffix(path.suffix + ".tmp")
    tmp.write_text(json.dumps(obj, indent=1, default=float))
    os.replace(tmp, path)  # atomic: a killed run leaves the old file or the new one


def estimates(mf: MultifidelityStudy, d: Path, record: dict[str, Any]) -> dict[str, Any]:
    """Every quantity's estimate: the allocation's sample structure, the quantity's own optimal weights
    from the pilot, the bootstrap interval of the realised estimator, and the cost plain Monte Carlo of
    the high-fidelity model needs for the same (realised) variance (at the variance of all the
    high-fidelity samples held and the pilot's cost per sample); then each exceedance probability
    ``P(q > t)`` the study declares, the same way on the indicators."""
    from uqdrill.stats import multifidelity as mfs

    cols = Columns(d)
    alloc, outputs = _allocation(mf, d, record, cols)
    n_high = cols.size(HIGH)  # the nested-window stores start there (never below pilot + N_0)
    st, counts = _available(mf, cols, alloc, n_high)
    start = mf.pilot  # the estimation samples follow the pilot, whose outputs chose the weights ...
    if alloc.method == "mc":  # ... but a plain Monte Carlo fall-back weighs nothing: the pilot's samples join
        start, counts = 0, [n_high]
        st = mfs.structure("mc", (0,), n_high)

    def values(q: str) -> dict[int, np.ndarray]:
        return {c: _values(mf, cols, mf.models[c], q, start, start + int(n), n_high)
                for c, n in zip(alloc.models, counts)}

    def hf_all(y: np.ndarray, vals: dict[int, np.ndarray]) -> np.ndarray:  # every high-fidelity sample held
        return np.asarray(vals[0], dtype=float) if start == 0 else np.concatenate([y[:, 0], vals[0]])

    res: dict[str, Any] = {}
    for q in mf.quantities:
        vals = values(q)
        res[q] = _estimate(mf, q, alloc, st, counts, outputs[q], vals, hf_all(outputs[q], vals), record)
    for q, thresholds in (mf.exceedance or {}).items():
        y, vals = outputs[q], values(q)
        for t in thresholds:
            tk = _matched_thresholds(y, t)
            ind = mfs.indicators(y, tk)
            ind_vals = {c: mfs.indicators(v, tk[c]) for c, v in vals.items()}
            if np.var(ind[:, 0], ddof=1) > 0:
                out = _estimate(mf, q, alloc, st, counts, ind, ind_vals, hf_all(ind, ind_vals), record)
            else:
                out = _hf_only_proportion(mf, q, ind_vals[0])
            out.update(threshold=t, thresholds=tk.tolist())
            res[f"P({q} > {t:g})"] = out
    return res


def _estimate(mf: MultifidelityStudy, q: str, alloc, st, counts, y: np.ndarray, vals: dict[int, np.ndarray],
              hf: np.ndarray, record: dict[str, Any]) -> dict[str, Any]:
    """The estimate of the mean of column 0 of the pilot ``y`` (its own weights) from the values ``vals``;
    ``hf``: every high-fidelity sample held (plain Monte Carlo's variance per sample)."""
    from uqdrill.stats import multifidelity as mfs

    cov = np.cov(y, rowvar=False, ddof=1)
    w, var = mfs.optimal_weights(st, cov)  # st.models picks its columns
    a_q = dataclasses.replace(alloc, structure=st, samples=tuple(counts), weights=tuple(float(x) for x in w),
                              variance=float(var), cov=cov)
    est = mfs.evaluate(a_q, vals, level=mf.level, seed=mf.study.seed)
    # plain Monte Carlo's variance per sample: that of every high-fidelity sample held (pilot and estimation
    # samples, all independent draws of the high-fidelity model), not the pilot's alone
    v_all = float(np.var(hf, ddof=1))
    out = est.to_dict()
    with np.errstate(invalid="ignore", divide="ignore"):
        rho = np.corrcoef(y, rowvar=False)[0]
    out.update(quantity=q, rho=rho.tolist(), pilot_mean=y.mean(axis=0).tolist(), pilot_variance_high=float(cov[0, 0]),
               variance_high=v_all, n_high=int(hf.size),
               mc_cost_same_variance=v_all / est.realised_variance * float(record["costs"][0])
               if est.realised_variance > 0 else float("nan"))
    return out


def _matched_thresholds(y: np.ndarray, t: float) -> np.ndarray:
    """Each model's threshold: ``t`` for the high-fidelity model; for a cheaper one, its pilot quantile at
    the fraction of the high-fidelity pilot at or below ``t`` (a biased cheaper model exceeds its own
    threshold where the high-fidelity one exceeds ``t``). Chosen on the pilot, which the estimation samples
    do not include: the estimator stays unbiased."""
    f0 = float(np.mean(y[:, 0] <= t))
    tk = np.array([t] + [float(np.quantile(y[:, k], f0)) if 0.0 < f0 < 1.0 else t for k in range(1, y.shape[1])])
    return tk


def _hf_only_proportion(mf: MultifidelityStudy, q: str, z: np.ndarray) -> dict[str, Any]:
    """P(Y_0 > t) from the high-fidelity estimation samples alone, when the pilot has no exceedance (or only
    exceedances) and so no covariance to weight a cheaper model with: the proportion and its exact
    (Clopper-Pearson) interval."""
    from scipy import stats

    n, k = int(z.size), int(np.sum(z))
    ci = stats.binomtest(k, n).proportion_ci(confidence_level=mf.level, method="exact")
    p = k / n
    var = p * (1.0 - p) / n
    return {"estimate": p, "interval": {"estimate": p, "low": float(ci.low), "high": float(ci.high), "level": mf.level,
                                        "method": "high-fidelity samples alone (the pilot has no exceedance to "
                                                  "correlate): exact binomial interval", "n": n},
            "predicted_variance": float("nan"), "realised_variance": var, "bootstrap_variance": float("nan"),
            "method": "mc", "models": [0], "samples": [n], "weights": [], "cost": float("nan"),
            "total_cost": float("nan"), "quantity": q, "rho": [1.0] + [float("nan")] * (len(mf.models) - 1),
            "pilot_mean": [], "pilot_variance_high": 0.0, "variance_high": var * n, "n_high": n,
            "mc_cost_same_variance": float("nan")}


def _available(mf: MultifidelityStudy, cols: Columns, alloc, n_high: int):
    """The sample structure of every estimation sample the stores hold (a store grown for an earlier, larger
    target keeps its rows: the estimator uses them, with the weights optimal for these counts), or the
    allocation's when those counts do not nest as its estimator needs."""
    from uqdrill.stats import multifidelity as mfs

    def held(m: str) -> int:
        if m == HIGH:
            return n_high - mf.pilot
        if mf.nested(m):
            return n_high - mf.pilot + (cols.size(m) if cols.exists(m) else 0)
        return cols.size(m) - mf.pilot

    counts = [held(mf.models[c]) for c in alloc.models]
    nests = all(n >= counts[0] for n in counts) and (alloc.method != "mfmc" or counts == sorted(counts))
    if alloc.method == "mc" or not nests or counts == list(alloc.samples):
        return alloc.structure, list(alloc.samples)
    return mfs.structure(alloc.method, list(alloc.models), counts[0], counts[1:]), counts


def measured_cost(mf: MultifidelityStudy, d: Path) -> dict[str, float]:
    """The wall time [s] every store recorded, per model and in total (the pilot included)."""
    cols = Columns(d)
    out = {m: float(np.nansum(cols.wall_time(m))) for m in mf.models if cols.exists(m)}
    return {**out, "total": float(sum(out.values()))}


