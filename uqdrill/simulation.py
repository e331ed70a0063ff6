"""One deterministic drillstring simulation -> xarray.Dataset.

    ds = uqdrill.simulate(uqdrill.Parameters.preset("enoc2014"), t_end=20.0, n_elements=500)
    float(ds.rop), int(ds.n_shocks)

The finite-element model and its reduced basis depend only on the structural
parameters and are cached (`uqdrill.rom.cached_reduced_basis`), so a study that varies
friction, wall or bit-rock parameters builds them once per worker.
"""

from __future__ import annotations

import json
import math
import sys
from dataclasses import asdict
from typing import Iterable, Mapping

import numpy as np
import xarray as xr

from .forces import bit_force, bit_torque
from .integrate.solver import IntegrationResult, SimulationError, SolverSettings, integrate
from .params import Parameters
from .rom.basis import Bands, ReducedBasis, cached_reduced_basis
from .rom.operators import ReducedOperators, build_operators, reaction_at_origin

__all__ = ["simulate", "SimulationError", "SolverSettings", "PAPER_SNAPSHOTS", "QOI_NAMES", "QOI_UNITS"]

PAPER_SNAPSHOTS = (0.10, 1.18, 7.20, 15.56)
QOI_UNITS = {
    "rop": ("m/s", "rate of penetration: mean bit axial velocity over the window"),
    "n_shocks": ("1", "number of wall shocks (node transitions into contact) in the window"),
    "max_lateral_displacement": ("m", "maximum radial displacement sqrt(v^2 + w^2) over nodes and window"),
    "stick_slip_severity": ("1", "(max - min) / mean of the bit rotation speed over the window"),
    "efficiency": ("1", "energy dissipated at the bit / energy injected at x = 0 over the window"),
    "mean_weight_on_bit": ("N", "mean weight on bit -F_BR over the window"),
    "mean_torque_on_bit": ("N m", "mean torque on bit -T_BR over the window"),
}
QOI_NAMES = tuple(QOI_UNITS)
MIN_ELEMENTS = 4


def _check_positive(name, value):
    if isinstance(value, bool) or not isinstance(value, (int, float, np.floating, np.integer)) or not math.isfinite(value) or value <= 0:
        raise ValueError(f"{name} = {value!r} must be a positive finite number")


def validate_arguments(t_end, n_elements, output_interval, transient, snapshot_times) -> np.ndarray:
    """Checks done before any work; returns the snapshot times to use."""
    _check_positive("t_end", t_end)
    if isinstance(n_elements, bool) or not isinstance(n_elements, (int, np.integer)) or n_elements < MIN_ELEMENTS:
        raise ValueError(f"n_elements = {n_elements!r} is too few; allowed: integer >= {MIN_ELEMENTS}")
    _check_positive("output_interval", output_interval)
    if output_interval > t_end:
        raise ValueError(f"output_interval = {output_interval!r} s is larger than the window t_end = {t_end!r} s")
    if not (isinstance(transient, (int, float)) and math.isfinite(transient) and 0 <= transient < t_end):
        raise ValueError(f"transient = {transient!r} s must lie in [0, t_end = {t_end!r} s)")
    if t_end - transient < output_interval:
        raise ValueError(
            f"the window after the transient ({t_end - transient:g} s) is shorter than output_interval = {output_interval:g} s"
        )
    if snapshot_times is None:
        return np.array([t for t in PAPER_SNAPSHOTS if t <= t_end])
    snaps = np.asarray(list(snapshot_times), dtype=float)
    bad = snaps[(snaps < 0) | (snaps > t_end) | ~np.isfinite(snaps)]
    if bad.size:
        raise ValueError(f"snapshot_times {bad.tolist()} outside the window [0, t_end = {t_end} s]")
    return np.sort(snaps)


class Drillstring:
    """A built drillstring model (FE model, reduced basis, operators) ready to integrate.

    Building it costs the eigen-solution; `run(params)` reuses it for any parameters
    that share the structural ones (see `uqdrill.rom.basis.structural_key`).
    """

    def __init__(self, params: Parameters, n_elements: int = 500, bands: Bands | None = None, n_gauss_nl: int = 1):
        self.params = params
        self.n_elements = int(n_elements)
        self.bands = bands or Bands()
        self.n_gauss_nl = n_gauss_nl
        self.basis: ReducedBasis = cached_reduced_basis(params, self.n_elements, self.bands)
        self.ops: ReducedOperators = build_operators(self.basis, params, n_gauss_nl)

    def for_parameters(self, params: Parameters) -> "Drillstring":
        from .rom.basis import structural_key

        if structural_key(params) == structural_key(self.params):
            new = object.__new__(Drillstring)
            new.__dict__.update(self.__dict__)
            new.params = params
            new.ops = build_operators(self.basis, params, self.n_gauss_nl)
            return new
        return Drillstring(params, self.n_elements, self.bands, self.n_gauss_nl)


