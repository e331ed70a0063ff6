"""A study resolved once, before any work: the plain values one run needs of it.

:func:`resolve_study` validates a :class:`~uqdrill.study.spec.Study` and asks it, and its model,
each question of a run once: the kept outputs and their units (:func:`uqdrill.study.resolve.resolve_outputs`),
the serialised study and its hashes (:mod:`uqdrill.study.identity`), the code identity
(:mod:`uqdrill.study.code`) and the sampling plan (:class:`~uqdrill.study.plan.SamplingPlan`: rule,
replicates, round sizes). The :class:`ResolvedStudy` it returns is frozen: the store plan, the stopping
rule and the driver's :class:`~uqdrill.study.worker.WorkPlan` read its fields instead of calling the
Study's methods, which call each other. The Study itself rides along (``study``) for the sampling,
which draws the inputs from its distributions, and for the repair of a damaged store.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from . import identity as _identity
from .code import CodeIdentity, code_identity
from .outputs import series_json
from .plan import SamplingPlan
from .resolve import Outputs, resolve_outputs

__all__ = ["ResolvedStudy", "resolve_study"]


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


def resolve_study(study) -> ResolvedStudy:
    """``study`` validated (:meth:`Study.validate <uqdrill.study.spec.Study.validate>`) and resolved."""
    outputs = resolve_outputs(study)
    code = code_identity(study)
    declared, kept = series_json(study.declared_series), series_json(outputs.series_specs)
    study_dict, study_hash, legacy_hash = _identity.described(study, outputs, declared, kept)
    sampling = study.plan
    design = sampling.design
    return ResolvedStudy(
        study=study, name=study.name, source_file=study.source_file, n_samples=study.n_samples,
        width=len(study.input_names) + (len(design.names) if design is not None else 0), sampling=sampling,
        outputs=outputs, study_dict=study_dict, study_hash=study_hash, legacy_hash=legacy_hash,
        code=code, design_json=design.to_json() if design is not None else None,
        layout=_identity.layout_of(study, outputs, study_dict, study_hash, code))
