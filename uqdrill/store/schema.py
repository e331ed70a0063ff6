"""The store contract in one place: dimensions, statuses, rules, meta variables, attributes.

Everything that writes a study store (:mod:`uqdrill.store.writer`, the synthetic writer of
the tests) and everything that reads one (:mod:`uqdrill.store.reader`, the statistics,
the report) takes its names from here; docs/store-format.md describes the same contract
in prose. A new coordinate of the store (say a ``design`` dimension) is declared here
first, as is a new meta variable; a new sampling rule is declared in :mod:`uqdrill.store.rules`.

This module imports only the standard library, NumPy and :mod:`uqdrill.store.rules`.
"""

from __future__ import annotations

import enum
import json
import re
from dataclasses import dataclass, field
from typing import Any, Mapping

import numpy as np

from .rules import QMC_RULES, RULES, Rule, is_qmc  # noqa: F401  (the rules are declared in rules.py)

__all__ = [
    "FORMAT_VERSION",
    "LOCK_GROUP",
    "REALIZATION",
    "Status",
    "Rule",
    "RULES",
    "QMC_RULES",
    "is_qmc",
    "Role",
    "MetaVariable",
    "META",
    "SALTELLI_META",
    "SaltelliLayout",
    "DESIGN_META",
    "DesignLayout",
    "REPLICATE_META",
    "ReplicateLayout",
    "META_VARIABLES",
    "VARIABLE_NAME",
    "Attr",
    "json_attr",
    "SeriesLayout",
    "Layout",
]

#: Attribute ``uqdrill_store_format`` of every store written by this version. Format 2: every
#: chunk carries a CRC-32C checksum and is written even when it equals the fill value; stores
#: of format 1 are read, resumed and extended as they are (docs/store-format.md).
FORMAT_VERSION = 2

#: The group inside a store that holds its lock while a driver writes it (:mod:`uqdrill.store.lock`).
LOCK_GROUP = "uqdrill_lock"

#: The dimension along which realisations are stored (coordinate int64 0..N-1).
REALIZATION = "realization"


class Status(enum.IntEnum):
    """Value of the ``status`` variable (int8). It is the truth: a value counts only where ok."""

    PENDING = 0
    OK = 1
    FAILED = 2

    @property
    def label(self) -> str:
        return self.name.lower()


class Role(enum.StrEnum):
    """``attrs["role"]`` of every data variable."""

    INPUT = "input"
    QOI = "qoi"
    SERIES = "series"
    META = "meta"
    #: the value of a design variable (optimisation studies): a column of the row, like an input
    DESIGN = "design"


@dataclass(frozen=True)
class MetaVariable:
    """A per-realisation variable the runner keeps beside inputs and results.

    ``initial`` says what a new row holds: ``"result"`` (float, left unwritten: reads as
    the fill value NaN until a result arrives), ``"sample"`` (taken from the input sample:
    ``replicate``, ``sample_block``) or a constant of ``dtype``.
    """

    name: str
    dtype: str  # numpy dtype; "str" for variable-length strings
    initial: Any
    attrs: Mapping[str, Any] = field(default_factory=dict)
    #: for ``initial == "sample"``: the attribute of the input sample holding the new rows
    sample_field: str | None = None

    @property
    def is_result(self) -> bool:
        return self.initial == "result"

    def full(self, n: int, value: Any = None) -> np.ndarray:
        """``n`` rows of this variable holding ``value`` (default: its constant initial value)."""
        v = self.initial if value is None else value
        if self.dtype == "str":
            return np.full(n, v, dtype=object)
        return np.full(n, v, dtype=self.dtype)

    def new_rows(self, n: int, sample) -> np.ndarray:
        """The ``n`` rows a new block of ``sample`` (rows of the input sample, at creation or on an
        extension) gives this variable, which is not a result: the sample's ``sample_field``, or
        the constant initial value."""
        if self.initial == "sample":
            return np.asarray(getattr(sample, self.sample_field), dtype=self.dtype)
        return self.full(n)


_FINISHED_UNITS = "seconds since 1970-01-01T00:00:00"

