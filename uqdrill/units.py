"""Units: the store is SI, people read and type engineering units (pint does the arithmetic).

* **Storage**: every number in a store, summary.json and summary.csv is in the unit the model
  declares (SI for the drillstring: ``PARAMETER_UNITS``, ``QOI_UNITS``, ``SERIES_UNITS``).
* **Display**: each quantity has one display unit, declared once here. For the drillstring the
  engineer's defaults of :data:`DRILLSTRING_DISPLAY` (ROP in m/h, weights in kN, torques in kN m,
  rotation speeds in rpm, lateral displacements in mm); a custom model's quantities are shown in the
  units the model (or ``Study(units=...)``) declares, as declared: nothing is converted by its name.
* **Input**: a number may be given with its unit wherever one is typed (``Study(base={"omega":
  "50 rpm"})``, design bounds ``("45 rpm", "60 rpm")``, ``--set v0=5m/h``, ``--threshold
  rop=3m/h``); it is converted to the stored unit by pint. A bare number keeps meaning the stored
  (SI) unit. In Python, :func:`si` gives the SI value for a chaospy distribution's parameters:
  ``chaospy.Uniform(si("45 rpm"), si("60 rpm"))``.
"""

from __future__ import annotations

import functools
import math
import tokenize
from typing import Any, Mapping

from uqdrill.physics import outputs as _outputs  # a leaf: the output catalogue, no numerics

__all__ = ["DRILLSTRING_DISPLAY", "registry", "conversion_factor", "parse_value", "si", "display_unit",
           "is_drillstring", "pretty_unit", "DRILLSTRING_MODELS", "DRILLSTRING_SERIES_MEANING", "meanings"]

#: quantity, input or series name -> display unit, for the drillstring model (stored in SI): the outputs'
#: display units declared in the output catalogue (`uqdrill.physics.outputs`) and the inputs' below
DRILLSTRING_DISPLAY: dict[str, str] = {
    **_outputs.DISPLAY,
    "v0": "m/h",
    "omega": "rpm",
    "gamma_br": "kN",
}

#: series name -> one line of meaning, for the drillstring's kept series (their stored units are
#: ``uqdrill.physics.model.SERIES_UNITS``; the quantities' meanings are ``QOI_UNITS``): a view of the
#: output catalogue (`uqdrill.physics.outputs`), the long names of the simulation's Dataset unless the
#: catalogue gives the glossary a line of its own
DRILLSTRING_SERIES_MEANING: dict[str, str] = dict(_outputs.SERIES_MEANING)

#: the names under which a store records the drillstring model (uqdrill.study.adapters.DRILLSTRING_MODEL)
DRILLSTRING_MODELS = ("uqdrill.model.DrillstringModel", "uqdrill.physics.model.DrillstringModel")

#: display spelling of a few units (pint's long names are not what engineers write)
_PRETTY = {"revolutions_per_minute": "rpm", "rpm": "rpm"}


@functools.lru_cache(maxsize=1)
def registry():
    """The shared pint registry (created on first use)."""
    import pint

    ureg = pint.UnitRegistry(autoconvert_offset_to_baseunit=False)
    return ureg


def _unit(text: str):
    ureg = registry()
    t = (text or "").strip()
    if t in ("", "1", "-"):
        return ureg.dimensionless
    return ureg.parse_units(t) if " " not in t and "(" not in t else ureg.parse_expression(t).units


@functools.lru_cache(maxsize=256)
def conversion_factor(from_units: str, to_units: str) -> float:
    """x [from_units] * factor = x [to_units]; ValueError if the units are not of the same kind."""
    if (from_units or "") == (to_units or ""):
        return 1.0
    import pint

    ureg = registry()
    try:
        q = ureg.Quantity(1.0, _unit(from_units)).to(_unit(to_units))
    except pint.errors.DimensionalityError:
        raise ValueError(f"{from_units!r} cannot be converted to {to_units!r}") from None
    except (pint.errors.UndefinedUnitError, AttributeError, TypeError) as exc:
        raise ValueError(f"unknown unit in {from_units!r} or {to_units!r}: {exc}") from None
    f = float(q.magnitude)
    if not (math.isfinite(f) and f != 0):
        raise ValueError(f"no multiplicative conversion from {from_units!r} to {to_units!r}")
    return f


