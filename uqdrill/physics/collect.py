"""The results of one integration: fields, episodes, energy balance and quantities of interest.

:func:`collect_outputs` turns an `IntegrationResult` into `SimulationOutputs` (NumPy arrays;
``to_dataset()`` gives the xarray.Dataset). It computes values only: the names, dims and
attributes of every variable and coordinate are those of the output catalogue
(`uqdrill.physics.outputs`), and an output computed here but not declared there, or declared
but not computed, is an error.
"""

from __future__ import annotations

import dataclasses
import json
import warnings as _warnings
from dataclasses import asdict, dataclass, field
from typing import TYPE_CHECKING

import numpy as np

from .determinism import single_blas_thread
from .drillstring import Drillstring, SimulationSettings
from .forces import bit_force, bit_torque
from .integrate.contract import ENERGY_COLUMNS
from .integrate.solver import IntegrationResult, SimulationError
from .outputs import QOI_NAMES, WINDOW_ERROR_QOIS, coordinates, variables
from .params import Parameters
from .rom.operators import ReducedOperators
from .window import window_quantities

if TYPE_CHECKING:  # xarray is imported when a Dataset is built (it is the largest import)
    import xarray as xr

__all__ = ["collect_outputs", "SimulationOutputs", "to_dataset", "quantities", "warnings_of", "ENERGY_WARNING",
           "truncate", "prefix_quantities"]

#: name of the warning raised (and recorded in the dataset attrs) when energy_error > energy_bound
ENERGY_WARNING = "energy_residual_exceeds_bound"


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
        xv, xw = eta[:, ops.nd_v.cols] @ ops.nd_v.mat[cn].T, eta[:, ops.nd_w.cols] @ ops.nd_w.mat[cn].T
        n_contact[a:b], rmax = _radius_counts(xv, xw, params.gap, wc)
        if rmax is not None:
            maxr = max(maxr, rmax)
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


#: relative margin about gap**2 and the largest x*x + y*y within which `_radius_counts` asks np.hypot: far
#: above the rounding of x*x + y*y and of hypot (a few 1e-16)
_RADIUS_MARGIN = 1e-9


def _radius_counts(x: np.ndarray, y: np.ndarray, gap: float, rows: np.ndarray):
    """With r = np.hypot(x, y) (2-D): the number of entries r > gap of each row, and the largest r of the
    rows ``rows`` (None when there are none, or one is NaN), bit for bit; np.hypot (the slowest part of the
    outputs) is evaluated only where s = x*x + y*y cannot tell: within `_RADIUS_MARGIN` of gap**2 or of the
    largest s, non-finite, or too small for its square to be normal."""
    s = x * x + y * y
    g2 = gap * gap
    if not 1e-250 < g2 < 1e250:
        r = np.hypot(x, y)
        counts = (r > gap).sum(axis=1)
    else:
        above = s > g2 * (1.0 + _RADIUS_MARGIN)
        unsure = ~(above | (s < g2 * (1.0 - _RADIUS_MARGIN)))  # near gap, or NaN
        counts = above.sum(axis=1)
        if unsure.any():
            i, j = np.nonzero(unsure)
            counts += np.bincount(i, weights=np.hypot(x[i, j], y[i, j]) > gap, minlength=x.shape[0]).astype(counts.dtype)
    if not (rows.any() and x.size):
        return counts, None
    sw = s[rows]
    smax = sw.max()
    if np.isfinite(smax) and smax > 1e-250:
        near = sw >= smax * (1.0 - _RADIUS_MARGIN)
        rmax = np.hypot(x[rows][near], y[rows][near]).max()
    else:  # NaN, overflow or underflow in s: as np.hypot everywhere
        rmax = np.hypot(x[rows], y[rows]).max()
    # a NaN radius leaves the largest one unchanged (Python's max(m, nan) is m)
    return counts, None if np.isnan(rmax) else float(rmax)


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
    #: nested windows (`run_simulation(prefixes=...)`): window end t1 -> the quantities over [transient, t1]
    prefix_qoi: dict = field(default_factory=dict)
    #: window end t1 -> the wall time [s] of the integration up to t1
    prefix_wall_time: dict = field(default_factory=dict)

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