#: The meta variables, in store order. Results are written for ``status`` last.
META: tuple[MetaVariable, ...] = (
    MetaVariable("status", "int8", int(Status.PENDING), {
        "role": Role.META.value, "long_name": "realisation status",
        "flag_values": [int(s) for s in Status], "flag_meanings": " ".join(s.label for s in Status)}),
    MetaVariable("error", "str", "", {
        "role": Role.META.value,
        "long_name": "error of a failed realisation: first line 'Type: message', then a shortened traceback"}),
    MetaVariable("warning", "str", "", {
        "role": Role.META.value,
        "long_name": "warnings of a realisation that finished ok: one 'name: message' per line "
                     "(e.g. energy_residual_exceeds_bound); empty when none"}),
    MetaVariable("wall_time", "float64", "result", {
        "role": Role.META.value, "units": "s", "long_name": "seconds spent in the model call"}),
    MetaVariable("worker", "str", "", {
        "role": Role.META.value, "long_name": "address of the worker that ran the realisation"}),
    MetaVariable("environment", "str", "", {
        "role": Role.META.value,
        "long_name": "kind of machine and library set that computed the realisation: a key of attr "
                     "environments (uqdrill.store.provenance); empty for a failure recorded by the driver"}),
    MetaVariable("attempts", "int16", 0, {
        "role": Role.META.value, "long_name": "times the realisation was submitted"}),
    MetaVariable("replicate", "int32", "sample", {
        "role": Role.META.value, "long_name": "independent scrambled QMC replicate (-1: not QMC)"},
        sample_field="replicate"),
    MetaVariable("sample_block", "int32", "sample", {
        "role": Role.META.value, "long_name": "sampling block: 0 at creation, +1 per extension"},
        sample_field="block"),
    MetaVariable("finished_at", "float64", "result", {
        "role": Role.META.value, "units": _FINISHED_UNITS, "calendar": "proleptic_gregorian",
        "long_name": "time the driver received the result"}),
)

#: The meta variables of a ``saltelli`` store only (after those of `META`): which matrix of the
#: pick-freeze design a row belongs to and which base point (tuple) it is part of. Row
#: ``t * k + m`` (k = `SaltelliLayout.tuple_size`) is matrix m of base point t.
SALTELLI_META: tuple[MetaVariable, ...] = (
    MetaVariable("saltelli_matrix", "int16", "sample", {
        "role": Role.META.value,
        "long_name": "matrix of the pick-freeze design: 0 A, 1 B, 2+i AB_i (A with input i from B), "
                     "2+d+i BA_i (B with input i from A; second order only); names in attr saltelli"},
        sample_field="matrix"),
    MetaVariable("saltelli_point", "int64", "sample", {
        "role": Role.META.value,
        "long_name": "base point (pick-freeze tuple) of the row: 0, 1, ... in design order"},
        sample_field="point"),
)

#: The meta variables of a store with design variables (optimisation studies; after those of `META`):
#: which point of the design grid a row is evaluated at and which common-random-numbers sample it
#: uses. Rows are sample-major: row ``i * D + d`` (D = `DesignLayout.n_points`) is sample i at
#: design point d; its random inputs are sample i's, its random stream ``SeedSequence(seed,
#: spawn_key=(i,))``.
DESIGN_META: tuple[MetaVariable, ...] = (
    MetaVariable("design_point", "int32", "sample", {
        "role": Role.META.value,
        "long_name": "index of the design-grid point of the row (0 .. D-1; the grid is in attr design)"},
        sample_field="design_point"),
    MetaVariable("design_sample", "int64", "sample", {
        "role": Role.META.value,
        "long_name": "common-random-numbers sample of the row: its random inputs and stream are those of "
                     "sample i at every design point"},
        sample_field="design_sample"),
)
#: The meta variables of a store with replicate trajectories (``Study(replicates=R)``, R >= 2; after
#: those of `META`): rows are sample-major, row ``i * R + r`` is trajectory r of input sample i. Every
#: trajectory of a sample has the sample's inputs; its random stream is ``SeedSequence(seed,
#: spawn_key=(i, r))`` (docs/store-format.md).
REPLICATE_META: tuple[MetaVariable, ...] = (
    MetaVariable("trajectory", "int32", "sample", {
        "role": Role.META.value,
        "long_name": "replicate trajectory of the row within its input sample (0 .. R-1; R in attr replicates); "
                     "its random stream is SeedSequence(seed, spawn_key=(input_sample, trajectory))"},
        sample_field="trajectory"),
    MetaVariable("input_sample", "int64", "sample", {
        "role": Role.META.value,
        "long_name": "input sample of the row: every trajectory of a sample has the same random inputs"},
        sample_field="input_sample"),
)
META_BY_NAME: dict[str, MetaVariable] = {m.name: m for m in META + SALTELLI_META + DESIGN_META + REPLICATE_META}

