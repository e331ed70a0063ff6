"""Multifidelity studies: one high-fidelity model, cheaper ones on common random numbers, and the
estimator that combines them (docs/multifidelity.md).

A study file defines ``study = MultifidelityStudy(Study(...), fidelities={...}, quantities=[...])``. The
:class:`Study` is the high-fidelity model (rule ``random``). Each fidelity is a cheaper model of the same
random inputs:

* ``{"stop": t1}``: the nested window -- the same run stopped at t1 [s], its quantities those of
  [transient, t1]. The high-fidelity run returns them too (``simulation["prefixes"]``), bit for bit the
  same, so on the samples where the high-fidelity model runs this model costs nothing more; it runs on
  its own only on the samples beyond them.
* ``{"simulation": {...}}``: other simulation settings (a coarser mesh, a lower bending band).
* ``{"model": M, "simulation": {...}, "base": {...}}``: another model (a callable or a class, as
  ``Study(model=...)``; ``"lumped"`` names the drillstring's lumped axial-torsional model).

Every fidelity is an ordinary store (resumable, extendable, checksummed, verified) in the folder
``results/<name>.mf/``: ``<fidelity>.zarr``, with ``high.zarr`` for the high-fidelity model. Row i of every
store is input sample i of one sequence (the inputs of row i of the study, its stream
``SeedSequence(seed, spawn_key=(i,))``: common random numbers); a nested-window store starts later in the
sequence (``Study(first_sample=k)``). ``uqdrill run`` does:

1. the pilot: samples 0 .. pilot-1 on every model (the nested windows read from the high-fidelity rows);
2. the allocation (:func:`uqdrill.stats.multifidelity.allocate` on the pilot's covariance of the first
   quantity and the measured cost per sample of each model, written once to ``allocation.json``: a resumed
   run reuses it), for the budget or the interval target;
3. the estimation samples: sample ``pilot + j`` for j < N_k on model k (nested sets: MFMC and ACV-MF);
4. the estimates of every quantity (:func:`uqdrill.stats.multifidelity.evaluate`: the allocation's
   structure, each quantity's own optimal weights from the pilot, bootstrap intervals), written to
   ``estimates.json`` and ``report.md``.

Cost: the median wall time per realisation each store records on the pilot (one BLAS thread per worker:
CPU time; the median leaves out a worker's first call, which may compile); a nested window's cost is that
of the high-fidelity run scaled by t1 / t_end (its integration share). The pilot's cost is the sum of its
wall times, compilation included.
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Mapping, Sequence

import numpy as np

from uqdrill.store import faults
from uqdrill.store.schema import Rule

from .spec import Study

__all__ = ["MultifidelityStudy", "run_multifidelity", "HIGH", "ALLOCATION_FILE", "ESTIMATES_FILE"]

#: the name of the high-fidelity model's store in the study's folder
HIGH = "high"
ALLOCATION_FILE = "allocation.json"
ESTIMATES_FILE = "estimates.json"
#: estimators whose sample sets are nested prefixes of one sequence (what the stores hold)
NESTED_METHODS = ("mfmc", "acvmf")
_KEYS = {"stop", "simulation", "model", "base"}


def _fail(name: str, msg: str) -> ValueError:
    return ValueError(f"multifidelity study {name!r}: {msg}")


@dataclass(frozen=True, eq=False)
class MultifidelityStudy:
    """A high-fidelity :class:`Study` and cheaper fidelities of it (module docstring).

    quantities: the quantities whose means are estimated; the allocation is that of the first.
    pilot: samples every model runs first (>= number of models + 2). Exactly one of ``budget`` (the total
    cost in CPU seconds, pilot included) and ``half_width`` (the target 95 % half-width of the first
    quantity's mean, relative to its pilot mean). method: ``"mfmc"``, ``"acvmf"`` or ``"best"`` (both; the
    lower predicted variance kept; the other is reported beside it). costs: ``{model: cost per sample}`` for
    every model (``"high"`` and each fidelity, any consistent unit) used by the allocation instead of the
    measured wall times (known relative costs; the measured ones are still reported).
    """

    study: Study
    fidelities: Mapping[str, Mapping[str, Any]]
    quantities: Sequence[str]
    pilot: int = 16
    budget: float | None = None
    half_width: float | None = None
    method: str = "best"
    level: float = 0.95
    costs: Mapping[str, float] | None = None
    _stops: dict = field(default_factory=dict, repr=False)

    def __post_init__(self) -> None:
        s = self.study
        if not isinstance(s, Study):
            raise ValueError(f"MultifidelityStudy: study must be a uqdrill.study.Study, got {type(s).__name__}")
        name = s.name
        if s.rule != Rule.RANDOM or s.is_design or s.replicates > 1 or s.is_saltelli or s.first_sample:
            raise _fail(name, f"the high-fidelity study must use rule 'random' without design variables, replicates "
                              f"or first_sample (rule {s.rule!r})")
        if s.declared_series:
            raise _fail(name, "series are not kept in a multifidelity study; keep scalar quantities only (series=None)")
        if not isinstance(self.fidelities, Mapping) or not self.fidelities:
            raise _fail(name, "fidelities must be a non-empty dict {name: {...}}")
        stops = {}
        for fid, spec in self.fidelities.items():
            if not (isinstance(fid, str) and fid.isidentifier() and fid != HIGH):
                raise _fail(name, f"fidelity name {fid!r} must be an identifier other than {HIGH!r}")
            if not isinstance(spec, Mapping) or not spec or set(spec) - _KEYS:
                raise _fail(name, f"fidelities[{fid!r}] = {spec!r}: a dict with keys among {sorted(_KEYS)}")
            if "stop" in spec:
                if set(spec) != {"stop"}:
                    raise _fail(name, f"fidelities[{fid!r}]: 'stop' (a nested window) takes no other key")
                if not s.is_drillstring:
                    raise _fail(name, f"fidelities[{fid!r}]: nested windows ('stop') need the drillstring model")
                t1 = spec["stop"]
                if isinstance(t1, bool) or not isinstance(t1, (int, float)):
                    raise _fail(name, f"fidelities[{fid!r}]['stop'] = {t1!r} must be a time [s]; the model checks "
                                      "its range when the fidelity's study is validated")
                stops[fid] = float(t1)
        object.__setattr__(self, "_stops", stops)
        q = list(self.quantities) if not isinstance(self.quantities, str) else [self.quantities]
        if not q:
            raise _fail(name, "quantities must name at least one quantity of interest")
        object.__setattr__(self, "quantities", tuple(q))
        unknown = [k for k in q if k not in s.qoi_names()]
        if unknown:
            raise _fail(name, f"quantities {unknown} are not kept by the study; kept: {', '.join(s.qoi_names())}")
        n_models = 1 + len(self.fidelities)
        if isinstance(self.pilot, bool) or not isinstance(self.pilot, (int, np.integer)) or self.pilot < n_models + 2:
            raise _fail(name, f"pilot = {self.pilot!r} must be an integer >= number of models + 2 = {n_models + 2}")
        given = [k for k in ("budget", "half_width") if getattr(self, k) is not None]
        if len(given) != 1:
            raise _fail(name, f"give exactly one of budget (CPU seconds) and half_width (relative); got {given or 'none'}")
        v = getattr(self, given[0])
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not (v > 0 and math.isfinite(v)):
            raise _fail(name, f"{given[0]} = {v!r} must be a finite number > 0")
        if self.method not in NESTED_METHODS + ("best",):
            raise _fail(name, f"method = {self.method!r}: one of 'mfmc', 'acvmf', 'best' (ACV-IS needs sample sets "
                              "that are not nested prefixes; use uqdrill.stats.multifidelity directly)")
        if self.costs is not None:
            c = dict(self.costs)
            if set(c) != set(self.models) or not all(isinstance(v, (int, float)) and not isinstance(v, bool)
                                                     and math.isfinite(v) and v > 0 for v in c.values()):
                raise _fail(name, f"costs = {c!r}: a positive number for each of {list(self.models)}")
        for fid in self.fidelities:  # every fidelity is a valid study now, before any work
            self.fidelity_study(fid, 0, 1).validate()
        self.high_study(1).validate()

    # ------------------------------------------------------------ the models as studies
    @property
    def name(self) -> str:
        return self.study.name

    @property
    def models(self) -> tuple[str, ...]:
        """The models in pilot-column order: the high-fidelity one, then the fidelities as declared."""
        return (HIGH, *self.fidelities)

    def nested(self, fid: str) -> bool:
        return fid in self._stops

    def _qois(self, names: Sequence[str]) -> Sequence[str] | None:
        return None if self.study.qois is None else tuple(names)

    def high_study(self, n_samples: int) -> Study:
        """The high-fidelity store's study: the study, with the nested windows' quantities."""
        s = self.study
        sim = dict(s.simulation)
        if self._stops:
            sim["prefixes"] = sorted(set(self._stops.values()))
        extra = [self._prefix_column(q, t1) for t1 in sorted(set(self._stops.values())) for q in s.qoi_names()]
        return dataclasses.replace(s, name=f"{s.name}-{HIGH}", simulation=sim, n_samples=n_samples,
                                   qois=self._qois([*s.qoi_names(), *extra]))

    def fidelity_study(self, fid: str, first_sample: int, n_samples: int) -> Study:
        """The study of fidelity ``fid``'s store: rows are input samples first_sample, first_sample + 1, ..."""
        s, spec = self.study, self.fidelities[fid]
        if fid in self._stops:
            return dataclasses.replace(s, name=f"{s.name}-{fid}", simulation={**s.simulation, "stop": self._stops[fid]},
                                       n_samples=n_samples, first_sample=first_sample)
        model = spec.get("model", s.model)
        sim = {**(s.simulation if model is s.model else {}), **dict(spec.get("simulation", {}))}
        if isinstance(model, str) and model == "lumped":  # the window of the high-fidelity model, by default
            window = {k: s.simulation[k] for k in ("t_end", "transient", "output_interval", "stick_speed")
                      if k in s.simulation}
            model, sim = None, {**window, **dict(spec.get("simulation", {})), "model": "lumped"}
        qois = tuple(self.quantities) if model is not s.model or "model" in sim else self._qois(s.qoi_names())
        return dataclasses.replace(s, name=f"{s.name}-{fid}", model=model, simulation=sim,
                                   base={**dict(s.base), **dict(spec.get("base", {}))}, n_samples=n_samples,
                                   first_sample=first_sample, qois=qois,
                                   **({"model_uncertainty": None} if "model" in sim else {}))

    def _prefix_column(self, quantity: str, t1: float) -> str:
        """The high-fidelity store's variable of ``quantity`` over the nested window ending at t1 (the model's name)."""
        names = self.study.adapter.face.prefix_quantity_names({"prefixes": [t1]})
        return next(k for k, q in names.items() if q == quantity)

    def column(self, model: str, quantity: str) -> tuple[str, str]:
        """(store, variable) that holds ``quantity`` of ``model`` on the samples the high-fidelity model runs."""
        if model in self._stops:
            return HIGH, self._prefix_column(quantity, self._stops[model])
        return model, quantity