@single_blas_thread
def collect_outputs(res: IntegrationResult, model: Drillstring, params: Parameters,
                    settings: SimulationSettings) -> SimulationOutputs:
    """Fields, episodes, energy balance and quantities of interest of an integration.

    Releases the state arrays of `res` (eta, etad on the output grid) once the fields are
    computed, unless settings.keep_modal_coordinates keeps them as `modal_coordinates`."""
    ops, s, t = model.ops, settings, res.t_out
    win = t >= s.transient - 1e-12
    i0 = int(np.argmax(win))
    values = _bit_series(res, ops, params)
    values.update(_mid_series(res, ops))
    n_contact, maxr, compression, shortening, mean_n = _point_fields(ops, params, res, win)
    values.update(n_contact=n_contact, lag_compression=compression, lag_shortening=shortening,
                  lag_remainder=values["bit_lag"] - compression - shortening, mean_axial_force=mean_n)
    values.update(_episode_fields(res, ops, s.output_interval))
    values.update({name: res.energy[:, k] for k, name in enumerate(ENERGY_COLUMNS)})
    values["energy_bit"] = -values["work_bit"]
    qoi = _quantities(values, res, win, i0, maxr, s)
    warnings = _energy_warnings(qoi, s)
    if s.keep_modal_coordinates:
        values["modal_coordinates"] = res.eta
    res.eta = res.etad = None  # the largest arrays of the run
    data_vars = _variables(values, qoi, s, t, i0)
    return SimulationOutputs(data_vars, _coordinates(res, model), _attrs(res, model, params, s, warnings),
                             qoi, warnings)


def truncate(res: IntegrationResult, t1: float) -> IntegrationResult:
    """The integration seen up to time ``t1`` (an output time): the output samples ``t <= t1``, the
    episodes that start by ``t1``, the node entries of the steps that end before t1, no snapshots, and ``energy_error`` the largest |energy residual| of
    those output samples. The same for a run to any t_end >= t1 and for a run stopped at t1
    (`integrate(..., stop=t1)`): what the nested (prefix) windows of a multifidelity study read."""
    t = res.t_out
    n1 = int(np.searchsorted(t, t1 * (1 + 1e-12) + 1e-12, side="right"))
    if n1 < 2 or abs(t[n1 - 1] - t1) > 1e-9 * max(1.0, t1):
        raise ValueError(f"prefix window end t1 = {t1!r} s is not an output time of the run (output grid {t[0]:g} .. {t[-1]:g} s)")
    keep = res.episode_time <= t[n1 - 1] + 1e-12
    # bin k counts the entries of the steps that end in [t_k, t_k+1): bin n1 - 1 holds entries after t1,
    # which a run stopped at t1 has not all seen
    entries = res.entries_per_bin[:n1].copy()
    entries[-1] = 0
    resid = res.energy[:n1, ENERGY_COLUMNS.index("energy_residual")]
    return dataclasses.replace(
        res, t_out=t[:n1], eta=res.eta[:n1], etad=res.etad[:n1], reaction=res.reaction[:n1], energy=res.energy[:n1],
        entries_per_bin=entries, episode_time=res.episode_time[keep],
        episode_node=res.episode_node[keep], episode_speed=res.episode_speed[keep], t_snap=res.t_snap[:0],
        eta_snap=res.eta_snap[:0], energy_error=float(np.max(np.abs(resid))), stats=dict(res.stats))


def prefix_quantities(res: IntegrationResult, model: Drillstring, params: Parameters, settings: SimulationSettings,
                      t1: float) -> dict[str, float]:
    """The quantities of interest over the nested window [transient, t1] of an integration (`truncate`):
    those a run of the same settings stopped at t1 gives, bit for bit."""
    s = dataclasses.replace(settings, t_end=float(t1), snapshot_times=(), keep_modal_coordinates=False)
    with _warnings.catch_warnings():
        _warnings.simplefilter("ignore", RuntimeWarning)  # the energy warning belongs to the run, not its prefix
        return dict(collect_outputs(truncate(res, t1), model, params, s).qoi)


def _bit_series(res: IntegrationResult, ops: ReducedOperators, params: Parameters) -> dict[str, np.ndarray]:
    """The bit's motion and forces, the drive's reactions and the bit lag on the output grid."""
    t = res.t_out
    ub = params.v0 * t + res.eta @ ops.bit_u
    udb = params.v0 + res.etad @ ops.bit_u
    txdb = params.omega + res.etad @ ops.bit_tx
    fbr, _ = bit_force(udb, params.gamma_br, params.alpha_br, params.bit_velocity_eps)
    tbr = bit_torque(fbr, txdb, params.mu_br, params.bit_regularisation, params.bit_torque_length)
    return {"bit_displacement": ub, "bit_velocity": udb, "bit_rotation_speed": txdb, "weight_on_bit": -fbr,
            "torque_on_bit": -tbr, "reaction_force": res.reaction[:, 0], "reaction_torque": res.reaction[:, 1],
            "bit_lag": params.v0 * t - ub}


