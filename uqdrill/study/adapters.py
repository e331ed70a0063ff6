"""Models as the study layer sees them: the only place in uqdrill.study that imports the physics.

A study runs a *model*: ``f(values: dict) -> dict`` of scalar quantities and 1-d series,
optionally ``f(values, rng=Generator)``. A model may declare ``qoi_names``,
``series_names`` (tuples) and ``units`` (dict); then the study checks its names
against them. An adapter wraps one kind of model and answers every question the study
layer asks about it:

* :class:`DrillstringAdapter` (``Study(model=None)``, the default): a model with a study face, the
  drillstring's :mod:`uqdrill.physics.face` (the one physics module the study layer imports).
  The face knows the model: its name and class, which inputs exist and may be random or design
  variables, their allowed ranges and units, the simulation settings, the dispersion bounds of its
  model uncertainty and the store's record of it; the adapter asks it and phrases the study's
  errors. Quantities, series, units and the series time grid are read from the model class;
* :class:`FunctionAdapter`: a callable, called with ``{**base, **random values}``;
* :class:`ClassAdapter`: a class, instantiated once per worker as ``cls(**simulation)``.

Model uncertainty (``Study(model_uncertainty={"stiffness": 0.1, "mass": 0.05})``, the random
reduced matrices of the nonparametric approach) is a property of the drillstring:
:func:`normalise_model_uncertainty` checks the declaration through the face (a dispersion may be a
number or a chaospy distribution, which becomes the random input ``dispersion_<matrix>``), the
drillstring adapter checks the dispersions against the size of the reduced matrices before any
work and builds the model with them (docs/model-uncertainty.md).

An adapter is also the picklable recipe a worker builds the model from (:meth:`build`),
once per worker process. A new kind of model (a surrogate, a model with random reduced
matrices) is a new adapter here, chosen in :func:`adapter_for`.

Errors are ValueErrors with the message only; the study adds its name.
"""

from __future__ import annotations

import hashlib
import inspect
import math
from typing import Any, Callable, Mapping, Sequence

import numpy as np

from uqdrill.physics import face as drillstring_face
from uqdrill.physics.face import PARAMETER_UNITS, Parameters  # noqa: F401  (spec.py: the drillstring's inputs)
from uqdrill.store.schema import VARIABLE_NAME

from .inputs import RandomInputs, format_interval, format_number, suggest

__all__ = ["ModelAdapter", "FunctionAdapter", "ClassAdapter", "DrillstringAdapter", "adapter_for",
           "DRILLSTRING_MODEL", "normalise_model_uncertainty", "PerturbedDrillstring"]

#: the name under which a store records the drillstring model
DRILLSTRING_MODEL = drillstring_face.MODEL_NAME


def _callable_identity(obj: Any) -> dict[str, str]:
    """Name and source digest of a custom model (enters the study hash)."""
    target = obj if (inspect.isfunction(obj) or inspect.isclass(obj) or inspect.ismethod(obj)) else type(obj)
    qualname = getattr(target, "__qualname__", None) or getattr(target, "__name__", repr(target))
    try:
        source = inspect.getsource(target)
        digest = hashlib.sha256(source.encode()).hexdigest()[:16]
    except (OSError, TypeError):
        digest = ""
    return {"qualname": str(qualname), "source_sha256": digest}


