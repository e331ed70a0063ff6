"""Display units of a report (the store, summary.json and summary.csv stay in the stored units).

One display unit per quantity, input, design variable and series, from :mod:`uqdrill.units`: the
drillstring's engineer defaults (ROP in m/h, weights in kN, torques in kN m, rotation speeds in rpm,
lateral displacements in mm), a custom model's units as it declares them (never converted by name).
"""

from __future__ import annotations

import copy
from typing import Any, Mapping

from uqdrill.stats import catalogue
from uqdrill.units import display_unit, is_drillstring

__all__ = ["display_table", "convert_description", "to_display", "factor_of", "units_of"]

#: keys of a `uqdrill.stats.describe` dict that carry the quantity's units (the statistic catalogue's
#: entries in the unit of the quantity, uqdrill/stats/catalogue.py)
_SCALED = catalogue.scaled_keys()


def display_table(ds, study: Mapping[str, Any] | None = None) -> dict[str, dict[str, Any]]:
    """{name: {"units": display unit, "stored": stored unit, "factor": display per stored}} for every
    quantity, input, design variable and kept series of a store."""
    from uqdrill.store import reader
    from uqdrill.store.schema import Role

    study = reader.study_definition(ds) if study is None else study
    ds_ = is_drillstring(study)
    out = {}
    for k, v in ds.variables.items():
        role = v.attrs.get("role")
        if role not in (Role.QOI.value, Role.INPUT.value, Role.SERIES.value, "design") and k not in (
                (study or {}).get("design") or {}):
            continue
        stored = str(v.attrs.get("units", "") or "")
        u, f = display_unit(str(k), stored, drillstring=ds_)
        out[str(k)] = {"units": u, "stored": stored, "factor": f}
    return out


def factor_of(table: Mapping[str, Any], name: str) -> float:
    return float((table.get(name) or {}).get("factor", 1.0))


def units_of(table: Mapping[str, Any], name: str, default: str = "") -> str:
    return str((table.get(name) or {}).get("units", default) or "")


def convert_description(d: Mapping[str, Any], units: str, factor: float) -> dict[str, Any]:
    """A copy of a describe() dict with every value in the quantity's units multiplied by ``factor``."""
    out = copy.deepcopy(dict(d))
    for stat in catalogue.statistics():  # each statistic's unit rule (uqdrill/stats/catalogue.py)
        stat.display(out, factor)
    out["units"] = units
    return out


def to_display(ds, table: Mapping[str, Any]):
    """The dataset with every variable of ``table`` in its display unit (lazy for series)."""
    changes = {}
    for k, t in table.items():
        if k in ds.variables and t["factor"] != 1.0:
            v = ds[k] * t["factor"]
            v.attrs = {**ds[k].attrs, "units": t["units"]}
            changes[k] = v
    if not changes:
        return ds
    return ds.assign(changes)
