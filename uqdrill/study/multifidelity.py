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

from .mf_estimates import (ALLOCATION_FILE, ESTIMATES_FILE, HIGH, NESTED_METHODS, _hf_costs, allocate,  # noqa: F401
                           estimates, folder, measured_cost, pilot, store_plan, write_json)
from .spec import Study

__all__ = ["MultifidelityStudy", "run_multifidelity", "HIGH", "ALLOCATION_FILE", "ESTIMATES_FILE"]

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
    measured wall times (known relative costs; the measured ones are still reported). exceedance:
    ``{quantity: threshold or [thresholds]}``: also estimate P(quantity > threshold) with the same samples
    (the mean of the indicator; each cheaper model's indicator at its own threshold, the pilot quantile of
    that model at the high-fidelity pilot's fraction below the threshold); it does not change the
    allocation or the stores.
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
    exceedance: Mapping[str, Any] | None = None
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
        if self.exceedance is not None:
            object.__setattr__(self, "exceedance", _exceedance(name, self.exceedance, self.quantities))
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

    @property
    def nested_windows(self) -> dict[str, float]:
        """{fidelity: t1} of the nested windows ({"stop": t1}: the quantities over [transient, t1])."""
        return dict(self._stops)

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
        # another model keeps the estimated quantities, in the high-fidelity study's order (not the order of
        # `quantities`, whose first one only chooses the allocation: the store stays the same study)
        estimated = tuple(q for q in s.qoi_names() if q in self.quantities)
        qois = estimated if model is not s.model or "model" in sim else self._qois(s.qoi_names())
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


def _exceedance(name: str, spec: Any, kept: Sequence[str]) -> dict[str, tuple[float, ...]]:
    """{quantity: (thresholds, ...)} of ``exceedance``, checked."""
    if not isinstance(spec, Mapping) or not spec:
        raise _fail(name, f"exceedance = {spec!r}: a non-empty dict {{quantity: threshold or [thresholds]}}")
    out = {}
    for q, t in spec.items():
        if q not in kept:
            raise _fail(name, f"exceedance[{q!r}]: not one of the estimated quantities ({', '.join(kept)}): every "
                              "model keeps those")
        ts = list(t) if isinstance(t, (list, tuple)) else [t]
        if not ts or not all(isinstance(x, (int, float, np.floating)) and not isinstance(x, bool) and math.isfinite(x)
                             for x in ts):
            raise _fail(name, f"exceedance[{q!r}] = {t!r}: a finite threshold or a non-empty list of them")
        out[q] = tuple(float(x) for x in ts)
    return out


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
        write_json(record_path, record)
    for phase in ("pilot", "allocation") if record is None else ("allocation",):
        for model, study, path in store_plan(mf, d, record if phase == "allocation" else None):
            say(f"{phase}: model {model}: {study.n_samples} samples -> {path}")
            if mf.study.source_file:
                object.__setattr__(study, "_source_file", mf.study.source_file)
            run(study, store=path, resume=True, n_samples=study.n_samples, echo=echo, **run_options)
        if record is None:
            record = {**allocate(mf, d), "declaration": declaration(mf)}
            faults.point("mf.allocate")
            write_json(record_path, record)
            faults.point("mf.allocated")
            a = record["allocations"][record["chosen"]]
            say(f"allocation ({record['chosen']}, quantity {record['quantity']}): samples "
                + ", ".join(f"{mf.models[c]} {n}" for c, n in zip(a["models"], a["samples"]))
                + f"; predicted variance reduction x{a['variance_reduction']:.3g} against plain Monte Carlo"
                + (" (fell back to plain Monte Carlo: " + a["reason"] + ")" if a["fell_back"] else ""))
    result = {"allocation": record, "estimates": estimates(mf, d, record), "measured_cost": measured_cost(mf, d)}
    write_json(d / ESTIMATES_FILE, result)
    from .mf_report import write_report

    write_report(mf, d, result)
    return result