def parse_value(value: Any, units: str | None, *, what: str = "value") -> float:
    """A number in ``units`` (the stored unit) from a number (taken as already in ``units``) or a string
    such as ``"50 rpm"``, ``"5m/h"`` or ``"1e-3"`` (converted by pint). ValueError with ``what`` named."""
    import pint

    if isinstance(value, bool):
        raise ValueError(f"{what} = {value!r} must be a number")
    if isinstance(value, (int, float)) or (hasattr(value, "__float__") and not isinstance(value, str)):
        return float(value)
    if not isinstance(value, str):
        raise ValueError(f"{what} = {value!r} must be a number or a string with a unit such as '50 rpm'")
    text = value.strip()
    try:
        return float(text)
    except ValueError:
        pass
    ureg = registry()
    try:
        q = ureg.parse_expression(text)
    except (pint.errors.UndefinedUnitError, pint.errors.DefinitionSyntaxError, SyntaxError, TypeError,
            AttributeError, ValueError, tokenize.TokenError) as exc:
        raise ValueError(f"{what} = {value!r}: not a number with a unit ({_one_line(exc)})") from None
    if not isinstance(q, ureg.Quantity):
        return float(q)
    target = (units or "").strip()
    if target in ("", "1", "-") and not q.dimensionless:
        raise ValueError(f"{what} = {value!r}: this quantity is dimensionless or declares no unit, so a value "
                         f"with a unit cannot be converted; give a plain number")
    try:
        mag = float(q.to(_unit(target)).magnitude)
    except pint.errors.DimensionalityError:
        raise ValueError(f"{what} = {value!r}: {pretty_unit(str(q.units))} cannot be converted to the stored unit "
                         f"{target} (dimensions {q.dimensionality} against {_unit(target).dimensionality})") from None
    if not math.isfinite(mag):
        raise ValueError(f"{what} = {value!r} is not finite")
    return mag


def _one_line(exc: BaseException) -> str:
    return " ".join(str(exc).split()) or type(exc).__name__


def si(value: Any) -> float:
    """The SI (base-unit) magnitude of ``"50 rpm"`` (5.236 rad/s) or ``"5 m/h"`` (1.389e-3 m/s); a number
    is returned as is. For chaospy parameters: ``chaospy.Uniform(si("45 rpm"), si("60 rpm"))``."""
    if not isinstance(value, str):
        return float(value)
    ureg = registry()
    q = ureg.parse_expression(value.strip())
    if not isinstance(q, ureg.Quantity):
        return float(q)
    return float(q.to_base_units().magnitude)


def pretty_unit(text: str) -> str:
    t = (text or "").strip()
    return _PRETTY.get(t, t)


def is_drillstring(study: Mapping[str, Any] | None) -> bool:
    """Whether a store's study definition is the drillstring model."""
    return bool(study) and str((study or {}).get("model", "")) in DRILLSTRING_MODELS


def display_unit(name: str, stored_units: str, *, drillstring: bool,
                 declared: Mapping[str, str] | None = None) -> tuple[str, float]:
    """(display unit, factor from the stored unit). ``declared``: display units a study declares
    (drillstring: :data:`DRILLSTRING_DISPLAY` by default). Quantities of a custom model are shown as
    stored unless ``declared`` names them."""
    table = dict(DRILLSTRING_DISPLAY) if drillstring else {}
    table.update(declared or {})
    want = table.get(name)
    if want is None and name.endswith("_se"):  # a standard error is shown in the unit of its quantity
        want = table.get(name[: -len("_se")])
    if not want or not stored_units or want == stored_units:
        return stored_units or "", 1.0
    try:
        return want, conversion_factor(stored_units, want)
    except ValueError:  # a stored unit of another kind: show it as stored
        return stored_units, 1.0


def meanings(study: Mapping[str, Any] | None) -> dict[str, str]:
    """One line of meaning per output the store's model declares: for the drillstring, its quantities'
    descriptions (``QOI_UNITS``) and :data:`DRILLSTRING_SERIES_MEANING`, both read from the output
    catalogue; a custom model declares none (empty)."""
    if not is_drillstring(study):
        return {}
    return {**{k: text for k, (_, text) in _outputs.QOI_UNITS.items()}, **DRILLSTRING_SERIES_MEANING}