def simulate(
    params: Parameters | None = None,
    t_end: float = 20.0,
    n_elements: int = 500,
    *,
    output_interval: float = 1e-3,
    transient: float = 0.0,
    snapshot_times: Iterable[float] | None = None,
    solver: SolverSettings | Mapping | None = None,
    bands: Bands | None = None,
    progress: bool | None = None,
    kernel: str = "numba",
    model: Drillstring | None = None,
) -> xr.Dataset:
    """Integrate the drillstring over [0, t_end] and return the results as a Dataset.

    params: uqdrill.Parameters (default: the enoc2014 preset).
    output_interval: spacing of the uniform output grid [s]. transient: the scalar
    quantities of interest are computed over [transient, t_end]. snapshot_times:
    instants of the deformed-shape snapshots (default: the paper's 0.10, 1.18, 7.20,
    15.56 s that fall in the window). solver: SolverSettings or a dict of its fields.
    progress: a progress bar on stderr (default: when stderr is a terminal).
    Raises ValueError for bad arguments (before any work) and SimulationError when a
    realisation diverges (with the time and the cause).
    """
    params = params or Parameters.preset("enoc2014")
    if not isinstance(params, Parameters):
        raise ValueError(f"params must be a uqdrill.Parameters, got {type(params).__name__}")
    snaps = validate_arguments(t_end, n_elements, output_interval, transient, snapshot_times)
    if solver is None:
        solver = SolverSettings()
    elif isinstance(solver, Mapping):
        solver = SolverSettings(**solver)
    n_out = int(math.floor(t_end / output_interval + 1e-9)) + 1
    t_out = np.arange(n_out) * output_interval
    if model is None:
        model = Drillstring(params, n_elements, bands, solver.n_gauss_nl)
    elif model.params is not params:
        model = model.for_parameters(params)
    bar = None
    cb = None
    if progress is None:
        progress = sys.stderr.isatty()
    if progress:
        from tqdm.auto import tqdm

        bar = tqdm(total=float(t_end), unit="s", desc="simulate", bar_format="{l_bar}{bar}| {n:.2f}/{total:.2f} s [{elapsed}<{remaining}]")

        def cb(t):
            bar.n = min(t, t_end)
            bar.refresh()

    try:
        res = integrate(model.ops, params, solver, t_end, t_out, snaps, progress=cb, kernel=kernel)
    finally:
        if bar is not None:
            bar.close()
    return to_dataset(res, model, params, solver, transient, output_interval)


# --------------------------------------------------------------------------- results
def _reactions(ops: ReducedOperators, params: Parameters, res: IntegrationResult):
    g = ops.gp_first
    vp = res.eta[:, ops.gp_v.cols] @ ops.gp_v.mat[g].T
    wp = res.eta[:, ops.gp_w.cols] @ ops.gp_w.mat[g].T
    return reaction_at_origin(
        res.eta, res.etad, res.etadd, params.c, params.v0, params.omega, ops.re_lift_u, ops.re_lift_t,
        ops.re_Mu, ops.re_Ku, ops.re_Mt, ops.re_Kt, vp, wp, ops.gp_EAw[g], ops.gp_first_dNu0,
    )


def _nodal(block, eta):
    return eta[..., block.cols] @ block.mat.T


