"""Physical and modelling parameters of the ENOC 2014 horizontal drillstring.

`Parameters` is a frozen dataclass in SI units. Every field is validated on
construction; a bad value raises a ValueError that names the field, the value
and the allowed range. Nothing is clipped.

Presets (see docs/model.md):

* ``enoc2014`` (default): ENOC 2014 Table 1 as printed, including the cross
  section area A = 5500 pi mm^2 (which does not match the 50/80 mm radii);
  I and I_p are computed from the radii.
* ``consistent``: every section property derived from the radii
  (A = 3900 pi mm^2).
"""

from __future__ import annotations

import dataclasses
import json
import math
import tomllib
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any, Mapping

__all__ = ["Parameters", "PRESETS", "PARAMETER_UNITS", "cowper_shear_factor", "GRAVITY_DIRECTIONS"]

RPM = 2.0 * math.pi / 60.0
M_PER_H = 1.0 / 3600.0

GRAVITY_DIRECTIONS = ("-z", "+z", "-y", "+y")
FRICTION_SIGNS = ("dissipative", "as_printed")
BIT_REGULARISATIONS = ("ritto2009", "tanh")
LEFT_END_MODELS = ("lifting",)
STRAIN_MODELS = ("von_karman", "linear")


def cowper_shear_factor(r_int: float, r_ext: float, nu: float) -> float:
    """Cowper (1966) shear correction factor of a hollow circular section."""
    m = r_int / r_ext
    m2 = m * m
    a = (1.0 + m2) ** 2
    return 6.0 * a * (1.0 + nu) / (a * (7.0 + 6.0 * nu) + m2 * (20.0 + 12.0 * nu))


# (kind, low, low_inclusive, high, high_inclusive, description)
# kind: "float" (finite real) or "choice".
_POS = (0.0, False, math.inf, False)
_NONNEG = (0.0, True, math.inf, False)
_ANY = (-math.inf, False, math.inf, False)


def _rng(low, low_inc, high, high_inc):
    return (low, low_inc, high, high_inc)