def folder(mf: MultifidelityStudy, directory: str | os.PathLike | None = None) -> Path:
    return Path(directory) if directory is not None else Path("results") / f"{mf.name}.mf"


def _read(path: Path, names: Sequence[str]) -> dict[str, np.ndarray]:
    import xarray as xr

    from uqdrill.store.schema import Status

    ds = xr.open_zarr(path, consolidated=False, chunks=None)
    out = {k: np.asarray(ds[k].values, dtype=float) for k in names}
    out["status"] = np.asarray(ds["status"].values)
    out["wall_time"] = np.asarray(ds["wall_time"].values, dtype=float)
    bad = np.nonzero(out["status"] != Status.OK)[0]
    if bad.size:
        raise RuntimeError(f"{path}: realisations {bad[:10].tolist()} are not ok (failed or pending); the estimator "
                           f"needs every model at each of its samples: rerun with --resume --retry-failed")
    return out


def _size(path: Path) -> int:
    import xarray as xr

    return int(xr.open_zarr(path, consolidated=False, chunks=None).sizes["realization"])


def _values(mf: MultifidelityStudy, d: Path, model: str, q: str, start: int, stop: int,
            n_high: int) -> np.ndarray:
    """``quantity`` of ``model`` at input samples start .. stop-1 (nested windows: from the high-fidelity
    rows below ``n_high``, then from their own store, which starts at sample n_high)."""
    store, var = mf.column(model, q)
    if store == HIGH and mf.nested(model):
        a = _read(d / f"{HIGH}.zarr", [var])[var][start:min(stop, n_high)]
        if stop <= n_high:
            return a
        b = _read(d / f"{model}.zarr", [q])[q][max(start, n_high) - n_high:stop - n_high]
        return np.concatenate([a, b])
    return _read(d / f"{store}.zarr", [var])[var][start:stop]


