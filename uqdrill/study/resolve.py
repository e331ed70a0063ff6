"""What a :class:`~uqdrill.study.spec.Study` resolves with its model, as functions over it.

The kept quantities (default: every one the model declares), the series with their grids (a grid
not declared is the model's), the units and one-line meanings of the outputs, and
:meth:`Study.validate <uqdrill.study.spec.Study.validate>`: the checks that need the model class,
called by :func:`uqdrill.study.run` before any work starts. The Study's methods of the same names
call these.

:func:`resolve_study` validates a Study and asks it, and its model, each question of a run once: the
kept outputs and their units (:func:`resolve_outputs`), the serialised study and its hashes
(:mod:`uqdrill.study.identity`), the code identity (:mod:`uqdrill.study.code`) and the sampling plan
(:class:`~uqdrill.study.plan.SamplingPlan`: rule, replicates, round sizes). The :class:`ResolvedStudy`
it returns is frozen: the store plan, the stopping rule and the driver's
:class:`~uqdrill.study.worker.WorkPlan` read its fields instead of calling the Study's methods, which
call each other. The Study itself rides along (``study``) for the sampling, which draws the inputs from
its distributions, and for the repair of a damaged store.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from . import identity as _identity
from .code import CodeIdentity, code_identity
# Outputs was defined here (the kept outputs, serialised by identity.py)
from .identity import Outputs
from .inputs import suggest
from .normalise import _fail
from .plan import SamplingPlan

# `Study` in the annotations is uqdrill.study.spec.Study; it is not imported, not even for type
# checking: spec.py imports this module (its methods call these functions)

__all__ = ["series_specs", "qoi_names", "output_units", "output_descriptions", "validate", "Outputs",
           "resolve_outputs", "ResolvedStudy", "resolve_study"]


@dataclass(frozen=True, eq=False)
class ResolvedStudy:
    """What one run needs of a study, asked once (:func:`resolve_study`)."""

    study: Any  # the Study (the sampling draws from it)
    name: str
    source_file: str | None
    n_samples: int
    width: int  # columns of a row's inputs: the random inputs and the design variables
    sampling: SamplingPlan
    outputs: Outputs
    study_dict: dict  # Study.to_dict: what the store records of the study
    study_hash: str
    legacy_hash: str  # the hash of stores of format 1
    code: CodeIdentity  # the code behind the numbers, as this run finds it
    design_json: str | None  # a design study's objective and constraints (recorded in the runs)
    layout: Any  # what a new store of the study holds (uqdrill.store.schema.Layout)

    @property
    def rule(self) -> str:
        return self.sampling.rule

    @property
    def n_replicates(self) -> int:
        return self.sampling.n_replicates

    @property
    def replicates(self) -> int:
        return self.sampling.trajectories

    @property
    def is_design(self) -> bool:
        return self.sampling.design is not None


def resolve_study(study: Study) -> ResolvedStudy:
    """``study`` validated (:meth:`Study.validate <uqdrill.study.spec.Study.validate>`) and resolved."""
    outputs = resolve_outputs(study)
    code = code_identity(study)
    declared, kept = _identity.series_json(study.declared_series), _identity.series_json(outputs.series_specs)
    study_dict, study_hash, legacy_hash = _identity.described(study, outputs, declared, kept)
    sampling = study.plan
    design = sampling.design
    return ResolvedStudy(
        study=study, name=study.name, source_file=study.source_file, n_samples=study.n_samples,
        width=len(study.input_names) + (len(design.names) if design is not None else 0), sampling=sampling,
        outputs=outputs, study_dict=study_dict, study_hash=study_hash, legacy_hash=legacy_hash,
        code=code, design_json=design.to_json() if design is not None else None,
        layout=_identity.layout_of(study, outputs, study_dict, study_hash, code))


def _asked(study: Study, question, *args):
    """The model adapter's answer to ``question(*args)``, its ValueError prefixed with the study name
    (as ``Study._checked``; asked here, not through the Study, which calls these functions)."""
    try:
        return question(*args)
    except ValueError as exc:
        raise _fail(study.name, str(exc)) from None


def series_specs(study: Study) -> dict[str, dict[str, Any]]:
    """``{name: {"dim", "grid", "units"}}`` with the grids resolved (drillstring: from the model)."""
    specs = {k: dict(v) for k, v in study._series_specs.items()}
    missing = [k for k, v in specs.items() if v.get("grid") is None]
    if missing:
        grid = _asked(study, study._adapter.series_grid)
        for k in missing:
            specs[k]["grid"] = grid
    grids: dict[str, np.ndarray] = {}
    for k, v in specs.items():
        g = grids.setdefault(v["dim"], v["grid"])
        if g.shape != v["grid"].shape or not np.array_equal(g, v["grid"]):
            raise _fail(study.name, f"series {k!r}: its grid differs from another series on dim {v['dim']!r}; "
                        "series that share a dim must share the grid")
    return specs


def qoi_names(study: Study) -> tuple[str, ...]:
    """The kept scalar quantities (resolved default)."""
    if study.qois is not None:
        return tuple(study.qois)
    declared = _asked(study, study._adapter.declared_qois)
    if declared is None:
        raise _fail(study.name, "qois=[...] is required for a custom model that does not declare qoi_names")
    return declared


def output_units(study: Study) -> dict[str, str]:
    """Units of inputs, outputs and grid dimensions: the model's, the series', the study's."""
    units = _asked(study, study._adapter.units)
    for k, spec in study._series_specs.items():
        if spec.get("units"):
            units[k] = str(spec["units"])
    units.update(study.units)
    return units


