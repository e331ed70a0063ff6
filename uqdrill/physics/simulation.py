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
import json
import math
import sys
from dataclasses import asdict, dataclass, field
from typing import TYPE_CHECKING, Any, Iterable, Mapping

import numpy as np

from .determinism import single_blas_thread
from .forces import bit_force, bit_torque
from .integrate.contract import ENERGY_COLUMNS
from .integrate.solver import IntegrationResult, SimulationError, SolverSettings, integrate
from .params import Parameters
from .rom.basis import Bands, ReducedBasis, cached_reduced_basis, structural_key
from .rom.operators import ReducedOperators, build_operators
from .window_stats import batch_se, window_error

if TYPE_CHECKING:  # xarray is imported when a Dataset is built (it is the largest import)
    import xarray as xr

__all__ = [
    "simulate", "run_simulation", "SimulationOutputs", "SimulationError", "SolverSettings", "SimulationSettings", "Drillstring",
    "PAPER_SNAPSHOTS", "QOI_NAMES", "QOI_UNITS", "TIME_AVERAGE_QOIS", "ENERGY_WARNING",
    "BIT_REGULARISATION_SPEED",
]

PAPER_SNAPSHOTS = (0.10, 1.18, 7.20, 15.56)
#: [rad/s] the velocity scale of the bit-torque regularisation xi(w) (w in rad/s, an implicit unit
#: scale in ENOC 2014 Eq. 5 for both "ritto2009" and "tanh"): the default stick threshold
BIT_REGULARISATION_SPEED = 1.0
_EXTREME = "an extreme over the window [transient, t_end]: it grows with the window by definition"
QOI_UNITS = {
    "rop": ("m/s", "rate of penetration: mean bit axial velocity over the window (a time average)"),
    "n_shocks": ("1", "number of impact episodes starting in the window (docs/model.md); a total: it grows "
                      "in proportion to the window, shock_rate is its rate"),
    "n_node_entries": ("1", "number of node entries into the wall in the window (a mesh-dependent diagnostic)"),
    "mean_impact_speed": ("m/s", "mean radial entry speed of the impact episodes in the window (an average over "
                                 "episodes; 0 if none)"),
    "max_impact_speed": ("m/s", "largest radial entry speed of the impact episodes in the window (0 if none); "
                                f"{_EXTREME}; impact_speed_p90 is its window-independent counterpart"),
    "max_lateral_displacement": ("m", "maximum radial displacement sqrt(v^2 + w^2) over nodes and window; "
                                      f"{_EXTREME} (bounded by the wall: gap plus indentation)"),
    "stick_slip_severity": ("1", "(max - min) / mean of the bit rotation speed over the window; "
                                 f"{_EXTREME}; bit_speed_cov and stick_fraction are its window-independent "
                                 "counterparts"),
    "efficiency": ("1", "energy dissipated at the bit / energy injected at x = 0 over the window (a ratio of "
                        "time averages of power)"),
    "axial_efficiency": ("1", "axial drilling work at the bit, integral of -F_BR u_dot_bit dt, / energy injected at "
                              "x = 0 over the window (Ritto et al. 2013's output/input power ratio; a ratio of "
                              "time averages of power; docs/model.md)"),
    "mean_weight_on_bit": ("N", "mean weight on bit -F_BR over the window (a time average)"),
    "mean_torque_on_bit": ("N m", "mean torque on bit -T_BR over the window (a time average)"),
    "energy_error": ("J", "largest |residual| of the energy balance over the run (a numerical-accuracy certificate)"),
    # window-independent counterparts of the extremes (issue 18, item 5)
    "shock_rate": ("1/s", "impact episodes per second in the window: n_shocks / window duration (a time "
                          "average of the episode count per output interval)"),
    "bit_speed_cov": ("1", "standard deviation (ddof 0) of the bit rotation speed over its mean over the window: "
                           "the window-independent counterpart of stick_slip_severity"),
    "stick_fraction": ("1", "fraction of the window the bit sticks, |bit rotation speed| < stick_speed (simulation "
                            "setting, default 1 rad/s, the velocity scale of the bit-torque regularisation); a "
                            "time average of the indicator"),
    "stored_energy_share": ("1", "mechanical energy at the end of the window minus at its start, over the energy "
                                 "injected in the window: the part of the injected energy stored (> 0) or released "
                                 "(< 0) in the window, an end effect of order 1 / window in efficiency and "
                                 "axial_efficiency that their _se leave out"),
    "impact_speed_p90": ("m/s", "90th percentile (linear interpolation) of the radial entry speeds of the impact "
                                "episodes in the window (0 if none): the window-independent counterpart of "
                                "max_impact_speed"),
}
#: the time-average quantities and the series their standard error is computed from (docs/time-averages.md)
TIME_AVERAGE_QOIS = {
    "rop": "the bit axial velocity per output interval, (u_bit(t_k+1) - u_bit(t_k)) / dt",
    "mean_weight_on_bit": "the weight on bit on the output grid",
    "mean_torque_on_bit": "the torque on bit on the output grid",
    "shock_rate": "the episodes starting in each output interval / dt",
    "stick_fraction": "the stick indicator |bit rotation speed| < stick_speed on the output grid",
    "axial_efficiency": "the linearised ratio (p_axial - r (p_in - dE_mech/dt)) / mean(p_in) per output interval "
                        "(delta method; the energy stored in the window enters as an end effect)",
    "efficiency": "the linearised ratio (p_bit - r (p_in - dE_mech/dt)) / mean(p_in) per output interval "
                  "(delta method; the energy stored in the window enters as an end effect)",
    "bit_speed_cov": "the linearised s / m of the bit rotation speed, -(s / m^2)(x - m) + ((x - m)^2 - s^2) / (2 s m) "
                     "(delta method)",
}
_END_EFFECT = ("; combined in quadrature with the end effect of the stored energy, r sqrt(2) sd(E_mech) / E_in over "
               "the window")