def pilot(mf: MultifidelityStudy, d: Path) -> tuple[dict[str, np.ndarray], np.ndarray, float]:
    """({quantity: (pilot, M) outputs}, cost per sample of each model [s], the pilot's measured cost [s])."""
    n = mf.pilot
    outputs = {q: np.column_stack([_values(mf, d, m, q, 0, n, n) for m in mf.models]) for q in mf.quantities}
    wall = {m: _read(d / f"{m}.zarr", [])["wall_time"][:n] for m in mf.models if not mf.nested(m)}
    t_end = float(mf.study.simulation.get("t_end", 20.0))
    # the median: the first call of a worker may compile (numba) or build, a cost per worker, not per sample
    costs = np.array([float(np.median(wall[HIGH])) * mf._stops[m] / t_end if mf.nested(m) else float(np.median(wall[m]))
                      for m in mf.models])
    if mf.costs is not None:  # declared: the pilot's cost is counted in the same unit
        declared = np.array([float(mf.costs[m]) for m in mf.models])
        return outputs, declared, float(n * declared[[j for j, m in enumerate(mf.models) if not mf.nested(m)]].sum())
    return outputs, costs, float(sum(np.sum(w) for w in wall.values()))


def pilot_costs_measured(mf: MultifidelityStudy, d: Path) -> list[float]:
    """The measured wall time per sample of each model on the pilot (a nested window: its share of the run)."""
    if mf.costs is None:
        return pilot(mf, d)[1].tolist()
    return pilot(dataclasses.replace(mf, costs=None), d)[1].tolist()


