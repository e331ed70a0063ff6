"""Units a drilling engineer reads, for display only (the store and summary.json stay SI).

ROP in m/h (and mm/s), forces in kN, torques in kN m, lateral displacements in mm. A quantity
is converted by its name first (ROP is a speed in m/s, but impact speeds stay in m/s), then
by its SI units. Dimensionless quantities, counts and relative numbers are never converted.
"""

from __future__ import annotations

import copy
from typing import Any, Mapping

__all__ = ["display_units", "convert_description", "DISPLAY_BY_NAME", "DISPLAY_BY_UNITS"]

#: quantity name -> [(display units, factor from SI)], the first is the table's
DISPLAY_BY_NAME: dict[str, list[tuple[str, float]]] = {
    "rop": [("m/h", 3600.0), ("mm/s", 1000.0)],
    "max_lateral_displacement": [("mm", 1000.0)],
    # the imposed motion (design variables of docs/optimisation.md): rpm and m/h
    "omega": [("rpm", 30.0 / 3.141592653589793)],
    "v0": [("m/h", 3600.0)],
}
#: SI units -> [(display units, factor)] for quantities not named above
DISPLAY_BY_UNITS: dict[str, list[tuple[str, float]]] = {
    "N": [("kN", 1e-3)],
    "N m": [("kN m", 1e-3)],
}
#: keys of a `uqdrill.stats.describe` dict that carry the quantity's units
_SCALED = ("mean", "std", "se", "ci_low", "ci_high", "bootstrap_ci_low", "bootstrap_ci_high", "clt_ci_low",
           "clt_ci_high", "std_ci_low", "std_ci_high", "min", "max", "pooled_mean", "conv_final")


def display_units(name: str, units: str) -> list[tuple[str, float]]:
    """[(units, factor)] to show ``name`` in (empty: show as stored)."""
    return list(DISPLAY_BY_NAME.get(name) or DISPLAY_BY_UNITS.get(units or "") or [])


def _scale(x: Any, f: float) -> Any:
    return x * f if isinstance(x, (int, float)) and not isinstance(x, bool) else x


def convert_description(d: Mapping[str, Any], units: str, factor: float) -> dict[str, Any]:
    """A copy of a describe() dict with every value in the quantity's units multiplied by ``factor``."""
    out = copy.deepcopy(dict(d))
    for k in _SCALED:
        if k in out:
            out[k] = _scale(out[k], factor)
    fb = out.get("failure_bounds_mean")
    if isinstance(fb, dict):
        for k in ("low", "high"):
            fb[k] = _scale(fb.get(k), factor)
    for q in out.get("quantiles", []):
        for k in ("value", "ci_low", "ci_high", "bound_low_missing", "bound_high_missing"):
            q[k] = _scale(q.get(k), factor)
    for e in out.get("exceedance", []):
        e["threshold"] = _scale(e.get("threshold"), factor)
    out["replicate_means"] = [_scale(v, factor) for v in out.get("replicate_means", [])]
    out["units"] = units
    return out
