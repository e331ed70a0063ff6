"""The declaration of a robust optimisation problem: objective, constraints and their statistics.

``Study(objective=..., constraints=[...])`` (docs/optimisation.md) declares the problem as plain
dicts; :meth:`Problem.from_spec` checks and normalises them (a ValueError naming the field), and
:meth:`Problem.to_dict` gives the normal form that the store keeps. A :class:`Statistic` is one
of :data:`STATISTICS` of one quantity with its parameters, and computes itself at every design
point from the matrix ``Q[sample, design point]`` (:meth:`Statistic.columns`); a
:class:`Constraint` bounds one. The solver is :mod:`uqdrill.stats.optimisation`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Mapping, Sequence

import numpy as np

__all__ = ["STATISTICS", "SENSES", "Statistic", "Constraint", "Problem", "problem_of"]

#: statistic name -> (its parameters with defaults, description)
STATISTICS: dict[str, tuple[dict[str, Any], str]] = {
    "mean": ({}, "E[Q]"),
    "std": ({}, "standard deviation of Q"),
    "mean_minus_k_std": ({"k": 1.0}, "E[Q] - k std(Q) (a robust objective to maximise)"),
    "mean_plus_k_std": ({"k": 1.0}, "E[Q] + k std(Q) (a robust objective to minimise)"),
    "quantile": ({"q": 0.1}, "the q-quantile of Q"),
    "exceedance": ({"threshold": None}, "P(Q > threshold), a probability of exceedance"),
}
SENSES = ("max", "min")


def _fail(where: str, msg: str) -> ValueError:
    return ValueError(f"{where}: {msg}")


def _number(where: str, key: str, v: Any) -> float:
    if isinstance(v, bool) or not isinstance(v, (int, float, np.integer, np.floating)) or not math.isfinite(float(v)):
        raise _fail(where, f"{key} = {v!r} must be a finite number")
    return float(v)


@dataclass(frozen=True)
class Statistic:
    """A statistic of one quantity: ``name`` in :data:`STATISTICS` and its parameters."""

    quantity: str
    name: str = "mean"
    params: Mapping[str, float] = field(default_factory=dict)

    @classmethod
    def from_spec(cls, spec: Mapping[str, Any], where: str, extra: Sequence[str] = ()) -> "Statistic":
        if not isinstance(spec, Mapping):
            raise _fail(where, f"must be a dict with keys 'quantity', 'statistic' (one of "
                        f"{', '.join(STATISTICS)}) and its parameters, got {spec!r}")
        q = spec.get("quantity")
        if not isinstance(q, str) or not q:
            raise _fail(where, f"'quantity' = {q!r} must name a kept quantity of interest")
        name = spec.get("statistic", "mean")
        if name not in STATISTICS:
            raise _fail(where, f"unknown statistic {name!r}; allowed: {', '.join(STATISTICS)}")
        defaults = STATISTICS[name][0]
        allowed = {"quantity", "statistic", *defaults, *extra}
        unknown = sorted(set(map(str, spec)) - allowed)
        if unknown:
            raise _fail(where, f"unknown key(s) {unknown} for statistic {name!r}; "
                        f"allowed: {', '.join(sorted(allowed))}")
        params = {}
        for k, dv in defaults.items():
            v = spec.get(k, dv)
            if v is None:
                raise _fail(where, f"statistic {name!r} needs {k!r} (a number)")
            params[k] = _number(where, k, v)
        if name == "quantile" and not 0.0 < params["q"] < 1.0:
            raise _fail(where, f"q = {params['q']!r} must be in (0, 1)")
        if name in ("mean_minus_k_std", "mean_plus_k_std") and params["k"] < 0:
            raise _fail(where, f"k = {params['k']!r} must be >= 0")
        return cls(q, name, params)

    def to_dict(self) -> dict[str, Any]:
        return {"quantity": self.quantity, "statistic": self.name, **dict(self.params)}

    @property
    def is_probability(self) -> bool:
        return self.name == "exceedance"

    def label(self) -> str:
        p = self.params
        if self.name == "mean":
            return f"E[{self.quantity}]"
        if self.name == "std":
            return f"std[{self.quantity}]"
        if self.name == "mean_minus_k_std":
            return f"E[{self.quantity}] - {p['k']:g} std"
        if self.name == "mean_plus_k_std":
            return f"E[{self.quantity}] + {p['k']:g} std"
        if self.name == "quantile":
            return f"q{p['q']:g}[{self.quantity}]"
        return f"P({self.quantity} > {p['threshold']:g})"

    def columns(self, Q: np.ndarray) -> np.ndarray:
        """The statistic at every design point: ``Q`` (n, D) with NaN where missing -> (D,).
        Also (B, n, D) -> (B, D) (the bootstrap resamples at once)."""
        ok = np.isfinite(Q)
        cnt = ok.sum(axis=-2)
        with np.errstate(invalid="ignore", divide="ignore"):
            if self.name == "exceedance":
                hit = np.where(ok, Q > self.params["threshold"], False).sum(axis=-2)
                return np.where(cnt > 0, hit / np.maximum(cnt, 1), np.nan)
            if self.name == "quantile":
                return np.nanquantile(Q, self.params["q"], axis=-2)
            z = np.where(ok, Q, 0.0)
            mean = z.sum(axis=-2) / cnt
            if self.name == "mean":
                return np.where(cnt > 0, mean, np.nan)
            dev = np.where(ok, Q - np.expand_dims(mean, -2), 0.0)
            std = np.sqrt((dev * dev).sum(axis=-2) / (cnt - 1))
            std = np.where(cnt > 1, std, np.nan)
            if self.name == "std":
                return std
            k = self.params["k"]
            return mean - k * std if self.name == "mean_minus_k_std" else mean + k * std


@dataclass(frozen=True)
class Constraint:
    """``lower <= statistic <= upper`` (either bound may be None)."""

    statistic: Statistic
    lower: float | None = None
    upper: float | None = None

    def to_dict(self) -> dict[str, Any]:
        return {**self.statistic.to_dict(), **({"lower": self.lower} if self.lower is not None else {}),
                **({"upper": self.upper} if self.upper is not None else {})}

    def label(self) -> str:
        s = self.statistic.label()
        if self.lower is not None and self.upper is not None:
            return f"{self.lower:g} <= {s} <= {self.upper:g}"
        return f"{s} <= {self.upper:g}" if self.upper is not None else f"{s} >= {self.lower:g}"

    def slack(self, value):
        """>= 0 where satisfied: min(upper - value, value - lower)."""
        out = np.inf
        if self.upper is not None:
            out = np.minimum(out, self.upper - value)
        if self.lower is not None:
            out = np.minimum(out, value - self.lower)
        return out


@dataclass(frozen=True)
class Problem:
    """The optimisation problem: an objective statistic to maximise or minimise, and constraints."""

    objective: Statistic
    sense: str = "max"
    constraints: tuple[Constraint, ...] = ()

    @classmethod
    def from_spec(cls, objective: Mapping[str, Any] | None, constraints: Sequence[Mapping[str, Any]] | None = None
                  ) -> "Problem":
        """Check and normalise ``Study(objective=..., constraints=[...])``: ValueError naming the field."""
        if objective is None:
            raise _fail("objective", "a design study needs an objective, e.g. {'quantity': 'rop', "
                        "'statistic': 'mean', 'sense': 'max'}")
        obj = Statistic.from_spec(objective, "objective", extra=("sense",))
        sense = objective.get("sense", "max")
        if sense not in SENSES:
            raise _fail("objective", f"sense = {sense!r} must be 'max' or 'min'")
        if constraints is None:
            constraints = ()
        if isinstance(constraints, Mapping) or isinstance(constraints, str):
            raise _fail("constraints", "must be a list of dicts (one per constraint)")
        out = []
        for j, c in enumerate(constraints):
            where = f"constraints[{j}]"
            st = Statistic.from_spec(c, where, extra=("lower", "upper"))
            lo = c.get("lower")
            hi = c.get("upper")
            lo = None if lo is None else _number(where, "lower", lo)
            hi = None if hi is None else _number(where, "upper", hi)
            if lo is None and hi is None:
                raise _fail(where, "give a bound: 'upper' and/or 'lower'")
            if lo is not None and hi is not None and lo > hi:
                raise _fail(where, f"lower = {lo!r} > upper = {hi!r}")
            if st.is_probability:
                for k, v in (("lower", lo), ("upper", hi)):
                    if v is not None and not 0.0 <= v <= 1.0:
                        raise _fail(where, f"{k} = {v!r} bounds a probability (statistic 'exceedance'): it must "
                                    "be in [0, 1]")
            out.append(Constraint(st, lo, hi))
        return cls(obj, str(sense), tuple(out))

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> "Problem":
        obj = dict(d["objective"])
        return cls.from_spec(obj, d.get("constraints") or ())

    def to_dict(self) -> dict[str, Any]:
        return {"objective": {**self.objective.to_dict(), "sense": self.sense},
                "constraints": [c.to_dict() for c in self.constraints]}

    def quantities(self) -> list[str]:
        return list(dict.fromkeys([self.objective.quantity, *(c.statistic.quantity for c in self.constraints)]))

    def check_quantities(self, known: Sequence[str]) -> None:
        for where, st in [("objective", self.objective)] + [(f"constraints[{j}]", c.statistic)
                                                             for j, c in enumerate(self.constraints)]:
            if st.quantity not in known:
                raise _fail(where, f"unknown quantity {st.quantity!r}; the kept quantities are: {', '.join(known)}")


def problem_of(ds, problem: Problem | Mapping[str, Any] | None) -> Problem:
    """``problem`` as a :class:`Problem` (a Problem, or its dict), or the one a design store declares (None)."""
    from uqdrill.store import reader

    if isinstance(problem, Problem):
        return problem
    if problem is None:
        info = reader.design_info(ds)
        if not info.get("objective"):
            raise ValueError("the design store declares no objective; pass problem=Problem.from_spec(...)")
        return Problem.from_spec(info["objective"], info.get("constraints") or ())
    return Problem.from_dict(problem)