@dataclass(frozen=True)
class Parameters:
    """ENOC 2014 drillstring parameters, SI units.

    Geometry and material
        rho [kg/m^3], E [Pa], G [Pa], R_int, R_ext, R_bh, L [m]
    Damping and gravity
        c [1/s] (C = c M), g [m/s^2]
    Imposed motion at x = 0
        omega [rad/s] rotation speed, v0 [m/s] axial speed
    Wall shock (Hunt-Crossley) and torsional friction
        k_fs1 [N/m], k_fs2 [N/m^3], c_fs [(N/m^3)/(m/s)], mu_fs [-]
    Bit-rock interaction
        gamma_br [N], alpha_br [s/m], mu_br [-], bit_torque_length [m]: the length that makes
        mu_BR xi(theta_x_dot) a length in T_BR = -mu_BR |F_BR| xi l (ENOC 2014 Eq. 5 prints xi
        dimensionless although it "takes into account the dimension of length": an implicit 1 m,
        the default, which reproduces the paper's TOB of 3.03 kN m)
    Optional section overrides (None: derived from the radii)
        A [m^2], I [m^4], I_p [m^4], kappa [-]
    Modelling switches
        gravity_direction: "-z" (default), "+z", "-y", "+y"
        friction_eps [rad/s]: width of tanh regularisation of sgn(theta_x_dot)
        friction_sign: "dissipative" (default) or "as_printed" (ENOC Eq. 3 sign)
        bit_regularisation: "ritto2009" xi(w) = tanh(w) + 2w/(1+w^2), or "tanh"
        bit_velocity_eps [m/s]: width of the smooth switch of F_BR at u_dot = 0
                                 (0 gives the sharp switch of ENOC Eq. 4)
        left_end: "lifting" (imposed motion at x = 0 by lifting)
        strain_model: "von_karman" (default; axial strain u' + (v'^2 + w'^2)/2, the
                      geometric stiffness) or "linear" (no geometric non-linearity)
    """

    rho: float = 7900.0
    E: float = 203e9
    G: float = 78e9
    R_int: float = 0.050
    R_ext: float = 0.080
    R_bh: float = 0.095
    L: float = 100.0
    c: float = 0.01
    g: float = 9.81
    omega: float = 50.0 * RPM
    v0: float = 5.0 * M_PER_H
    k_fs1: float = 1e10
    k_fs2: float = 1e16
    c_fs: float = 1e-3
    mu_fs: float = 5e-4
    gamma_br: float = 250e3
    alpha_br: float = 180.0
    mu_br: float = 0.04
    bit_torque_length: float = 1.0
    A: float | None = 5500e-6 * math.pi
    I: float | None = None
    I_p: float | None = None
    kappa: float | None = None
    gravity_direction: str = "-z"
    friction_eps: float = 1e-3
    friction_sign: str = "dissipative"
    bit_regularisation: str = "ritto2009"
    bit_velocity_eps: float = 0.0
    left_end: str = "lifting"
    strain_model: str = "von_karman"
    preset_name: str = field(default="enoc2014", compare=False)

    def __post_init__(self) -> None:
        for f in fields(self):
            if f.name.startswith("_") or f.name == "preset_name":
                continue
            value = getattr(self, f.name)
            if f.name in _CHOICES:
                allowed = _CHOICES[f.name]
                if value not in allowed:
                    raise ValueError(
                        f"parameter {f.name!r} = {value!r} is not allowed; "
                        f"choose one of {', '.join(repr(a) for a in allowed)}"
                    )
                continue
            if value is None and f.name in _OPTIONAL:
                continue
            _check_float(f.name, value)
        if self.preset_name not in PRESETS and self.preset_name != "custom":
            raise ValueError(
                f"parameter 'preset' = {self.preset_name!r} is not a known preset; "
                f"choose one of {', '.join(map(repr, PRESETS))}"
            )
        if not self.R_int < self.R_ext:
            raise ValueError(
                f"parameter 'R_int' = {self.R_int!r} m must be smaller than "
                f"R_ext = {self.R_ext!r} m (allowed range 0 <= R_int < R_ext)"
            )
        if not self.R_bh > self.R_ext:
            raise ValueError(
                f"parameter 'R_bh' = {self.R_bh!r} m must be larger than "
                f"R_ext = {self.R_ext!r} m (allowed range R_bh > R_ext; the gap R_bh - R_ext must be positive)"
            )
        nu = self.E / (2.0 * self.G) - 1.0
        if not (-1.0 < nu < 0.5):
            raise ValueError(
                f"parameters 'E' = {self.E!r} Pa and 'G' = {self.G!r} Pa give a Poisson ratio "
                f"nu = E/(2G) - 1 = {nu:.4g}; the allowed range is -1 < nu < 0.5 (G in (E/3, E/2))"
            )

    # ------------------------------------------------------------- derived
    @property
    def gap(self) -> float:
        """Radial clearance R_bh - R_ext [m]."""
        return self.R_bh - self.R_ext

    @property
    def nu(self) -> float:
        """Poisson ratio E/(2G) - 1."""
        return self.E / (2.0 * self.G) - 1.0

    @property
    def area(self) -> float:
        """Cross-section area [m^2] (override A, else from the radii)."""
        if self.A is not None:
            return float(self.A)
        return math.pi * (self.R_ext**2 - self.R_int**2)

    @property
    def inertia(self) -> float:
        """Second moment of area about y or z [m^4]."""
        if self.I is not None:
            return float(self.I)
        return math.pi / 4.0 * (self.R_ext**4 - self.R_int**4)

    @property
    def polar_inertia(self) -> float:
        """Polar moment of area [m^4] (torsion constant of the circular tube)."""
        if self.I_p is not None:
            return float(self.I_p)
        return math.pi / 2.0 * (self.R_ext**4 - self.R_int**4)

    @property
    def shear_factor(self) -> float:
        """Timoshenko shear factor kappa (override, else Cowper's hollow circle)."""
        if self.kappa is not None:
            return float(self.kappa)
        return cowper_shear_factor(self.R_int, self.R_ext, self.nu)

    @property
    def mass_per_length(self) -> float:
        return self.rho * self.area

    @property
    def omega_rpm(self) -> float:
        return self.omega / RPM

    @property
    def v0_m_per_h(self) -> float:
        return self.v0 / M_PER_H

    @property
    def gravity_vector(self) -> tuple[float, float]:
        """(g_y, g_z) components of gravity acceleration [m/s^2]."""
        d = self.gravity_direction
        sign = -1.0 if d[0] == "-" else 1.0
        return (sign * self.g, 0.0) if d[1] == "y" else (0.0, sign * self.g)

    @property
    def euler_buckling_load(self) -> float:
        """Pinned-pinned Euler load pi^2 EI / L^2 of the whole span [N]."""
        return math.pi**2 * self.E * self.inertia / self.L**2

    @property
    def steady_weight_on_bit(self) -> float:
        """Gamma_BR (1 - exp(-alpha_BR V0)) [N]: bit force at a steady advance V0."""
        return self.gamma_br * (1.0 - math.exp(-self.alpha_br * self.v0))

    # ----------------------------------------------------------- construction
    @classmethod
    def preset_names(cls) -> tuple[str, ...]:
        return tuple(PRESETS)

    @classmethod
    def preset(cls, name: str = "enoc2014", **changes: Any) -> "Parameters":
        """Named parameter set, optionally with changes (validated)."""
        if name not in PRESETS:
            raise ValueError(f"unknown preset {name!r}; choose one of {', '.join(map(repr, PRESETS))}")
        base = dict(PRESETS[name])
        _check_names(changes)
        base.update(changes)
        return cls(preset_name=name, **base)

    def replace(self, **changes: Any) -> "Parameters":
        """A copy with some fields changed (validated, unknown names rejected)."""
        _check_names(changes)
        return dataclasses.replace(self, **changes)

    @classmethod
    def field_names(cls) -> tuple[str, ...]:
        return tuple(f.name for f in fields(cls) if not f.name.startswith("_") and f.name != "preset_name")

    @classmethod
    def numeric_field_names(cls) -> tuple[str, ...]:
        return tuple(n for n in cls.field_names() if n not in _CHOICES)

    @classmethod
    def allowed_range(cls, name: str) -> tuple[float, bool, float, bool]:
        """(low, low_inclusive, high, high_inclusive) for a numeric field."""
        if name not in _RANGES:
            raise ValueError(f"{name!r} is not a numeric parameter")
        return _RANGES[name]

    @classmethod
    def within_range(cls, name: str, value):
        """Whether ``value`` (a number or a NumPy array, elementwise) lies in the allowed range
        of numeric field ``name`` (NaN never does; cross-field rules are not checked)."""
        return _within(cls.allowed_range(name), value)

    # ------------------------------------------------------------------- I/O
    def to_dict(self) -> dict[str, Any]:
        d = {n: getattr(self, n) for n in self.field_names()}
        d["preset"] = self.preset_name
        return d

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> "Parameters":
        data = dict(data)
        preset = data.pop("preset", "enoc2014")
        _check_names(data)
        if preset in PRESETS:
            return cls.preset(preset, **data)
        return cls(preset_name=preset, **data)

    def to_json(self) -> str:
        return json.dumps(self.to_dict(), indent=2)

    def save(self, path: str | Path) -> Path:
        """Write to ``.toml`` or ``.json`` (chosen by suffix)."""
        path = Path(path)
        d = self.to_dict()
        if path.suffix == ".toml":
            import tomli_w

            # TOML has no null: leave derived (None) fields out
            path.write_text(tomli_w.dumps({k: v for k, v in d.items() if v is not None}))
        elif path.suffix == ".json":
            path.write_text(json.dumps(d, indent=2))
        else:
            raise ValueError(f"parameter file {str(path)!r}: suffix must be .toml or .json")
        return path

    @classmethod
    def load(cls, path: str | Path) -> "Parameters":
        path = Path(path)
        if path.suffix == ".toml":
            data = tomllib.loads(path.read_text())
            # absent optional fields are derived, not preset defaults
            for name in _OPTIONAL:
                data.setdefault(name, None)
        elif path.suffix == ".json":
            data = json.loads(path.read_text())
        else:
            raise ValueError(f"parameter file {str(path)!r}: suffix must be .toml or .json")
        return cls.from_dict(data)

    def summary(self) -> str:
        rows = [
            ("length L", f"{self.L:g} m"),
            ("radii R_int / R_ext / R_bh", f"{self.R_int*1e3:g} / {self.R_ext*1e3:g} / {self.R_bh*1e3:g} mm"),
            ("gap", f"{self.gap*1e3:g} mm"),
            ("area A", f"{self.area*1e6/math.pi:.1f} pi mm^2"),
            ("I / I_p", f"{self.inertia:.4e} / {self.polar_inertia:.4e} m^4"),
            ("shear factor kappa", f"{self.shear_factor:.4f} (nu = {self.nu:.4f})"),
            ("Omega / V0", f"{self.omega_rpm:g} rpm / {self.v0_m_per_h:g} m/h"),
            ("steady WOB", f"{self.steady_weight_on_bit/1e3:.2f} kN (Euler load of span {self.euler_buckling_load/1e3:.2f} kN)"),
        ]
        w = max(len(r[0]) for r in rows)
        return f"preset {self.preset_name!r}\n" + "\n".join(f"  {a:<{w}}  {b}" for a, b in rows)


