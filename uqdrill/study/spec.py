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

The Study holds its fields, normalises and checks them, and defines its identity
(``hash``, ``to_dict``: what the store keeps). The random inputs are a
:class:`~uqdrill.study.inputs.RandomInputs`, the kept outputs are normalised by
:mod:`uqdrill.study.outputs`, the model is reached through an adapter
(:mod:`uqdrill.study.adapters`), study files are read by :mod:`uqdrill.study.loader`.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import math
import re
from dataclasses import dataclass, field
from typing import Any, Callable, Mapping, Sequence

import numpy as np

from uqdrill.store.schema import (META_VARIABLES, QMC_RULES, RULES, VARIABLE_NAME, DesignLayout, Layout,
                                  ReplicateLayout, Rule, SaltelliLayout, SeriesLayout)

from .adapters import DrillstringAdapter, ModelAdapter, adapter_for, normalise_model_uncertainty
from .inputs import RandomInputs, suggest
from .outputs import check_distinct_names, jsonable, normalise_qois, normalise_series, series_json
from uqdrill.units import parse_value

__all__ = ["Study", "DEFAULT_N_REPLICATES", "DRILLSTRING_PERTURBATION"]

DEFAULT_N_REPLICATES = 8
#: how the trajectories of one input sample of the drillstring differ (``Study(replicates=R)``, R >= 2):
#: the parameter is multiplied by ``1 + relative * u``, u uniform on [-1, 1) drawn first from the row's
#: stream SeedSequence(seed, spawn_key=(i, r)) (uqdrill.study.adapters.PerturbedDrillstring)
DRILLSTRING_PERTURBATION = {"parameter": "mu_fs", "relative": 1e-9,
                            "draw": "mu_fs * (1 + relative * (2 * rng.random() - 1)), first draw of the row's stream"}
_STUDY_NAME_RE = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.-]*$")
#: study fields compared when a store made by another study is refused
def _comparable(key: str, value: Any) -> Any:
    """A field of the serialised study as compared with a store's: the random inputs without
    their declarative record (stores written before it lack it; the text says the same)."""
    if key == "random" and isinstance(value, list):
        return [{k: v for k, v in e.items() if k != "chaospy"} if isinstance(e, dict) else e for e in value]
    return value


_IDENTITY_FIELDS = ("model", "model_source_sha256", "preset", "base", "random", "rule", "n_replicates",
                    "seed", "qois", "series", "simulation", "allow_nonfinite", "sensitivity",
                    "model_uncertainty", "design", "design_grid", "replicates")
#: default points per design variable of the design grid
DEFAULT_DESIGN_GRID = 5
#: keys of ``Study(sensitivity={...})`` and their defaults
SENSITIVITY_DEFAULTS = {"base": Rule.SOBOL.value, "second_order": False}
SENSITIVITY_BASES = (Rule.SOBOL.value, Rule.RANDOM.value)


