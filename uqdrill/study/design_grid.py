"""The design grid of a robust optimisation study (``Study(design=..., design_grid=...)``).

:func:`declare_design` turns the declared design variables, points per variable, objective and
constraints into a :class:`DesignGrid`: the bounds in SI, the tensor grid of design points (bounds
included) as the store's :class:`~uqdrill.store.schema.DesignLayout`, and the optimisation
problem (:class:`uqdrill.stats.problem.Problem`). Its errors are ValueErrors that the
`Study` prefixes with its name. docs/optimisation.md.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Callable, Mapping, Sequence

import numpy as np

from uqdrill.store.schema import META_VARIABLES, VARIABLE_NAME, DesignLayout, Rule
from uqdrill.units import parse_value

__all__ = ["DEFAULT_DESIGN_GRID", "DesignGrid", "declare_design"]

#: default points per design variable of the design grid
DEFAULT_DESIGN_GRID = 5


@dataclass(frozen=True)
class DesignGrid:
    """The normal form of a study's design variables: ``bounds`` ``{name: [lower, upper]}`` (SI),
    ``sizes`` ``{name: points}``, the optimisation ``problem`` and the store's ``layout``."""

    bounds: dict[str, list[float]]
    sizes: dict[str, int]
    problem: Any
    layout: DesignLayout

    @property
    def n_points(self) -> int:
        return self.layout.n_points

    def summary(self, n_samples: int) -> str:
        lay = self.layout
        return (f"  design: {', '.join(f'{k} in [{lo:g}, {hi:g}]' for k, (lo, hi) in self.bounds.items())}, "
                f"{' x '.join(map(str, lay.shape))} grid = {lay.n_points} points, "
                f"{n_samples // lay.n_points} samples each (common random numbers)")


def _bounds(k: str, b: Any, unit: str | None) -> list[float]:
    """``design[k]`` -> ``[lower, upper]`` (unit-qualified strings converted to ``unit``), checked."""
    if (isinstance(b, (str, bytes)) or not isinstance(b, (Sequence, np.ndarray)) or len(b) != 2):
        raise ValueError(f"design[{k!r}] = {b!r} must be a pair (lower, upper) in SI units")
    try:
        lo, hi = (parse_value(x, unit, what=f"design[{k!r}]") if isinstance(x, str)
                  else float(x) for x in (b[0], b[1]))
    except ValueError as exc:
        if "unit" in str(exc) or "convert" in str(exc):
            raise ValueError(str(exc)) from None
        raise ValueError(f"design[{k!r}] = {b!r} must be a pair of numbers (lower, upper)") from None
    except TypeError:
        raise ValueError(f"design[{k!r}] = {b!r} must be a pair of numbers (lower, upper)") from None
    if not (math.isfinite(lo) and math.isfinite(hi)):
        raise ValueError(f"design[{k!r}] = ({lo!r}, {hi!r}): the bounds must be finite numbers")
    if not lo < hi:
        raise ValueError(f"design[{k!r}] = ({lo!r}, {hi!r}): the bounds are reversed or equal; the "
                         f"allowed range is lower < upper")
    return [lo, hi]


def _sizes(design_grid: Any, names: Sequence[str]) -> dict[str, int]:
    """``design_grid`` (an int, a ``{name: int}`` or None) -> points per design variable, checked."""
    grid = DEFAULT_DESIGN_GRID if design_grid is None else design_grid
    if isinstance(grid, Mapping):
        unknown = sorted(set(map(str, grid)) - set(names))
        if unknown:
            raise ValueError(f"design_grid: unknown design variable(s) {unknown}; the design variables are "
                             f"{', '.join(names)}")
        sizes = {k: grid.get(k, DEFAULT_DESIGN_GRID) for k in names}
    else:
        sizes = {k: grid for k in names}
    for k, m in sizes.items():
        if isinstance(m, bool) or not isinstance(m, (int, np.integer)) or m < 2:
            raise ValueError(f"design_grid[{k!r}] = {m!r} must be an integer >= 2 (points per design variable, "
                             "bounds included)")
    return {k: int(m) for k, m in sizes.items()}


def declare_design(design: Any, design_grid: Any, objective: Any, constraints: Any, *, rule: str,
                   input_names: Sequence[str], base: Mapping[str, Any], input_units: Callable[[], Mapping[str, str]],
                   check_design: Callable[[dict], None], qois: Sequence[str] | None) -> DesignGrid | None:
    """The design grid of a study, or None without design variables (then ``design_grid``,
    ``objective`` and ``constraints`` must not be given). ``input_units()``: the stored unit of each
    input (bounds given as strings with units are converted to it); ``check_design``: the model
    adapter's check of the bounds; ``qois``: the declared quantities (None: the model's default)."""
    if design is None or (isinstance(design, Mapping) and not design):
        for k, v in (("design_grid", design_grid), ("objective", objective)):
            if v is not None:
                raise ValueError(f"{k} is given but no design variables: declare design={{name: (lower, "
                                 "upper)}} (docs/optimisation.md)")
        if constraints:
            raise ValueError("constraints are given but no design variables: declare design={name: (lower, "
                             "upper)} (docs/optimisation.md)")
        return None
    if not isinstance(design, Mapping):
        raise ValueError(f"design must be a dict {{name: (lower, upper)}} in SI units, got {design!r}")
    if rule == Rule.SALTELLI:
        raise ValueError("design variables cannot be combined with the 'saltelli' sensitivity design; run the "
                         "sensitivity study at a fixed design (base=...) instead")
    norm: dict[str, list[float]] = {}
    units = input_units()
    for k, b in design.items():
        if not isinstance(k, str) or not VARIABLE_NAME.match(k):
            raise ValueError(f"design variable name {k!r} is not a valid identifier")
        if k in META_VARIABLES:
            raise ValueError(f"design variable name {k!r} is reserved (a store variable)")
        if k in input_names or k in base:
            where = "random" if k in input_names else "base"
            raise ValueError(f"design variable {k!r} is also in {where}; a name is a design variable, a random "
                             "input or a fixed value, not two of them")
        norm[k] = _bounds(k, b, units.get(k))
    check_design(norm)
    sizes = _sizes(design_grid, list(norm))
    from uqdrill.stats.problem import Problem

    problem = Problem.from_spec(objective, constraints)
    if qois is not None:
        problem.check_quantities(list(qois))
    pd = problem.to_dict()
    axes = [np.linspace(lo, hi, sizes[k]) for k, (lo, hi) in norm.items()]
    pts = np.stack([g.ravel() for g in np.meshgrid(*axes, indexing="ij")], axis=1)
    layout = DesignLayout(names=tuple(norm), bounds=tuple(tuple(b) for b in norm.values()),
                          shape=tuple(sizes.values()), points=pts, problem=pd)
    return DesignGrid(bounds=norm, sizes=sizes, problem=problem, layout=layout)