for _name, _src in TIME_AVERAGE_QOIS.items():
    _u = QOI_UNITS[_name][0]
    _end = _END_EFFECT if _name in ("axial_efficiency", "efficiency") else ""
    QOI_UNITS[f"{_name}_se"] = (_u, f"within-window standard error of {_name}: batch means (25 batches of the window, "
                                    f"none shorter than 10 output samples) of {_src}{_end}; NaN if the window holds "
                                    "fewer than 20 output samples (docs/time-averages.md)")
    QOI_UNITS[f"{_name}_tau"] = ("s", f"integrated autocorrelation time of {_src} over the window (Sokal's window, "
                                      "c = 5; docs/time-averages.md)")
QOI_UNITS["rop_se"] = ("m/s", "within-window standard error of rop: the end difference sqrt(2) sd(bit lag over the "
                               "window, linear trend removed) / window (rop = V0 - lag change / window telescopes); NaN if the window holds "
                               "fewer than 20 output samples (docs/time-averages.md)")
QOI_UNITS["mean_weight_on_bit_se"] = ("N", "within-window standard error of mean_weight_on_bit: batch means (25 "
                                           "batches) of the weight on bit minus its least-squares part beta v in the "
                                           "bit velocity, combined in quadrature with beta rop_se (that part "
                                           "telescopes); NaN if the window holds fewer than 20 output samples "
                                           "(docs/time-averages.md)")
QOI_UNITS["mean_impact_speed_se"] = ("m/s", "standard error of mean_impact_speed over the episodes of the window: "
                                            "sd(entry speeds, ddof 1) / sqrt(n_shocks), episodes taken as "
                                            "independent; 0 with fewer than 2 episodes")
del _name, _src, _u, _end
#: quantities that are NaN (not an error) when the window is too short for their estimator
WINDOW_ERROR_QOIS = tuple(k for k in QOI_UNITS if k.endswith(("_se", "_tau")) and k != "mean_impact_speed_se")
QOI_NAMES = tuple(QOI_UNITS)
#: name of the warning raised (and recorded in the dataset attrs) when energy_error > energy_bound
ENERGY_WARNING = "energy_residual_exceeds_bound"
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
            raise ValueError(f"simulation setting 'solver' must be a SolverSettings or a dict of its fields, got {type(self.solver).__name__}")
        if not isinstance(self.bands, Bands):
            raise ValueError(f"simulation setting 'bands' must be a uqdrill.physics.rom.Bands or a dict of its fields, got {type(self.bands).__name__}")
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


