"""The drillstring as a Monte Carlo model: parameters in, quantities of interest out.

`DrillstringModel` is what a `uqdrill.Study` runs by default. It is built once per
worker (FE model, reduced basis, numba kernel) and called once per realisation with
the random parameter values; parameters that do not change the structure (friction,
wall, bit-rock, imposed motion, damping) reuse the same reduced basis.

With ``model_uncertainty={"stiffness": delta_K, "mass": delta_M}`` the reduced matrices of
each realisation are random (nonparametric approach, `uqdrill.physics.rom.random_reduced`): their
germs are drawn from the realisation's ``rng`` and applied to the reduced operators built
for its parameters; the FE model and the basis are not rebuilt. All dispersions zero: the
deterministic model, bit for bit.
"""

from __future__ import annotations

import dataclasses
from typing import Any, Mapping

import numpy as np

# SERIES_UNITS (the kept series -> stored unit) and COUNT_SERIES (counts per output bin, summed onto
# the coarser series grid): views of the output catalogue (tags "series", "count"), importable from here
from .face import LUMPED
from .outputs import COUNT_SERIES, SERIES_UNITS
from .params import Parameters
from .rom.random_reduced import DISPERSION_INPUTS, ModelUncertainty, RandomMatrixError, randomise
from .simulation import (QOI_NAMES, QOI_UNITS, Drillstring, SimulationError, SimulationSettings, check_windows,
                         run_simulation, warnings_of)

#: the simulation settings a study may set (the fields of `SimulationSettings`)
SIMULATION_KEYS = tuple(f.name for f in dataclasses.fields(SimulationSettings))


#: the model options a study's ``simulation`` dict may carry besides the settings (nested windows)
WINDOW_KEYS = ("stop", "prefixes")


def _settings(simulation: Mapping[str, Any]) -> SimulationSettings:
    sim = {k: v for k, v in dict(simulation).items() if k not in WINDOW_KEYS}
    if sim.pop("model", None) == LUMPED:  # the lumped model's settings: those of SimulationSettings it uses
        from .lumped import LUMPED_SETTINGS

        sim = {k: v for k, v in sim.items() if k in LUMPED_SETTINGS}
    return SimulationSettings.from_dict(sim)


def prefix_name(name: str, t1: float) -> str:
    """The name of quantity ``name`` over the nested window ending at t1 [s]: ``rop__to_5s``,
    ``rop__to_2p5s`` (what a run with ``prefixes`` returns and a store keeps)."""
    return f"{name}__to_{float(t1):g}s".replace(".", "p").replace("-", "m")


def check_simulation(simulation: Mapping[str, Any]) -> SimulationSettings:
    """The settings of a study's ``simulation`` dict, its nested windows (``stop``, ``prefixes``) checked."""
    s = _settings(simulation)
    sim = dict(simulation)
    check_windows(s, sim.get("stop"), sim.get("prefixes", ()))
    return s