def _hf_costs(mf: MultifidelityStudy, costs: np.ndarray) -> np.ndarray:
    """The costs the allocation optimises: a nested window is free on the high-fidelity samples, so the
    high-fidelity model costs its run less the windows' (every set contains the high-fidelity one)."""
    c = costs.copy()
    c[0] = max(costs[0] - sum(costs[j] for j, m in enumerate(mf.models) if mf.nested(m)), 0.05 * costs[0])
    return c


def allocate(mf: MultifidelityStudy, d: Path) -> dict[str, Any]:
    """The allocation of the first quantity from the pilot (both nested estimators when method is "best")."""
    from uqdrill.stats import multifidelity as mfs

    outputs, costs, pilot_cost = pilot(mf, d)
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
    measured = pilot_costs_measured(mf, d)
    return {"quantity": q0, "chosen": best, "costs": costs.tolist(), "measured_costs": measured, "pilot_cost": pilot_cost,
            "models": list(mf.models), "target": target, "pilot": mf.pilot,
            "allocations": {m: a.to_dict() for m, a in cands.items()}}


def _allocation(mf: MultifidelityStudy, d: Path, record: dict[str, Any]):
    """The chosen allocation again (the optimiser is deterministic: the same pilot gives the same one),
    checked against the record that set the stores' sizes."""
    from uqdrill.stats import multifidelity as mfs

    outputs, costs, pilot_cost = pilot(mf, d)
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
    samples = {m: n0 for m in mf.models}
    if record is not None:
        a = record["allocations"][record["chosen"]]
        for col, n in zip(a["models"], a["samples"]):
            samples[mf.models[col]] = n0 + int(n)
    for m in mf.models:  # a store never shrinks (a lower target than before): the estimator reads its prefix
        if not mf.nested(m) and (d / f"{m}.zarr").exists():
            samples[m] = max(samples[m], _size(d / f"{m}.zarr"))
    n_high = samples[HIGH]
    out = [(HIGH, mf.high_study(n_high))]
    for m in mf.fidelities:
        if mf.nested(m):
            if samples[m] > n_high:
                out.append((m, mf.fidelity_study(m, n_high, samples[m] - n_high)))
        else:
            out.append((m, mf.fidelity_study(m, 0, samples[m])))
    return [(m, s, d / f"{m}.zarr") for m, s in out]