class ModelAdapter:
    """What the study layer asks of a model. Subclasses override what differs."""

    #: the drillstring preset, part of the study identity (None for other models)
    preset: str | None = None

    def __init__(self, model: Any, base: Mapping[str, Any], simulation: Mapping[str, Any]):
        self.model = model
        self.base = dict(base)
        self.simulation = dict(simulation)

    # ------------------------------------------------------------ what the model declares
    def declaring(self) -> Any:
        """The object whose ``qoi_names``, ``series_names`` and ``units`` are read."""
        return self.model

    def identity(self) -> dict[str, str]:
        return _callable_identity(self.model)

    def declared_qois(self) -> tuple[str, ...] | None:
        names = getattr(self.declaring(), "qoi_names", None)
        return tuple(names) if names is not None else None

    def declared_series(self) -> tuple[str, ...] | None:
        names = getattr(self.declaring(), "series_names", None)
        return tuple(names) if names is not None else None

    def units(self) -> dict[str, str]:
        """Default units of inputs, outputs and grid dimensions."""
        return dict(getattr(self.declaring(), "units", None) or {})

    def descriptions(self) -> dict[str, str]:
        """One line of meaning per output, as the model declares them (attribute ``descriptions``;
        the report's glossary shows them)."""
        d = getattr(self.declaring(), "descriptions", None) or {}
        if not isinstance(d, dict) or not all(isinstance(v, str) for v in d.values()):
            raise ValueError("the model's descriptions must be a dict {output name: one line of text}")
        return {str(k): " ".join(v.split()) for k, v in d.items()}

    @property
    def provides_series_grid(self) -> bool:
        """Whether a series without a declared grid gets one from the model (:meth:`series_grid`)."""
        return False

    def series_grid(self) -> np.ndarray:
        raise ValueError("a custom model's series needs a declared grid ({'dim': ..., 'grid': array})")

    # ------------------------------------------------------------ checks
    def check_base(self) -> None:
        """At study construction: the fixed inputs."""
        for k in self.base:
            if not VARIABLE_NAME.match(k):
                raise ValueError(f"base name {k!r} is not a valid identifier")

    def check_inputs(self, inputs: RandomInputs) -> None:
        """At study construction: the random inputs against what the model accepts."""

    def check_settings(self) -> None:
        """At validation: the simulation settings (before any work)."""

    def check_design(self, design: Mapping[str, Sequence[float]]) -> None:
        """At study construction: the design variables ``{name: [lower, upper]}`` against what the model
        accepts (a custom model accepts any name)."""

    def check_sample(self, names: Sequence[str], values: np.ndarray, start: int) -> None:
        """Every row of a generated sample (rows ``start`` ...) is a valid model input."""

    # ------------------------------------------------------------ on the worker
    def build(self) -> tuple[Callable[..., Mapping[str, Any]], dict[str, Any]]:
        """(the callable, fixed values merged into every call)."""
        return self.model, self.base


class FunctionAdapter(ModelAdapter):
    """A callable model: ``f({**base, **random values})``."""


class ClassAdapter(ModelAdapter):
    """A model class: ``cls(**simulation)`` once per worker, the instance called per realisation."""

    def build(self):
        return self.model(**self.simulation), self.base


def normalise_model_uncertainty(model_uncertainty: Any, model: Any = None) -> tuple[dict[str, Any] | None, dict[str, Any]]:
    """``Study(model_uncertainty=...)`` -> (its JSON-ready normal form or None, random inputs).

    Model uncertainty is a property of the drillstring: its face declares the normal form
    (:func:`uqdrill.physics.face.normalise_model_uncertainty`); ValueError for a custom model,
    an unknown key or a dispersion outside [0, 1) (the size-dependent bound is checked by
    :meth:`DrillstringAdapter.check_settings`).
    """
    if model_uncertainty is None or (isinstance(model_uncertainty, Mapping) and not model_uncertainty):
        return None, {}
    if model is not None:
        raise ValueError("model_uncertainty (random reduced matrices) applies to the drillstring model only "
                         "(model=None); a custom model draws its own randomness from rng=")
    return drillstring_face.normalise_model_uncertainty(model_uncertainty)