def _mid_series(res: IntegrationResult, ops: ReducedOperators) -> dict[str, np.ndarray]:
    """Lateral displacements and velocities at mid-string, and the deformed shapes at the snapshots."""
    mid, v, w = ops.mid_node, ops.nd_v, ops.nd_w
    return {"mid_v": res.eta[:, v.cols] @ v.mat[mid], "mid_w": res.eta[:, w.cols] @ w.mat[mid],
            "mid_v_velocity": res.etad[:, v.cols] @ v.mat[mid], "mid_w_velocity": res.etad[:, w.cols] @ w.mat[mid],
            "snapshot_v": res.eta_snap[:, v.cols] @ v.mat.T, "snapshot_w": res.eta_snap[:, w.cols] @ w.mat.T}


def _episode_fields(res: IntegrationResult, ops: ReducedOperators, dt_out: float) -> dict[str, np.ndarray]:
    """The impact episodes (per output bin, per node, one row each) and the node entries."""
    t, ep_t, ep_node = res.t_out, res.episode_time, res.episode_node
    shocks_bin = np.bincount(np.clip(np.floor(ep_t / dt_out + 1e-9).astype(np.int64), 0, t.size - 1), minlength=t.size)
    return {"shocks": shocks_bin.astype(np.int32), "node_entries": res.entries_per_bin.astype(np.int32),
            "shocks_per_node": np.bincount(ep_node, minlength=ops.n_nodes).astype(np.int32),
            "node_entries_per_node": res.entries_per_node.astype(np.int32), "episode_time": ep_t,
            "episode_x": ops.node_x[ep_node] if ep_node.size else np.zeros(0),
            "episode_node": ep_node.astype(np.int32), "episode_speed": res.episode_speed}


def _quantities(v: dict, res: IntegrationResult, win: np.ndarray, i0: int, maxr: float,
                s: SimulationSettings) -> dict:
    """The quantities of interest over the window, in the order of QOI_NAMES."""
    t = res.t_out
    tw = t[win]
    ub, udb, txdb, wob = v["bit_displacement"], v["bit_velocity"], v["bit_rotation_speed"], v["weight_on_bit"]
    mean_tx = float(np.mean(txdb[win]))
    e_in = v["energy_injected"][-1] - v["energy_injected"][i0]
    e_bit = -(v["work_bit"][-1] - v["work_bit"][i0])
    e_axial = float(np.trapezoid((wob * udb)[win], tw))  # the axial (drilling) part of the bit work, trapezoidal
    in_win = res.episode_time >= t[i0] - 1e-12
    speeds = res.episode_speed[in_win]
    q = {
        "rop": float((ub[-1] - ub[i0]) / (tw[-1] - tw[0])),
        "n_shocks": int(in_win.sum()),
        "n_node_entries": int(res.entries_per_bin[i0:].sum()),
        "mean_impact_speed": float(speeds.mean()) if speeds.size else 0.0,
        "max_impact_speed": float(speeds.max()) if speeds.size else 0.0,
        "max_lateral_displacement": maxr,
        "stick_slip_severity": float((txdb[win].max() - txdb[win].min()) / mean_tx) if mean_tx != 0 else float("nan"),
        "efficiency": float(e_bit / e_in if e_in > 0 else float("nan")),
        "axial_efficiency": float(e_axial / e_in if e_in > 0 else float("nan")),
        "mean_weight_on_bit": float(np.mean(wob[win])),
        "mean_torque_on_bit": float(np.mean(v["torque_on_bit"][win])),
        "energy_error": float(res.energy_error),
    }
    q.update(window_quantities(t, i0, ub, txdb, wob, v["torque_on_bit"], wob * udb, v["energy_injected"],
                               v["energy_bit"], v["energy_mechanical"], res.episode_time[in_win], speeds,
                               stick_speed=s.stick_speed, bit_lag=v["bit_lag"]))
    if set(q) != set(QOI_NAMES):
        raise AssertionError(f"quantities computed {sorted(set(q) - set(QOI_NAMES))} but not in the output catalogue, "
                             f"declared {sorted(set(QOI_NAMES) - set(q))} but not computed")
    for k, x in q.items():
        if not np.isfinite(x) and k not in WINDOW_ERROR_QOIS:
            raise SimulationError(f"quantity of interest {k!r} is not finite ({x}); the realisation is not usable", cause=k)
    return {k: q[k] for k in QOI_NAMES}


