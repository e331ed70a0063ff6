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

The Study holds its fields, normalises and checks them. Its sampling plan (rule, replicates,
round sizes) is a :class:`~uqdrill.study.plan.SamplingPlan`, its design grid a
:class:`~uqdrill.study.design_grid.DesignGrid`, and its identity (``hash``, ``to_dict``,
``store_layout``: what the store keeps) is computed by :mod:`uqdrill.study.identity`. The random
inputs are a :class:`~uqdrill.study.inputs.RandomInputs`, the kept outputs are normalised by
:mod:`uqdrill.study.outputs`, the model is reached through an adapter
(:mod:`uqdrill.study.adapters`), study files are read by :mod:`uqdrill.study.loader`.
"""

from __future__ import annotations

import dataclasses
import re
from dataclasses import dataclass, field
from typing import Any, Callable, Mapping, Sequence

import numpy as np

from uqdrill.store.schema import QMC_RULES, DesignLayout, Layout, ReplicateLayout, Rule, SaltelliLayout
from uqdrill.units import parse_value

from . import identity as _identity
from .adapters import DrillstringAdapter, ModelAdapter, adapter_for, normalise_model_uncertainty
from .design_grid import DEFAULT_DESIGN_GRID, declare_design  # noqa: F401
from .inputs import RandomInputs, suggest
from .outputs import check_distinct_names, jsonable, normalise_qois, normalise_series
# DEFAULT_DESIGN_GRID, MAX_N_SAMPLES, SENSITIVITY_* and check_sample_count were defined here before the
# sampling plan and the design grid had their own modules; they stay importable from this one
from .plan import (DEFAULT_N_REPLICATES, MAX_N_SAMPLES, SENSITIVITY_BASES, SENSITIVITY_DEFAULTS,  # noqa: F401
                   SamplingPlan, check_saltelli_inputs, check_sample_count, normalise_sizes)

__all__ = ["Study", "DEFAULT_N_REPLICATES", "DRILLSTRING_PERTURBATION"]

#: how the trajectories of one input sample of the drillstring differ (``Study(replicates=R)``, R >= 2):
#: the parameter is multiplied by ``1 + relative * u``, u uniform on [-1, 1) drawn first from the row's
#: stream SeedSequence(seed, spawn_key=(i, r)) (uqdrill.study.adapters.PerturbedDrillstring)
DRILLSTRING_PERTURBATION = {"parameter": "mu_fs", "relative": 1e-9,
                            "draw": "mu_fs * (1 + relative * (2 * rng.random() - 1)), first draw of the row's stream"}
_STUDY_NAME_RE = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.-]*$")


def _fail(study_name: str | None, msg: str) -> ValueError:
    prefix = f"study {study_name!r}: " if study_name else "study: "
    return ValueError(prefix + msg)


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

    # ------------------------------------------------------------ normalisation
    def __post_init__(self) -> None:
        set_ = lambda k, v: object.__setattr__(self, k, v)  # noqa: E731 (frozen dataclass)
        name = self.name
        if not isinstance(name, str) or not _STUDY_NAME_RE.match(name):
            raise _fail(None, f"name {name!r} must be a non-empty string of ASCII letters (A-Z, a-z: no accents such "
                              "as é or ü), digits, '_', '.', '-', starting with a letter or digit")
        for k, v in self._checked(normalise_sizes, self.rule, self.sensitivity, self.n_samples, self.seed,
                                  self.n_replicates).items():
            set_(k, v)
        if self.model is not None and not callable(self.model):
            raise _fail(name, f"model = {self.model!r} is not callable")
        if not isinstance(self.preset, str):
            raise _fail(name, f"preset = {self.preset!r} must be a string")

        # base, simulation, units
        if not isinstance(self.base, Mapping):
            raise _fail(name, f"base must be a dict of name -> value, got {type(self.base).__name__}")
        if not isinstance(self.simulation, Mapping):
            raise _fail(name, f"simulation must be a dict, got {type(self.simulation).__name__}")
        if not isinstance(self.units, Mapping):
            raise _fail(name, f"units must be a dict, got {type(self.units).__name__}")
        try:
            set_("base", dict(jsonable(self._base_in_stored_units(), "base")))
            set_("simulation", dict(jsonable(dict(self.simulation), "simulation")))
            set_("units", {str(k): str(v) for k, v in self.units.items()})
        except ValueError as exc:
            raise _fail(name, str(exc)) from None
        mu, mu_random = self._checked(normalise_model_uncertainty, self.model_uncertainty, self.model)
        set_("_model_uncertainty", mu)
        set_("_adapter", self._checked(adapter_for, self.model, self.base, self.simulation, self.preset, mu))

        inputs = self._checked(RandomInputs, self._with_dispersions(mu_random), self.names)
        set_("_inputs", inputs)
        set_("input_names", inputs.names)
        both = [k for k in inputs.names if k in self.base]
        if both:
            raise _fail(name, f"{', '.join(map(repr, both))} is both in base and in random; a name is either "
                        "fixed (base) or random, not both")
        allow = self.allow_nonfinite
        if isinstance(allow, str) or not all(isinstance(k, str) for k in (allow or ())):
            raise _fail(name, f"allow_nonfinite = {allow!r} must be a list of quantity or series names")
        set_("allow_nonfinite", tuple(dict.fromkeys(allow or ())))
        set_("qois", self._checked(normalise_qois, self.qois))
        set_("_series_specs", self._checked(normalise_series, self.series, self._adapter.provides_series_grid))
        self._checked(check_distinct_names, self.input_names, self.qois, self._series_specs)
        self._checked(self._adapter.check_base)
        self._checked(self._adapter.check_inputs, inputs)
        if self.rule in QMC_RULES and not self.input_names:
            raise _fail(name, f"the {self.rule!r} rule needs at least one random variable")
        self._normalise_replicates()
        if self.rule == Rule.SALTELLI:
            self._checked(check_saltelli_inputs, inputs)
            self._checked(self.plan.check_round, self.n_samples)
        self._normalise_design()
        set_("_validated", False)

    def _input_units(self) -> dict[str, str]:
        """The stored unit of every input a model declares (drillstring: SI `Parameters` units)."""
        if self.model is None:
            from .adapters import PARAMETER_UNITS

            return {**PARAMETER_UNITS, **dict(self.units)}
        declared = getattr(self.model, "units", None)
        return {**(dict(declared) if isinstance(declared, Mapping) else {}), **dict(self.units)}

    def _base_in_stored_units(self) -> dict[str, Any]:
        """``base`` with unit-qualified strings (``"50 rpm"``) converted to the stored unit by pint; a bare
        number is already in the stored (SI) unit. A custom model's string value without a declared unit
        is passed on as the string it is."""
        units = self._input_units()
        numeric = None
        if self.model is None:
            from .adapters import Parameters

            numeric = set(Parameters.numeric_field_names())
        out = {}
        for k, v in dict(self.base).items():
            if isinstance(v, str) and ((numeric is not None and k in numeric)
                                       or (numeric is None and units.get(k, "") not in ("", "1"))):
                v = parse_value(v, units.get(k), what=f"base[{k!r}]")
            out[k] = v
        return out

    def _normalise_design(self) -> None:
        """``design``, ``design_grid``, ``objective``, ``constraints`` -> normal form (or None), checked
        (:func:`uqdrill.study.design_grid.declare_design`)."""
        set_ = lambda k, v: object.__setattr__(self, k, v)  # noqa: E731 (frozen dataclass)
        set_("_design_layout", None)
        set_("_without_design", None)
        grid = self._checked(declare_design, self.design, self.design_grid, self.objective, self.constraints,
                             rule=self.rule, input_names=self.input_names, base=self.base,
                             input_units=self._input_units,
                             check_design=self._adapter.check_design, qois=self.qois)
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
        self._checked(self.plan.check_round, self.n_samples)

    def _normalise_replicates(self) -> None:
        """``replicates`` -> an int >= 1; R >= 2 checked against the other options and the sizes."""
        set_ = lambda k, v: object.__setattr__(self, k, v)  # noqa: E731 (frozen dataclass)
        name, R = self.name, self.replicates
        set_("_without_replicates", None)
        if isinstance(R, bool) or not isinstance(R, (int, np.integer)) or R < 1:
            raise _fail(name, f"replicates = {R!r} must be an integer >= 1 (trajectories per input sample)")
        R = int(R)
        set_("replicates", R)
        if R == 1:
            return
        for what, on in (("design variables (design=...)", bool(self.design)),
                         ("the 'saltelli' sensitivity design", self.is_saltelli)):
            if on:
                raise _fail(name, f"replicates = {R} cannot be combined with {what}; use replicates=1")
        if self.is_drillstring:
            p = DRILLSTRING_PERTURBATION["parameter"]
            if p not in self.input_names and getattr(self._adapter.base_parameters, p) == 0:
                raise _fail(name, f"replicates = {R}: the drillstring's trajectories differ by a relative perturbation "
                            f"of {p}, which is 0 here; give {p} a non-zero value")
            self._adapter.perturbation = dict(DRILLSTRING_PERTURBATION)
        self._checked(self.plan.check_round, self.n_samples)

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

    def _with_dispersions(self, mu_random: Mapping[str, Any]) -> Any:
        """``random`` with the dispersions declared as random variables (``dispersion_<matrix>``)."""
        if not mu_random:
            return self.random
        if self.random is not None and not isinstance(self.random, Mapping):
            raise _fail(self.name, "a random dispersion in model_uncertainty needs random= as a dict "
                        "(name -> distribution), not a single joint distribution")
        clash = sorted(set(mu_random) & set(self.random or {}))
        if clash:
            raise _fail(self.name, f"random variable(s) {clash} are set by model_uncertainty; remove them from random=")
        return {**(self.random or {}), **mu_random}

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
        specs = {k: dict(v) for k, v in self._series_specs.items()}
        missing = [k for k, v in specs.items() if v.get("grid") is None]
        if missing:
            grid = self._checked(self._adapter.series_grid)
            for k in missing:
                specs[k]["grid"] = grid
        grids: dict[str, np.ndarray] = {}
        for k, v in specs.items():
            g = grids.setdefault(v["dim"], v["grid"])
            if g.shape != v["grid"].shape or not np.array_equal(g, v["grid"]):
                raise _fail(self.name, f"series {k!r}: its grid differs from another series on dim {v['dim']!r}; "
                            "series that share a dim must share the grid")
        return specs

    def model_qoi_names(self) -> tuple[str, ...] | None:
        """Quantity names the model declares (None for a custom model that declares none)."""
        return self._checked(self._adapter.declared_qois)

    def qoi_names(self) -> tuple[str, ...]:
        """The kept scalar quantities (resolved default)."""
        if self.qois is not None:
            return tuple(self.qois)
        declared = self.model_qoi_names()
        if declared is None:
            raise _fail(self.name, "qois=[...] is required for a custom model that does not declare qoi_names")
        return declared

    def output_units(self) -> dict[str, str]:
        """Units of inputs, outputs and grid dimensions: the model's, the series', the study's."""
        units = self._checked(self._adapter.units)
        for k, spec in self._series_specs.items():
            if spec.get("units"):
                units[k] = str(spec["units"])
        units.update(self.units)
        return units

    def output_descriptions(self) -> dict[str, str]:
        """The model's one-line meanings of the kept quantities and series (stored as their ``description``)."""
        kept = set(self.qoi_names()) | set(self.series_specs())
        return {k: v for k, v in self._checked(self._adapter.descriptions).items() if k in kept}

    def validate(self) -> "Study":
        """Checks that need the model class (called by `run` before any work); returns self."""
        declared = self.model_qoi_names()
        if self.qois is None and declared is None:
            raise _fail(self.name, "qois=[...] is required for a custom model that does not declare qoi_names")
        if declared is not None and self.qois is not None:
            for k in self.qois:
                if k not in declared:
                    raise _fail(self.name, f"unknown quantity of interest {k!r}{suggest(k, declared)}; "
                                f"the model provides: {', '.join(declared)}")
        self._checked(self._adapter.check_settings)
        series_declared = self._checked(self._adapter.declared_series)
        if series_declared is not None:
            for k in self._series_specs:
                if k not in series_declared:
                    raise _fail(self.name, f"unknown series {k!r}{suggest(k, series_declared)}; "
                                f"the model provides: {', '.join(series_declared)}")
        for k in self.qoi_names():
            if k in self.input_names or k in self._series_specs or k in (self.design or {}):
                raise _fail(self.name, f"quantity name {k!r} clashes with an input, design variable or series name")
        outputs = (*self.qoi_names(), *self._series_specs)
        for k in self.allow_nonfinite:
            if k not in outputs:
                raise _fail(self.name, f"allow_nonfinite: {k!r} is not a kept quantity or series"
                            f"{suggest(k, outputs)}; kept: {', '.join(outputs)}")
        self.series_specs()
        if self.is_design:
            try:
                self._problem.check_quantities(list(self.qoi_names()))
            except ValueError as exc:
                raise _fail(self.name, str(exc)) from None
        object.__setattr__(self, "_validated", True)
        return self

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

    def store_layout(self) -> Layout:
        """What a new store of this study holds (:class:`uqdrill.store.schema.Layout`)."""
        return _identity.store_layout(self)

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