def to_dataset(res: IntegrationResult, model: Drillstring, params: Parameters, solver: SolverSettings, transient: float, output_interval: float) -> xr.Dataset:
    from . import __version__

    ops, rb = model.ops, model.basis
    t = res.t_out
    ub = params.v0 * t + res.eta @ ops.bit_u
    udb = params.v0 + res.etad @ ops.bit_u
    txdb = params.omega + res.etad @ ops.bit_tx
    fbr, _ = bit_force(udb, params.gamma_br, params.alpha_br, params.bit_velocity_eps)
    tbr = bit_torque(fbr, txdb, params.mu_br, params.bit_regularisation)
    ru, rt = _reactions(ops, params, res)
    mid = ops.mid_node
    v_all = _nodal(ops.nd_v, res.eta)  # (n_out, n_nodes)
    w_all = _nodal(ops.nd_w, res.eta)
    r_all = np.hypot(v_all, w_all)
    n_contact = (r_all[:, ops.contact_nodes] > params.gap).sum(axis=1)
    vmid = v_all[:, mid]
    wmid = w_all[:, mid]
    vdmid = res.etad[:, ops.nd_v.cols] @ ops.nd_v.mat[mid]
    wdmid = res.etad[:, ops.nd_w.cols] @ ops.nd_w.mat[mid]
    snap_v = _nodal(ops.nd_v, res.eta_snap)
    snap_w = _nodal(ops.nd_w, res.eta_snap)

    win = t >= transient - 1e-12
    i0 = int(np.argmax(win))
    tw = t[win]
    span = tw[-1] - tw[0]
    rop = (ub[-1] - ub[i0]) / span
    mean_tx = float(np.mean(txdb[win]))
    severity = float((txdb[win].max() - txdb[win].min()) / mean_tx) if mean_tx != 0 else float("nan")
    e_in = res.energy[-1, 0] - res.energy[i0, 0]
    e_bit = res.energy[-1, 1] - res.energy[i0, 1]
    efficiency = e_bit / e_in if e_in > 0 else float("nan")
    shocks_window = int(res.shocks_per_bin[i0:].sum())
    qoi = {
        "rop": float(rop),
        "n_shocks": shocks_window,
        "max_lateral_displacement": float(r_all[win].max()),
        "stick_slip_severity": severity,
        "efficiency": float(efficiency),
        "mean_weight_on_bit": float(np.mean(-fbr[win])),
        "mean_torque_on_bit": float(np.mean(-tbr[win])),
    }
    for k, v in qoi.items():
        if not np.isfinite(v):
            raise SimulationError(f"quantity of interest {k!r} is not finite ({v}); the realisation is not usable", cause=k)

    def var(dims, data, units, long_name):
        return xr.Variable(dims, data, attrs={"units": units, "long_name": long_name})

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
        "mid_w_velocity": var(T, wdmid, "m/s", "lateral velocity dw/dt at x = L/2"),
        "n_contact": var(T, n_contact.astype(np.int32), "1", "number of nodes in contact with the wall"),
        "shocks": var(T, res.shocks_per_bin.astype(np.int32), "1", "shocks in [time, time + output_interval)"),
        "energy_injected": var(T, res.energy[:, 0], "J", "cumulative energy injected at x = 0"),
        "energy_bit": var(T, res.energy[:, 1], "J", "cumulative energy dissipated at the bit"),
        "shocks_per_node": var(("node",), res.shocks_per_node.astype(np.int32), "1", "shocks per node over the whole run"),
        "snapshot_v": var(("snapshot_time", "node"), snap_v, "m", "deformed shape v(x) at the snapshot times"),
        "snapshot_w": var(("snapshot_time", "node"), snap_w, "m", "deformed shape w(x) at the snapshot times"),
        "modal_coordinates": var(("time", "mode"), res.eta, "m kg^0.5", "reduced coordinates of the elastic motion"),
    }
    for k, v in qoi.items():
        u, ln = QOI_UNITS[k]
        data_vars[k] = var((), v, u, ln)
    coords = {
        "time": ("time", t, {"units": "s"}),
        "node": ("node", np.arange(ops.n_nodes)),
        "x": ("node", ops.node_x, {"units": "m", "long_name": "position along the string"}),
        "snapshot_time": ("snapshot_time", res.t_snap, {"units": "s"}),
        "mode": ("mode", np.arange(ops.m)),
        "mode_frequency": ("mode", np.array([m.frequency_hz for m in rb.modes]), {"units": "Hz"}),
        "mode_kind": ("mode", np.array([m.kind if m.plane is None else f"{m.kind}_{m.plane}" for m in rb.modes], dtype=object)),
    }
    stats = dict(res.stats)
    attrs = {
        "title": "uqdrill drillstring simulation (Cunha Jr, Soize, Sampaio ENOC 2014 model)",
        "uqdrill_version": __version__,
        "parameters": json.dumps(params.to_dict()),
        "solver": json.dumps(solver.to_dict()),
        "n_elements": model.n_elements,
        "basis_size": ops.m,
        "bands": json.dumps(asdict(model.bands)),
        "t_end": float(t[-1]),
        "transient": float(transient),
        "output_interval": float(output_interval),
        "max_lateral_displacement_all_steps": res.max_lateral,
        "energy_injected_total": res.energy_in,
        "energy_bit_total": res.energy_bit,
        "solver_stats": json.dumps(stats),
    }
    for k in ("steps", "rejected_steps", "iterations", "min_step", "wall_time"):
        attrs[f"solver_{k}"] = stats[k]
    return xr.Dataset(data_vars, coords=coords, attrs=attrs)


def quantities(ds: xr.Dataset) -> dict[str, float]:
    """The scalar quantities of interest of a simulation Dataset as plain floats."""
    return {k: float(ds[k]) for k in QOI_NAMES}