_OPTIONAL = ("A", "I", "I_p", "kappa")
_CHOICES: dict[str, tuple[str, ...]] = {
    "gravity_direction": GRAVITY_DIRECTIONS,
    "friction_sign": FRICTION_SIGNS,
    "bit_regularisation": BIT_REGULARISATIONS,
    "left_end": LEFT_END_MODELS,
    "strain_model": STRAIN_MODELS,
}
_RANGES: dict[str, tuple[float, bool, float, bool]] = {
    "rho": _POS, "E": _POS, "G": _POS, "R_int": _NONNEG, "R_ext": _POS, "R_bh": _POS, "L": _POS,
    "c": _NONNEG, "g": _NONNEG,
    "omega": _ANY, "v0": _NONNEG,
    "k_fs1": _POS, "k_fs2": _NONNEG, "c_fs": _NONNEG, "mu_fs": _NONNEG,
    "gamma_br": _NONNEG, "alpha_br": _NONNEG, "mu_br": _NONNEG, "bit_torque_length": _POS,
    "A": _POS, "I": _POS, "I_p": _POS, "kappa": _rng(0.0, False, 1.0, True),
    "friction_eps": _POS, "bit_velocity_eps": _NONNEG,
}


#: Units of the numeric `Parameters` fields (SI), written to study stores as attrs["units"].
PARAMETER_UNITS: dict[str, str] = {
    "rho": "kg/m^3", "E": "Pa", "G": "Pa", "R_int": "m", "R_ext": "m", "R_bh": "m", "L": "m",
    "c": "1/s", "g": "m/s^2",
    "omega": "rad/s", "v0": "m/s",
    "k_fs1": "N/m", "k_fs2": "N/m^3", "c_fs": "(N/m^3)/(m/s)", "mu_fs": "1",
    "gamma_br": "N", "alpha_br": "s/m", "mu_br": "1", "bit_torque_length": "m",
    "A": "m^2", "I": "m^4", "I_p": "m^4", "kappa": "1",
    "friction_eps": "rad/s", "bit_velocity_eps": "m/s",
}


