"""The drillstring's study face: everything the study layer may know of the physics, in one module.

The stochastic side (``uqdrill.study``) reaches the physics only through this module, imported by
``uqdrill/study/adapters.py``. It answers what a study asks of the drillstring, in the study's
terms, and builds the model:

* the model: its recorded name (:data:`MODEL_NAME`), its class (:func:`model_class`), its
  construction on a worker (:func:`build`), the folder of its code (:data:`CODE_ROOT`, the code
  identity of a drillstring store digests every file below it);
* the parameters: which inputs exist and which may be random or design variables (numeric
  `Parameters` fields), their allowed ranges, their SI units, a preset with fixed values (its
  `Parameters.replace` checks the cross-field rules of a sample row);
* the simulation settings: their normal form (`SimulationSettings`), the unit of the series grid;
* model uncertainty (random reduced matrices, docs/model-uncertainty.md): the declaration's normal
  form, the dispersion inputs, the matrix sizes of the base parameters, the admissible dispersion
  bounds and what the store records about it.

Heavy modules (the FE model, the reduced basis, the kernel) are imported when a function needs
them; importing this module costs `params` only. The errors are ValueErrors with the message
only; the study adds its name.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any, Mapping

import numpy as np

from .params import PARAMETER_UNITS, Parameters

__all__ = ["MODEL_NAME", "MODEL_NOUN", "CODE_ROOT", "PARAMETER_UNITS", "GRID_UNITS", "Parameters", "model_class", "build",
           "input_units", "parameter_names", "prefix_quantity_names", "numeric_parameter_names", "allowed_range", "within_range",
           "parameters", "settings", "SIMULATION_KEYS", "DISPERSION_INPUTS", "MATRICES",
           "normalise_model_uncertainty", "matrix_sizes", "admissible_dispersion", "check_dispersion",
           "model_uncertainty_record"]

#: the name under which a store records the drillstring model (the study's ``model`` field)
MODEL_NAME = "uqdrill.model.DrillstringModel"

#: the folder of the model's code: every file below it enters the code identity of a drillstring store
CODE_ROOT = Path(__file__).resolve().parent

#: ``simulation["model"]`` of the lumped axial-torsional model (a cheaper fidelity of a multifidelity study)
LUMPED = "lumped"

#: how the study's messages call this model ("is not a drillstring parameter")
MODEL_NOUN = "drillstring"

#: the units of the model's grid dimensions: its series are on its time grid, in seconds
GRID_UNITS = {"time": "s"}

#: the random reduced matrices (``MATRICES``: stiffness, mass), the study inputs that carry a random
#: dispersion of one (``DISPERSION_INPUTS``: ``dispersion_<matrix>`` -> matrix) and the simulation
#: settings a study may set (``SIMULATION_KEYS``: the fields of `SimulationSettings`), read from the
#: modules that declare them when first asked (importing them builds nothing, but costs ~0.5 s)
_LAZY = {"MATRICES": ".rom.random_reduced", "DISPERSION_INPUTS": ".rom.random_reduced", "SIMULATION_KEYS": ".model"}


def __getattr__(name: str) -> Any:
    if name in _LAZY:
        import importlib

        return getattr(importlib.import_module(_LAZY[name], __package__), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


# ------------------------------------------------------------------ the model
def model_class():
    """`uqdrill.physics.model.DrillstringModel` (its ``qoi_names``, ``series_names``, ``units``,
    ``series_grid``); ImportError when the physics cannot be imported."""
    from .model import DrillstringModel

    return DrillstringModel


def build(base: Parameters, simulation: Mapping[str, Any], model_uncertainty: Mapping[str, Any] | None = None):
    """The model a worker calls: ``DrillstringModel(base, model_uncertainty=..., **simulation)``;
    model_uncertainty: the fixed dispersions (a random one as 0, each call brings its value) or None.
    The compiled kernel is made ready here (`uqdrill.physics.simulation.compile_kernel`): a fresh
    cache's compile is part of the worker's build, not of its first realisation's time (its time limit)."""
    if dict(simulation).get("model") == LUMPED:  # the lumped axial-torsional model (docs/model.md)
        if model_uncertainty is not None:
            raise ValueError("the lumped model has no reduced matrices: model_uncertainty does not apply to it")
        from .lumped import LumpedDrillstringModel

        return LumpedDrillstringModel(base, **{k: v for k, v in dict(simulation).items() if k != "model"})
    cls = model_class()
    model = (cls(base, **simulation) if model_uncertainty is None
             else cls(base, model_uncertainty=model_uncertainty, **simulation))
    from .simulation import compile_kernel

    compile_kernel()  # with the build, before the clock of the first realisation runs
    return model


# ------------------------------------------------------------------ the parameters
def input_units() -> dict[str, str]:
    """The SI unit of every numeric parameter (the stored unit of an input)."""
    return dict(PARAMETER_UNITS)


def parameter_names() -> tuple[str, ...]:
    """Every parameter a study may fix in ``base``."""
    return tuple(Parameters.field_names())


def numeric_parameter_names() -> tuple[str, ...]:
    """The parameters that may be random or design variables (numbers, not choices)."""
    return tuple(Parameters.numeric_field_names())


def allowed_range(name: str) -> tuple[float, bool, float, bool]:
    """(low, low included, high, high included) of a numeric parameter."""
    return Parameters.allowed_range(name)


def within_range(name: str, values: np.ndarray) -> np.ndarray:
    """Which of ``values`` lie in the allowed range of ``name`` (a boolean array)."""
    return Parameters.within_range(name, values)