#: Names no input, quantity, series or dimension of a study may take.
META_VARIABLES: tuple[str, ...] = (tuple(m.name for m in META + SALTELLI_META + DESIGN_META + REPLICATE_META)
                                   + (REALIZATION,))

#: What a variable or dimension name must look like (a Python identifier).
VARIABLE_NAME = re.compile(r"^[A-Za-z_][A-Za-z0-9_]*$")


class Attr:
    """Keys of the store's group attributes (``ds.attrs``)."""

    TITLE = "title"
    FORMAT = "uqdrill_store_format"
    STUDY = "uqdrill_study"  # JSON: the serialised Study
    STUDY_HASH = "uqdrill_study_hash"
    VERSION = "uqdrill_version"
    STUDY_NAME = "study_name"
    SEED = "seed"
    RULE = "sampling_rule"
    N_REPLICATES = "n_replicates"
    INPUT_NAMES = "input_names"  # JSON list
    QOI_NAMES = "qoi_names"  # JSON list
    SERIES_NAMES = "series_names"  # JSON list
    CHUNK_SIZE = "chunk_size"
    CREATED = "created"
    RUNS = "runs"  # JSON list: one record per `uqdrill run`
    STOPPING = "stopping"  # JSON list: the stopping-rule checks
    CODE = "uqdrill_code"  # JSON: digests of the code that produces the numbers (format 2)
    BLOCKS = "sample_blocks"  # JSON list of [start, stop] per sampling block (format 2)
    TRANSACTION = "uqdrill_transaction"  # JSON: an extension under way (absent when committed)
    SALTELLI = "saltelli"  # JSON (saltelli stores only): base rule, second order, tuple size, matrix names
    DESIGN = "design"  # JSON (stores with design variables only): variables, bounds, grid, objective, constraints
    #: JSON (stores with replicate trajectories only): R, the layout, the streams, the declared perturbation
    REPLICATES = "replicates"
    MODEL_UNCERTAINTY = "model_uncertainty"  # JSON: dispersions of the random reduced matrices (absent: none)
    #: JSON: {kind: {cpu, blas, versions, hosts}} of every machine and library set that computed rows
    ENVIRONMENTS = "environments"


def json_attr(attrs: Mapping[str, Any], key: str, default: Any = None) -> Any:
    """A JSON-encoded attribute, decoded; ``default`` when absent or unreadable."""
    raw = attrs.get(key)
    if raw is None:
        return default
    if not isinstance(raw, str):
        return raw
    try:
        return json.loads(raw)
    except (TypeError, ValueError):
        return default


@dataclass(frozen=True)
class SeriesLayout:
    """A kept 1-d output: its grid dimension and coordinate."""

    dim: str
    grid: np.ndarray


@dataclass(frozen=True)
class SaltelliLayout:
    """The pick-freeze structure of a ``saltelli`` store (attribute ``saltelli``)."""

    base: str  # "sobol" (scrambled Sobol' base points) or "random"
    second_order: bool
    input_names: tuple[str, ...]

    @property
    def tuple_size(self) -> int:
        """Rows per base point: A, B, the d AB_i (and the d BA_i with second order)."""
        d = len(self.input_names)
        return 2 + d * (2 if self.second_order else 1)

    def matrix_names(self) -> list[str]:
        """Label of each value of ``saltelli_matrix``: A, B, AB_<input> ..., BA_<input> ..."""
        names = ["A", "B"] + [f"AB_{k}" for k in self.input_names]
        return names + ([f"BA_{k}" for k in self.input_names] if self.second_order else [])

    def to_json(self) -> str:
        return json.dumps({"base": self.base, "second_order": self.second_order, "tuple_size": self.tuple_size,
                           "matrices": self.matrix_names()})