class DrillstringModel:
    """Callable model for studies: ``model(values, rng=None) -> {qoi: float, series: array}``.

    model_uncertainty: None, or the dispersions of the random reduced matrices and the
    axial-correction option (`uqdrill.physics.rom.random_reduced.ModelUncertainty`, or a dict of its
    fields). A dispersion can also come with each call, as the value
    ``values["dispersion_stiffness"]`` (``"dispersion_mass"``): a random variable of the study.
    With a non-zero dispersion the call needs ``rng`` (the realisation's stream).

    Nested windows (the short-window model of a multifidelity study, docs/multifidelity.md):
    ``stop=t1`` makes the model the run of these settings stopped at t1, its quantities those of
    [transient, t1] -- bit for bit the prefix of the full run; ``prefixes=(t1, ...)`` makes each call
    also return the quantities of the nested windows [transient, t1] of its run, as
    ``out[prefix_name(q, t1)]`` (e.g. ``rop__to_5s``).
    """

    qoi_names = QOI_NAMES
    series_names = tuple(SERIES_UNITS)
    units = {**{k: v[0] for k, v in QOI_UNITS.items()}, **SERIES_UNITS,
             **{k: "1" for k in DISPERSION_INPUTS}}

    def __init__(self, base: Parameters, *, model_uncertainty: Mapping[str, Any] | ModelUncertainty | None = None,
                 stop: float | None = None, prefixes: tuple = (), **simulation):
        self.base = base
        self.settings = _settings(simulation)
        s = self.settings
        self.prefixes = check_windows(s, stop, prefixes)
        self.stop = None if stop is None else float(stop)
        self.uncertainty = ModelUncertainty.from_mapping(model_uncertainty)
        self.drillstring = Drillstring(base, s.n_elements, s.bands, s.solver.n_gauss_nl)
        self.uncertainty.check_sizes(self.drillstring.ops)

    @staticmethod
    def series_grid(simulation: Mapping[str, Any]) -> np.ndarray:
        return check_simulation(simulation).series_grid()

    def parameters(self, values: Mapping[str, Any]) -> Parameters:
        return self.base.replace(**{k: (float(v) if isinstance(v, (np.floating, np.integer)) else v) for k, v in values.items()})

    def realisation(self, values: Mapping[str, Any], rng=None) -> tuple[Parameters, Drillstring, Any]:
        """(parameters, built model, its random operators or None) of one realisation.

        The dispersions of the call are the model's, replaced by ``values["dispersion_*"]``
        when given; when one is non-zero the random matrices are drawn from ``rng`` and applied
        to the operators of these parameters (`uqdrill.physics.rom.random_reduced.randomise`).
        """
        values = dict(values)
        drawn = {DISPERSION_INPUTS[k]: values.pop(k) for k in list(values) if k in DISPERSION_INPUTS}
        mu = self.uncertainty.with_values(drawn) if drawn else self.uncertainty
        params = self.parameters(values)
        if not mu.active:
            return params, self.drillstring, None
        model = self.drillstring.for_parameters(params)
        try:
            rand = randomise(model.ops, mu, rng)
        except RandomMatrixError as exc:
            raise SimulationError(f"random reduced matrices of this realisation unusable: {exc}",
                                  cause="random reduced matrices") from exc
        model.ops = rand.ops
        return params, model, rand

    def outputs(self, values: Mapping[str, Any], rng=None, settings: SimulationSettings | None = None):
        """The `SimulationOutputs` of one realisation (its random matrices described in
        ``attrs["model_uncertainty"]``)."""
        s = settings or self.settings
        params, model, rand = self.realisation(values, rng)
        out = run_simulation(params, settings=s, progress=False, model=model, stop=self.stop, prefixes=self.prefixes)
        if rand is not None:
            out.attrs["model_uncertainty"] = rand.to_json()
        return out

    def dataset(self, values: Mapping[str, Any], rng=None, settings: SimulationSettings | None = None):
        """The full simulation Dataset of one realisation (`outputs` as an xarray.Dataset)."""
        return self.outputs(values, rng, settings).to_dataset()

    def __call__(self, values: Mapping[str, Any], rng=None) -> dict[str, Any]:
        s = dataclasses.replace(self.settings, snapshot_times=())
        ds = self.outputs(values, rng, settings=s)
        out: dict[str, Any] = {k: float(ds[k]) for k in QOI_NAMES}
        for t1, q in ds.prefix_qoi.items():
            out.update({prefix_name(k, t1): float(v) for k, v in q.items()})
        if self.stop is not None:  # the series of a stopped run are those of [0, stop]
            s = dataclasses.replace(s, t_end=self.stop)
        step = s.series_step
        n = s.series_grid().size
        for name in self.series_names:
            x = ds[name]
            if name in COUNT_SERIES:  # counts: sum over the coarser bins
                pad = np.zeros(n * step, dtype=float)
                pad[: min(x.size, pad.size)] = x[: pad.size]
                out[name] = pad.reshape(n, step).sum(axis=1)
            else:
                out[name] = np.asarray(x[::step], dtype=float)
        out["warnings"] = warnings_of(ds)
        return out
