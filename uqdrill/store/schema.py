"""The store contract in one place: dimensions, statuses, rules, meta variables, attributes.

Everything that writes a study store (:mod:`uqdrill.store.writer`, the synthetic writer of
the tests) and everything that reads one (:mod:`uqdrill.store.reader`, the statistics,
the report) takes its names from here; docs/store-format.md describes the same contract
in prose. A new coordinate of the store (say a ``design`` dimension) is declared here
first, as is a new sampling rule or a new meta variable.

This module imports only the standard library and NumPy.
"""

from __future__ import annotations

import enum
import json
import re
from dataclasses import dataclass, field
from typing import Any, Mapping

import numpy as np

__all__ = [
    "FORMAT_VERSION",
    "REALIZATION",
    "Status",
    "Rule",
    "RULES",
    "QMC_RULES",
    "is_qmc",
    "Role",
    "MetaVariable",
    "META",
    "META_VARIABLES",
    "VARIABLE_NAME",
    "Attr",
    "json_attr",
    "SeriesLayout",
    "Layout",
]

#: Attribute ``uqdrill_store_format`` of every store written by this version.
FORMAT_VERSION = 1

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


class Rule(enum.StrEnum):
    """Sampling rules (attribute ``sampling_rule``)."""

    RANDOM = "random"
    LATIN_HYPERCUBE = "latin_hypercube"
    SOBOL = "sobol"
    HALTON = "halton"


RULES: tuple[str, ...] = tuple(r.value for r in Rule)
#: Scrambled quasi-Monte Carlo rules: points in independent replicates (variable ``replicate``).
QMC_RULES: tuple[str, ...] = (Rule.SOBOL.value, Rule.HALTON.value)


def is_qmc(rule: str | None) -> bool:
    """True for the quasi-Monte Carlo rules, whose intervals come from the replicates."""
    return str(rule).lower() in QMC_RULES


class Role(enum.StrEnum):
    """``attrs["role"]`` of every data variable."""

    INPUT = "input"
    QOI = "qoi"
    SERIES = "series"
    META = "meta"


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

    @property
    def is_result(self) -> bool:
        return self.initial == "result"

    def full(self, n: int, value: Any = None) -> np.ndarray:
        """``n`` rows of this variable holding ``value`` (default: its constant initial value)."""
        v = self.initial if value is None else value
        if self.dtype == "str":
            return np.full(n, v, dtype=object)
        return np.full(n, v, dtype=self.dtype)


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
    MetaVariable("attempts", "int16", 0, {
        "role": Role.META.value, "long_name": "times the realisation was submitted"}),
    MetaVariable("replicate", "int32", "sample", {
        "role": Role.META.value, "long_name": "independent scrambled QMC replicate (-1: not QMC)"}),
    MetaVariable("sample_block", "int32", "sample", {
        "role": Role.META.value, "long_name": "sampling block: 0 at creation, +1 per extension"}),
    MetaVariable("finished_at", "float64", "result", {
        "role": Role.META.value, "units": _FINISHED_UNITS, "calendar": "proleptic_gregorian",
        "long_name": "time the driver received the result"}),
)
META_BY_NAME: dict[str, MetaVariable] = {m.name: m for m in META}

#: Names no input, quantity, series or dimension of a study may take.
META_VARIABLES: tuple[str, ...] = tuple(m.name for m in META) + (REALIZATION,)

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
    MODEL_UNCERTAINTY = "model_uncertainty"  # JSON: dispersions of the random reduced matrices (absent: none)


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
    #: JSON description of the model uncertainty (random reduced matrices); "" for none
    model_uncertainty: str = ""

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
            **extra,
        }
