"""The normalisation of a :class:`~uqdrill.study.spec.Study`'s fields, as functions over it.

``Study.__post_init__`` calls :func:`normalise`: the name, the sizes (:mod:`uqdrill.study.plan`),
``base`` in its stored units (a unit-qualified string converted by pint), the model uncertainty and
the model's adapter (:mod:`uqdrill.study.adapters`), the random inputs (with the dispersions declared
random), the kept outputs, the replicate trajectories (:data:`DRILLSTRING_PERTURBATION`) and the
design variables (:mod:`uqdrill.study.design_grid`). What fails is a ValueError that names the study.
"""

from __future__ import annotations

import re
from typing import Any, Mapping

import numpy as np

from uqdrill.store.schema import QMC_RULES, Rule
from uqdrill.units import parse_value

from .adapters import adapter_for, normalise_model_uncertainty
from .design_grid import declare_design
from .inputs import RandomInputs
from .outputs import check_distinct_names, jsonable, normalise_qois, normalise_series
from .plan import check_saltelli_inputs, normalise_sizes

# `Study` in the annotations is uqdrill.study.spec.Study; it is not imported, not even for type
# checking: spec.py imports this module (its methods call these functions)

__all__ = ["DRILLSTRING_PERTURBATION", "normalise", "input_units", "base_in_stored_units", "with_dispersions",
           "normalise_design", "normalise_replicates"]

#: how the trajectories of one input sample of the drillstring differ (``Study(replicates=R)``, R >= 2):
#: the parameter is multiplied by ``1 + relative * u``, u uniform on [-1, 1) drawn first from the row's
#: stream SeedSequence(seed, spawn_key=(i, r)) (uqdrill.study.adapters.PerturbedDrillstring)
DRILLSTRING_PERTURBATION = {"parameter": "mu_fs", "relative": 1e-9,
                            "draw": "mu_fs * (1 + relative * (2 * rng.random() - 1)), first draw of the row's stream"}
_STUDY_NAME_RE = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.-]*$")


def _fail(study_name: str | None, msg: str) -> ValueError:
    prefix = f"study {study_name!r}: " if study_name else "study: "
    return ValueError(prefix + msg)


def normalise(study: Study) -> None:
    """Normalise and check the fields of a new ``study`` (``Study.__post_init__``); a ValueError names
    the study."""
    set_ = lambda k, v: object.__setattr__(study, k, v)  # noqa: E731 (frozen dataclass)
    name = study.name
    if not isinstance(name, str) or not _STUDY_NAME_RE.match(name):
        raise _fail(None, f"name {name!r} must be a non-empty string of ASCII letters (A-Z, a-z: no accents such "
                          "as é or ü), digits, '_', '.', '-', starting with a letter or digit")
    for k, v in study._checked(normalise_sizes, study.rule, study.sensitivity, study.n_samples, study.seed,
                               study.n_replicates).items():
        set_(k, v)
    if study.model is not None and not callable(study.model):
        raise _fail(name, f"model = {study.model!r} is not callable")
    if not isinstance(study.preset, str):
        raise _fail(name, f"preset = {study.preset!r} must be a string")

    # base, simulation, units
    if not isinstance(study.base, Mapping):
        raise _fail(name, f"base must be a dict of name -> value, got {type(study.base).__name__}")
    if not isinstance(study.simulation, Mapping):
        raise _fail(name, f"simulation must be a dict, got {type(study.simulation).__name__}")
    if not isinstance(study.units, Mapping):
        raise _fail(name, f"units must be a dict, got {type(study.units).__name__}")
    try:
        set_("base", dict(jsonable(base_in_stored_units(study), "base")))
        set_("simulation", dict(jsonable(dict(study.simulation), "simulation")))
        set_("units", {str(k): str(v) for k, v in study.units.items()})
    except ValueError as exc:
        raise _fail(name, str(exc)) from None
    mu, mu_random = study._checked(normalise_model_uncertainty, study.model_uncertainty, study.model)
    set_("_model_uncertainty", mu)
    set_("_adapter", study._checked(adapter_for, study.model, study.base, study.simulation, study.preset, mu))

    inputs = study._checked(RandomInputs, with_dispersions(study, mu_random), study.names)
    set_("_inputs", inputs)
    set_("input_names", inputs.names)
    both = [k for k in inputs.names if k in study.base]
    if both:
        raise _fail(name, f"{', '.join(map(repr, both))} is both in base and in random; a name is either "
                          "fixed (base) or random, not both")
    allow = study.allow_nonfinite
    if isinstance(allow, str) or not all(isinstance(k, str) for k in (allow or ())):
        raise _fail(name, f"allow_nonfinite = {allow!r} must be a list of quantity or series names")
    set_("allow_nonfinite", tuple(dict.fromkeys(allow or ())))
    set_("qois", study._checked(normalise_qois, study.qois))
    set_("_series_specs", study._checked(normalise_series, study.series, study._adapter.provides_series_grid))
    if study.qois == () and not study._series_specs:
        raise _fail(name, "qois = [] and no series: the study would keep nothing; name at least one quantity of "
                          "interest (or a series), or leave qois out for the model's own")
    study._checked(check_distinct_names, study.input_names, study.qois, study._series_specs)
    study._checked(study._adapter.check_base)
    study._checked(study._adapter.check_inputs, inputs)
    if study.rule in QMC_RULES and not study.input_names:
        raise _fail(name, f"the {study.rule!r} rule needs at least one random variable")
    normalise_replicates(study)
    normalise_first_sample(study)
    if study.rule == Rule.SALTELLI:
        study._checked(check_saltelli_inputs, inputs)
        study._checked(study.plan.check_round, study.n_samples)
    normalise_design(study)
    set_("_validated", False)