@dataclass(frozen=True)
class DesignLayout:
    """The design grid of an optimisation store (attribute ``design``): a tensor grid over the design
    variables, point d of the grid is ``points[d]``; rows are sample-major (row = i * D + d)."""

    names: tuple[str, ...]
    bounds: tuple[tuple[float, float], ...]
    shape: tuple[int, ...]  # grid points per variable
    points: np.ndarray  # (D, p): the grid, C order over `shape` (the last variable fastest)
    #: the optimisation problem as declared (objective, constraints, solver settings); not part of the
    #: store's identity: rewritten with the running study's at each run start
    problem: Mapping[str, Any] = field(default_factory=dict)

    @property
    def n_points(self) -> int:
        return int(self.points.shape[0])

    def to_json(self) -> str:
        return json.dumps({"variables": list(self.names), "bounds": [list(map(float, b)) for b in self.bounds],
                           "shape": list(self.shape), "n_points": self.n_points,
                           "points": [list(map(float, r)) for r in self.points],
                           "layout": "sample-major: row = design_sample * n_points + design_point",
                           **dict(self.problem)})


@dataclass(frozen=True)
class ReplicateLayout:
    """R replicate trajectories per input sample (attribute ``replicates``): rows are sample-major,
    row ``i * R + r`` is trajectory r of input sample i."""

    replicates: int  # R >= 2
    #: how the model makes the trajectories of a sample differ (the drillstring: a declared relative
    #: perturbation of one parameter drawn from the row's stream); {} for a model that draws from ``rng``
    perturbation: Mapping[str, Any] = field(default_factory=dict)

    def to_json(self) -> str:
        return json.dumps({"replicates": int(self.replicates),
                           "layout": "sample-major: row = input_sample * replicates + trajectory",
                           "stream": "row (i, r): numpy SeedSequence(seed, spawn_key=(i, r))",
                           "perturbation": dict(self.perturbation)})


@dataclass(frozen=True)
class Layout:
    """What a new store holds besides the meta variables, as the study layer declares it."""

    input_names: tuple[str, ...]
    qoi_names: tuple[str, ...]
    series: Mapping[str, SeriesLayout]
    units: Mapping[str, str]  # variable or dimension name -> units
    study_json: str
    study_hash: str
    study_name: str
    seed: int
    rule: str
    n_replicates: int
    code_json: str = ""  # the study's code identity (uqdrill.study.code), JSON
    saltelli: SaltelliLayout | None = None  # the pick-freeze structure of a saltelli store

    @property
    def meta(self) -> tuple[MetaVariable, ...]:
        """The meta variables of a new store of this layout."""
        return (META + (SALTELLI_META if self.saltelli is not None else ())
                + (DESIGN_META if self.design is not None else ())
                + (REPLICATE_META if self.replicates is not None else ()))
    #: JSON description of the model uncertainty (random reduced matrices); "" for none
    model_uncertainty: str = ""
    #: the design grid of an optimisation study (None: no design variables)
    design: DesignLayout | None = None
    #: the replicate trajectories (None: one trajectory per input sample)
    replicates: ReplicateLayout | None = None
    #: one line of meaning per quantity or series, as the model declares it (variable attribute ``description``)
    descriptions: Mapping[str, str] = field(default_factory=dict)

    def attrs(self, chunk: int, version: str, created: str) -> dict[str, Any]:
        """The group attributes of a new store."""
        extra = {Attr.MODEL_UNCERTAINTY: self.model_uncertainty} if self.model_uncertainty else {}
        return {
            Attr.TITLE: f"uqdrill study {self.study_name}",
            Attr.FORMAT: FORMAT_VERSION,
            Attr.STUDY: self.study_json,
            Attr.STUDY_HASH: self.study_hash,
            Attr.VERSION: version,
            Attr.STUDY_NAME: self.study_name,
            Attr.SEED: self.seed,
            Attr.RULE: self.rule,
            Attr.N_REPLICATES: self.n_replicates,
            Attr.INPUT_NAMES: json.dumps(list(self.input_names)),
            Attr.QOI_NAMES: json.dumps(list(self.qoi_names)),
            Attr.SERIES_NAMES: json.dumps(list(self.series)),
            Attr.CHUNK_SIZE: chunk,
            Attr.CREATED: created,
            Attr.RUNS: "[]",
            Attr.STOPPING: "[]",
            **({Attr.CODE: self.code_json} if self.code_json else {}),
            **({Attr.SALTELLI: self.saltelli.to_json()} if self.saltelli is not None else {}),
            **({Attr.DESIGN: self.design.to_json()} if self.design is not None else {}),
            **({Attr.REPLICATES: self.replicates.to_json()} if self.replicates is not None else {}),
            **extra,
        }
