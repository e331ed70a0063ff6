"""One deterministic drillstring simulation -> xarray.Dataset.

    ds = uqdrill.simulate(uqdrill.Parameters.preset("enoc2014"), t_end=20.0, n_elements=500)
    float(ds.rop), int(ds.n_shocks), float(ds.energy_error)

The settings of a simulation (window, mesh, output grid, solver, reduced basis, shock
counting, energy bound) are one validated dataclass, `SimulationSettings`, shared by
`simulate()` and the study model (`uqdrill.physics.model.DrillstringModel`).

The finite-element model and its reduced basis depend only on the structural parameters
and are cached (`uqdrill.physics.rom.cached_reduced_basis`), so a study that varies friction,
wall or bit-rock parameters builds them once per worker.
"""

from __future__ import annotations

import dataclasses
import math
import sys
from typing import TYPE_CHECKING, Iterable, Mapping

import numpy as np

from .collect import (ENERGY_WARNING, SimulationOutputs, collect_outputs, prefix_quantities, quantities,  # noqa: F401
                      to_dataset, truncate, warnings_of)
# the settings and the built drillstring live below collect.py, which takes both; importable from here as before
from .drillstring import MIN_ELEMENTS, PAPER_SNAPSHOTS, Drillstring, SimulationSettings  # noqa: F401
from .integrate.solver import SimulationError, SolverSettings, integrate
from .outputs import (EPISODE_QOIS, EXTREME_QOIS, QOI_NAMES, QOI_UNITS, TIME_AVERAGE_QOIS,  # noqa: F401
                      WINDOW_ERROR_QOIS)
from .params import Parameters
from .rom.basis import Bands
from .window import BIT_REGULARISATION_SPEED, cov_influence, ratio_influence, window_quantities  # noqa: F401

if TYPE_CHECKING:  # xarray is imported when a Dataset is built (it is the largest import)
    import xarray as xr

__all__ = [
    "simulate", "run_simulation", "SimulationOutputs", "SimulationError", "SolverSettings", "SimulationSettings", "Drillstring",
    "PAPER_SNAPSHOTS", "QOI_NAMES", "QOI_UNITS", "TIME_AVERAGE_QOIS", "ENERGY_WARNING",
    "BIT_REGULARISATION_SPEED",
]
#: the tables of the outputs (QOI_UNITS, TIME_AVERAGE_QOIS, ...) are views of the output catalogue,
#: `uqdrill.physics.outputs`; the results of a run are collected in `collect.py`, the quantities over
#: the window in `window.py`; all are importable from here as before
_EPISODE_QOIS = EPISODE_QOIS


def validate_arguments(t_end, n_elements, output_interval, transient, snapshot_times) -> np.ndarray:
    """Checks done before any work; returns the snapshot times to use."""
    s = SimulationSettings(t_end=t_end, n_elements=n_elements, output_interval=output_interval, transient=transient,
                           snapshot_times=None if snapshot_times is None else tuple(snapshot_times))
    return s.snapshots()


def check_windows(s: SimulationSettings, stop: float | None = None, prefixes: Iterable[float] = ()) -> tuple[float, ...]:
    """The nested-window ends ``stop`` and ``prefixes`` checked against the settings: output times in
    [transient + output_interval, t_end); returns the prefixes sorted. ValueError naming the field."""
    try:
        prefixes = tuple(sorted(float(t1) for t1 in prefixes))
    except (TypeError, ValueError):
        raise ValueError(f"prefixes = {prefixes!r} must be a list of window end times [s]") from None
    for name, t1 in [("stop", stop)] * (stop is not None) + [("prefixes", t1) for t1 in prefixes]:
        ok = isinstance(t1, (int, float)) and not isinstance(t1, bool) and math.isfinite(t1)
        if not (ok and s.transient + s.output_interval <= t1 < s.t_end):
            raise ValueError(f"{name} = {t1!r} s must lie in [transient + output_interval = "
                             f"{s.transient + s.output_interval:g} s, t_end = {s.t_end:g} s)")
        k = t1 / s.output_interval
        if abs(k - round(k)) > 1e-9 * max(1.0, k):
            raise ValueError(f"{name} = {t1!r} s is not an output time (a multiple of output_interval = "
                             f"{s.output_interval:g} s)")
    return prefixes


