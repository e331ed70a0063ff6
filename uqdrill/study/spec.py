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
"""

from __future__ import annotations

import dataclasses
import difflib
import hashlib
import inspect
import itertools
import json
import math
import re
import sys
import traceback
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Mapping, Sequence

import numpy as np

__all__ = [
    "Study",
    "load_study",
    "RULES",
    "QMC_RULES",
    "DEFAULT_N_REPLICATES",
    "META_VARIABLES",
    "PARAMETER_UNITS",
]

RULES = ("random", "latin_hypercube", "sobol", "halton")
QMC_RULES = ("sobol", "halton")
DEFAULT_N_REPLICATES = 8

#: Store variables written by the runner; no input, quantity or series may use these names.
META_VARIABLES = (
    "status",
    "error",
    "wall_time",
    "worker",
    "attempts",
    "replicate",
    "sample_block",
    "finished_at",
    "realization",
)

#: Units of the numeric `Parameters` fields (SI), written to the store as attrs["units"].
PARAMETER_UNITS = {
    "rho": "kg/m^3",
    "E": "Pa",
    "G": "Pa",
    "R_int": "m",
    "R_ext": "m",
    "R_bh": "m",
    "L": "m",
    "c": "1/s",
    "g": "m/s^2",
    "omega": "rad/s",
    "v0": "m/s",
    "k_fs1": "N/m",
    "k_fs2": "N/m^3",
    "c_fs": "(N/m^3)/(m/s)",
    "mu_fs": "1",
    "gamma_br": "N",
    "alpha_br": "s/m",
    "mu_br": "1",
    "A": "m^2",
    "I": "m^4",
    "I_p": "m^4",
    "kappa": "1",
    "friction_eps": "rad/s",
    "bit_velocity_eps": "m/s",
}

DRILLSTRING_MODEL = "uqdrill.model.DrillstringModel"
_NAME_RE = re.compile(r"^[A-Za-z_][A-Za-z0-9_]*$")
_STUDY_NAME_RE = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.-]*$")
# Fixed probabilities at which the joint inverse CDF is evaluated to fingerprint the
# distribution in the study hash (a repr alone can hide parameters).
_FINGERPRINT_U = (0.05, 0.21, 0.37, 0.5, 0.63, 0.79, 0.95)


def _fail(study_name: str | None, msg: str) -> ValueError:
    prefix = f"study {study_name!r}: " if study_name else "study: "
    return ValueError(prefix + msg)


def _suggest(name: str, known: Sequence[str]) -> str:
    close = difflib.get_close_matches(name, list(known), n=3)
    return f" (did you mean {', '.join(map(repr, close))}?)" if close else ""


def _fmt_num(x: float) -> str:
    if math.isinf(x):
        return "inf" if x > 0 else "-inf"
    return f"{x:.6g}"


def _fmt_interval(lo: float, lo_inc: bool, hi: float, hi_inc: bool) -> str:
    left = "[" if lo_inc and math.isfinite(lo) else "("
    right = "]" if hi_inc and math.isfinite(hi) else ")"
    return f"{left}{_fmt_num(lo)}, {_fmt_num(hi)}{right}"


def _jsonable(value: Any, where: str) -> Any:
    """Convert to plain JSON types (numpy scalars/arrays allowed), or raise naming `where`."""
    if isinstance(value, (str, bool)) or value is None:
        return value
    if isinstance(value, (int, np.integer)):
        return int(value)
    if isinstance(value, (float, np.floating)):
        v = float(value)
        if not math.isfinite(v):
            raise ValueError(f"{where} = {v!r} is not a finite number")
        return v
    if isinstance(value, np.ndarray):
        return [_jsonable(v, f"{where}[{i}]") for i, v in enumerate(value.tolist())]
    if isinstance(value, (list, tuple)):
        return [_jsonable(v, f"{where}[{i}]") for i, v in enumerate(value)]
    if isinstance(value, Mapping):
        out = {}
        for k, v in value.items():
            if not isinstance(k, str):
                raise ValueError(f"{where}: key {k!r} must be a string")
            out[k] = _jsonable(v, f"{where}[{k!r}]")
        return out
    raise ValueError(
        f"{where} = {value!r} ({type(value).__name__}) cannot be serialised; "
        "use numbers, strings, booleans, None, lists and dicts"
    )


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


@dataclass(frozen=True, eq=False)
class Study:
    """A Monte Carlo study: base parameters, random variables, sampling rule and outputs.

    Parameters
    ----------
    name
        Study name (letters, digits, ``_ . -``); the default store is ``results/<name>.zarr``.
    model
        ``None`` (default): the drillstring model ``uqdrill.model.DrillstringModel``;
        random-variable and base names are `Parameters` field names. Otherwise a
        callable ``f(values: dict) -> dict`` (optionally ``f(values, rng=Generator)``)
        with its own input and output names. A custom model may declare ``qoi_names``
        (tuple) and ``units`` (dict) attributes; then ``qois`` is checked against them.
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
        (scrambled quasi-Monte Carlo in ``n_replicates`` independent replicates).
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
        Keyword arguments for the drillstring model factory (JSON-serialisable).
    preset
        Drillstring parameter preset (``enoc2014`` default, or ``consistent``).
    n_replicates
        Number of independent scrambled replicates for QMC rules (default 8);
        ``n_samples`` must be a multiple of it.
    units
        Units of custom-model inputs/outputs, written to the store attrs.
    description
        Free text, kept in the store.
    """

    name: str
    model: Callable[..., Mapping[str, Any]] | None = None
    base: Mapping[str, Any] = field(default_factory=dict)
    random: Any = None
    names: Sequence[str] | None = None
    rule: str = "random"
    n_samples: int = 100
    seed: int = 0
    qois: Sequence[str] | None = None
    series: Any = None
    simulation: Mapping[str, Any] = field(default_factory=dict)
    preset: str = "enoc2014"
    n_replicates: int | None = None
    units: Mapping[str, str] = field(default_factory=dict)
    description: str = ""

    # ------------------------------------------------------------ normalisation
    def __post_init__(self) -> None:
        set_ = lambda k, v: object.__setattr__(self, k, v)  # noqa: E731 (frozen dataclass)
        name = self.name
        if not isinstance(name, str) or not _STUDY_NAME_RE.match(name):
            raise _fail(None, f"name {name!r} must be a non-empty string of letters, digits, '_', '.', '-'")

        # rule and sizes
        if self.rule not in RULES:
            raise _fail(name, f"unknown sampling rule {self.rule!r}{_suggest(str(self.rule), RULES)}; "
                        f"choose one of {', '.join(map(repr, RULES))}")
        n = self.n_samples
        if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n <= 0:
            raise _fail(name, f"n_samples = {n!r} must be a positive integer")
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
        else:
            if self.n_replicates not in (None, 0, 1):
                raise _fail(name, f"n_replicates applies to the QMC rules {QMC_RULES} only, not {self.rule!r}")
            set_("n_replicates", 0)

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
            set_("base", dict(_jsonable(dict(self.base), "base")))
            set_("simulation", dict(_jsonable(dict(self.simulation), "simulation")))
            set_("units", {str(k): str(v) for k, v in self.units.items()})
        except ValueError as exc:
            raise _fail(name, str(exc)) from None

        self._normalise_random()
        self._normalise_outputs()
        if self.model is None:
            self._check_drillstring_inputs()
        else:
            for k in self.base:
                if not _NAME_RE.match(k):
                    raise _fail(name, f"base name {k!r} is not a valid identifier")
        if self.rule in QMC_RULES and not self.input_names:
            raise _fail(name, f"the {self.rule!r} rule needs at least one random variable")
        set_("_validated", False)

    def _normalise_random(self) -> None:
        import chaospy

        name = self.name
        rnd = self.random
        comps: list[tuple[tuple[str, ...], Any]] = []
        if rnd is None:
            if self.names:
                raise _fail(name, "names= given but random= is empty")
        elif isinstance(rnd, chaospy.Distribution):
            if self.names is None:
                raise _fail(name, "random= is a single chaospy distribution: give names=[...] for its components")
            names = tuple(self.names)
            if len(names) != len(rnd):
                raise _fail(name, f"names has {len(names)} entries but the distribution has {len(rnd)} components")
            comps.append((names, rnd))
        elif isinstance(rnd, Mapping):
            if self.names is not None:
                raise _fail(name, "names= is only used when random= is a single joint distribution")
            for key, dist in rnd.items():
                keys = (key,) if isinstance(key, str) else tuple(key) if isinstance(key, tuple) else None
                if keys is None or not all(isinstance(k, str) for k in keys):
                    raise _fail(name, f"random variable key {key!r} must be a name or a tuple of names")
                if not isinstance(dist, chaospy.Distribution):
                    raise _fail(name, f"random variable {key!r}: {dist!r} is not a chaospy distribution")
                if len(dist) != len(keys):
                    raise _fail(name, f"random variable {key!r}: the distribution has {len(dist)} "
                                f"components but {len(keys)} name(s) were given")
                comps.append((keys, dist))
        else:
            raise _fail(name, f"random must be a dict name -> chaospy distribution or a chaospy joint "
                        f"with names=[...], got {type(rnd).__name__}")
        names = tuple(itertools.chain.from_iterable(k for k, _ in comps))
        for k in names:
            if not _NAME_RE.match(k):
                raise _fail(name, f"random variable name {k!r} is not a valid identifier")
            if k in META_VARIABLES:
                raise _fail(name, f"random variable name {k!r} is reserved for the store")
        dup = [k for k in set(names) if names.count(k) > 1]
        if dup:
            raise _fail(name, f"random variable(s) {', '.join(map(repr, sorted(dup)))} declared twice")
        # Groups evaluated together: one joint when every component is univariate (so a
        # distribution may depend on another entry); one group per component otherwise
        # (chaospy cannot join multivariate distributions with others).
        groups: list[tuple[tuple[int, ...], Any]] = []
        if comps:
            try:
                if all(len(k) == 1 for k, _ in comps):
                    joint = comps[0][1] if len(comps) == 1 else chaospy.J(*[d for _, d in comps])
                    groups.append((tuple(range(len(names))), joint))
                else:
                    i = 0
                    for keys, dist in comps:
                        groups.append((tuple(range(i, i + len(keys))), dist))
                        i += len(keys)
                lower = np.zeros(len(names))
                upper = np.zeros(len(names))
                for idx, dist in groups:
                    if len(dist) != len(idx):
                        raise ValueError(f"the joint has {len(dist)} components for {len(idx)} names")
                    lower[list(idx)] = np.asarray(dist.lower, dtype=float).ravel()
                    upper[list(idx)] = np.asarray(dist.upper, dtype=float).ravel()
                    # every group must be evaluable on its own (no hidden dependencies)
                    np.asarray(dist.inv(np.full((len(idx), 1), 0.5)), dtype=float)
            except Exception as exc:  # chaospy raises assorted errors for bad joints
                raise _fail(name, f"random variables {list(names)}: chaospy cannot build or evaluate the "
                            f"joint distribution ({type(exc).__name__}: {exc}); every distribution a "
                            "variable depends on must itself be declared (dependent variables: "
                            "univariate entries, or one joint/copula with names=[...])") from None
        else:
            lower = upper = np.zeros(0)
        object.__setattr__(self, "_components", tuple(comps))
        object.__setattr__(self, "_groups", tuple(groups))
        object.__setattr__(self, "input_names", names)
        object.__setattr__(self, "_bounds", (lower, upper))

    def inv(self, u: np.ndarray) -> np.ndarray:
        """Map uniforms ``u`` of shape (n, d) to input values (n, d) through the inverse
        Rosenblatt transform of the joint distribution (chaospy ``dist.inv``)."""
        u = np.asarray(u, dtype=float)
        n, d = u.shape
        out = np.empty((n, d))
        for idx, dist in self._groups:
            x = np.asarray(dist.inv(u[:, list(idx)].T), dtype=float).reshape(len(idx), n)
            out[:, list(idx)] = x.T
        return out

    def _inv_safe(self, u: np.ndarray) -> np.ndarray:
        """`inv`, row by row where chaospy fails on a batch (NaN rows where it fails)."""
        with np.errstate(all="ignore"):
            try:
                return self.inv(u)
            except Exception:
                out = np.full(u.shape, np.nan)
                for r in range(u.shape[0]):
                    try:
                        out[r] = self.inv(u[r:r + 1])[0]
                    except Exception:
                        pass
                return out

    def _pdf(self, x: np.ndarray, i: int) -> np.ndarray:
        """Density of the group holding input i at points x (d, k); NaN where chaospy fails."""
        k = x.shape[1]
        for idx, dist in self._groups:
            if i in idx:
                xi = x[list(idx)]
                out = np.full(k, np.nan)
                with np.errstate(all="ignore"):
                    try:
                        return np.asarray(dist.pdf(xi), dtype=float).reshape(k)
                    except Exception:
                        for j in range(k):
                            try:
                                out[j] = float(np.asarray(dist.pdf(xi[:, j:j + 1])).ravel()[0])
                            except Exception:
                                pass
                return out
        return np.full(k, np.nan)

    def _fwd(self, x: np.ndarray) -> np.ndarray:
        """Rosenblatt transform of points x (d, k) -> (d, k); NaN where chaospy fails."""
        d, k = x.shape
        out = np.full((d, k), np.nan)
        for idx, dist in self._groups:
            xi = x[list(idx)]
            with np.errstate(all="ignore"):
                try:
                    out[list(idx)] = np.asarray(dist.fwd(xi), dtype=float).reshape(len(idx), k)
                    continue
                except Exception:
                    pass
                for j in range(k):
                    try:
                        out[list(idx), j] = np.asarray(dist.fwd(xi[:, j:j + 1]), dtype=float).ravel()
                    except Exception:
                        pass
        return out

    def _normalise_outputs(self) -> None:
        name = self.name
        q = self.qois
        if q is not None:
            if isinstance(q, str):
                q = [q]
            q = tuple(q)
            for k in q:
                if not isinstance(k, str) or not _NAME_RE.match(k):
                    raise _fail(name, f"quantity of interest name {k!r} is not a valid identifier")
            if len(set(q)) != len(q):
                raise _fail(name, f"qois {list(q)} contain duplicates")
        object.__setattr__(self, "qois", q)
        s = self.series
        specs: dict[str, dict[str, Any]] = {}
        if s is None:
            pass
        elif isinstance(s, str):
            specs[s] = {}
        elif isinstance(s, Mapping):
            for k, v in s.items():
                if v is None:
                    v = {}
                if not isinstance(v, Mapping):
                    raise _fail(name, f"series {k!r}: expected a dict with 'dim', 'grid', 'units', got {v!r}")
                unknown = set(v) - {"dim", "grid", "units"}
                if unknown:
                    raise _fail(name, f"series {k!r}: unknown key(s) {sorted(unknown)}; use 'dim', 'grid', 'units'")
                specs[k] = dict(v)
        elif isinstance(s, (list, tuple)):
            for k in s:
                specs[k] = {}
        else:
            raise _fail(name, f"series must be a list of names or a dict, got {type(s).__name__}")
        for k, spec in specs.items():
            if not isinstance(k, str) or not _NAME_RE.match(k):
                raise _fail(name, f"series name {k!r} is not a valid identifier")
            dim = spec.get("dim", "time")
            if not isinstance(dim, str) or not _NAME_RE.match(dim) or dim in META_VARIABLES:
                raise _fail(name, f"series {k!r}: dim {dim!r} is not a valid dimension name")
            spec["dim"] = dim
            if spec.get("grid") is not None:
                g = np.asarray(spec["grid"], dtype=float)
                if g.ndim != 1 or g.size == 0 or not np.all(np.isfinite(g)):
                    raise _fail(name, f"series {k!r}: grid must be a non-empty 1-d array of finite numbers")
                spec["grid"] = g
            elif self.model is not None:
                raise _fail(name, f"series {k!r}: a custom model's series needs a declared grid "
                            "({'dim': ..., 'grid': array})")
        object.__setattr__(self, "_series_specs", specs)
        # name clashes between inputs, quantities, series and dims
        used: dict[str, str] = {k: "random variable" for k in self.input_names}
        for kind, keys in (("quantity", q or ()), ("series", tuple(specs))):
            for k in keys:
                if k in META_VARIABLES:
                    raise _fail(name, f"{kind} name {k!r} is reserved for the store")
                if k in used:
                    raise _fail(name, f"{kind} name {k!r} is also a {used[k]}")
                used[k] = kind
        for k, spec in specs.items():
            if spec["dim"] in used:
                raise _fail(name, f"series {k!r}: dim {spec['dim']!r} is also a {used[spec['dim']]} name")

    def _check_drillstring_inputs(self) -> None:
        from uqdrill.params import Parameters

        name = self.name
        try:
            base_params = Parameters.preset(self.preset, **self.base)
        except (ValueError, TypeError) as exc:
            raise _fail(name, f"base parameters: {exc}") from None
        object.__setattr__(self, "_base_parameters", base_params)
        numeric = Parameters.numeric_field_names()
        known = Parameters.field_names()
        for k in self.input_names:
            if k not in known:
                raise _fail(name, f"random variable {k!r} is not a drillstring parameter{_suggest(k, known)}; "
                            f"parameters: {', '.join(numeric)}")
            if k not in numeric:
                raise _fail(name, f"random variable {k!r} is a choice parameter, it cannot be random")
        for i, (lo_s, hi_s) in enumerate(self.supports()):
            k = self.input_names[i]
            low, low_inc, high, high_inc = Parameters.allowed_range(k)
            # Support [lo_s, hi_s]; an end point equal to an excluded bound has probability 0.
            bad_low = lo_s < low
            bad_high = hi_s > high
            if bad_low or bad_high:
                chaos_lo, chaos_hi = self._bounds[0][i], self._bounds[1][i]
                note = ""
                if (math.isinf(lo_s) or math.isinf(hi_s)):
                    note = (f" (the distribution has unbounded tails; chaospy's numerical bounds are "
                            f"[{_fmt_num(chaos_lo)}, {_fmt_num(chaos_hi)}])")
                raise _fail(
                    name,
                    f"random variable {k!r}: the support of {self._dist_repr(k)} is "
                    f"{_fmt_interval(lo_s, True, hi_s, True)}{note}, which leaves the allowed range of "
                    f"{k!r}: {_fmt_interval(low, low_inc, high, high_inc)}. Use a distribution whose "
                    "support lies inside the range (e.g. chaospy.Gamma or chaospy.LogNormal for a "
                    "positive quantity, chaospy.Uniform/Beta/TruncNormal for a bounded one)",
                )

    # ------------------------------------------------------------ derived views
    @property
    def joint(self):
        """The chaospy joint distribution of all random inputs, or None (no random inputs, or
        several multivariate components that chaospy cannot join: use `inv`)."""
        return self._groups[0][1] if len(self._groups) == 1 else None

    @property
    def is_drillstring(self) -> bool:
        return self.model is None

    @property
    def is_qmc(self) -> bool:
        return self.rule in QMC_RULES

    def _dist_repr(self, var: str) -> str:
        for keys, dist in self._components:
            if var in keys:
                return repr(dist) if len(keys) == 1 else f"component {var!r} of {dist!r}"
        return "?"

    def supports(self) -> list[tuple[float, float]]:
        """Support (lower, upper) of each random input, -inf/inf where a tail is unbounded.

        chaospy reports finite numerical bounds even for unbounded distributions (about
        +-8.2 standard deviations for a normal). A side is taken as unbounded when the
        (conditional) CDF at chaospy's bound is not 0 (lower) or 1 (upper), checked with
        the other inputs at several quantiles including their bounds, so that dependent
        variables (whose extremes occur at the extremes of what they depend on) are covered.
        """
        if not self._groups:
            return []
        d = len(self.input_names)
        # Points in probability space: the other inputs at a few levels (bounds included,
        # where a dependent variable reaches its extremes), input i at 0 / 0.5 / 1. Mapped
        # through inv and back through fwd, so conditional bounds are those chaospy uses.
        lv = np.array([0.0, 1e-6, 0.5, 1.0 - 1e-6, 1.0])
        out = []
        for i in range(d):
            others = [j for j in range(d) if j != i]
            if len(others) <= 3:
                combos = np.array(list(itertools.product(range(lv.size), repeat=len(others))), dtype=int)
            else:
                rows = [np.full(len(others), 2)] + [np.full(len(others), k) for k in (0, 1, 3, 4)]
                for j in range(len(others)):
                    for k in (0, 1, 3, 4):
                        r = np.full(len(others), 2)
                        r[j] = k
                        rows.append(r)
                combos = np.array(rows)
            U = np.full((combos.shape[0], d), 0.5)
            if others:
                U[:, others] = lv[combos]
            res = []
            for q in (0.0, 0.5, 1.0):
                Uq = U.copy()
                Uq[:, i] = q
                X = self._inv_safe(Uq).T  # (d, k)
                res.append((X, self._fwd(X)[i], self._pdf(X, i)))
            (x_lo, f_lo, p_lo), (_, _, p_mid), (x_hi, f_hi, p_hi) = res
            lo = float(np.nanmin(x_lo[i])) if np.isfinite(x_lo[i]).any() else float(self._bounds[0][i])
            hi = float(np.nanmax(x_hi[i])) if np.isfinite(x_hi[i]).any() else float(self._bounds[1][i])
            # At a bounded end the CDF is 0 (lower) or 1 (upper) up to rounding (~1e-16);
            # chaospy's finite bound of an unbounded tail leaves a tail mass there (~1e-16
            # for a normal at 8.2 sigma, more for heavier tails) with a density that has
            # fallen to ~0 but is positive. A tail is seen when the tail mass is clearly
            # positive, or positive with such a vanishing density. CDF values of exactly 0
            # or 1 (degenerate conditionings) are ignored.
            tail_lo = f_lo
            tail_hi = 1.0 - f_hi
            for tail, dens, side in ((tail_lo, p_lo, "lo"), (tail_hi, p_hi, "hi")):
                inside = (tail > 0.0) & (tail < 1.0)
                seen = np.any(inside & (tail > 1e-15)) or np.any(
                    inside & (dens > 0) & (dens < 1e-10 * p_mid))
                if seen and side == "lo":
                    lo = -math.inf
                elif seen:
                    hi = math.inf
            out.append((lo, hi))
        return out

    def series_specs(self) -> dict[str, dict[str, Any]]:
        """``{name: {"dim", "grid", "units"}}`` with the grids resolved (drillstring: from the model)."""
        specs = {k: dict(v) for k, v in self._series_specs.items()}
        missing = [k for k, v in specs.items() if v.get("grid") is None]
        if missing:
            cls = self.model_class()
            try:
                grid = np.asarray(cls.series_grid(dict(self.simulation)), dtype=float)
            except Exception as exc:
                raise _fail(self.name, f"cannot get the series time grid from {DRILLSTRING_MODEL}."
                            f"series_grid(simulation): {type(exc).__name__}: {exc}") from None
            if grid.ndim != 1 or grid.size == 0:
                raise _fail(self.name, f"{DRILLSTRING_MODEL}.series_grid(simulation) must return a non-empty 1-d array")
            for k in missing:
                specs[k]["grid"] = grid
        grids: dict[str, np.ndarray] = {}
        for k, v in specs.items():
            g = grids.setdefault(v["dim"], v["grid"])
            if g.shape != v["grid"].shape or not np.array_equal(g, v["grid"]):
                raise _fail(self.name, f"series {k!r}: its grid differs from another series on dim {v['dim']!r}; "
                            "series that share a dim must share the grid")
        return specs

    def model_class(self):
        """The drillstring model class (imported lazily), or the custom model object."""
        if self.model is not None:
            return self.model
        try:
            from uqdrill.model import DrillstringModel
        except ImportError as exc:
            raise _fail(self.name, f"the drillstring model {DRILLSTRING_MODEL} is not available "
                        f"({type(exc).__name__}: {exc}); pass model=callable for a custom model") from None
        return DrillstringModel

    def model_qoi_names(self) -> tuple[str, ...] | None:
        """Quantity names the model declares (None for a custom model that declares none)."""
        obj = self.model_class()
        names = getattr(obj, "qoi_names", None)
        return tuple(names) if names is not None else None

    def qoi_names(self) -> tuple[str, ...]:
        """The kept scalar quantities (resolved default)."""
        if self.qois is not None:
            return tuple(self.qois)
        declared = self.model_qoi_names()
        if declared is None:
            raise _fail(self.name, "qois=[...] is required for a custom model that does not declare qoi_names")
        return declared

    def output_units(self) -> dict[str, str]:
        units = dict(PARAMETER_UNITS) if self.model is None else {}
        units.update(dict(getattr(self.model_class(), "units", None) or {}))
        for k, spec in self._series_specs.items():
            if spec.get("units"):
                units[k] = str(spec["units"])
        units.update(self.units)
        return units

    def validate(self) -> "Study":
        """Checks that need the model class (called by `run` before any work); returns self."""
        declared = self.model_qoi_names()
        if self.qois is None and declared is None:
            raise _fail(self.name, "qois=[...] is required for a custom model that does not declare qoi_names")
        if declared is not None and self.qois is not None:
            for k in self.qois:
                if k not in declared:
                    raise _fail(self.name, f"unknown quantity of interest {k!r}{_suggest(k, declared)}; "
                                f"the model provides: {', '.join(declared)}")
        obj = self.model_class()
        if self.model is None and hasattr(obj, "series_grid"):
            # the drillstring model checks its simulation settings here, before any work
            try:
                obj.series_grid(dict(self.simulation))
            except (ValueError, TypeError) as exc:
                raise _fail(self.name, f"simulation settings: {exc}") from None
        series_declared = getattr(obj, "series_names", None)
        if series_declared is not None:
            for k in self._series_specs:
                if k not in series_declared:
                    raise _fail(self.name, f"unknown series {k!r}{_suggest(k, series_declared)}; "
                                f"the model provides: {', '.join(series_declared)}")
        for k in self.qoi_names():
            if k in self.input_names or k in self._series_specs:
                raise _fail(self.name, f"quantity name {k!r} clashes with an input or series name")
        self.series_specs()
        object.__setattr__(self, "_validated", True)
        return self

    def replace(self, **changes: Any) -> "Study":
        """A copy with some fields changed (validated again)."""
        return dataclasses.replace(self, **changes)

    # ------------------------------------------------------------ serialisation
    def _model_identity(self) -> dict[str, str]:
        if self.model is None:
            return {"qualname": DRILLSTRING_MODEL, "source_sha256": ""}
        return _callable_identity(self.model)

    def _random_dict(self) -> list[dict[str, Any]]:
        supports = self.supports()
        out = []
        i = 0
        for keys, dist in self._components:
            out.append({
                "names": list(keys),
                "distribution": repr(dist),
                "support": [[_fmt_num(a), _fmt_num(b)] for a, b in supports[i:i + len(keys)]],
            })
            i += len(keys)
        return out

    def _fingerprint(self) -> list[str]:
        if not self._groups:
            return []
        d = len(self.input_names)
        # k x d grid: rotate the fixed probabilities so the components differ
        u = np.array([[_FINGERPRINT_U[(j + 3 * i) % len(_FINGERPRINT_U)] for i in range(d)]
                      for j in range(len(_FINGERPRINT_U))])
        x = self.inv(u)
        return [f"{v:.10g}" for v in x.ravel()]

    def _series_dict(self, resolved: bool) -> dict[str, Any]:
        specs = self.series_specs() if resolved else self._series_specs
        out = {}
        for k, v in specs.items():
            g = v.get("grid")
            out[k] = {"dim": v["dim"], "grid": None if g is None else [float(x) for x in g]}
            if v.get("units"):
                out[k]["units"] = v["units"]
        return out

    def identity(self) -> dict[str, Any]:
        """The parts of the study that define the inputs and the model (hashed)."""
        return {
            "model": self._model_identity(),
            "preset": self.preset if self.model is None else None,
            "base": self.base,
            "input_names": list(self.input_names),
            "random": [{"names": c["names"], "distribution": c["distribution"]} for c in self._random_dict()],
            "random_fingerprint": self._fingerprint(),
            "rule": self.rule,
            "n_replicates": self.n_replicates,
            "seed": self.seed,
            "simulation": self.simulation,
            # as declared: "all the model provides" stays the same study when the model
            # gains a quantity (the store keeps the list it was created with)
            "qois": list(self.qois) if self.qois is not None else "model default",
            "series": self._series_dict(resolved=False),
        }

    @property
    def hash(self) -> str:
        """sha256 of the canonical JSON of `identity()` (name, n_samples, description excluded)."""
        blob = json.dumps(self.identity(), sort_keys=True, separators=(",", ":"))
        return hashlib.sha256(blob.encode()).hexdigest()

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready description of the study (stored in the store attrs)."""
        return {
            "name": self.name,
            "description": self.description,
            "model": self._model_identity()["qualname"],
            "model_source_sha256": self._model_identity()["source_sha256"],
            "preset": self.preset if self.model is None else None,
            "base": self.base,
            "random": self._random_dict(),
            "input_names": list(self.input_names),
            "rule": self.rule,
            "n_samples": self.n_samples,
            "n_replicates": self.n_replicates,
            "seed": self.seed,
            "qois": list(self.qoi_names()),
            "series": self._series_dict(resolved=True),
            "simulation": self.simulation,
            "units": dict(self.units),
        }

    def to_json(self, indent: int | None = 2) -> str:
        return json.dumps(self.to_dict(), indent=indent, sort_keys=False)

    def summary(self) -> str:
        lines = [f"study {self.name!r}: {self.n_samples} samples, rule {self.rule!r}"
                 + (f" ({self.n_replicates} replicates)" if self.n_replicates else "")
                 + f", seed {self.seed}",
                 "  model: " + self._model_identity()["qualname"]]
        for c in self._random_dict():
            lines.append(f"  random {', '.join(c['names'])}: {c['distribution']}")
        return "\n".join(lines)

    def __repr__(self) -> str:
        return (f"Study(name={self.name!r}, model={self._model_identity()['qualname']}, "
                f"inputs={list(self.input_names)}, rule={self.rule!r}, n_samples={self.n_samples}, seed={self.seed})")


