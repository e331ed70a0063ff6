"""Study specification: what to sample, which model to run, what to keep.

A study script is a Python file that defines a module-level ``study = Study(...)``::

    import chaospy
    from uqdrill.study import Study

    study = Study(
        name="bit_rock",
        random={"alpha_br": chaospy.Gamma(25, scale=180 / 25)},
        rule="random", n_samples=200, seed=2014,
        simulation={"n_elements": 40, "t_end": 2.0, "transient": 0.5},
    )

Everything that can be checked without running the model is checked when the
Study is built (names, ranges, supports, rule, sizes); ``Study.validate()``
adds the checks that need the model class (quantity names, series grid) and is
called by :func:`uqdrill.study.run` before any work starts.

The Study holds its fields, normalised and checked by :mod:`uqdrill.study.normalise`; what it
resolves with the model (the kept outputs, their units, ``validate``) is :mod:`uqdrill.study.resolve`.
Its sampling plan (rule, replicates, round sizes) is a :class:`~uqdrill.study.plan.SamplingPlan`, its design grid a
:class:`~uqdrill.study.design_grid.DesignGrid`, and its identity (``hash``, ``to_dict``,
``store_layout``: what the store keeps) is computed by :mod:`uqdrill.study.identity`. The random
inputs are a :class:`~uqdrill.study.inputs.RandomInputs`, the kept outputs are normalised by
:mod:`uqdrill.study.outputs`, the model is reached through an adapter
(:mod:`uqdrill.study.adapters`), study files are read by :mod:`uqdrill.study.loader`.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Any, Callable, Mapping, Sequence

import numpy as np

from uqdrill.store.schema import DesignLayout, Layout, ReplicateLayout, Rule, SaltelliLayout

from . import identity as _identity
from . import normalise as _normalise
from . import resolve as _resolve
from .adapters import DrillstringAdapter, ModelAdapter
from .design_grid import DEFAULT_DESIGN_GRID, declare_design  # noqa: F401
from .inputs import RandomInputs
# DRILLSTRING_PERTURBATION was defined here before the normalisation had its own module; DEFAULT_DESIGN_GRID,
# MAX_N_SAMPLES, SENSITIVITY_* and check_sample_count before the sampling plan and the design grid had theirs;
# they stay importable from this one
from .normalise import DRILLSTRING_PERTURBATION, _fail  # noqa: F401
from .plan import (DEFAULT_N_REPLICATES, MAX_N_SAMPLES, SENSITIVITY_BASES, SENSITIVITY_DEFAULTS,  # noqa: F401
                   SamplingPlan, check_saltelli_inputs, check_sample_count, normalise_sizes)

__all__ = ["Study", "DEFAULT_N_REPLICATES", "DRILLSTRING_PERTURBATION"]


@dataclass(frozen=True, eq=False)
class Study:
    """A Monte Carlo study: base parameters, random variables, sampling rule and outputs.

    Parameters
    ----------
    name
        Study name (letters, digits, ``_ . -``); the default store is ``results/<name>.zarr``.
    model
        ``None`` (default): the drillstring model ``uqdrill.physics.model.DrillstringModel``;
        random-variable and base names are `Parameters` field names. Otherwise a
        callable ``f(values: dict) -> dict`` (optionally ``f(values, rng=Generator)``)
        with its own input and output names, or a class (``cls(**simulation)`` once per
        worker). A custom model may declare ``qoi_names``, ``series_names`` (tuples) and
        ``units`` (dict) attributes; then ``qois`` is checked against them. How each kind is
        run: :mod:`uqdrill.study.adapters`.
    base
        Fixed inputs. Drillstring: overrides of the preset (validated by `Parameters`).
        Custom model: passed to every call together with the random values.
    random
        ``{name: chaospy distribution}``; a key may be a tuple of names for a
        multivariate distribution (e.g. ``chaospy.MvNormal`` or a copula such as
        ``chaospy.Nataf``). Distributions may depend on each other
        (``b = chaospy.Normal(a, 0.1)``). Or a chaospy joint distribution together
        with ``names=[...]``.
    names
        Names of the components of ``random`` when it is a single joint distribution.
    rule
        ``random`` (iid Monte Carlo), ``latin_hypercube``, ``sobol`` or ``halton``
        (scrambled quasi-Monte Carlo in ``n_replicates`` independent replicates), or
        ``saltelli``: the pick-freeze design of variance-based sensitivity analysis
        (matrices A, B and AB_i per base point; see ``sensitivity``).
    sensitivity
        Sobol' sensitivity indices by pick-freeze sampling (docs/sensitivity.md). ``True`` with
        ``rule="sobol"`` (scrambled Sobol' base points) or ``rule="random"`` (iid base points)
        makes the study a ``saltelli`` design with those base points; or a dict
        ``{"base": "sobol" | "random", "second_order": bool}`` (defaults ``"sobol"``, ``False``)
        with ``rule="saltelli"`` (or the base rule). Each base point costs d + 2 realisations
        (2 d + 2 with second order); ``n_samples`` counts realisations and must be a multiple
        of that times ``n_replicates`` (Sobol' base: default 1 replicate). The random inputs
        must be independent.
    n_samples
        Number of realisations (can be extended later with ``--n-samples``).
    seed
        Root seed (non-negative integer); everything random derives from it.
    qois
        Scalar quantities to keep (default: all the model declares).
    series
        1-d outputs to keep: a list of names (drillstring: on the model's time grid) or
        ``{name: {"dim": "x", "grid": array, "units": "m"}}``.
    simulation
        Keyword arguments of the model factory (JSON-serialisable): the drillstring's
        simulation settings, or a custom class's constructor arguments.
    preset
        Drillstring parameter preset (``enoc2014`` default, or ``consistent``).
    n_replicates
        Number of independent scrambled replicates for QMC rules (default 8);
        ``n_samples`` must be a multiple of it. For a ``saltelli`` design with Sobol' base
        points: default 1 (bootstrap intervals); with 2 or more, intervals over the replicates
        are reported too.
    units
        Units of custom-model inputs/outputs, written to the store attrs.
    description
        Free text, kept in the store.
    allow_nonfinite
        Names of kept quantities or series that may legitimately be NaN or +-inf. By
        default a realisation whose model returns a non-finite value (or None, a string,
        a boolean) where a number is declared fails, with the quantity named in its error.
    model_uncertainty
        Drillstring only: random reduced matrices of the nonparametric approach (Soize),
        ``{"stiffness": delta_K, "mass": delta_M}`` (dispersions in [0, sqrt((n+1)/(n+5))),
        n the size of the reduced matrix; options ``"axial_correction": "nominal" | "off"``,
        ``"gravity": "nominal" | "random_mass"``).
        A dispersion may be a chaospy distribution: it becomes the random input
        ``dispersion_stiffness`` (``dispersion_mass``) of the study. The germs of realisation i
        come from its stream ``SeedSequence(seed, spawn_key=(i,))``. docs/model-uncertainty.md.
    design
        Design variables of a robust optimisation (docs/optimisation.md): ``{name: (lower, upper)}``
        in SI (drillstring: `Parameters` fields, e.g. ``{"omega": (45 * RPM, 60 * RPM), "v0": (10 *
        M_PER_H, 30 * M_PER_H)}``). The model receives them like inputs. Every design point of the
        grid is evaluated with the same random inputs and per-realisation streams (common random
        numbers): row ``i * D + d`` is sample i at grid point d, so ``n_samples`` counts rows and is a
        multiple of D (times ``n_replicates`` for QMC rules).
    design_grid
        Points per design variable of the tensor design grid (bounds included): an int for every
        variable (default 5) or ``{name: int}``; each >= 2.
    objective
        The statistic to optimise: ``{"quantity": q, "statistic": s, ..., "sense": "max" | "min"}``,
        s one of ``mean``, ``std``, ``mean_minus_k_std`` (``k``), ``mean_plus_k_std`` (``k``),
        ``quantile`` (``q``), ``exceedance`` (``threshold``: P(Q > threshold)). Not part of the store's
        identity (it can change between runs of the same store).
    constraints
        A list of ``{"quantity", "statistic", ..., "upper": b, "lower": a}`` (either bound), e.g.
        ``{"quantity": "stick_slip_severity", "statistic": "exceedance", "threshold": 2, "upper": 0.1}``.
    replicates
        Trajectories per input sample, R >= 1 (default 1: one, as before; the same store and study hash).
        With R >= 2 rows are sample-major: row ``i * R + r`` is trajectory r of input sample i, every
        trajectory of a sample has its inputs, and the model receives the row's own stream
        ``rng = SeedSequence(seed, spawn_key=(i, r))``: a custom model draws its trajectory noise from
        it; the drillstring multiplies ``mu_fs`` by ``1 + 1e-9 u``, u uniform on [-1, 1) drawn from it
        (`DRILLSTRING_PERTURBATION`). ``n_samples`` counts rows and is a multiple of R (times
        ``n_replicates`` for QMC rules); an extension adds whole samples. The report splits each
        variance into its intrinsic (trajectory) and parametric (input) parts
        (:func:`uqdrill.stats.intrinsic.variance_split`). Not combined with design variables, the
        ``saltelli`` design, model uncertainty or the stopping rule.
    first_sample
        Rule ``random`` only: row r of the store is input sample ``first_sample + r`` of the study's
        sequence -- its inputs those of row ``first_sample + r`` of the same study with
        ``first_sample=0``, its stream ``SeedSequence(seed, spawn_key=(first_sample + r,))``. A
        multifidelity study (:mod:`uqdrill.study.multifidelity`) keeps the samples of a model that are
        not already in another store this way. Default 0 (the study and its hash as before).
    """

    name: str
    model: Callable[..., Mapping[str, Any]] | None = None
    base: Mapping[str, Any] = field(default_factory=dict)
    random: Any = None
    names: Sequence[str] | None = None
    rule: str = Rule.RANDOM.value
    n_samples: int = 100
    seed: int = 0
    qois: Sequence[str] | None = None
    series: Any = None
    simulation: Mapping[str, Any] = field(default_factory=dict)
    preset: str = "enoc2014"
    n_replicates: int | None = None
    units: Mapping[str, str] = field(default_factory=dict)
    description: str = ""
    allow_nonfinite: Sequence[str] = ()
    sensitivity: Any = None
    model_uncertainty: Mapping[str, Any] | None = None
    design: Mapping[str, Any] | None = None
    design_grid: Any = None
    objective: Mapping[str, Any] | None = None
    constraints: Sequence[Mapping[str, Any]] = ()
    replicates: int = 1
    first_sample: int = 0

    # ------------------------------------------------------------ normalisation
    def __post_init__(self) -> None:
        _normalise.normalise(self)  # the fields normalised and checked (study/normalise.py)

    def without_replicates(self) -> "Study":
        """The same study with one trajectory per sample: what draws the inputs of the samples (sample i of
        a study with replicates has the inputs of realisation i of this one)."""
        if self.replicates == 1:
            return self
        if self._without_replicates is None:
            object.__setattr__(self, "_without_replicates", dataclasses.replace(
                self, replicates=1, n_samples=max(1, self.n_samples // self.replicates)))
        return self._without_replicates

    def replicate_layout(self) -> ReplicateLayout | None:
        """The replicate trajectories of the store (None for R = 1)."""
        if self.replicates == 1:
            return None
        pert = dict(DRILLSTRING_PERTURBATION) if self.is_drillstring else {
            "how": "the model draws its own randomness from rng (the row's stream)"}
        return ReplicateLayout(self.replicates, pert)

    def _checked(self, fn, *args, **kwargs):
        """``fn(*args, **kwargs)``, its ValueError prefixed with the study name."""
        try:
            return fn(*args, **kwargs)
        except ValueError as exc:
            raise _fail(self.name, str(exc)) from None

    # ------------------------------------------------------------ derived views
    @property
    def adapter(self) -> ModelAdapter:
        """How this study's model is checked, described and built (:mod:`uqdrill.study.adapters`)."""
        return self._adapter

    @property
    def random_inputs(self) -> RandomInputs:
        return self._inputs

    @property
    def joint(self):
        """The chaospy joint distribution of all random inputs, or None (no random inputs, or
        several multivariate components that chaospy cannot join: use `inv`)."""
        return self._inputs.joint

    @property
    def is_drillstring(self) -> bool:
        """Whether the model is the drillstring (for callers: the study layer asks its adapter)."""
        return isinstance(self._adapter, DrillstringAdapter)

    @property
    def plan(self) -> SamplingPlan:
        """Rule, replicates, pick-freeze tuples and round sizes (:class:`~uqdrill.study.plan.SamplingPlan`)."""
        return SamplingPlan(rule=self.rule, n_replicates=self.n_replicates, sensitivity=self.sensitivity,
                            input_names=tuple(getattr(self, "input_names", ())),
                            design=getattr(self, "_design_layout", None),
                            replicates=self.replicates)

    @property
    def is_qmc(self) -> bool:
        return self.plan.is_qmc

    @property
    def is_saltelli(self) -> bool:
        """A pick-freeze sensitivity design (rule ``saltelli``)."""
        return self.plan.is_saltelli

    @property
    def tuple_size(self) -> int:
        """Realisations per base point of a saltelli design (d + 2, or 2 d + 2 with second order); 1 otherwise."""
        return self.plan.tuple_size

    @property
    def sample_round(self) -> int:
        """Sizes (n_samples, extensions) are multiples of this: R for QMC rules, tuple size x R for saltelli."""
        return self.plan.sample_round

    def round_description(self) -> str:
        return self.plan.round_description()

    def saltelli_layout(self) -> SaltelliLayout | None:
        """The pick-freeze structure of a saltelli design (None for other rules)."""
        return self.plan.saltelli_layout()

    def design_layout(self) -> DesignLayout | None:
        """The design grid of an optimisation study (None without design variables)."""
        return self._design_layout

    @property
    def is_design(self) -> bool:
        return self._design_layout is not None

    @property
    def problem(self):
        """The optimisation problem (:class:`uqdrill.stats.problem.Problem`), or None."""
        return getattr(self, "_problem", None) if self.is_design else None

    @property
    def n_design(self) -> int:
        """Design points D (1 without design variables)."""
        return self._design_layout.n_points if self.is_design else 1

    def without_design(self) -> "Study":
        """The same study without design variables: what draws the random inputs of its samples
        (sample i of a design study has the inputs of realisation i of this one)."""
        if self._without_design is None:
            D = self.n_design
            object.__setattr__(self, "_without_design", dataclasses.replace(
                self, design=None, design_grid=None, objective=None, constraints=(),
                n_samples=max(1, self.n_samples // D)))
        return self._without_design

    @property
    def source_file(self) -> str | None:
        """The study file it was loaded from (:func:`uqdrill.study.load_study`), or None."""
        return getattr(self, "_source_file", None)

    def inv(self, u: np.ndarray) -> np.ndarray:
        """Uniforms (n, d) -> input values (n, d) (:meth:`RandomInputs.inv`)."""
        return self._inputs.inv(u)

    def supports(self) -> list[tuple[float, float]]:
        """Support (lower, upper) of each random input, -inf/inf where a tail is unbounded."""
        return self._inputs.supports()

    @property
    def declared_series(self) -> dict[str, dict[str, Any]]:
        """The kept series as declared, normal form (a grid None: the model's, resolved by `series_specs`)."""
        return self._series_specs

    def series_specs(self) -> dict[str, dict[str, Any]]:
        """``{name: {"dim", "grid", "units"}}`` with the grids resolved (drillstring: from the model)."""
        return _resolve.series_specs(self)

    def model_qoi_names(self) -> tuple[str, ...] | None:
        """Quantity names the model declares (None for a custom model that declares none)."""
        return self._checked(self._adapter.declared_qois)

    def qoi_names(self) -> tuple[str, ...]:
        """The kept scalar quantities (resolved default)."""
        return _resolve.qoi_names(self)

    def output_units(self) -> dict[str, str]:
        """Units of inputs, outputs and grid dimensions: the model's, the series', the study's."""
        return _resolve.output_units(self)

    def output_descriptions(self) -> dict[str, str]:
        """The model's one-line meanings of the kept quantities and series (stored as their ``description``)."""
        return _resolve.output_descriptions(self)

    def validate(self) -> "Study":
        """Checks that need the model class (called by `run` before any work); returns self."""
        return _resolve.validate(self)

    def replace(self, **changes: Any) -> "Study":
        """A copy with some fields changed (validated again)."""
        return dataclasses.replace(self, **changes)

    # ------------------------------------------------------------ identity and the store (study/identity.py)
    def identity(self) -> dict[str, Any]:
        """The parts of the study that define the inputs and the model (hashed)."""
        return _identity.identity(self)

    @property
    def hash(self) -> str:
        """sha256 of the canonical JSON of `identity()` (name, n_samples, description excluded),
        without the model's source digest: the code is identified by `code_identity()`."""
        return _identity.study_hash(self)

    @property
    def legacy_hash(self) -> str:
        """The hash of stores of format 1: `identity()` with the model function's source digest."""
        return _identity.legacy_hash(self)

    def code_identity(self):
        """Digests of the code behind the numbers (:mod:`uqdrill.study.code`)."""
        from .code import code_identity

        return code_identity(self)

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready description of the study (stored in the store attrs)."""
        return _identity.to_dict(self)

    @property
    def model_uncertainty_spec(self) -> dict[str, Any] | None:
        """The declared model uncertainty in normal form (numbers, or ``{"random_variable": name}``),
        or None."""
        return dict(self._model_uncertainty) if self._model_uncertainty else None

    def model_uncertainty_record(self) -> dict[str, Any] | None:
        """What the store records about the model uncertainty (dispersions, matrix sizes), or None."""
        if not self._model_uncertainty:
            return None
        return self._checked(self._adapter.model_uncertainty_record)

    def to_json(self, indent: int | None = 2) -> str:
        return _identity.to_json(self, indent)

    def store_layout(self, code=None) -> Layout:
        """What a new store of this study holds (:class:`uqdrill.store.schema.Layout`); ``code``: its
        code identity when it is already computed (:meth:`code_identity` otherwise)."""
        return _identity.store_layout(self, code)

    def check_store(self, store) -> None:
        """Refuse a store (a :class:`uqdrill.store.Store`) made by another study, naming what differs
        (:func:`uqdrill.study.identity.check_store`)."""
        _identity.check_store(self, store)

    def summary(self) -> str:
        lines = [f"study {self.name!r}: {self.n_samples} samples, rule {self.rule!r}"
                 + (f" ({self.n_replicates} replicates)" if self.n_replicates else "")
                 + (f", {self.sensitivity['base']} base points, {self.n_samples // self.tuple_size} tuples of "
                    f"{self.tuple_size}" if self.is_saltelli else "")
                 + f", seed {self.seed}",
                 "  model: " + self._adapter.identity()["qualname"]]
        for c in self._inputs.to_list():
            lines.append(f"  random {', '.join(c['names'])}: {c['distribution']}")
        if self.is_design:
            lines.append(self._design_grid.summary(self.n_samples))
        if self.replicates > 1:
            lines.append(f"  replicates: {self.replicates} trajectories per input sample, "
                         f"{self.n_samples // self.replicates} input samples")
        if self._model_uncertainty:
            lines.append("  model uncertainty (random reduced matrices): "
                         + ", ".join(f"{k} {v}" for k, v in self._model_uncertainty.items()))
        return "\n".join(lines)

    def __repr__(self) -> str:
        return (f"Study(name={self.name!r}, model={self._adapter.identity()['qualname']}, "
                f"inputs={list(self.input_names)}, rule={self.rule!r}, n_samples={self.n_samples}, seed={self.seed})")