def run_simulation(
    params: Parameters | None = None,
    t_end: float = 20.0,
    n_elements: int = 500,
    *,
    output_interval: float = 1e-3,
    transient: float = 0.0,
    snapshot_times: Iterable[float] | None = None,
    solver: SolverSettings | Mapping | None = None,
    bands: Bands | Mapping | None = None,
    shock_separation: float = 1.0,
    shock_release: float = 5e-4,
    energy_bound: float = 1000.0,
    keep_modal_coordinates: bool = False,
    settings: SimulationSettings | None = None,
    progress: bool | None = None,
    kernel: str = "numba",
    model: Drillstring | None = None,
    stop: float | None = None,
    prefixes: Iterable[float] = (),
) -> "SimulationOutputs":
    """Integrate the drillstring over [0, t_end]; the results as NumPy arrays (`SimulationOutputs`).

    `simulate` is the same returning an xarray.Dataset; this form skips xarray (the study model
    and `uqdrill simulate` without --out use it). Arguments and errors as `simulate`.

    Nested windows (docs/multifidelity.md): ``stop`` (an output time in (transient, t_end)) ends the
    run there, its steps those of the run to t_end, and the outputs are those of [0, stop] (the
    quantities over [transient, stop]) -- bit for bit the prefix of the full run. ``prefixes``
    (output times) adds, to the outputs of the full run, the quantities of each nested window
    [transient, t1] in ``outputs.prefix_qoi[t1]`` and the wall time of the run up to t1 in
    ``outputs.prefix_wall_time[t1]``.
    """
    params = params or Parameters.preset("enoc2014")
    if not isinstance(params, Parameters):
        raise ValueError(f"params must be a uqdrill.Parameters, got {type(params).__name__}")
    if settings is None:
        settings = SimulationSettings.from_dict(
            t_end=t_end, n_elements=n_elements, output_interval=output_interval, transient=transient,
            snapshot_times=None if snapshot_times is None else tuple(snapshot_times),
            solver=solver if solver is not None else SolverSettings(), bands=bands if bands is not None else Bands(),
            shock_separation=shock_separation, shock_release=shock_release, energy_bound=energy_bound,
            keep_modal_coordinates=keep_modal_coordinates,
        )
    s = settings
    if model is None or not model.matches(s):
        model = Drillstring(params, s.n_elements, s.bands, s.solver.n_gauss_nl)
    elif model.params is not params:
        model = model.for_parameters(params)
    bar = None
    cb = None
    if progress is None:
        progress = sys.stderr.isatty()
    if progress:
        from tqdm.auto import tqdm

        bar = tqdm(total=float(s.t_end), unit="s", desc="simulate", bar_format="{l_bar}{bar}| {n:.2f}/{total:.2f} s [{elapsed}<{remaining}]")

        def cb(t):
            bar.n = min(t, s.t_end)
            bar.refresh()

    prefixes = check_windows(s, stop, prefixes)
    try:
        res = integrate(model.ops, params, s.solver, s.t_end, s.output_grid(), s.snapshots(), progress=cb, kernel=kernel,
                        shock_separation=s.shock_separation, shock_release=s.shock_release, stop=stop, marks=prefixes)
    finally:
        if bar is not None:
            bar.close()
    if stop is not None:
        short = dataclasses.replace(s, t_end=float(stop), snapshot_times=tuple(t for t in s.snapshots() if t <= stop))
        return collect_outputs(truncate(res, stop), model, params, short)
    prefix_qoi = {t1: prefix_quantities(res, model, params, s, t1) for t1 in prefixes}
    outputs = collect_outputs(res, model, params, s)
    outputs.prefix_qoi = prefix_qoi
    outputs.prefix_wall_time = dict(zip(prefixes, res.stats["mark_wall_time"]))
    return outputs


def simulate(params: Parameters | None = None, t_end: float = 20.0, n_elements: int = 500, **kwargs) -> "xr.Dataset":
    """Integrate the drillstring over [0, t_end] and return the results as an xarray.Dataset.

    params: uqdrill.Parameters (default: the enoc2014 preset). The keyword arguments are the
    fields of `SimulationSettings` (or pass `settings=` whole), plus `progress` (a progress bar
    on stderr; default: when stderr is a terminal), `kernel` ("numba" or the "numpy" twin) and
    `model` (a built `Drillstring` to reuse). Raises ValueError for bad arguments (before any
    work) and SimulationError when a realisation diverges (with the time and the cause). A run
    whose energy residual exceeds `energy_bound` returns normally, with the warning
    `ENERGY_WARNING` in ``ds.attrs["warnings"]`` (and a Python warning).
    """
    return run_simulation(params, t_end, n_elements, **kwargs).to_dataset()


def compile_kernel() -> None:
    """Make the compiled kernel ready in this process: compiled, or loaded from its cache
    (`uqdrill.physics.integrate.phases.cachekey`), by a run of a tiny model (4 elements, 1 ms; about
    0.1 s once cached). A study's worker does it when it builds its model (`uqdrill.physics.face.build`),
    so that its first realisation's time, which a time limit bounds and the store records, holds no
    compile. Nothing to do when this process has run the kernel already (a second model's build)."""
    from .integrate import newmark

    if getattr(newmark.kernel, "signatures", None):  # compiled or loaded in this process
        return
    run_simulation(t_end=1e-3, n_elements=4, progress=False)
