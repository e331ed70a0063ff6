"""The types of the statistic catalogue (:mod:`uqdrill.stats.catalogue`): a reported :class:`Statistic`,
its :class:`Unit` rule, an HTML :class:`Cell`, and the :class:`Sample` a statistic is computed from."""

from __future__ import annotations

import enum
from dataclasses import dataclass, field
from typing import Any, Callable, Mapping

import numpy as np

__all__ = ["Unit", "Cell", "Sample", "Statistic", "TABLES"]


class Unit(enum.Enum):
    """The unit of a statistic's value: the quantity's own, none, or a fraction shown as a percentage."""

    SAME = "same unit as the quantity"
    DIMENSIONLESS = "dimensionless"
    PERCENT = "percent"


@dataclass(frozen=True)
class Cell:
    """One column of an HTML table of the statistics section: its header (``{lvl}`` is replaced by the
    level, "95 %", and ``{target}`` by the precision target in %) and its cell, ``render(d, h)`` with ``d``
    the quantity's describe dict in display units and ``h`` the report's markup helpers."""

    header: str
    render: Callable[[Mapping[str, Any], Any], str]


#: the tables of the HTML statistics section a statistic's cells may go in
TABLES = ("statistics", "convergence")


def _f(v):
    """float or None (for JSON)."""
    if v is None:
        return None
    v = float(v)
    return v if np.isfinite(v) else (None if np.isnan(v) else v)


@dataclass
class Sample:
    """What the statistics of one quantity are computed from (built by :func:`~uqdrill.stats.describe`):
    the ok finite values ``v`` in realisation order (their indices ``idx``), the store ``ds``, its
    accounting ``acc`` and sampling ``info``, the replicate ids ``rep`` of a QMC store, the interval of
    the mean ``ci`` valid for the rule, the pooled CLT interval ``clt``, the std ``sd`` and mean ``m``,
    and the options of ``describe``."""

    ds: Any
    name: str
    v: np.ndarray
    idx: np.ndarray
    acc: Mapping[str, Any]
    info: Mapping[str, Any]
    count: bool
    qmc: bool
    rep: np.ndarray | None
    ci: Any
    clt: Any
    sd: float
    m: float
    level: float
    target_rel_error: float
    quantiles: tuple[float, ...]
    thresholds: list[float] | None
    bootstrap: bool
    n_resamples: int
    seed: int

    @property
    def n(self) -> int:
        return int(self.v.size)

    def replicated(self, d: Mapping[str, Any]) -> bool:
        """A QMC store with at least 2 replicates (intervals over the replicates)."""
        return self.qmc and self.rep is not None and d.get("n_replicates", 0) >= 2


@dataclass(frozen=True)
class Statistic:
    """One reported statistic of a scalar quantity (see the module docstring)."""

    name: str
    label: str  #: what it is, in words (the glossary of the statistics)
    unit: Unit
    #: ``compute(sample, d)`` -> the keys it adds to the describe dict ``d`` (which holds the entries before it)
    compute: Callable[[Sample, Mapping[str, Any]], Mapping[str, Any]]
    #: keys of the describe dict in the quantity's unit (multiplied by the display factor)
    scaled: tuple[str, ...] = ()
    #: ``to_display(d, factor)``: scale nested values in place (lists, dicts), beside ``scaled``
    to_display: Callable[[dict, float], None] | None = None
    #: summary.csv columns, each the describe key of the same name
    csv: tuple[str, ...] = ()
    #: ``csv_row(d)`` -> {column: value}: columns not taken by name from ``d`` (families, nested values)
    csv_row: Callable[[Mapping[str, Any]], Mapping[str, Any]] | None = None
    #: ``(table, Cell)`` pairs: its columns in the HTML statistics or convergence table
    html: tuple[tuple[str, Cell], ...] = ()
    #: ``block(qs, s, h)`` -> HTML of its own block in the statistics section ("" when nothing to show)
    block: Callable[[Mapping[str, Any], Mapping[str, Any], Any], str] | None = None
    doc: str = field(default="", compare=False)

    def row(self, d: Mapping[str, Any]) -> dict[str, Any]:
        """Its summary.csv columns for the describe dict ``d``."""
        out = {c: d.get(c) for c in self.csv}
        if self.csv_row is not None:
            out.update(self.csv_row(d))
        return out

    @property
    def in_html(self) -> bool:
        return bool(self.html) or self.block is not None

    def display(self, d: dict, factor: float) -> None:
        """Convert ``d``'s values of this statistic to the display unit (in place)."""
        for k in self.scaled:
            if k in d:
                d[k] = _scale(d[k], factor)
        if self.to_display is not None:
            self.to_display(d, factor)


def _scale(x: Any, f: float) -> Any:
    return x * f if isinstance(x, (int, float)) and not isinstance(x, bool) else x