def parameters(preset: str, base: Mapping[str, Any]) -> Parameters:
    """``Parameters.preset(preset, **base)``: ValueError or TypeError for invalid values."""
    return Parameters.preset(preset, **base)


# ------------------------------------------------------------------ the simulation settings
def settings(simulation: Mapping[str, Any]):
    """The `SimulationSettings` of a study's ``simulation`` dict (ValueError, TypeError if invalid)."""
    from .model import check_simulation

    return check_simulation(simulation)


def prefix_quantity_names(simulation: Mapping[str, Any]) -> dict[str, str]:
    """{name of a nested-window quantity: the quantity it restricts} of a model built with this
    ``simulation`` dict (its ``prefixes``: docs/multifidelity.md); {} without prefixes."""
    from .model import QOI_NAMES, prefix_name

    return {prefix_name(k, t1): k for t1 in sorted(float(t) for t in dict(simulation).get("prefixes", ())) for k in QOI_NAMES}


# ------------------------------------------------------------------ model uncertainty
def normalise_model_uncertainty(model_uncertainty: Mapping[str, Any] | Any) -> tuple[dict[str, Any], dict[str, Any]]:
    """A non-empty ``Study(model_uncertainty=...)`` -> (its JSON-ready normal form, random inputs).

    The normal form lists every matrix: a fixed dispersion as a number, a random one (a chaospy
    distribution) as ``{"random_variable": "dispersion_<matrix>"}``; and the options
    ``axial_correction``, ``gravity``, ``germs``. The random inputs are ``{"dispersion_<matrix>":
    chaospy distribution}``. ValueError for an unknown key or a dispersion outside [0, 1) (the
    size-dependent bound is :func:`admissible_dispersion` of :func:`matrix_sizes`)."""
    import chaospy

    from .rom.random_reduced import DISPERSION_INPUTS, MATRICES, ModelUncertainty

    if not isinstance(model_uncertainty, Mapping):
        raise ValueError(f"model_uncertainty must be a dict of matrix name -> dispersion, e.g. "
                         f"{{'stiffness': 0.1, 'mass': 0.05}}, got {type(model_uncertainty).__name__}")
    fixed = dict(model_uncertainty)
    random: dict[str, Any] = {}
    by_matrix = {v: k for k, v in DISPERSION_INPUTS.items()}
    for k, v in model_uncertainty.items():
        if k in MATRICES and isinstance(v, chaospy.Distribution):
            if len(v) != 1:
                raise ValueError(f"model_uncertainty[{k!r}]: a dispersion is one random variable, got a "
                                 f"{len(v)}-variate distribution")
            random[by_matrix[k]] = v
            fixed[k] = 0.0
    mu = ModelUncertainty.from_mapping(fixed)  # names, types, [0, 1)
    normal: dict[str, Any] = mu.to_dict()
    for name in random:
        normal[DISPERSION_INPUTS[name]] = {"random_variable": name}
    return normal, random


def matrix_sizes(base: Parameters, simulation: Mapping[str, Any], germs: str = "full") -> dict[str, int]:
    """{matrix: size} of the reduced matrices of ``base`` under these settings (the reduced basis is
    built for that: ~0.1 s); with germs="families" the sizes of the smallest family."""
    from .rom.basis import cached_reduced_basis
    from .rom.operators import build_operators
    from .rom.random_reduced import matrix_sizes as sizes_of

    s = settings(simulation)
    rb = cached_reduced_basis(base, s.n_elements, s.bands)
    return sizes_of(build_operators(rb, base, s.solver.n_gauss_nl), germs)


def admissible_dispersion(n: int) -> float:
    """The upper bound sqrt((n+1)/(n+5)) of a dispersion of an n x n random matrix (excluded)."""
    from .random_matrices import admissible_dispersion as bound

    return bound(n)


def check_dispersion(delta: Any, n: int, name: str) -> float:
    """``delta`` as a float inside the admissible range of an n x n matrix (ValueError naming ``name``)."""
    from .random_matrices import check_dispersion as check

    return check(delta, n, name)


def model_uncertainty_record(model_uncertainty: Mapping[str, Any], sizes: Mapping[str, int]) -> dict[str, Any]:
    """What the store records about the model uncertainty (its normal form, the matrix ``sizes`` of the
    base parameters): the dispersions, the sizes and their admissible bounds, the expected first-order
    frequency CoV, the germs and their streams."""
    from .rom.random_reduced import MATRICES

    rec: dict[str, Any] = {
        "approach": "nonparametric probabilistic approach (Soize 2000, 2005): random reduced matrices "
                    "[A] = [L_A]^T [G(delta)] [L_A], germs [G] of the ensemble SG+",
        **model_uncertainty,
        "matrix_size": dict(sizes),
        "admissible_dispersion": {k: admissible_dispersion(sizes[k]) for k in MATRICES},
        "germs": model_uncertainty.get("germs", "full"),
        "germ_streams": "per realisation i, from its stream SeedSequence(seed, spawn_key=(i,)): one child "
                        "stream per matrix, stiffness then mass (with germs='families', the family blocks "
                        "in turn from it)",
        "documentation": "docs/model-uncertainty.md",
    }
    # with germs="families" the sizes are those of the smallest family: the largest CoV
    rec["frequency_cov_first_order"] = {
        k: rec[k] / math.sqrt(2 * (sizes[k] + 1)) for k in MATRICES if not isinstance(rec[k], Mapping)}
    return rec