def input_units(study: Study) -> dict[str, str]:
    """The stored unit of every input a model declares (drillstring: SI `Parameters` units)."""
    if study.model is None:
        from .adapters import PARAMETER_UNITS

        return {**PARAMETER_UNITS, **dict(study.units)}
    declared = getattr(study.model, "units", None)
    return {**(dict(declared) if isinstance(declared, Mapping) else {}), **dict(study.units)}


def base_in_stored_units(study: Study) -> dict[str, Any]:
    """``base`` with unit-qualified strings (``"50 rpm"``) converted to the stored unit by pint; a bare
    number is already in the stored (SI) unit. A custom model's string value without a declared unit
    is passed on as the string it is."""
    units = input_units(study)
    numeric = None
    if study.model is None:
        from .adapters import Parameters

        numeric = set(Parameters.numeric_field_names())
    out = {}
    for k, v in dict(study.base).items():
        if isinstance(v, str) and ((numeric is not None and k in numeric)
                                   or (numeric is None and units.get(k, "") not in ("", "1"))):
            v = parse_value(v, units.get(k), what=f"base[{k!r}]")
        out[k] = v
    return out


def with_dispersions(study: Study, mu_random: Mapping[str, Any]) -> Any:
    """``random`` with the dispersions declared as random variables (``dispersion_<matrix>``)."""
    if not mu_random:
        return study.random
    if study.random is not None and not isinstance(study.random, Mapping):
        raise _fail(study.name, "a random dispersion in model_uncertainty needs random= as a dict "
                                "(name -> distribution), not a single joint distribution")
    clash = sorted(set(mu_random) & set(study.random or {}))
    if clash:
        raise _fail(study.name, f"random variable(s) {clash} are set by model_uncertainty; remove them from random=")
    return {**(study.random or {}), **mu_random}


def normalise_design(study: Study) -> None:
    """``design``, ``design_grid``, ``objective``, ``constraints`` -> normal form (or None), checked
    (:func:`uqdrill.study.design_grid.declare_design`)."""
    set_ = lambda k, v: object.__setattr__(study, k, v)  # noqa: E731 (frozen dataclass)
    set_("_design_layout", None)
    set_("_without_design", None)
    grid = study._checked(declare_design, study.design, study.design_grid, study.objective, study.constraints,
                          rule=study.rule, input_names=study.input_names, base=study.base,
                          input_units=lambda: input_units(study),
                          check_design=study._adapter.check_design, qois=study.qois)
    if grid is None:
        set_("design", None)
        set_("constraints", ())
        return
    set_("design", grid.bounds)
    set_("design_grid", grid.sizes)
    set_("objective", grid.layout.problem["objective"])
    set_("constraints", tuple(grid.layout.problem["constraints"]))
    set_("_problem", grid.problem)
    set_("_design_grid", grid)
    set_("_design_layout", grid.layout)
    study._checked(study.plan.check_round, study.n_samples)


def normalise_first_sample(study: Study) -> None:
    """``first_sample`` -> an int >= 0; > 0 only with the ``random`` rule and one trajectory per row."""
    k = study.first_sample
    if isinstance(k, bool) or not isinstance(k, (int, np.integer)) or k < 0:
        raise _fail(study.name, f"first_sample = {k!r} must be an integer >= 0 (the input sample of row 0)")
    object.__setattr__(study, "first_sample", int(k))
    if k and (study.rule != Rule.RANDOM or study.design or study.replicates > 1):
        raise _fail(study.name, f"first_sample = {k} needs rule 'random' without design variables or replicates "
                                f"(rule {study.rule!r}); use first_sample=0")


def normalise_replicates(study: Study) -> None:
    """``replicates`` -> an int >= 1; R >= 2 checked against the other options and the sizes."""
    set_ = lambda k, v: object.__setattr__(study, k, v)  # noqa: E731 (frozen dataclass)
    name, R = study.name, study.replicates
    set_("_without_replicates", None)
    if isinstance(R, bool) or not isinstance(R, (int, np.integer)) or R < 1:
        raise _fail(name, f"replicates = {R!r} must be an integer >= 1 (trajectories per input sample)")
    R = int(R)
    set_("replicates", R)
    if R == 1:
        return
    for what, on in (("design variables (design=...)", bool(study.design)),
                     ("the 'saltelli' sensitivity design", study.is_saltelli)):
        if on:
            raise _fail(name, f"replicates = {R} cannot be combined with {what}; use replicates=1")
    if study.is_drillstring:
        p = DRILLSTRING_PERTURBATION["parameter"]
        if p not in study.input_names and getattr(study._adapter.base_parameters, p) == 0:
            raise _fail(name, f"replicates = {R}: the drillstring's trajectories differ by a relative perturbation "
                              f"of {p}, which is 0 here; give {p} a non-zero value")
        study._adapter.perturbation = dict(DRILLSTRING_PERTURBATION)
    study._checked(study.plan.check_round, study.n_samples)
