"""A study's identity, as functions over a :class:`~uqdrill.study.spec.Study`.

What a store keeps of its study and how a store is recognised as this study's: the identity
(the declaration that defines the inputs and the model, hashed), the serialised study (stored
in the store attrs), the :class:`~uqdrill.store.schema.Layout` a new store is created from, and
the refusal of a store made by another study. ``Study.hash``, ``Study.to_dict``,
``Study.store_layout`` and ``Study.check_store`` call these. It serialises what is resolved already
and asks the model nothing: :func:`to_dict` and :func:`store_layout` take the kept outputs from the
Study (its methods resolve them, :mod:`uqdrill.study.resolve`), :func:`described` and
:func:`layout_of` from a run's :func:`~uqdrill.study.resolve.resolve_study`.

The hash is the sha256 of the canonical JSON (sorted keys, no spaces) of :func:`identity`: a
function of the declaration only. A key that an option adds is present only when the option is
used, so that the hash of every study without it stays what it was before the option existed.
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import dataclass
from typing import Any, Mapping

import numpy as np

from uqdrill.store.schema import Layout, SeriesLayout

# `Study` in the annotations is uqdrill.study.spec.Study; it is not imported, not even for type
# checking: spec.py imports this module (its methods call these functions)

__all__ = ["IDENTITY_FIELDS", "identity", "study_hash", "legacy_hash", "to_dict", "to_json", "described",
           "store_layout", "layout_of", "check_store", "check_resolved", "refuse_other_store", "Outputs",
           "series_json"]

#: study fields compared when a store made by another study is refused
IDENTITY_FIELDS = ("model", "model_source_sha256", "preset", "base", "random", "rule", "n_replicates",
                   "seed", "qois", "series", "simulation", "allow_nonfinite", "sensitivity",
                   "model_uncertainty", "design", "design_grid", "replicates")


@dataclass(frozen=True)
class Outputs:
    """What a study keeps, resolved with its model once: the kept quantities, the series with their
    grids, the units and the one-line meanings (:func:`uqdrill.study.resolve.resolve_outputs`)."""

    qoi_names: tuple[str, ...]
    series_specs: dict[str, dict[str, Any]]
    units: dict[str, str]
    descriptions: dict[str, str]


def series_json(specs: Mapping[str, Mapping[str, Any]]) -> dict[str, Any]:
    """Series specs as JSON (grids as lists, None where the model will give one): how the serialised
    study and its identity record the series."""
    out = {}
    for k, v in specs.items():
        g = v.get("grid")
        out[k] = {"dim": v["dim"], "grid": None if g is None else [float(x) for x in g]}
        if v.get("units"):
            out[k]["units"] = v["units"]
    return out


def _sha256(obj: Any) -> str:
    canonical = json.dumps(obj, sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(canonical.encode()).hexdigest()


def _comparable(key: str, value: Any) -> Any:
    """A field of the serialised study as compared with a store's: the random inputs without
    their declarative record (stores written before it lack it; the text says the same)."""
    if key == "random" and isinstance(value, list):
        return [{k: v for k, v in e.items() if k != "chaospy"} if isinstance(e, dict) else e for e in value]
    return value


def identity(study: "Study") -> dict[str, Any]:
    """The parts of the study that define the inputs and the model (hashed)."""
    return _identity_of(study, series_json(study.declared_series))


def _identity_of(study: "Study", series: dict[str, Any]) -> dict[str, Any]:
    """:func:`identity`, its declared series in JSON (``series``) given."""
    adapter, inputs = study.adapter, study.random_inputs
    mu = study.model_uncertainty_spec
    return {
        "model": adapter.identity(),
        "preset": adapter.preset,
        "base": study.base,
        "input_names": list(study.input_names),
        "random": [{"names": c["names"], "distribution": c["distribution"]} for c in inputs.to_list()],
        "random_fingerprint": inputs.fingerprint(),
        "rule": study.rule,
        "n_replicates": study.n_replicates,
        "seed": study.seed,
        "simulation": study.simulation,
        # as declared: "all the model provides" stays the same study when the model
        # gains a quantity (the store keeps the list it was created with)
        "qois": list(study.qois) if study.qois is not None else "model default",
        "series": series,
        # only when given: the hash of a study without it is what it was before the option
        **({"allow_nonfinite": list(study.allow_nonfinite)} if study.allow_nonfinite else {}),
        # only for sensitivity designs: the hash of every other study stays what it was
        **({"sensitivity": study.sensitivity} if study.sensitivity is not None else {}),
        # only when declared: studies without model uncertainty keep their hash
        **({"model_uncertainty": mu} if mu else {}),
        # only for design studies (the objective and constraints are not part of the identity)
        **({"design": study.design, "design_grid": study.design_grid} if study.is_design else {}),
        # only with replicate trajectories: a study with replicates=1 keeps its hash
        **({"replicates": study.replicates, "replicate_perturbation": study.replicate_layout().perturbation}
           if study.replicates > 1 else {}),
        # only when rows start later in the sequence: every other study keeps its hash
        **({"first_sample": study.first_sample} if study.first_sample else {}),
    }


def study_hash(study: "Study") -> str:
    """sha256 of the canonical JSON of :func:`identity` (name, n_samples, description excluded),
    without the model's source digest: the code is identified by the code identity."""
    return _sha256(_without_source(identity(study)))