def _write_json(path: Path, obj: Any) -> None:
    tmp = path.with_suffix(path.suffix + ".tmp")
    tmp.write_text(json.dumps(obj, indent=1, default=float))
    os.replace(tmp, path)  # atomic: a killed run leaves the old file or the new one


def estimates(mf: MultifidelityStudy, d: Path, record: dict[str, Any]) -> dict[str, Any]:
    """Every quantity's estimate: the allocation's sample structure, the quantity's own optimal weights
    from the pilot, the bootstrap interval of the realised estimator, and the cost plain Monte Carlo of
    the high-fidelity model needs for the same (realised) variance."""
    from uqdrill.stats import multifidelity as mfs

    alloc, outputs = _allocation(mf, d, record)
    cols = list(alloc.models)
    n_high = _size(d / f"{HIGH}.zarr")  # the nested-window stores start there (never below pilot + N_0)
    st, counts = _available(mf, d, alloc, n_high)
    res: dict[str, Any] = {}
    for q in mf.quantities:
        y = outputs[q]
        cov = np.cov(y, rowvar=False, ddof=1)
        w, var = mfs.optimal_weights(st, cov)  # st.models picks its columns
        a_q = dataclasses.replace(alloc, structure=st, samples=tuple(counts), weights=tuple(float(x) for x in w),
                                  variance=float(var), cov=cov)
        vals = {c: _values(mf, d, mf.models[c], q, mf.pilot, mf.pilot + int(n), n_high)
                for c, n in zip(cols, counts)}
        est = mfs.evaluate(a_q, vals, level=mf.level, seed=mf.study.seed)
        v0 = float(cov[0, 0])
        out = est.to_dict()
        out.update(quantity=q, rho=np.corrcoef(y, rowvar=False)[0].tolist(), pilot_mean=y.mean(axis=0).tolist(),
                   pilot_variance_high=v0,
                   mc_cost_same_variance=v0 / est.realised_variance * float(record["costs"][0])
                   if est.realised_variance > 0 else float("nan"))
        res[q] = out
    return res


def _available(mf: MultifidelityStudy, d: Path, alloc, n_high: int):
    """The sample structure of every estimation sample the stores hold (a store grown for an earlier, larger
    target keeps its rows: the estimator uses them, with the weights optimal for these counts), or the
    allocation's when those counts do not nest as its estimator needs."""
    from uqdrill.stats import multifidelity as mfs

    def held(m: str) -> int:
        if m == HIGH:
            return n_high - mf.pilot
        if mf.nested(m):
            return n_high - mf.pilot + (_size(d / f"{m}.zarr") if (d / f"{m}.zarr").exists() else 0)
        return _size(d / f"{m}.zarr") - mf.pilot

    counts = [held(mf.models[c]) for c in alloc.models]
    nests = all(n >= counts[0] for n in counts) and (alloc.method != "mfmc" or counts == sorted(counts))
    if alloc.method == "mc" or not nests or counts == list(alloc.samples):
        return alloc.structure, list(alloc.samples)
    return mfs.structure(alloc.method, list(alloc.models), counts[0], counts[1:]), counts


def measured_cost(mf: MultifidelityStudy, d: Path) -> dict[str, float]:
    """The wall time [s] every store recorded, per model and in total (the pilot included)."""
    out = {m: float(np.nansum(_read(d / f"{m}.zarr", [])["wall_time"])) for m in mf.models
           if (d / f"{m}.zarr").exists()}
    return {**out, "total": float(sum(out.values()))}