def _sha256(obj: Any) -> str:
    canonical = json.dumps(obj, sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(canonical.encode()).hexdigest()


#: the most realisations a store may hold (a documented bound, docs/store-format.md); a run also
#: needs the memory to generate the inputs of the rows it adds (:func:`check_sample_count`)
MAX_N_SAMPLES = 2**40


def check_sample_count(n: int, what: str = "n_samples", width: int = 1) -> None:
    """Refuse a number of realisations beyond :data:`MAX_N_SAMPLES`, or whose inputs (``width``
    columns of float64, and the uniforms they come from) cannot be generated in the memory this
    machine has available, before any work (issue 24: a raw ArrayMemoryError)."""
    if n > MAX_N_SAMPLES:
        raise ValueError(f"{what} = {n} is too large: at most 2**40 = {MAX_N_SAMPLES} realisations")
    need = int(n) * 8 * (2 * max(1, int(width)) + 4)  # uniforms + values + replicate/block/index rows
    try:
        import psutil

        avail = int(psutil.virtual_memory().available)
    except Exception:  # pragma: no cover
        return
    if need > avail:
        most = max(1, avail // (8 * (2 * max(1, int(width)) + 4)))
        raise ValueError(f"{what} = {n} is too large for this machine: generating its inputs needs about "
                         f"{need / 2**30:.3g} GiB, {avail / 2**30:.3g} GiB of memory are available; at most about "
                         f"{most} realisations here (and at most 2**40 anywhere)")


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
        self._normalise_sizes()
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
            self._check_saltelli(inputs)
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
        """``design``, ``design_grid``, ``objective``, ``constraints`` -> normal form (or None), checked."""
        set_ = lambda k, v: object.__setattr__(self, k, v)  # noqa: E731 (frozen dataclass)
        name, design = self.name, self.design
        set_("_design_layout", None)
        set_("_without_design", None)
        if design is None or (isinstance(design, Mapping) and not design):
            for k in ("design_grid", "objective"):
                if getattr(self, k) is not None:
                    raise _fail(name, f"{k} is given but no design variables: declare design={{name: (lower, "
                                "upper)}} (docs/optimisation.md)")
            if self.constraints:
                raise _fail(name, "constraints are given but no design variables: declare design={name: (lower, "
                            "upper)} (docs/optimisation.md)")
            set_("design", None)
            set_("constraints", ())
            return
        if not isinstance(design, Mapping):
            raise _fail(name, f"design must be a dict {{name: (lower, upper)}} in SI units, got {design!r}")
        if self.rule == Rule.SALTELLI:
            raise _fail(name, "design variables cannot be combined with the 'saltelli' sensitivity design; run the "
                        "sensitivity study at a fixed design (base=...) instead")
        norm: dict[str, list[float]] = {}
        for k, b in design.items():
            if not isinstance(k, str) or not VARIABLE_NAME.match(k):
                raise _fail(name, f"design variable name {k!r} is not a valid identifier")
            if k in META_VARIABLES:
                raise _fail(name, f"design variable name {k!r} is reserved (a store variable)")
            if k in self.input_names or k in self.base:
                where = "random" if k in self.input_names else "base"
                raise _fail(name, f"design variable {k!r} is also in {where}; a name is a design variable, a random "
                            "input or a fixed value, not two of them")
            if (isinstance(b, (str, bytes)) or not isinstance(b, (Sequence, np.ndarray)) or len(b) != 2):
                raise _fail(name, f"design[{k!r}] = {b!r} must be a pair (lower, upper) in SI units")
            try:
                lo, hi = (parse_value(x, self._input_units().get(k), what=f"design[{k!r}]") if isinstance(x, str)
                          else float(x) for x in (b[0], b[1]))
            except ValueError as exc:
                if "unit" in str(exc) or "convert" in str(exc):
                    raise _fail(name, str(exc)) from None
                raise _fail(name, f"design[{k!r}] = {b!r} must be a pair of numbers (lower, upper)") from None
            except TypeError:
                raise _fail(name, f"design[{k!r}] = {b!r} must be a pair of numbers (lower, upper)") from None
            if not (math.isfinite(lo) and math.isfinite(hi)):
                raise _fail(name, f"design[{k!r}] = ({lo!r}, {hi!r}): the bounds must be finite numbers")
            if not lo < hi:
                raise _fail(name, f"design[{k!r}] = ({lo!r}, {hi!r}): the bounds are reversed or equal; the "
                            f"allowed range is lower < upper")
            norm[k] = [lo, hi]
        self._checked(self._adapter.check_design, norm)
        grid = DEFAULT_DESIGN_GRID if self.design_grid is None else self.design_grid
        if isinstance(grid, Mapping):
            unknown = sorted(set(map(str, grid)) - set(norm))
            if unknown:
                raise _fail(name, f"design_grid: unknown design variable(s) {unknown}; the design variables are "
                            f"{', '.join(norm)}")
            sizes = {k: grid.get(k, DEFAULT_DESIGN_GRID) for k in norm}
        else:
            sizes = {k: grid for k in norm}
        for k, m in sizes.items():
            if isinstance(m, bool) or not isinstance(m, (int, np.integer)) or m < 2:
                raise _fail(name, f"design_grid[{k!r}] = {m!r} must be an integer >= 2 (points per design variable, "
                            "bounds included)")
        sizes = {k: int(m) for k, m in sizes.items()}
        from uqdrill.stats.optimisation import Problem

        try:
            problem = Problem.from_spec(self.objective, self.constraints)
        except ValueError as exc:
            raise _fail(name, str(exc)) from None
        if self.qois is not None:
            try:
                problem.check_quantities(list(self.qois))
            except ValueError as exc:
                raise _fail(name, str(exc)) from None
        set_("design", norm)
        set_("design_grid", sizes)
        pd = problem.to_dict()
        set_("objective", pd["objective"])
        set_("constraints", tuple(pd["constraints"]))
        set_("_problem", problem)
        axes = [np.linspace(lo, hi, sizes[k]) for k, (lo, hi) in norm.items()]
        pts = np.stack([g.ravel() for g in np.meshgrid(*axes, indexing="ij")], axis=1)
        set_("_design_layout", DesignLayout(names=tuple(norm), bounds=tuple(tuple(b) for b in norm.values()),
                                            shape=tuple(sizes.values()), points=pts, problem=pd))
        D = len(pts)
        if self.n_samples % self.sample_round:
            lo = max(1, self.n_samples // self.sample_round) * self.sample_round
            raise _fail(name, f"n_samples = {self.n_samples} must be a multiple of {self.sample_round} for a design "
                        f"study ({self.round_description()}): n_samples counts rows, one per sample and design "
                        f"point; e.g. {lo} = {lo // D} samples at each of the {D} design points")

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
                         ("the 'saltelli' sensitivity design", self.is_saltelli),
                         ("model uncertainty (model_uncertainty=...)", bool(self._model_uncertainty))):
            if on:
                raise _fail(name, f"replicates = {R} cannot be combined with {what}; use replicates=1")
        if self.is_drillstring:
            p = DRILLSTRING_PERTURBATION["parameter"]
            if p not in self.input_names and getattr(self._adapter.base_parameters, p) == 0:
                raise _fail(name, f"replicates = {R}: the drillstring's trajectories differ by a relative perturbation "
                            f"of {p}, which is 0 here; give {p} a non-zero value")
            self._adapter.perturbation = dict(DRILLSTRING_PERTURBATION)
        if self.n_samples % self.sample_round:
            lo = max(1, self.n_samples // self.sample_round) * self.sample_round
            raise _fail(name, f"n_samples = {self.n_samples} must be a multiple of {self.sample_round} for "
                        f"replicates = {R} ({self.round_description()}): n_samples counts rows, one per "
                        f"trajectory; e.g. {lo} = {lo // R} input samples x {R} trajectories")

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

    def _checked(self, fn, *args):
        """``fn(*args)``, its ValueError prefixed with the study name."""
        try:
            return fn(*args)
        except ValueError as exc:
            raise _fail(self.name, str(exc)) from None

    def _normalise_sensitivity(self) -> None:
        """``sensitivity`` -> None or {"base", "second_order"}; a sensitivity study's rule -> saltelli."""
        set_ = lambda k, v: object.__setattr__(self, k, v)  # noqa: E731 (frozen dataclass)
        sens, rule, name = self.sensitivity, self.rule, self.name
        if sens is None or sens is False:
            if rule != Rule.SALTELLI:
                set_("sensitivity", None)
                return
            sens = {}
        elif sens is True:
            sens = {}
        elif not isinstance(sens, Mapping):
            raise _fail(name, f"sensitivity = {sens!r} must be True, False or a dict with keys "
                        f"{', '.join(map(repr, SENSITIVITY_DEFAULTS))}")
        unknown = sorted(set(map(str, sens)) - set(SENSITIVITY_DEFAULTS))
        if unknown:
            raise _fail(name, f"sensitivity: unknown key(s) {unknown}; allowed: {', '.join(SENSITIVITY_DEFAULTS)}")
        sens = {**SENSITIVITY_DEFAULTS, **({"base": rule} if rule in SENSITIVITY_BASES else {}), **dict(sens)}
        if rule not in (Rule.SALTELLI, *SENSITIVITY_BASES) or sens["base"] not in SENSITIVITY_BASES:
            bad = rule if rule not in (Rule.SALTELLI, *SENSITIVITY_BASES) else sens["base"]
            raise _fail(name, f"sensitivity: the pick-freeze design draws its base points with the 'sobol' "
                        f"(scrambled Sobol') or 'random' rule, not {bad!r}; use rule='saltelli' with "
                        "sensitivity={'base': 'sobol' | 'random'}, or rule='sobol' / 'random' with sensitivity=True")
        if rule in SENSITIVITY_BASES and sens["base"] != rule:
            raise _fail(name, f"sensitivity: base {sens['base']!r} contradicts rule {rule!r}")
        if not isinstance(sens["second_order"], bool):
            raise _fail(name, f"sensitivity: second_order = {sens['second_order']!r} must be True or False")
        set_("sensitivity", {"base": str(sens["base"]), "second_order": sens["second_order"]})
        set_("rule", Rule.SALTELLI.value)

    def _check_saltelli(self, inputs: RandomInputs) -> None:
        """A pick-freeze design: independent inputs, and sizes in whole rounds of tuples."""
        name = self.name
        if not inputs.names:
            raise _fail(name, "the 'saltelli' design needs at least one random variable")
        for idx, dist in inputs.groups:
            dep = len(idx) > 1 and bool(getattr(dist, "stochastic_dependent", True))
            if dep:
                which = [inputs.names[i] for i in idx]
                raise _fail(name, f"the 'saltelli' design (Sobol' indices by pick-freeze) needs independent random "
                            f"inputs, but {', '.join(map(repr, which))} are dependent in {dist!r}: swapping one "
                            "input between the matrices A and B is valid only for independent inputs. Declare "
                            "independent distributions, or study the dependent ones through their independent "
                            "parameters")
        if self.n_samples % self.sample_round:
            k = self.tuple_size
            lo = max(1, self.n_samples // self.sample_round) * self.sample_round
            raise _fail(name, f"n_samples = {self.n_samples} must be a multiple of {self.sample_round} for the "
                        f"'saltelli' design ({self.round_description()}); e.g. {lo} = {lo // k} base points, "
                        f"or {lo + self.sample_round}")

    def _normalise_sizes(self) -> None:
        set_ = lambda k, v: object.__setattr__(self, k, v)  # noqa: E731 (frozen dataclass)
        name = self.name
        if self.rule not in RULES:
            raise _fail(name, f"unknown sampling rule {self.rule!r}{suggest(str(self.rule), RULES)}; "
                        f"choose one of {', '.join(map(repr, RULES))}")
        self._normalise_sensitivity()
        set_("rule", str(Rule(self.rule)))
        n = self.n_samples
        if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n <= 0:
            raise _fail(name, f"n_samples = {n!r} must be a positive integer")
        if n > MAX_N_SAMPLES:
            raise _fail(name, f"n_samples = {n} is too large: at most 2**40 = {MAX_N_SAMPLES} realisations")
        set_("n_samples", int(n))
        seed = self.seed
        if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
            raise _fail(name, f"seed = {seed!r} must be a non-negative integer")
        set_("seed", int(seed))
        if self.rule in QMC_RULES:
            r = DEFAULT_N_REPLICATES if self.n_replicates is None else self.n_replicates
            if isinstance(r, bool) or not isinstance(r, (int, np.integer)) or r < 2:
                raise _fail(name, f"n_replicates = {r!r} must be an integer >= 2 for the {self.rule!r} rule "
                            "(independent scrambled replicates give the error estimate)")
            set_("n_replicates", int(r))
            if self.n_samples % self.n_replicates:
                raise _fail(name, f"n_samples = {self.n_samples} must be a multiple of n_replicates = "
                            f"{self.n_replicates} for the {self.rule!r} rule (each replicate gets "
                            "n_samples / n_replicates points)")
        elif self.rule == Rule.SALTELLI and self.sensitivity["base"] == Rule.SOBOL:
            r = 1 if self.n_replicates is None else self.n_replicates
            if isinstance(r, bool) or not isinstance(r, (int, np.integer)) or r < 1:
                raise _fail(name, f"n_replicates = {r!r} must be an integer >= 1 for the 'saltelli' design with "
                            "Sobol' base points (independent scrambled replicates of the base points)")
            set_("n_replicates", int(r))
        else:
            if self.n_replicates not in (None, 0, 1):
                what = "'saltelli' with random base points" if self.rule == Rule.SALTELLI else repr(self.rule)
                raise _fail(name, f"n_replicates applies to the QMC rules {QMC_RULES} and to the 'saltelli' "
                            f"design with Sobol' base points only, not {what}")
            set_("n_replicates", 0)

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
    def is_qmc(self) -> bool:
        return self.rule in QMC_RULES

    @property
    def is_saltelli(self) -> bool:
        """A pick-freeze sensitivity design (rule ``saltelli``)."""
        return self.rule == Rule.SALTELLI

    @property
    def tuple_size(self) -> int:
        """Realisations per base point of a saltelli design (d + 2, or 2 d + 2 with second order); 1 otherwise."""
        if not self.is_saltelli:
            return 1
        return self.saltelli_layout().tuple_size

    @property
    def sample_round(self) -> int:
        """Sizes (n_samples, extensions) are multiples of this: R for QMC rules, tuple size x R for saltelli."""
        D = self._design_layout.n_points if getattr(self, "_design_layout", None) is not None else 1
        R = self.replicates if isinstance(self.replicates, int) and self.replicates > 1 else 1
        if self.is_qmc:
            return self.n_replicates * D * R
        if self.is_saltelli:
            return self.tuple_size * max(1, self.n_replicates)
        return D * R

    def round_description(self) -> str:
        lay = getattr(self, "_design_layout", None)
        if lay is not None:
            return (f"{lay.n_points} design points ({' x '.join(map(str, lay.shape))} grid over "
                    f"{', '.join(lay.names)}) per sample" + (f" x n_replicates = {self.n_replicates}"
                                                             if self.is_qmc else ""))
        if isinstance(self.replicates, int) and self.replicates > 1:
            return (f"{self.replicates} trajectories per input sample"
                    + (f" x n_replicates = {self.n_replicates}" if self.is_qmc else ""))
        if self.is_saltelli:
            d = len(self.input_names)
            per = f"2 + {'2 x ' if self.sensitivity['second_order'] else ''}{d} inputs = {self.tuple_size}"
            return (f"{per} realisations per base point"
                    + (f" x {self.n_replicates} replicates" if self.n_replicates > 1 else ""))
        return f"n_replicates = {self.n_replicates}" if self.is_qmc else "any size"

    def saltelli_layout(self) -> SaltelliLayout | None:
        """The pick-freeze structure of a saltelli design (None for other rules)."""
        if not self.is_saltelli:
            return None
        return SaltelliLayout(base=self.sensitivity["base"], second_order=self.sensitivity["second_order"],
                              input_names=tuple(self.input_names))

    def design_layout(self) -> DesignLayout | None:
        """The design grid of an optimisation study (None without design variables)."""
        return self._design_layout

    @property
    def is_design(self) -> bool:
        return self._design_layout is not None

    @property
    def problem(self):
        """The optimisation problem (:class:`uqdrill.stats.optimisation.Problem`), or None."""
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

    # ------------------------------------------------------------ identity and the store
    def identity(self) -> dict[str, Any]:
        """The parts of the study that define the inputs and the model (hashed)."""
        return {
            "model": self._adapter.identity(),
            "preset": self._adapter.preset,
            "base": self.base,
            "input_names": list(self.input_names),
            "random": [{"names": c["names"], "distribution": c["distribution"]} for c in self._inputs.to_list()],
            "random_fingerprint": self._inputs.fingerprint(),
            "rule": self.rule,
            "n_replicates": self.n_replicates,
            "seed": self.seed,
            "simulation": self.simulation,
            # as declared: "all the model provides" stays the same study when the model
            # gains a quantity (the store keeps the list it was created with)
            "qois": list(self.qois) if self.qois is not None else "model default",
            "series": series_json(self._series_specs),
            # only when given: the hash of a study without it is what it was before the option
            **({"allow_nonfinite": list(self.allow_nonfinite)} if self.allow_nonfinite else {}),
            # only for sensitivity designs: the hash of every other study stays what it was
            **({"sensitivity": self.sensitivity} if self.sensitivity is not None else {}),
            # only when declared: studies without model uncertainty keep their hash
            **({"model_uncertainty": self._model_uncertainty} if self._model_uncertainty else {}),
            # only for design studies (the objective and constraints are not part of the identity)
            **({"design": self.design, "design_grid": self.design_grid} if self.is_design else {}),
            # only with replicate trajectories: a study with replicates=1 keeps its hash
            **({"replicates": self.replicates, "replicate_perturbation": self.replicate_layout().perturbation}
               if self.replicates > 1 else {}),
        }

    @property
    def hash(self) -> str:
        """sha256 of the canonical JSON of `identity()` (name, n_samples, description excluded),
        without the model's source digest: the code is identified by `code_identity()`."""
        ident = self.identity()
        ident["model"] = {k: v for k, v in ident["model"].items() if k != "source_sha256"}
        return _sha256(ident)

    @property
    def legacy_hash(self) -> str:
        """The hash of stores of format 1: `identity()` with the model function's source digest."""
        return _sha256(self.identity())

    def code_identity(self):
        """Digests of the code behind the numbers (:mod:`uqdrill.study.code`)."""
        from .code import code_identity

        return code_identity(self)

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready description of the study (stored in the store attrs)."""
        model = self._adapter.identity()
        return {
            "name": self.name,
            "description": self.description,
            "model": model["qualname"],
            "model_source_sha256": model["source_sha256"],
            "preset": self._adapter.preset,
            "base": self.base,
            "random": self._inputs.to_list(),
            "input_names": list(self.input_names),
            "rule": self.rule,
            "n_samples": self.n_samples,
            "n_replicates": self.n_replicates,
            "seed": self.seed,
            "qois": list(self.qoi_names()),
            "series": series_json(self.series_specs()),
            "simulation": self.simulation,
            "units": dict(self.units),
            **({"allow_nonfinite": list(self.allow_nonfinite)} if self.allow_nonfinite else {}),
            "sensitivity": self.sensitivity,
            **({"model_uncertainty": self._model_uncertainty} if self._model_uncertainty else {}),
            **({"design": self.design, "design_grid": self.design_grid, "objective": self.objective,
                "constraints": list(self.constraints)} if self.is_design else {}),
            **({"replicates": self.replicates} if self.replicates > 1 else {}),
        }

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
        return json.dumps(self.to_dict(), indent=indent, sort_keys=False)

    def store_layout(self) -> Layout:
        """What a new store of this study holds (:class:`uqdrill.store.schema.Layout`)."""
        specs = self.series_specs()
        return Layout(
            input_names=tuple(self.input_names),
            qoi_names=tuple(self.qoi_names()),
            series={k: SeriesLayout(v["dim"], np.asarray(v["grid"], dtype=float)) for k, v in specs.items()},
            units=self.output_units(),
            descriptions=self.output_descriptions(),
            study_json=self.to_json(indent=None),
            study_hash=self.hash,
            study_name=self.name,
            seed=self.seed,
            rule=self.rule,
            n_replicates=self.n_replicates,
            code_json=self.code_identity().to_json(),
            saltelli=self.saltelli_layout(),
            model_uncertainty=json.dumps(self.model_uncertainty_record()) if self._model_uncertainty else "",
            design=self._design_layout,
            replicates=self.replicate_layout(),
        )

    def check_store(self, store) -> None:
        """Refuse a store (a :class:`uqdrill.store.Store`) made by another study, naming what differs.

        A store of format 1 carries the legacy hash, which includes the model function's source:
        when that is the only difference it is a change of code (:class:`~uqdrill.study.code.CodeChanged`),
        which ``accept_code_change`` may override."""
        legacy = getattr(store, "format", 2) < 2
        if store.study_hash == (self.legacy_hash if legacy else self.hash):
            return
        theirs = store.study_dict
        mine = self.to_dict()
        fields = _IDENTITY_FIELDS if legacy else tuple(k for k in _IDENTITY_FIELDS if k != "model_source_sha256")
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
            f"{store.study_hash[:12]}) than {self.name!r} (hash {self.hash[:12]}); they differ in: {what}. "
            "Use another --store, or delete the old store to start again")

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
            lay = self._design_layout
            lines.append(f"  design: {', '.join(f'{k} in [{lo:g}, {hi:g}]' for k, (lo, hi) in self.design.items())}, "
                         f"{' x '.join(map(str, lay.shape))} grid = {lay.n_points} points, "
                         f"{self.n_samples // lay.n_points} samples each (common random numbers)")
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