def validate_arguments(t_end, n_elements, output_interval, transient, snapshot_times) -> np.ndarray:
    """Checks done before any work; returns the snapshot times to use."""
    s = SimulationSettings(t_end=t_end, n_elements=n_elements, output_interval=output_interval, transient=transient,
                           snapshot_times=None if snapshot_times is None else tuple(snapshot_times))
    return s.snapshots()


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
) -> "SimulationOutputs":
    """Integrate the drillstring over [0, t_end]; the results as NumPy arrays (`SimulationOutputs`).

    `simulate` is the same returning an xarray.Dataset; this form skips xarray (the study model
    and `uqdrill simulate` without --out use it). Arguments and errors as `simulate`.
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

    try:
        res = integrate(model.ops, params, s.solver, s.t_end, s.output_grid(), s.snapshots(), progress=cb, kernel=kernel,
                        shock_separation=s.shock_separation, shock_release=s.shock_release)
    finally:
        if bar is not None:
            bar.close()
    return collect_outputs(res, model, params, s)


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


# --------------------------------------------------------------------------- results
def _gauss_geometry(ops: ReducedOperators) -> tuple[np.ndarray, np.ndarray]:
    """Positions of the Gauss points of the geometric force and their quadrature lengths (weight x h)."""
    from .fe.element import gauss_points

    x = ops.node_x
    ne = x.size - 1
    nq = max(ops.n_gp // max(ne, 1), 1)
    xi, wq = gauss_points(nq)
    h = np.diff(x)
    xg = (x[:-1, None] + np.asarray(xi)[None, :] * h[:, None]).ravel()
    lw = (np.asarray(wq)[None, :] * h[:, None]).ravel()
    return xg[: ops.n_gp], lw[: ops.n_gp]


def _point_fields(ops: ReducedOperators, params: Parameters, res: IntegrationResult, win: np.ndarray, chunk: int = 256):
    """Fields at nodes and Gauss points on the output grid, computed in time chunks (bounded memory).

    Returns n_contact(t), the largest radial displacement over the window, the compression and
    the shortening of the string (the bit-lag decomposition) and the time-mean axial force at the
    Gauss points over the window.
    """
    n = res.t_out.size
    cn = ops.contact_nodes
    _, lw = _gauss_geometry(ops)
    EAw = ops.gp_EAw
    EA = EAw / lw  # axial stiffness at each Gauss point (0 with strain_model "linear")
    corrected = ops.ax_lam_inv.size > 0
    n_contact = np.zeros(n, dtype=np.int32)
    compression = np.zeros(n)
    shortening = np.zeros(n)
    n_sum = np.zeros(EAw.size)
    maxr = 0.0
    for a in range(0, n, chunk):
        b = min(n, a + chunk)
        eta, wc = res.eta[a:b], win[a:b]
        r = np.hypot(eta[:, ops.nd_v.cols] @ ops.nd_v.mat[cn].T, eta[:, ops.nd_w.cols] @ ops.nd_w.mat[cn].T)
        n_contact[a:b] = (r > params.gap).sum(axis=1)
        if wc.any() and r.size:
            maxr = max(maxr, float(r[wc].max()))
        up = eta[:, ops.gp_u.cols] @ ops.gp_u.mat.T
        vp = eta[:, ops.gp_v.cols] @ ops.gp_v.mat.T
        wp = eta[:, ops.gp_w.cols] @ ops.gp_w.mat.T
        sg = 0.5 * (vp**2 + wp**2)
        # the non-linear part of the axial strain: s, or its quasi-static projection c
        cg = (((sg * EAw) @ ops.gp_u.mat) * ops.ax_lam_inv) @ ops.gp_u.mat.T if corrected else sg
        eps = up + cg
        compression[a:b] = -(eps @ lw)
        shortening[a:b] = sg @ lw
        n_sum += (EA * eps[wc]).sum(axis=0)
    return n_contact, maxr, compression, shortening, n_sum / max(int(win.sum()), 1)


@dataclass
class SimulationOutputs:
    """The results of one run as NumPy arrays: `variables` name -> (dims, values, attrs),
    `coords` likewise, `attrs`, the scalar quantities of interest `qoi` and the `warnings`.

    ``outputs["bit_velocity"]`` is the array; `to_dataset()` makes the xarray.Dataset that
    `simulate` returns (xarray is imported then).
    """

    variables: dict
    coords: dict
    attrs: dict
    qoi: dict
    warnings: list

    def __getitem__(self, name: str) -> np.ndarray:
        if name in self.variables:
            return self.variables[name][1]
        if name in self.coords:
            return self.coords[name][1]
        raise KeyError(f"no output {name!r}; outputs: {', '.join(self.variables)}")

    def __contains__(self, name: str) -> bool:
        return name in self.variables or name in self.coords

    def to_dataset(self) -> "xr.Dataset":
        import xarray as xr

        data_vars = {k: xr.Variable(dims, values, attrs=a) for k, (dims, values, a) in self.variables.items()}
        coords = {k: (dims, values, a) for k, (dims, values, a) in self.coords.items()}
        return xr.Dataset(data_vars, coords=coords, attrs=dict(self.attrs))


def to_dataset(res: IntegrationResult, model: Drillstring, params: Parameters, settings: SimulationSettings) -> "xr.Dataset":
    """The Dataset of an integration (`collect_outputs(...).to_dataset()`)."""
    return collect_outputs(res, model, params, settings).to_dataset()


#: quantities that are extremes over the window (they grow with it; docs/model.md)
EXTREME_QOIS = ("max_impact_speed", "max_lateral_displacement", "stick_slip_severity")
_EPISODE_QOIS = ("n_shocks", "n_node_entries", "mean_impact_speed", "max_impact_speed", "shock_rate",
                 "impact_speed_p90", "mean_impact_speed_se", "shock_rate_se", "shock_rate_tau")


def _ratio_influence(num: np.ndarray, den: np.ndarray, den_noise: np.ndarray | None = None) -> np.ndarray:
    """The linearised series of r = mean(num) / mean(den): (num - r d) / mean(den), d = den or
    ``den_noise`` (a series of the same noise without an exact-derivative part); its batch means
    give the delta-method standard error of r."""
    md = float(np.mean(den))
    d = den if den_noise is None else den_noise
    return (num - (float(np.mean(num)) / md) * d) / md


def _cov_influence(x: np.ndarray) -> np.ndarray:
    """The linearised series of g = s / m (s the ddof-0 sd of x, m its mean):
    -(s / m^2)(x - m) + ((x - m)^2 - s^2) / (2 s m); zeros for a constant series."""
    m = float(np.mean(x))
    d = x - m
    s = float(np.sqrt(np.mean(d * d)))
    if s == 0.0:
        return np.zeros_like(x)
    return -(s / m**2) * d + (d * d - s * s) / (2.0 * s * m)


def window_quantities(t: np.ndarray, i0: int, bit_displacement: np.ndarray, bit_rotation_speed: np.ndarray,
                      weight_on_bit: np.ndarray, torque_on_bit: np.ndarray, axial_bit_power: np.ndarray,
                      energy_injected: np.ndarray, energy_bit: np.ndarray, energy_mechanical: np.ndarray,
                      episode_time: np.ndarray, episode_speed: np.ndarray,
                      stick_speed: float = BIT_REGULARISATION_SPEED, bit_lag: np.ndarray | None = None) -> dict[str, float]:
    """The window-independent quantities and the standard errors of the time averages (issue 18).

    Series on the uniform output grid ``t`` (step dt), the window from sample ``i0`` to the
    end; ``energy_injected`` / ``energy_bit`` cumulative [J], ``energy_mechanical`` [J]; the episodes (entry time, entry
    speed) that start in the window. Returns shock_rate, bit_speed_cov, stick_fraction,
    impact_speed_p90, mean_impact_speed_se and ``<name>_se``, ``<name>_tau`` [s] of every
    `TIME_AVERAGE_QOIS` entry (`uqdrill.physics.window_stats.window_error` of the series named
    there). The interval series (one value per output interval of the window) have means equal
    to the quantity exactly: rop is (u(t_end) - u(t_0)) / span, the energies are differences.

    With ``bit_lag`` (V0 t - u_bit on the grid; the simulation passes it) rop_se is the end difference
    sqrt(2) sd(lag over the window, its linear trend removed) / span (rop = V0 - (lag(t_end) - lag(t_0))
    / span telescopes; a drift of the lag is a change of the window's mean ROP, a bias, not noise; and
    batch means would count each batch's lag change as noise: sqrt(B) too large for a bounded lag), and
    mean_weight_on_bit_se = hypot(batch se of wob - beta v, beta rop_se), beta the least-squares slope
    of the weight on bit on the interval velocity v (its telescoping part); benchmarks/
    rop_se_end_difference.py calibrates both against twins (docs/time-averages.md). NaN stays NaN
    (fewer than 20 samples).

    The ratios' influence series take the injected power net of the change of mechanical energy,
    p_in - dE_mech/dt: the energy the string stores and gives back (the torsional spring of
    stick-slip) is an exact derivative, whose contribution to the window's ratio is one end
    difference, stored_energy_share, of order 1 / window, not noise that averages out as
    1 / sqrt(window); left in, batches shorter than the exchange count it as noise and the se
    is too large (efficiency_se 0.140 against 0.0012, stored share 0.017, on a 12-element run
    over [0.5, 2] s). That end difference is added in quadrature instead, with the sd of
    E(t_end) - E(t_0) taken as sqrt(2) sd(E_mech over the window) (two ends far apart against
    the exchange; a drift of E_mech in the window makes it larger, i.e. conservative).
    """
    tw = t[i0:]
    n = tw.size
    dt = float(tw[1] - tw[0]) if n >= 2 else float("nan")
    span = float(tw[-1] - tw[0])
    x = bit_rotation_speed[i0:]
    mean_tx = float(np.mean(x))
    out: dict[str, float] = {}
    # the series whose mean is each time-average quantity (or its linearised influence series)
    v = np.diff(bit_displacement[i0:]) / dt
    k = np.clip(np.floor((episode_time - tw[0]) / dt + 1e-9).astype(np.int64), 0, max(n - 2, 0))
    counts = np.bincount(k, minlength=max(n - 1, 0)).astype(float)[: max(n - 1, 0)] / dt
    stick = (np.abs(x) < stick_speed).astype(float)
    p_in = np.diff(energy_injected[i0:]) / dt
    p_net = p_in - np.diff(energy_mechanical[i0:]) / dt  # net of the energy stored: dissipated at bit, wall, damping
    p_bit = np.diff(energy_bit[i0:]) / dt
    pa = axial_bit_power[i0:]
    p_ax = 0.5 * (pa[1:] + pa[:-1])  # the trapezoidal rule of axial_efficiency, per interval
    out["shock_rate"] = float(episode_time.size / span) if span > 0 else float("nan")
    out["bit_speed_cov"] = float(np.std(x) / mean_tx) if mean_tx != 0 else float("nan")
    out["stick_fraction"] = float(np.mean(stick))
    e_in = float(energy_injected[-1] - energy_injected[i0])
    e_stored = float(energy_mechanical[-1] - energy_mechanical[i0])
    out["stored_energy_share"] = e_stored / e_in if e_in > 0 else float("nan")
    out["impact_speed_p90"] = float(np.percentile(episode_speed, 90.0)) if episode_speed.size else 0.0
    m = episode_speed.size
    out["mean_impact_speed_se"] = float(np.std(episode_speed, ddof=1) / np.sqrt(m)) if m >= 2 else 0.0
    series = {
        "rop": v,
        "mean_weight_on_bit": weight_on_bit[i0:],
        "mean_torque_on_bit": torque_on_bit[i0:],
        "shock_rate": counts,
        "stick_fraction": stick,
        "axial_efficiency": _ratio_influence(p_ax, p_in, p_net) if p_in.size and np.mean(p_in) > 0 else None,
        "efficiency": _ratio_influence(p_bit, p_in, p_net) if p_in.size and np.mean(p_in) > 0 else None,
        "bit_speed_cov": _cov_influence(x) if mean_tx != 0 else None,
    }
    assert tuple(series) == tuple(TIME_AVERAGE_QOIS)
    for name, z in series.items():
        se, tau = (float("nan"), float("nan")) if z is None or z.size < 2 else window_error(z, dt)
        out[f"{name}_se"], out[f"{name}_tau"] = se, tau
    if bit_lag is not None and math.isfinite(out["rop_se"]):  # rop telescopes: its noise is one end difference
        lag = bit_lag[i0:] - np.polyval(np.polyfit(tw, bit_lag[i0:], 1), tw)  # a drift is the window's bias
        end = math.sqrt(2.0) * float(np.std(lag)) / span
        out["rop_se"] = end
        w = weight_on_bit[i0:-1]
        beta = float(np.polyfit(v, w, 1)[0]) if np.ptp(v) > 0 else 0.0
        r = batch_se(w - beta * v)
        out["mean_weight_on_bit_se"] = math.hypot(r, beta * end) if math.isfinite(r) else float("nan")
    if e_in > 0:  # the end effect of the stored energy in the two ratios (docstring)
        end = math.sqrt(2.0) * float(np.std(energy_mechanical[i0:])) / e_in
        for name, num in (("axial_efficiency", p_ax), ("efficiency", p_bit)):
            r = float(np.mean(num) / np.mean(p_in))
            out[f"{name}_se"] = math.hypot(out[f"{name}_se"], r * end)
    return out


def _window_quantities(t, i0, ub, txdb, wob, tob, p_axial, col, ep_t, speeds, s: SimulationSettings,
                       lag=None) -> dict[str, float]:
    return window_quantities(t, i0, ub, txdb, wob, tob, p_axial, col["energy_injected"], -col["work_bit"],
                             col["energy_mechanical"], ep_t, speeds, stick_speed=s.stick_speed, bit_lag=lag)


@single_blas_thread
def collect_outputs(res: IntegrationResult, model: Drillstring, params: Parameters, settings: SimulationSettings) -> SimulationOutputs:
    """Fields, episodes, energy balance and quantities of interest of an integration.

    Releases the state arrays of `res` (eta, etad on the output grid) once the fields are
    computed, unless settings.keep_modal_coordinates keeps them as `modal_coordinates`."""
    from ..version import __version__

    ops, rb, s = model.ops, model.basis, settings
    transient = s.transient
    t = res.t_out
    ub = params.v0 * t + res.eta @ ops.bit_u
    udb = params.v0 + res.etad @ ops.bit_u
    txdb = params.omega + res.etad @ ops.bit_tx
    fbr, _ = bit_force(udb, params.gamma_br, params.alpha_br, params.bit_velocity_eps)
    tbr = bit_torque(fbr, txdb, params.mu_br, params.bit_regularisation, params.bit_torque_length)
    win = t >= transient - 1e-12
    i0 = int(np.argmax(win))
    n_contact, maxr, compression, shortening, mean_n = _point_fields(ops, params, res, win)
    ru, rt = res.reaction[:, 0], res.reaction[:, 1]
    mid = ops.mid_node
    vmid = res.eta[:, ops.nd_v.cols] @ ops.nd_v.mat[mid]
    wmid = res.eta[:, ops.nd_w.cols] @ ops.nd_w.mat[mid]
    vdmid = res.etad[:, ops.nd_v.cols] @ ops.nd_v.mat[mid]
    wdmid = res.etad[:, ops.nd_w.cols] @ ops.nd_w.mat[mid]
    snap_v = res.eta_snap[:, ops.nd_v.cols] @ ops.nd_v.mat.T
    snap_w = res.eta_snap[:, ops.nd_w.cols] @ ops.nd_w.mat.T
    lag = params.v0 * t - ub

    # impact episodes
    dt_out = s.output_interval
    ep_t, ep_node, ep_speed = res.episode_time, res.episode_node, res.episode_speed
    in_win = ep_t >= t[i0] - 1e-12
    shocks_bin = np.bincount(np.clip(np.floor(ep_t / dt_out + 1e-9).astype(np.int64), 0, t.size - 1), minlength=t.size)
    shocks_node = np.bincount(ep_node, minlength=ops.n_nodes)

    tw = t[win]
    span = tw[-1] - tw[0]
    rop = (ub[-1] - ub[i0]) / span
    mean_tx = float(np.mean(txdb[win]))
    severity = float((txdb[win].max() - txdb[win].min()) / mean_tx) if mean_tx != 0 else float("nan")
    en = res.energy
    col = {name: en[:, k] for k, name in enumerate(ENERGY_COLUMNS)}
    e_in = col["energy_injected"][-1] - col["energy_injected"][i0]
    e_bit = -(col["work_bit"][-1] - col["work_bit"][i0])
    efficiency = e_bit / e_in if e_in > 0 else float("nan")
    # the axial (drilling) part of the bit work, by the trapezoidal rule on the output grid
    e_axial = float(np.trapezoid(-(fbr * udb)[win], tw))
    axial_efficiency = e_axial / e_in if e_in > 0 else float("nan")
    speeds = ep_speed[in_win]
    qoi_window = _window_quantities(t, i0, ub, txdb, -fbr, -tbr, -(fbr * udb), col, ep_t[in_win], speeds, s, lag)
    qoi = {
        "rop": float(rop),
        "n_shocks": int(in_win.sum()),
        "n_node_entries": int(res.entries_per_bin[i0:].sum()),
        "mean_impact_speed": float(speeds.mean()) if speeds.size else 0.0,
        "max_impact_speed": float(speeds.max()) if speeds.size else 0.0,
        "max_lateral_displacement": maxr,
        "stick_slip_severity": severity,
        "efficiency": float(efficiency),
        "axial_efficiency": float(axial_efficiency),
        "mean_weight_on_bit": float(np.mean(-fbr[win])),
        "mean_torque_on_bit": float(np.mean(-tbr[win])),
        "energy_error": float(res.energy_error),
    }
    qoi.update(qoi_window)
    for k, v in qoi.items():
        if not np.isfinite(v) and k not in WINDOW_ERROR_QOIS:
            raise SimulationError(f"quantity of interest {k!r} is not finite ({v}); the realisation is not usable", cause=k)
    warnings = []
    if qoi["energy_error"] > s.energy_bound:
        msg = (f"the energy balance residual reaches {qoi['energy_error']:.4g} J, above the bound of {s.energy_bound:g} J "
               "(simulation setting energy_bound): the contact or the step is not resolved well enough for these results "
               "to be trusted (docs/model.md, energy balance)")
        warnings.append({"name": ENERGY_WARNING, "message": msg})
        import warnings as _w

        _w.warn(f"{ENERGY_WARNING}: {msg}", RuntimeWarning, stacklevel=3)

    modal = res.eta if s.keep_modal_coordinates else None
    res.eta = res.etad = None  # the largest arrays of the run

    def var(dims, data, units, long_name, **extra):
        return (dims, data, {"units": units, "long_name": long_name, **extra})

    band = {"bending_band_hz": float(s.bands.bending_hz)}
    T = ("time",)
    data_vars = {
        "bit_displacement": var(T, ub, "m", "axial displacement of the bit u(L)"),
        "bit_velocity": var(T, udb, "m/s", "axial velocity of the bit"),
        "bit_rotation_speed": var(T, txdb, "rad/s", "rotation speed of the bit"),
        "weight_on_bit": var(T, -fbr, "N", "weight on bit -F_BR"),
        "torque_on_bit": var(T, -tbr, "N m", "torque on bit -T_BR"),
        "reaction_force": var(T, ru, "N", "axial reaction force at x = 0 (drive on string)"),
        "reaction_torque": var(T, rt, "N m", "reaction torque at x = 0 (drive on string)"),
        "mid_v": var(T, vmid, "m", "lateral displacement v (y) at x = L/2"),
        "mid_w": var(T, wmid, "m", "lateral displacement w (z) at x = L/2"),
        "mid_v_velocity": var(T, vdmid, "m/s", "lateral velocity dv/dt at x = L/2"),
        "mid_w_velocity": var(T, wdmid, "m/s", "lateral velocity dv/dt at x = L/2".replace("dv", "dw")),
        "n_contact": var(T, n_contact, "1", "number of nodes in contact with the wall"),
        "shocks": var(T, shocks_bin.astype(np.int32), "1", "impact episodes starting in [time, time + output_interval)", **band),
        "node_entries": var(T, res.entries_per_bin.astype(np.int32), "1", "node entries into the wall in [time, time + output_interval) (diagnostic)", **band),
        "bit_lag": var(T, lag, "m", "bit lag V0 t - u(L) = compression + shortening + remainder"),
        "lag_compression": var(T, compression, "m", "axial compression of the string, -integral of N / EA dx"),
        "lag_shortening": var(T, shortening, "m", "bending shortening, integral of (v'^2 + w'^2)/2 dx"),
        "lag_remainder": var(T, lag - compression - shortening, "m", "bit lag minus compression and shortening (quadrature check)"),
        "shocks_per_node": var(("node",), shocks_node.astype(np.int32), "1", "impact episodes per node (where they start) over the whole run", **band),
        "node_entries_per_node": var(("node",), res.entries_per_node.astype(np.int32), "1", "node entries into the wall per node over the whole run (diagnostic)", **band),
        "mean_axial_force": var(("gauss_point",), mean_n, "N", "time-mean axial force N = EA eps over the window, at the Gauss points of the geometric force"),
        "episode_time": var(("episode",), ep_t, "s", "entry time of each impact episode", **band),
        "episode_x": var(("episode",), ops.node_x[ep_node] if ep_node.size else np.zeros(0), "m", "position of the node that starts each episode"),
        "episode_node": var(("episode",), ep_node.astype(np.int32), "1", "node that starts each episode"),
        "episode_speed": var(("episode",), ep_speed, "m/s", "radial entry speed of each episode"),
        "snapshot_v": var(("snapshot_time", "node"), snap_v, "m", "deformed shape v(x) at the snapshot times"),
        "snapshot_w": var(("snapshot_time", "node"), snap_w, "m", "deformed shape w(x) at the snapshot times"),
    }
    if modal is not None:
        data_vars["modal_coordinates"] = var(("time", "mode"), modal, "m kg^0.5", "reduced coordinates of the elastic motion")
    energy_names = {
        "energy_kinetic": "kinetic energy of the absolute motion",
        "energy_strain": "strain energy (linear and geometric)",
        "energy_wall": "potential energy of the elastic wall force",
        "energy_gravity": "gravity potential energy",
        "energy_mechanical": "mechanical energy: kinetic + strain + wall + gravity",
        "work_imposed": "cumulative work of the imposed motion (generalised reaction of the lifting)",
        "work_damping": "cumulative work of the damping forces (<= 0)",
        "work_wall": "cumulative work of the dissipative part of the wall force (<= 0)",
        "work_friction": "cumulative work of the torsional wall friction (<= 0)",
        "work_bit": "cumulative work of the bit force and torque (<= 0)",
        "energy_residual": "energy balance residual: mechanical energy change minus all works",
        "energy_injected": "cumulative energy injected at x = 0 (reaction force and torque times imposed velocities)",
    }
    for name, long_name in energy_names.items():
        data_vars[name] = var(T, col[name], "J", long_name)
    data_vars["energy_bit"] = var(T, -col["work_bit"], "J", "cumulative energy dissipated at the bit")
    for k, v in qoi.items():
        u, ln = QOI_UNITS[k]
        extra = band if k in _EPISODE_QOIS else {}
        if k in EXTREME_QOIS:  # the window an extreme was taken on, beside it
            extra = {**extra, "extreme_over_window": [float(t[i0]), float(t[-1])]}
        data_vars[k] = var((), v, u, ln, **extra)
    coords = {
        "time": ("time", t, {"units": "s"}),
        "node": ("node", np.arange(ops.n_nodes), {}),
        "x": ("node", ops.node_x, {"units": "m", "long_name": "position along the string"}),
        "gauss_x": ("gauss_point", _gauss_geometry(ops)[0], {"units": "m", "long_name": "position of the Gauss point"}),
        "snapshot_time": ("snapshot_time", res.t_snap, {"units": "s"}),
        "mode": ("mode", np.arange(ops.m), {}),
        "mode_frequency": ("mode", np.array([m.frequency_hz for m in rb.modes]), {"units": "Hz"}),
        "mode_kind": ("mode", np.array([(m.kind if m.plane is None else f"{m.kind}_{m.plane}") + ("_static" if m.origin == "static" else "")
                                        for m in rb.modes], dtype=object), {}),
    }
    stats = dict(res.stats)
    attrs = {
        "title": "uqdrill drillstring simulation (Cunha Jr, Soize, Sampaio ENOC 2014 model)",
        "uqdrill_version": __version__,
        "parameters": json.dumps(params.to_dict()),
        "settings": json.dumps(s.to_dict()),
        "solver": json.dumps(s.solver.to_dict()),
        "n_elements": model.n_elements,
        "basis_size": ops.m,
        "bands": json.dumps(asdict(model.bands)),
        "bending_band_hz": float(s.bands.bending_hz),
        "static_correction": int(model.bands.static_correction),
        "shock_separation": float(s.shock_separation),
        "shock_release": float(s.shock_release),
        "energy_bound": float(s.energy_bound),
        "warnings": json.dumps(warnings),
        "t_end": float(t[-1]),
        "transient": float(transient),
        "output_interval": float(s.output_interval),
        "max_lateral_displacement_all_steps": res.max_lateral,
        "energy_injected_total": float(col["energy_injected"][-1]),
        "energy_bit_total": float(-col["work_bit"][-1]),
        "solver_stats": json.dumps(stats),
    }
    for k in ("steps", "rejected_steps", "iterations", "min_step", "wall_time", "energy_error"):
        attrs[f"solver_{k}"] = stats[k]
    return SimulationOutputs(data_vars, coords, attrs, qoi, warnings)


def quantities(ds) -> dict[str, float]:
    """The scalar quantities of interest of a simulation Dataset (or SimulationOutputs) as plain floats."""
    return {k: float(ds[k]) for k in QOI_NAMES}


def warnings_of(ds) -> list[dict]:
    """The warnings recorded in a simulation Dataset or SimulationOutputs (e.g. ENERGY_WARNING): dicts name/message."""
    if isinstance(ds, SimulationOutputs):
        return list(ds.warnings)
    return json.loads(ds.attrs.get("warnings", "[]"))
