"""The drillstring as a Monte Carlo model: parameters in, quantities of interest out.

`DrillstringModel` is what a `uqdrill.Study` runs by default. It is built once per
worker (FE model, reduced basis, numba kernel) and called once per realisation with
the random parameter values; parameters that do not change the structure (friction,
wall, bit-rock, imposed motion, damping) reuse the same reduced basis.
"""

from __future__ import annotations

import math
from typing import Any, Mapping

import numpy as np

from .params import Parameters
from .simulation import QOI_NAMES, QOI_UNITS, Drillstring, simulate, validate_arguments

SERIES_UNITS = {
    "bit_displacement": "m",
    "bit_velocity": "m/s",
    "bit_rotation_speed": "rad/s",
    "weight_on_bit": "N",
    "torque_on_bit": "N m",
    "reaction_force": "N",
    "reaction_torque": "N m",
    "mid_v": "m",
    "mid_w": "m",
    "mid_v_velocity": "m/s",
    "mid_w_velocity": "m/s",
    "n_contact": "1",
    "shocks": "1",
}
SIMULATION_KEYS = ("t_end", "n_elements", "transient", "output_interval", "series_interval", "solver")
DEFAULTS = {"t_end": 20.0, "n_elements": 500, "transient": 0.0, "output_interval": 1e-3}


def _settings(simulation: Mapping[str, Any]) -> dict:
    unknown = set(simulation) - set(SIMULATION_KEYS)
    if unknown:
        raise ValueError(
            f"unknown simulation setting(s) {sorted(unknown)}; allowed: {', '.join(SIMULATION_KEYS)}"
        )
    s = {**DEFAULTS, **simulation}
    # default: about 200 samples, on a multiple of the output interval
    s.setdefault("series_interval", max(1, round(s["t_end"] / 200.0 / s["output_interval"])) * s["output_interval"])
    validate_arguments(s["t_end"], s["n_elements"], s["output_interval"], s["transient"], [])
    ratio = s["series_interval"] / s["output_interval"]
    if not (s["series_interval"] > 0 and abs(ratio - round(ratio)) < 1e-9 and round(ratio) >= 1):
        raise ValueError(
            f"simulation setting 'series_interval' = {s['series_interval']!r} must be a positive multiple of "
            f"output_interval = {s['output_interval']!r}"
        )
    return s


class DrillstringModel:
    """Callable model for studies: ``model(values, rng=None) -> {qoi: float, series: array}``."""

    qoi_names = QOI_NAMES
    series_names = tuple(SERIES_UNITS)
    units = {**{k: v[0] for k, v in QOI_UNITS.items()}, **SERIES_UNITS}

    def __init__(self, base: Parameters, **simulation):
        self.base = base
        self.settings = _settings(simulation)
        self.drillstring = Drillstring(base, self.settings["n_elements"])

    @staticmethod
    def series_grid(simulation: Mapping[str, Any]) -> np.ndarray:
        s = _settings(simulation)
        n = int(math.floor(s["t_end"] / s["series_interval"] + 1e-9)) + 1
        return np.arange(n) * s["series_interval"]

    def parameters(self, values: Mapping[str, Any]) -> Parameters:
        return self.base.replace(**{k: (float(v) if isinstance(v, (np.floating, np.integer)) else v) for k, v in values.items()})

    def __call__(self, values: Mapping[str, Any], rng=None) -> dict[str, Any]:
        s = self.settings
        params = self.parameters(values)
        ds = simulate(
            params,
            t_end=s["t_end"],
            n_elements=s["n_elements"],
            output_interval=s["output_interval"],
            transient=s["transient"],
            snapshot_times=[],
            solver=s.get("solver"),
            progress=False,
            model=self.drillstring,
        )
        out: dict[str, Any] = {k: float(ds[k]) for k in QOI_NAMES}
        step = int(round(s["series_interval"] / s["output_interval"]))
        for name in self.series_names:
            x = ds[name].values
            if name == "shocks":  # counts: sum over the coarser bins
                n = self.series_grid(s).size
                pad = np.zeros(n * step, dtype=float)
                pad[: min(x.size, pad.size)] = x[: pad.size]
                out[name] = pad.reshape(n, step).sum(axis=1)
            else:
                out[name] = np.asarray(x[::step], dtype=float)
        return out