class DrillstringAdapter(ModelAdapter):
    """A model with a study face (:attr:`face`, a module): the drillstring's is
    :mod:`uqdrill.physics.face`, ``face.build(face.parameters(preset, base), simulation,
    model_uncertainty)``. The adapter phrases the study's questions; the face knows the answers
    (parameter names, ranges and units, settings, dispersion bounds)."""

    #: the model's study face: everything this adapter knows of the model
    face = drillstring_face

    def __init__(self, base: Mapping[str, Any], simulation: Mapping[str, Any], preset: str,
                 model_uncertainty: Mapping[str, Any] | None = None):
        super().__init__(None, base, simulation)
        self.preset = preset
        self._base_parameters = None
        #: normal form of `normalise_model_uncertainty` (None: deterministic matrices)
        self.model_uncertainty = dict(model_uncertainty) if model_uncertainty else None
        self._dispersion_supports: dict[str, tuple[float, float]] = {}

    # ------------------------------------------------------------ model uncertainty
    def _fixed_uncertainty(self) -> dict[str, Any] | None:
        """What the model is built with: random dispersions as 0 (each call brings its value)."""
        if not self.model_uncertainty:
            return None
        return {k: (0.0 if isinstance(v, Mapping) else v) for k, v in self.model_uncertainty.items()}

    def _random_dispersions(self) -> dict[str, str]:
        """{input name: matrix} of the dispersions declared as random variables."""
        mu = self.model_uncertainty or {}
        return {n: k for n, k in self.face.DISPERSION_INPUTS.items() if isinstance(mu.get(k), Mapping)}

    def _matrix_sizes(self) -> dict[str, int]:
        return self.face.matrix_sizes(self.base_parameters, self.simulation, self.model_uncertainty.get("germs", "full"))

    def model_uncertainty_record(self) -> dict[str, Any] | None:
        """What the store records about the model uncertainty (the face's record for the matrix sizes of
        the base parameters), or None."""
        if not self.model_uncertainty:
            return None
        return self.face.model_uncertainty_record(self.model_uncertainty, self._matrix_sizes())

    def declaring(self):
        try:
            return self.face.model_class()
        except ImportError as exc:
            raise ValueError(f"the {self.face.MODEL_NOUN} model {self.face.MODEL_NAME} is not available "
                             f"({type(exc).__name__}: {exc}); pass model=callable for a custom model") from None

    def identity(self) -> dict[str, str]:
        return {"qualname": self.face.MODEL_NAME, "source_sha256": ""}

    def _prefixed(self) -> dict[str, str]:
        """{nested-window quantity: its full-window quantity} (simulation ``prefixes``)."""
        try:
            return self.face.prefix_quantity_names(self.simulation)
        except (TypeError, ValueError) as exc:
            raise ValueError(f"simulation['prefixes'] = {self.simulation.get('prefixes')!r}: {exc}; expected a list of "
                             "window end times [s]") from None

    def declared_qois(self) -> tuple[str, ...] | None:
        return (*super().declared_qois(), *self._prefixed())

    def units(self) -> dict[str, str]:
        units = {**self.face.input_units(), **self.face.GRID_UNITS, **super().units()}
        return {**units, **{k: units[q] for k, q in self._prefixed().items() if q in units}}

    def descriptions(self) -> dict[str, str]:
        d = super().descriptions()
        return {**d, **{k: f"{d.get(q, q)} (over the nested window ending at {k.rsplit('__to_', 1)[1]})"
                        for k, q in self._prefixed().items()}}

    @property
    def provides_series_grid(self) -> bool:
        return True

    def series_grid(self) -> np.ndarray:
        name = self.face.MODEL_NAME
        try:
            grid = np.asarray(self.declaring().series_grid(dict(self.simulation)), dtype=float)
        except Exception as exc:
            raise ValueError(f"cannot get the series time grid from {name}."
                             f"series_grid(simulation): {type(exc).__name__}: {exc}") from None
        if grid.ndim != 1 or grid.size == 0:
            raise ValueError(f"{name}.series_grid(simulation) must return a non-empty 1-d array")
        return grid

    @property
    def base_parameters(self):
        if self._base_parameters is None:
            self._base_parameters = self.face.parameters(self.preset, self.base)
        return self._base_parameters

    def check_base(self) -> None:
        try:
            self.base_parameters
        except (ValueError, TypeError) as exc:
            raise ValueError(f"base parameters: {exc}") from None

    def _check_name(self, what: str, k: str, choice: str) -> None:
        """``k`` names a numeric parameter of the model (``what``: "random variable", "design variable";
        ``choice``: the end of the message for a choice parameter)."""
        numeric, known = self.face.numeric_parameter_names(), self.face.parameter_names()
        if k not in known:
            raise ValueError(f"{what} {k!r} is not a {self.face.MODEL_NOUN} parameter{suggest(k, known)}; "
                             f"parameters: {', '.join(numeric)}")
        if k not in numeric:
            raise ValueError(f"{what} {k!r} is a choice parameter{choice}")

    def check_inputs(self, inputs: RandomInputs) -> None:
        face = self.face
        dispersions = self._random_dispersions()
        supports = dict(zip(inputs.names, inputs.supports()))
        for k in inputs.names:
            if k in face.DISPERSION_INPUTS:
                matrix = face.DISPERSION_INPUTS[k]
                if k not in dispersions:
                    raise ValueError(f"random variable {k!r} is the dispersion of the random reduced "
                                     f"{matrix} matrix: declare it as model_uncertainty="
                                     f"{{{matrix!r}: <chaospy distribution>}}")
                lo, hi = supports[k]
                if not (lo >= 0.0 and hi < 1.0):
                    raise ValueError(
                        f"model_uncertainty[{matrix!r}]: the support of {inputs.describe(k)} is "
                        f"{format_interval(lo, True, hi, True)}, which leaves the admissible range "
                        "[0, sqrt((n+1)/(n+5))) of a dispersion (below 1 for any n); use e.g. chaospy.Uniform "
                        "or chaospy.Beta on a sub-interval")
                self._dispersion_supports[k] = (lo, hi)
                continue
            self._check_name("random variable", k, ", it cannot be random")
        for i, (lo_s, hi_s) in enumerate(inputs.supports()):
            k = inputs.names[i]
            if k in face.DISPERSION_INPUTS:
                continue
            low, low_inc, high, high_inc = face.allowed_range(k)
            # Support [lo_s, hi_s]; an end point equal to an excluded bound has probability 0.
            if lo_s < low or hi_s > high:
                note = ""
                if math.isinf(lo_s) or math.isinf(hi_s):
                    note = (f" (the distribution has unbounded tails; chaospy's numerical bounds are "
                            f"[{format_number(inputs.bounds[0][i])}, {format_number(inputs.bounds[1][i])}])")
                raise ValueError(
                    f"random variable {k!r}: the support of {inputs.describe(k)} is "
                    f"{format_interval(lo_s, True, hi_s, True)}{note}, which leaves the allowed range of "
                    f"{k!r}: {format_interval(low, low_inc, high, high_inc)}. Use a distribution whose "
                    "support lies inside the range (e.g. chaospy.Gamma or chaospy.LogNormal for a "
                    "positive quantity, chaospy.Uniform/Beta/TruncNormal for a bounded one)",
                )

    def check_design(self, design: Mapping[str, Sequence[float]]) -> None:
        """Design variables are numeric parameters; both bounds inside the parameter's allowed range."""
        for k, (lo, hi) in design.items():
            self._check_name("design variable", k, "; design variables are numbers")
            low, low_inc, high, high_inc = self.face.allowed_range(k)
            ok = self.face.within_range(k, np.array([lo, hi]))
            if not ok.all():
                raise ValueError(f"design[{k!r}] = ({format_number(lo)}, {format_number(hi)}) leaves the allowed range "
                                 f"of {k!r}: {format_interval(low, low_inc, high, high_inc)} (SI units: "
                                 f"{self.units().get(k, '?')})")

    def check_settings(self) -> None:
        # the model checks its simulation settings here, before any work
        model = self.declaring()
        try:
            model.series_grid(dict(self.simulation))
        except (ValueError, TypeError) as exc:
            raise ValueError(f"simulation settings: {exc}") from None
        if self.model_uncertainty:
            self._check_dispersions()

    def _check_dispersions(self) -> None:
        """Every dispersion (fixed, or the support of a random one) inside the admissible range of
        its matrix size for the base parameters (the reduced basis is built for that: ~0.1 s)."""
        sizes = self._matrix_sizes()
        random = {k: n for n, k in self._random_dispersions().items()}
        for k in self.face.MATRICES:
            if k in random:
                hi = self._dispersion_supports.get(random[k], (0.0, 0.0))[1]
                bound = self.face.admissible_dispersion(sizes[k])
                if not hi < bound:
                    raise ValueError(
                        f"model_uncertainty[{k!r}]: the support of the random dispersion {random[k]!r} reaches "
                        f"{format_number(hi)}, outside the admissible range [0, {bound:.6g}) = [0, sqrt((n+1)/(n+5))) "
                        f"for the {sizes[k]} x {sizes[k]} reduced {k} matrix")
            else:
                self.face.check_dispersion(self.model_uncertainty[k], sizes[k], f"model_uncertainty[{k!r}]")

    def check_sample(self, names: Sequence[str], values: np.ndarray, start: int) -> None:
        """Every row must give valid parameters: each row's parameters are made (``Parameters.replace``),
        which checks every value against its allowed range and the cross-field rules; a dispersion
        input lies in [0, 1)."""
        if values.shape[1] == 0:
            return
        dispersions = self._random_dispersions()
        for j, k in enumerate(names):
            if k in dispersions:
                v = values[:, j]
                bad = ~((v >= 0.0) & (v < 1.0))
                if bad.any():
                    i = int(np.argmax(bad))
                    raise ValueError(f"realisation {start + i} has {k} = {v[i]!r}, outside [0, 1)")
        base = self.base_parameters
        for i in range(values.shape[0]):
            try:
                base.replace(**{k: float(values[i, j]) for j, k in enumerate(names) if k not in dispersions})
            except ValueError as exc:
                raise ValueError(f"realisation {start + i} gives invalid parameters: {exc}") from None

    #: the declared perturbation of the replicate trajectories (``Study(replicates=R)``, R >= 2), or None
    perturbation: Mapping[str, Any] | None = None

    def build(self):
        model = self.face.build(self.base_parameters, self.simulation, self._fixed_uncertainty())
        if self.perturbation:
            model = PerturbedDrillstring(model, self.base_parameters, self.perturbation)
        return model, {}


