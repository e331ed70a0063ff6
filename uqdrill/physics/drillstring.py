"""What one simulation integrates: its settings and the built drillstring.

`SimulationSettings` is everything that defines a simulation apart from the physical parameters
(window, mesh, output grid, solver, reduced basis, shock counting, energy bound), one validated
dataclass shared by `uqdrill.physics.simulation` (`run_simulation`, `simulate`), the collection of
its outputs (`uqdrill.physics.collect`) and the study model (`uqdrill.physics.model`);
`Drillstring` is the built model (FE model, reduced basis, operators) that a run integrates.
Both are importable from `uqdrill.physics.simulation` as before.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import asdict, dataclass, field
from typing import Any, Mapping

import numpy as np

from .integrate.solver import SolverSettings
from .params import Parameters
from .rom.basis import Bands, ReducedBasis, cached_reduced_basis, structural_key
from .rom.operators import ReducedOperators, build_operators
from .window import BIT_REGULARISATION_SPEED

__all__ = ["SimulationSettings", "Drillstring", "PAPER_SNAPSHOTS", "MIN_ELEMENTS"]

PAPER_SNAPSHOTS = (0.10, 1.18, 7.20, 15.56)
MIN_ELEMENTS = 4


def _positive(name, value, integer=False):
    if isinstance(value, bool) or not isinstance(value, (int, float, np.floating, np.integer)) or not math.isfinite(value) or value <= 0:
        raise ValueError(f"simulation setting {name!r} = {value!r} must be a positive finite number")
    if integer and not isinstance(value, (int, np.integer)):
        raise ValueError(f"simulation setting {name!r} = {value!r} must be an integer")


@dataclass(frozen=True)
class SimulationSettings:
    """Everything that defines one simulation apart from the physical parameters.

    t_end [s]: simulated window; n_elements: finite elements (>= 4); transient [s]: start of
    the window of the scalar quantities of interest; output_interval [s]: output grid;
    snapshot_times [s]: deformed-shape snapshots (None: the paper's instants in the window);
    series_interval [s]: grid of the series a study keeps (a multiple of output_interval; None:
    about 200 samples); solver: `SolverSettings`; bands: `uqdrill.physics.rom.Bands` of the reduced
    basis; shock_separation [m] and shock_release [m]: the impact-episode definition (an entry
    starts an episode when no node within shock_separation is engaged; a node stays engaged
    until its indentation falls below -shock_release); energy_bound [J]: a run whose energy
    residual exceeds it is flagged with the warning `ENERGY_WARNING`; keep_modal_coordinates:
    keep the reduced coordinates on the output grid in the Dataset (`modal_coordinates`, from
    which any field can be rebuilt; off by default: 9 MB for the paper's 20 s); stick_speed
    [rad/s]: the bit sticks while |bit rotation speed| < stick_speed (the quantity
    stick_fraction; default `BIT_REGULARISATION_SPEED`, the velocity scale of the bit-torque
    regularisation xi).
    """

    t_end: float = 20.0
    n_elements: int = 500
    transient: float = 0.0
    output_interval: float = 1e-3
    snapshot_times: tuple | None = None
    series_interval: float | None = None
    solver: SolverSettings = field(default_factory=SolverSettings)
    bands: Bands = field(default_factory=Bands)
    shock_separation: float = 1.0
    shock_release: float = 5e-4
    energy_bound: float = 1000.0
    keep_modal_coordinates: bool = False
    stick_speed: float = BIT_REGULARISATION_SPEED

    def __post_init__(self):
        _positive("t_end", self.t_end)
        if isinstance(self.n_elements, bool) or not isinstance(self.n_elements, (int, np.integer)) or self.n_elements < MIN_ELEMENTS:
            raise ValueError(f"simulation setting 'n_elements' = {self.n_elements!r} is too few; allowed: integer >= {MIN_ELEMENTS}")
        _positive("output_interval", self.output_interval)
        if self.output_interval > self.t_end:
            raise ValueError(f"simulation setting 'output_interval' = {self.output_interval!r} s is larger than the window t_end = {self.t_end!r} s")
        tr = self.transient
        if isinstance(tr, bool) or not (isinstance(tr, (int, float)) and math.isfinite(tr) and 0 <= tr < self.t_end):
            raise ValueError(f"simulation setting 'transient' = {tr!r} s must lie in [0, t_end = {self.t_end!r} s)")
        if self.t_end - tr < self.output_interval:
            raise ValueError(
                f"the window after the transient ({self.t_end - tr:g} s) is shorter than output_interval = {self.output_interval:g} s"
            )
        if self.snapshot_times is not None:
            snaps = np.asarray(list(self.snapshot_times), dtype=float)
            bad = snaps[(snaps < 0) | (snaps > self.t_end) | ~np.isfinite(snaps)]
            if bad.size:
                raise ValueError(f"snapshot_times {bad.tolist()} outside the window [0, t_end = {self.t_end} s]")
            object.__setattr__(self, "snapshot_times", tuple(float(s) for s in np.sort(snaps)))
        if self.series_interval is not None:
            si = self.series_interval
            ratio = si / self.output_interval if isinstance(si, (int, float)) and not isinstance(si, bool) else float("nan")
            if not (si > 0 and abs(ratio - round(ratio)) < 1e-9 and round(ratio) >= 1):
                raise ValueError(
                    f"simulation setting 'series_interval' = {si!r} must be a positive multiple of output_interval = {self.output_interval!r}"
                )
        if not isinstance(self.solver, SolverSettings):
            raise ValueError(f"simulation setting 'solver' must be a SolverSettings, got {type(self.solver).__name__} "
                             "(SimulationSettings.from_dict takes a dict of its fields)")
        if not isinstance(self.bands, Bands):
            raise ValueError(f"simulation setting 'bands' must be a uqdrill.physics.rom.Bands, got {type(self.bands).__name__} "
                             "(SimulationSettings.from_dict takes a dict of its fields)")
        _positive("shock_separation", self.shock_separation)
        _positive("shock_release", self.shock_release)
        _positive("energy_bound", self.energy_bound)
        _positive("stick_speed", self.stick_speed)
        if not isinstance(self.keep_modal_coordinates, bool):
            raise ValueError(f"simulation setting 'keep_modal_coordinates' = {self.keep_modal_coordinates!r} must be True or False")

    # ------------------------------------------------------------------ construction
    @classmethod
    def from_dict(cls, values: Mapping[str, Any] | None = None, **overrides) -> "SimulationSettings":
        """Settings from a (JSON-style) dict: `solver` and `bands` may be dicts of their fields."""
        d = {**(values or {}), **overrides}
        names = [f.name for f in dataclasses.fields(cls)]
        unknown = sorted(set(d) - set(names))
        if unknown:
            raise ValueError(f"unknown simulation setting(s) {unknown}; allowed: {', '.join(names)}")
        for key, typ in (("solver", SolverSettings), ("bands", Bands)):
            v = d.get(key)
            if isinstance(v, Mapping):
                allowed = [f.name for f in dataclasses.fields(typ)]
                bad = sorted(set(v) - set(allowed))
                if bad:
                    raise ValueError(f"unknown {key} setting(s) {bad}; allowed: {', '.join(allowed)}")
                d[key] = typ(**v)
            elif v is None and key in d:
                del d[key]
        return cls(**d)

    def to_dict(self) -> dict:
        d = asdict(self)
        d["snapshot_times"] = None if self.snapshot_times is None else list(self.snapshot_times)
        return d

    # ------------------------------------------------------------------ derived grids
    @property
    def n_out(self) -> int:
        return int(math.floor(self.t_end / self.output_interval + 1e-9)) + 1

    def output_grid(self) -> np.ndarray:
        return np.arange(self.n_out) * self.output_interval

    def snapshots(self) -> np.ndarray:
        if self.snapshot_times is None:
            return np.array([t for t in PAPER_SNAPSHOTS if t <= self.t_end])
        return np.asarray(self.snapshot_times, dtype=float)

    @property
    def series_step(self) -> int:
        """Output samples per kept-series sample."""
        if self.series_interval is None:
            return max(1, round(self.t_end / 200.0 / self.output_interval))
        return int(round(self.series_interval / self.output_interval))

    def series_grid(self) -> np.ndarray:
        dt = self.series_step * self.output_interval
        n = int(math.floor(self.t_end / dt + 1e-9)) + 1
        return np.arange(n) * dt


class Drillstring:
    """A built drillstring model (FE model, reduced basis, operators) ready to integrate.

    Building it costs the eigen-solution; `for_parameters(params)` reuses it for any
    parameters that share the structural ones (see `uqdrill.physics.rom.basis.structural_key`).
    """

    def __init__(self, params: Parameters, n_elements: int = 500, bands: Bands | None = None, n_gauss_nl: int = 1):
        self.params = params
        self.n_elements = int(n_elements)
        self.bands = bands or Bands()
        self.n_gauss_nl = n_gauss_nl
        self.basis: ReducedBasis = cached_reduced_basis(params, self.n_elements, self.bands)
        self.ops: ReducedOperators = build_operators(self.basis, params, n_gauss_nl)

    def for_parameters(self, params: Parameters) -> "Drillstring":
        if structural_key(params) == structural_key(self.params):
            new = object.__new__(Drillstring)
            new.__dict__.update(self.__dict__)
            new.params = params
            new.ops = build_operators(self.basis, params, self.n_gauss_nl)
            return new
        return Drillstring(params, self.n_elements, self.bands, self.n_gauss_nl)

    def matches(self, settings: SimulationSettings) -> bool:
        return (self.n_elements, self.bands, self.n_gauss_nl) == (settings.n_elements, settings.bands, settings.solver.n_gauss_nl)