def output_descriptions(study: Study) -> dict[str, str]:
    """The model's one-line meanings of the kept quantities and series (stored as their ``description``)."""
    kept = set(qoi_names(study)) | set(series_specs(study))
    return {k: v for k, v in _asked(study, study._adapter.descriptions).items() if k in kept}


def resolve_outputs(study: Study) -> Outputs:
    """The study validated (:func:`validate`) and its outputs resolved, each asked of the model once."""
    kept, specs = _check_outputs(study)
    descriptions = _asked(study, study._adapter.descriptions)
    wanted = set(kept) | set(specs)
    return Outputs(qoi_names=tuple(kept), series_specs=specs, units=output_units(study),
                   descriptions={k: v for k, v in descriptions.items() if k in wanted})


def validate(study: Study) -> Study:
    """Checks that need the model class (called by `run` before any work); returns the study."""
    _check_outputs(study)
    return study


def _check_outputs(study: Study) -> tuple[tuple[str, ...], dict[str, dict[str, Any]]]:
    """:func:`validate`'s checks; the kept quantities and the resolved series specs."""
    declared = _asked(study, study._adapter.declared_qois)
    if study.qois is None and declared is None:
        raise _fail(study.name, "qois=[...] is required for a custom model that does not declare qoi_names")
    if declared is not None and study.qois is not None:
        for k in study.qois:
            if k not in declared:
                raise _fail(study.name, f"unknown quantity of interest {k!r}{suggest(k, declared)}; "
                            f"the model provides: {', '.join(declared)}")
    _asked(study, study._adapter.check_settings)
    series_declared = _asked(study, study._adapter.declared_series)
    if series_declared is not None:
        for k in study._series_specs:
            if k not in series_declared:
                raise _fail(study.name, f"unknown series {k!r}{suggest(k, series_declared)}; "
                            f"the model provides: {', '.join(series_declared)}")
    kept = qoi_names(study)
    for k in kept:
        if k in study.input_names or k in study._series_specs or k in (study.design or {}):
            raise _fail(study.name, f"quantity name {k!r} clashes with an input, design variable or series name")
    outputs = (*kept, *study._series_specs)
    for k in study.allow_nonfinite:
        if k not in outputs:
            raise _fail(study.name, f"allow_nonfinite: {k!r} is not a kept quantity or series"
                        f"{suggest(k, outputs)}; kept: {', '.join(outputs)}")
    specs = series_specs(study)
    if study.is_design:
        try:
            study._problem.check_quantities(list(kept))
        except ValueError as exc:
            raise _fail(study.name, str(exc)) from None
    object.__setattr__(study, "_validated", True)
    return kept, specs