def declaration(mf: MultifidelityStudy) -> dict[str, Any]:
    """What the allocation was made for (recorded beside it)."""
    return {"budget": mf.budget, "half_width": mf.half_width, "method": mf.method, "level": mf.level,
            "costs": dict(mf.costs) if mf.costs is not None else None, "quantity": mf.quantities[0]}


def _recorded_allocation(mf: MultifidelityStudy, d: Path, record: dict[str, Any], say) -> dict[str, Any]:
    """The recorded allocation, or a new one from the same pilot when the target changed; a folder made
    with other models or another pilot is refused."""
    if list(record["models"]) != list(mf.models) or int(record["pilot"]) != mf.pilot:
        raise ValueError(f"{d}: made for the models {record['models']} with a pilot of {record['pilot']} samples; "
                         f"this study has {list(mf.models)} and {mf.pilot}: use another folder (--store)")
    if record.get("declaration") == declaration(mf):
        return record
    new = {**allocate(mf, d), "declaration": declaration(mf)}
    n_old = record["allocations"][record["chosen"]]["samples"][0]
    n_new = new["allocations"][new["chosen"]]["samples"][0]
    nested = [m for m in mf.models if mf.nested(m) and (d / f"{m}.zarr").exists()]
    if nested and n_new != n_old:
        raise ValueError(f"{d}: the allocation's target changed ({record.get('declaration')} -> {declaration(mf)}) and "
                         f"the new allocation runs the high-fidelity model on {n_new} samples instead of {n_old}, which "
                         f"moves the first sample of the nested-window store(s) {nested}: use another folder (--store)")
    say(f"the allocation's target changed ({record.get('declaration')} -> {declaration(mf)}): allocating again "
        "from the same pilot; the stores grow where the new allocation needs more samples")
    return new


def run_multifidelity(mf: MultifidelityStudy, directory: str | os.PathLike | None = None, *,
                      echo: Callable[[str], None] | None = None, **run_options: Any) -> dict[str, Any]:
    """Pilot, allocation, estimation samples and estimates of ``mf`` in its folder; resumable: a killed run
    continued with the same call (``resume=True`` is implied) finishes with the same results bit for bit.
    ``run_options``: those of :func:`uqdrill.study.run` (scheduler, workers, accept_code_change, ...)."""
    from .runner import run

    say = echo or (lambda msg: None)
    d = folder(mf, directory)
    d.mkdir(parents=True, exist_ok=True)
    run_options = {k: v for k, v in run_options.items() if k not in ("resume", "n_samples", "store")}
    record_path = d / ALLOCATION_FILE
    record = json.loads(record_path.read_text()) if record_path.exists() else None
    if record is not None:
        record = _recorded_allocation(mf, d, record, say)
        _write_json(record_path, record)
    for phase in ("pilot", "allocation") if record is None else ("allocation",):
        for model, study, path in store_plan(mf, d, record if phase == "allocation" else None):
            say(f"{phase}: model {model}: {study.n_samples} samples -> {path}")
            if mf.study.source_file:
                object.__setattr__(study, "_source_file", mf.study.source_file)
            run(study, store=path, resume=True, n_samples=study.n_samples, echo=echo, **run_options)
        if record is None:
            record = {**allocate(mf, d), "declaration": declaration(mf)}
            faults.point("mf.allocate")
            _write_json(record_path, record)
            faults.point("mf.allocated")
            a = record["allocations"][record["chosen"]]
            say(f"allocation ({record['chosen']}, quantity {record['quantity']}): samples "
                + ", ".join(f"{mf.models[c]} {n}" for c, n in zip(a["models"], a["samples"]))
                + f"; predicted variance reduction x{a['variance_reduction']:.3g} against plain Monte Carlo"
                + (" (fell back to plain Monte Carlo: " + a["reason"] + ")" if a["fell_back"] else ""))
    result = {"allocation": record, "estimates": estimates(mf, d, record), "measured_cost": measured_cost(mf, d)}
    _write_json(d / ESTIMATES_FILE, result)
    from .mf_report import write_report

    write_report(mf, d, result)
    return result