# ---------------------------------------------------------------- study files
_loaded_counter = itertools.count()


def load_study(path: str | Path) -> Study:
    """Execute a study script and return its module-level ``study`` (validated).

    Errors (missing file, syntax error, exception while running the script, missing or
    wrong ``study``, invalid study) raise FileNotFoundError / ValueError naming the file and line.
    """
    import importlib.util

    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"study file {str(path)!r} does not exist")
    source = path.read_text()
    try:
        code = compile(source, str(path), "exec")
    except SyntaxError as exc:
        line = (exc.text or "").rstrip("\n")
        caret = ""
        if line and exc.offset:
            caret = "\n    " + " " * (max(exc.offset, 1) - 1) + "^"
        raise ValueError(f"{path}:{exc.lineno}: syntax error in study file: {exc.msg}"
                         + (f"\n    {line}{caret}" if line else "")) from None
    modname = f"uqdrill_study_{re.sub(r'[^A-Za-z0-9_]', '_', path.stem)}_{next(_loaded_counter)}"
    spec = importlib.util.spec_from_loader(modname, loader=None, origin=str(path))
    module = importlib.util.module_from_spec(spec)
    module.__file__ = str(path)
    sys.modules[modname] = module
    try:
        import cloudpickle

        # functions and classes of the study file travel to the workers by value
        cloudpickle.register_pickle_by_value(module)
    except (ImportError, ValueError):  # pragma: no cover
        pass
    try:
        exec(code, module.__dict__)
    except Exception as exc:
        lineno = None
        for frame in traceback.extract_tb(exc.__traceback__):
            if frame.filename == str(path):
                lineno = frame.lineno
        where = f"{path}:{lineno}" if lineno else str(path)
        raise ValueError(f"{where}: error in study file: {type(exc).__name__}: {exc}") from None
    study = module.__dict__.get("study")
    if study is None:
        raise ValueError(f"{path}: the study file must define a module-level `study = Study(...)`")
    if not isinstance(study, Study):
        raise ValueError(f"{path}: `study` is a {type(study).__name__}, not a uqdrill.study.Study")
    try:
        study.validate()
    except ValueError as exc:
        raise ValueError(f"{path}: {exc}") from None
    object.__setattr__(study, "_source_file", str(path.resolve()))
    return study