def _within(r: tuple[float, bool, float, bool], x):
    low, li, high, hi = r
    return ((x >= low) if li else (x > low)) & ((x <= high) if hi else (x < high))


def _fmt_range(r: tuple[float, bool, float, bool]) -> str:
    low, li, high, hi = r
    if math.isinf(low) and math.isinf(high):
        return "any finite number"
    if math.isinf(high):
        return f"{'>=' if li else '>'} {low:g}"
    if math.isinf(low):
        return f"{'<=' if hi else '<'} {high:g}"
    return f"{'[' if li else '('}{low:g}, {high:g}{']' if hi else ')'}"


def _check_float(name: str, value: Any) -> None:
    r = _RANGES[name]
    if isinstance(value, bool) or not isinstance(value, (int, float)) and not hasattr(value, "__float__"):
        raise ValueError(f"parameter {name!r} = {value!r} must be a number ({_fmt_range(r)})")
    v = float(value)
    if not (math.isfinite(v) and _within(r, v)):
        raise ValueError(f"parameter {name!r} = {value!r} ({v:g}) is out of range; allowed: {_fmt_range(r)}")


def _check_names(changes: Mapping[str, Any]) -> None:
    known = set(Parameters.field_names())
    for k in changes:
        if k not in known:
            import difflib

            close = difflib.get_close_matches(k, sorted(known), n=3)
            hint = f" (did you mean {', '.join(close)}?)" if close else ""
            raise ValueError(
                f"unknown parameter name {k!r}{hint}; known parameters: {', '.join(sorted(known))}"
            )


PRESETS: dict[str, dict[str, Any]] = {
    # ENOC 2014 Table 1 as printed: A = 5500 pi mm^2 although the radii give 3900 pi mm^2.
    "enoc2014": {"A": 5500e-6 * math.pi},
    # Section properties consistent with R_int = 50 mm, R_ext = 80 mm.
    "consistent": {"A": None},
}


def parse_assignment(text: str) -> tuple[str, Any]:
    """Parse a ``name=value`` command-line assignment into (name, value)."""
    if "=" not in text:
        raise ValueError(f"--set expects name=value, got {text!r}")
    name, raw = (s.strip() for s in text.split("=", 1))
    _check_names({name: None})
    if name in _CHOICES:
        return name, raw
    if raw.lower() in ("none", "null", "") and name in _OPTIONAL:
        return name, None
    try:
        return name, float(raw)
    except ValueError:
        raise ValueError(f"parameter {name!r}: value {raw!r} is not a number") from None