def _energy_warnings(qoi: dict, s: SimulationSettings) -> list[dict]:
    """The warning ENERGY_WARNING (also raised as a Python warning) when energy_error > energy_bound."""
    if qoi["energy_error"] <= s.energy_bound:
        return []
    msg = (f"the energy balance residual reaches {qoi['energy_error']:.4g} J, above the bound of {s.energy_bound:g} J "
           "(simulation setting energy_bound): the contact or the step is not resolved well enough for these results "
           "to be trusted (docs/model.md, energy balance)")
    _warnings.warn(f"{ENERGY_WARNING}: {msg}", RuntimeWarning, stacklevel=4)  # the caller of run_simulation's caller
    return [{"name": ENERGY_WARNING, "message": msg}]


def _variables(values: dict, qoi: dict, s: SimulationSettings, t: np.ndarray, i0: int) -> dict:
    """name -> (dims, values, attrs) of every data variable, in catalogue order, attributes from the catalogue."""
    band = {"bending_band_hz": float(s.bands.bending_hz)}
    out = {}
    for o in variables():
        if "qoi" in o.tags:
            data = qoi[o.name]
        elif o.name in values:
            data = values[o.name]
        elif "optional" in o.tags:
            continue
        else:
            raise AssertionError(f"output {o.name!r} of the output catalogue is not computed")
        extra = dict(band) if "episode" in o.tags else {}
        if "extreme" in o.tags:  # the window an extreme was taken on, beside it
            extra["extreme_over_window"] = [float(t[i0]), float(t[-1])]
        out[o.name] = (o.dims, data, o.attrs(**extra))
    unknown = sorted(set(values) - set(out))
    if unknown:
        raise AssertionError(f"outputs {unknown} are computed but not in the output catalogue (uqdrill.physics.outputs)")
    return out


def _coordinates(res: IntegrationResult, model: Drillstring) -> dict:
    """name -> (dim, values, attrs) of every coordinate (all one-dimensional), attributes from the catalogue."""
    ops, modes = model.ops, model.basis.modes
    values = {
        "time": res.t_out, "node": np.arange(ops.n_nodes), "x": ops.node_x, "gauss_x": _gauss_geometry(ops)[0],
        "snapshot_time": res.t_snap, "mode": np.arange(ops.m),
        "mode_frequency": np.array([m.frequency_hz for m in modes]),
        "mode_kind": np.array([(m.kind if m.plane is None else f"{m.kind}_{m.plane}") + ("_static" if m.origin == "static" else "")
                               for m in modes], dtype=object),
    }
    return {o.name: (o.dims[0], values[o.name], o.attrs()) for o in coordinates()}


def _attrs(res: IntegrationResult, model: Drillstring, params: Parameters, s: SimulationSettings,
           warnings: list[dict]) -> dict:
    """The Dataset attributes: provenance, settings, the energy totals and the solver statistics."""
    from ..version import __version__

    energy = {name: res.energy[:, k] for k, name in enumerate(ENERGY_COLUMNS)}
    stats = dict(res.stats)
    attrs = {
        "title": "uqdrill drillstring simulation (Cunha Jr, Soize, Sampaio ENOC 2014 model)",
        "uqdrill_version": __version__,
        "parameters": json.dumps(params.to_dict()),
        "settings": json.dumps(s.to_dict()),
        "solver": json.dumps(s.solver.to_dict()),
        "n_elements": model.n_elements,
        "basis_size": model.ops.m,
        "bands": json.dumps(asdict(model.bands)),
        "bending_band_hz": float(s.bands.bending_hz),
        "static_correction": int(model.bands.static_correction),
        "shock_separation": float(s.shock_separation),
        "shock_release": float(s.shock_release),
        "energy_bound": float(s.energy_bound),
        "warnings": json.dumps(warnings),
        "t_end": float(res.t_out[-1]),
        "transient": float(s.transient),
        "output_interval": float(s.output_interval),
        "max_lateral_displacement_all_steps": res.max_lateral,
        "energy_injected_total": float(energy["energy_injected"][-1]),
        "energy_bit_total": float(-energy["work_bit"][-1]),
        "solver_stats": json.dumps(stats),
    }
    for k in ("steps", "rejected_steps", "iterations", "min_step", "wall_time", "energy_error"):
        attrs[f"solver_{k}"] = stats[k]
    return attrs


def quantities(ds) -> dict[str, float]:
    """The scalar quantities of interest of a simulation Dataset (or SimulationOutputs) as plain floats."""
    return {k: float(ds[k]) for k in QOI_NAMES}


def warnings_of(ds) -> list[dict]:
    """The warnings recorded in a simulation Dataset or SimulationOutputs (e.g. ENERGY_WARNING): dicts name/message."""
    if isinstance(ds, SimulationOutputs):
        return list(ds.warnings)
    return json.loads(ds.attrs.get("warnings", "[]"))