def _without_source(ident: dict[str, Any]) -> dict[str, Any]:
    """An identity without the model's source digest (what the hash of format 2 covers)."""
    return {**ident, "model": {k: v for k, v in ident["model"].items() if k != "source_sha256"}}


def legacy_hash(study: "Study") -> str:
    """The hash of stores of format 1: :func:`identity` with the model function's source digest."""
    return _sha256(identity(study))


def to_dict(study: "Study") -> dict[str, Any]:
    """JSON-ready description of the study (stored in the store attrs)."""
    return _dict_of(study, study.qoi_names(), series_json(study.series_specs()))


def described(study: "Study", outputs: Outputs, declared: dict[str, Any],
              kept: dict[str, Any]) -> tuple[dict[str, Any], str, str]:
    """(:func:`to_dict`, :func:`study_hash`, :func:`legacy_hash`) of ``study``, whose outputs are resolved
    already (:func:`uqdrill.study.resolve.resolve_outputs`): what a resolved study holds. ``declared``,
    ``kept``: its declared and its kept series in JSON (:func:`series_json`)."""
    ident = _identity_of(study, declared)
    return _dict_of(study, outputs.qoi_names, kept), _sha256(_without_source(ident)), _sha256(ident)


def _dict_of(study: "Study", qois, series: dict[str, Any]) -> dict[str, Any]:
    """:func:`to_dict`, the kept quantities and the series in JSON given."""
    adapter = study.adapter
    model = adapter.identity()
    mu = study.model_uncertainty_spec
    return {
        "name": study.name,
        "description": study.description,
        "model": model["qualname"],
        "model_source_sha256": model["source_sha256"],
        "preset": adapter.preset,
        "base": study.base,
        "random": study.random_inputs.to_list(),
        "input_names": list(study.input_names),
        "rule": study.rule,
        "n_samples": study.n_samples,
        "n_replicates": study.n_replicates,
        "seed": study.seed,
        "qois": list(qois),
        "series": series,
        "simulation": study.simulation,
        "units": dict(study.units),
        **({"allow_nonfinite": list(study.allow_nonfinite)} if study.allow_nonfinite else {}),
        "sensitivity": study.sensitivity,
        **({"model_uncertainty": mu} if mu else {}),
        **({"design": study.design, "design_grid": study.design_grid, "objective": study.objective,
            "constraints": list(study.constraints)} if study.is_design else {}),
        **({"replicates": study.replicates} if study.replicates > 1 else {}),
        **({"first_sample": study.first_sample} if study.first_sample else {}),
    }


def to_json(study: "Study", indent: int | None = 2) -> str:
    return json.dumps(to_dict(study), indent=indent, sort_keys=False)