class PerturbedDrillstring:
    """The drillstring of a study with replicate trajectories: each call multiplies one parameter by
    ``1 + relative * u``, u uniform on [-1, 1) drawn first from the row's stream ``rng``
    (SeedSequence(seed, spawn_key=(i, r))), so that the trajectories of one input sample differ by a
    declared, tiny amount (a chaotic path decorrelates them) and a row's perturbation depends on the row
    alone. Nothing in uqdrill.physics changes. The model then receives the sample's stream
    ``sample_rng`` (SeedSequence(seed, spawn_key=(i,)), that of realisation i without replicates), so
    whatever it draws, the germ of the random reduced matrices under model uncertainty, is the same for
    the R trajectories of a sample: they differ by the perturbation alone. Without ``sample_rng`` the
    model receives ``rng`` after the draw."""

    #: the worker passes ``sample_rng`` (the input sample's stream) beside the row's ``rng``
    shares_sample_stream = True

    def __init__(self, model: Any, base: Any, perturbation: Mapping[str, Any]):
        self.model = model
        self.parameter = str(perturbation["parameter"])
        self.relative = float(perturbation["relative"])
        self.nominal = float(getattr(base, self.parameter))

    def __getattr__(self, name: str) -> Any:  # qoi_names, series_names, units, ... of the model
        if name == "model":
            raise AttributeError(name)
        return getattr(self.model, name)

    def perturbed(self, values: Mapping[str, Any], rng) -> dict[str, Any]:
        if rng is None:
            raise ValueError("replicate trajectories need the row's stream (rng)")
        v = dict(values)
        u = 2.0 * float(rng.random()) - 1.0
        v[self.parameter] = float(v.get(self.parameter, self.nominal)) * (1.0 + self.relative * u)
        return v

    def __call__(self, values: Mapping[str, Any], rng=None, sample_rng=None) -> dict[str, Any]:
        v = self.perturbed(values, rng)
        return self.model(v, rng=rng if sample_rng is None else sample_rng)


def adapter_for(model: Any, base: Mapping[str, Any], simulation: Mapping[str, Any], preset: str,
                model_uncertainty: Mapping[str, Any] | None = None) -> ModelAdapter:
    """The adapter of ``Study(model=...)``: the drillstring for None, else a class or a function.

    model_uncertainty: the normal form of :func:`normalise_model_uncertainty` (drillstring only)."""
    if model is None:
        return DrillstringAdapter(base, simulation, preset, model_uncertainty)
    if model_uncertainty:
        raise ValueError("model_uncertainty (random reduced matrices) applies to the drillstring model only")
    if inspect.isclass(model):
        return ClassAdapter(model, base, simulation)
    return FunctionAdapter(model, base, simulation)
