"""Kept outputs of a study: scalar quantities and 1-d series, their names and grids.

``Study(qois=[...], series=...)`` is normalised here: ``qois`` to a tuple (or None: all
the model declares), ``series`` to ``{name: {"dim", "grid", "units"}}`` (a grid of None
is taken from the model later, when its adapter provides one). Names become store
variables, so they follow :data:`uqdrill.store.schema.VARIABLE_NAME` and may not clash
with each other, with the inputs or with the store's meta variables.

Errors are ValueErrors with the message only; the study adds its name.
"""

from __future__ import annotations

import math
from typing import Any, Mapping

import numpy as np

from uqdrill.store.schema import META_VARIABLES, VARIABLE_NAME

# series_json was defined here; it is the serialised study's form of the series (identity.py)
from .identity import series_json  # noqa: F401

__all__ = ["normalise_qois", "normalise_series", "check_distinct_names", "series_json", "jsonable"]


def normalise_qois(q: Any) -> tuple[str, ...] | None:
    if q is None:
        return None
    if isinstance(q, str):
        q = [q]
    q = tuple(q)
    for k in q:
        if not isinstance(k, str) or not VARIABLE_NAME.match(k):
            raise ValueError(f"quantity of interest name {k!r} is not a valid identifier")
    if len(set(q)) != len(q):
        raise ValueError(f"qois {list(q)} contain duplicates")
    return q


def _declared_series(s: Any) -> dict[str, dict[str, Any]]:
    if s is None:
        return {}
    if isinstance(s, str):
        return {s: {}}
    if isinstance(s, (list, tuple)):
        return {k: {} for k in s}
    if not isinstance(s, Mapping):
        raise ValueError(f"series must be a list of names or a dict, got {type(s).__name__}")
    specs = {}
    for k, v in s.items():
        if v is None:
            v = {}
        if not isinstance(v, Mapping):
            raise ValueError(f"series {k!r}: expected a dict with 'dim', 'grid', 'units', got {v!r}")
        unknown = set(v) - {"dim", "grid", "units"}
        if unknown:
            raise ValueError(f"series {k!r}: unknown key(s) {sorted(unknown)}; use 'dim', 'grid', 'units'")
        specs[k] = dict(v)
    return specs


def normalise_series(s: Any, model_provides_grid: bool) -> dict[str, dict[str, Any]]:
    """``{name: {"dim", "grid" (array or None), "units"?}}``; the default dim is ``time``."""
    specs = _declared_series(s)
    for k, spec in specs.items():
        if not isinstance(k, str) or not VARIABLE_NAME.match(k):
            raise ValueError(f"series name {k!r} is not a valid identifier")
        dim = spec.get("dim", "time")
        if not isinstance(dim, str) or not VARIABLE_NAME.match(dim) or dim in META_VARIABLES:
            raise ValueError(f"series {k!r}: dim {dim!r} is not a valid dimension name")
        spec["dim"] = dim
        if spec.get("grid") is not None:
            g = np.asarray(spec["grid"], dtype=float)
            if g.ndim != 1 or g.size == 0 or not np.all(np.isfinite(g)):
                raise ValueError(f"series {k!r}: grid must be a non-empty 1-d array of finite numbers")
            spec["grid"] = g
        elif not model_provides_grid:
            raise ValueError(f"series {k!r}: a custom model's series needs a declared grid "
                             "({'dim': ..., 'grid': array})")
    return specs


def check_distinct_names(input_names, qois, specs) -> None:
    """No clash between inputs, quantities, series, their dims and the store's meta variables."""
    used: dict[str, str] = {k: "random variable" for k in input_names}
    for kind, keys in (("quantity", qois or ()), ("series", tuple(specs))):
        for k in keys:
            if k in META_VARIABLES:
                raise ValueError(f"{kind} name {k!r} is reserved for the store")
            if k in used:
                raise ValueError(f"{kind} name {k!r} is also a {used[k]}")
            used[k] = kind
    for k, spec in specs.items():
        if spec["dim"] in used:
            raise ValueError(f"series {k!r}: dim {spec['dim']!r} is also a {used[spec['dim']]} name")


def jsonable(value: Any, where: str) -> Any:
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
        return [jsonable(v, f"{where}[{i}]") for i, v in enumerate(value.tolist())]
    if isinstance(value, (list, tuple)):
        return [jsonable(v, f"{where}[{i}]") for i, v in enumerate(value)]
    if isinstance(value, Mapping):
        out = {}
        for k, v in value.items():
            if not isinstance(k, str):
                raise ValueError(f"{where}: key {k!r} must be a string")
            out[k] = jsonable(v, f"{where}[{k!r}]")
        return out
    raise ValueError(
        f"{where} = {value!r} ({type(value).__name__}) cannot be serialised; "
        "use numbers, strings, booleans, None, lists and dicts"
    )