def store_layout(study: "Study", code=None) -> Layout:
    """What a new store of this study holds (:class:`uqdrill.store.schema.Layout`); ``code``: the study's
    code identity when it is already computed."""
    outputs = Outputs(qoi_names=tuple(study.qoi_names()), series_specs=study.series_specs(),
                      units=study.output_units(), descriptions=study.output_descriptions())
    return layout_of(study, outputs, to_dict(study), study_hash(study),
                     code if code is not None else study.code_identity())


def layout_of(study: "Study", outputs: Outputs, study_dict: dict[str, Any], hash_: str, code) -> Layout:
    """:func:`store_layout` of a study whose outputs, serialised form (``study_dict``), hash and code
    identity are resolved already."""
    specs = outputs.series_specs
    return Layout(
        input_names=tuple(study.input_names),
        qoi_names=tuple(outputs.qoi_names),
        series={k: SeriesLayout(v["dim"], np.asarray(v["grid"], dtype=float)) for k, v in specs.items()},
        units=outputs.units,
        descriptions=outputs.descriptions,
        study_json=json.dumps(study_dict, indent=None, sort_keys=False),
        study_hash=hash_,
        study_name=study.name,
        seed=study.seed,
        rule=study.rule,
        n_replicates=study.n_replicates,
        code_json=code.to_json(),
        saltelli=study.saltelli_layout(),
        model_uncertainty=(json.dumps(study.model_uncertainty_record()) if study.model_uncertainty_spec
                           else ""),
        design=study.design_layout(),
        replicates=study.replicate_layout(),
    )


def check_store(study: "Study", store) -> None:
    """Refuse a store (a :class:`uqdrill.store.Store`) made by another study, naming what differs.

    A store of format 1 carries the legacy hash, which includes the model function's source:
    when that is the only difference it is a change of code (:class:`~uqdrill.study.code.CodeChanged`),
    which ``accept_code_change`` may override."""
    mine_hash = study_hash(study)
    if store.study_hash != (legacy_hash(study) if getattr(store, "format", 2) < 2 else mine_hash):
        refuse_other_store(study.name, mine_hash, to_dict(study), store)


def check_resolved(resolved, store) -> None:
    """:func:`check_store` of a resolved study (:class:`~uqdrill.study.resolve.ResolvedStudy`: its name,
    hashes and serialised form computed already)."""
    if store.study_hash != (resolved.legacy_hash if getattr(store, "format", 2) < 2 else resolved.study_hash):
        refuse_other_store(resolved.name, resolved.study_hash, resolved.study_dict, store)


def refuse_other_store(name: str, mine_hash: str, mine: dict[str, Any], store) -> None:
    """:func:`check_store`'s refusal of a store whose hash is not this study's (``name``, ``mine_hash``,
    ``mine``: its :func:`to_dict`), naming what differs."""
    legacy = getattr(store, "format", 2) < 2
    theirs = store.study_dict
    fields = IDENTITY_FIELDS if legacy else tuple(k for k in IDENTITY_FIELDS if k != "model_source_sha256")
    diffs = [k for k in fields
             if json.dumps(_comparable(k, theirs.get(k)), sort_keys=True)
             != json.dumps(_comparable(k, mine.get(k)), sort_keys=True)]
    if legacy and diffs == ["model_source_sha256"]:
        from .code import CodeChanged

        raise CodeChanged(
            f"store {str(store.path)!r} was made by other code: the source of the model function "
            f"{mine.get('model')!r} changed. Resuming would put the results of two different models in one "
            "store; use another --store (or delete this one) to start again, or pass --accept-code-change to "
            "continue anyway (recorded in the store's run history)",
            [{"name": f"model {mine.get('model')}", "kind": "model", "file": "", "change": "changed",
              "old": str(theirs.get("model_source_sha256", "")), "new": str(mine.get("model_source_sha256", ""))}])
    what = ", ".join(diffs) if diffs else "the random-variable definitions"
    raise ValueError(
        f"store {str(store.path)!r} was made by another study ({theirs.get('name')!r}, hash "
        f"{store.study_hash[:12]}) than {name!r} (hash {mine_hash[:12]}); they differ in: {what}. "
        "Use another --store, or delete the old store to start again")
