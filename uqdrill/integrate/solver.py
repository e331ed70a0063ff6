"""Driver of the time integration: settings, packing, chunked calls of the kernel."""

from __future__ import annotations

import math
import time as _time
from dataclasses import asdict, dataclass, field

import numpy as np

from ..params import Parameters
from ..rom.operators import ReducedOperators
from . import newmark as nk

METHODS = ("newton", "fixed_point")


class SimulationError(RuntimeError):
    """A realisation that could not be integrated (never returned as NaN results)."""

    def __init__(self, message: str, time: float | None = None, cause: str | None = None):
        super().__init__(message)
        self.time = time
        self.cause = cause


@dataclass(frozen=True)
class SolverSettings:
    """Newmark (gamma = 1/2, beta = 1/4) with adaptive step.

    method: "newton" (default; contact, friction and bit tangents every iteration, the
        geometric tangent refreshed every `geometric_tangent_every` steps) or
        "fixed_point" (the published scheme: linear part implicit, forces lagged).
    dt: nominal step [s] (paper: 2.5 ms). dt_contact: step used to resolve a wall impact
        (a step in which a node enters the wall is redone with it). dt_min: smallest
        step before the run is declared diverged. tol: relative tolerance on the
        acceleration increment. max_iter: iterations per step before halving the step.
    coarsen_after: quiet steps before the step is doubled back towards dt.
    """

    method: str = "newton"
    dt: float = 2.5e-3
    dt_contact: float = 1e-4
    dt_min: float = 1e-8
    tol: float = 1e-6
    max_iter: int = 30
    coarsen_after: int = 4
    geometric_tangent_every: int = 5
    n_gauss_nl: int = 1
    beta: float = 0.25
    gamma: float = 0.5

    def __post_init__(self):
        if self.method not in METHODS:
            raise ValueError(f"solver method {self.method!r} unknown; choose one of {METHODS}")
        for name in ("dt", "dt_contact", "dt_min", "tol"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise ValueError(f"solver setting {name!r} = {v!r} must be a positive finite number")
        if self.dt_contact > self.dt:
            raise ValueError(f"solver setting 'dt_contact' = {self.dt_contact} must be <= dt = {self.dt}")
        if self.dt_min > self.dt_contact:
            raise ValueError(f"solver setting 'dt_min' = {self.dt_min} must be <= dt_contact = {self.dt_contact}")
        for name in ("max_iter", "coarsen_after", "geometric_tangent_every", "n_gauss_nl"):
            v = getattr(self, name)
            if not (isinstance(v, int) and v >= 1):
                raise ValueError(f"solver setting {name!r} = {v!r} must be an integer >= 1")

    def to_dict(self) -> dict:
        return asdict(self)


def pack_parameters(p: Parameters, ops: ReducedOperators) -> np.ndarray:
    prm = np.zeros(nk.N_PRM)
    prm[nk.P_C] = p.c
    prm[nk.P_OMEGA] = p.omega
    prm[nk.P_V0] = p.v0
    prm[nk.P_K1] = p.k_fs1
    prm[nk.P_K2] = p.k_fs2
    prm[nk.P_CFS] = p.c_fs
    prm[nk.P_MUFS] = p.mu_fs
    prm[nk.P_RBH] = p.R_bh
    prm[nk.P_GAP] = p.gap
    prm[nk.P_EPSF] = p.friction_eps
    prm[nk.P_FSIGN] = 1.0 if p.friction_sign == "dissipative" else -1.0
    prm[nk.P_GBR] = p.gamma_br
    prm[nk.P_ABR] = p.alpha_br
    prm[nk.P_MUBR] = p.mu_br
    prm[nk.P_BITREG] = {"ritto2009": 0.0, "tanh": 1.0}[p.bit_regularisation]
    prm[nk.P_BITEPS] = p.bit_velocity_eps
    prm[nk.P_LIFTU] = ops.re_lift_u
    prm[nk.P_LIFTT] = ops.re_lift_t
    prm[nk.P_DNU0] = ops.gp_first_dNu0
    return prm


def pack_settings(s: SolverSettings) -> np.ndarray:
    cfg = np.zeros(nk.N_CFG)
    cfg[nk.C_DT] = s.dt
    cfg[nk.C_DTC] = s.dt_contact
    cfg[nk.C_DTMIN] = s.dt_min
    cfg[nk.C_TOL] = s.tol
    cfg[nk.C_MAXIT] = s.max_iter
    cfg[nk.C_METHOD] = 0.0 if s.method == "newton" else 1.0
    cfg[nk.C_COARSEN] = s.coarsen_after
    cfg[nk.C_GEOAGE] = s.geometric_tangent_every
    cfg[nk.C_BETA] = s.beta
    cfg[nk.C_GAMMA] = s.gamma
    return cfg


def operator_args(ops: ReducedOperators) -> tuple:
    """Operator arrays in the order of the kernel's signature (after prm, cfg)."""
    return (
        ops.gp_u.mat, ops.gp_u.cols, ops.gp_v.mat, ops.gp_v.cols, ops.gp_w.mat, ops.gp_w.cols, ops.gp_EAw, ops.gp_first,
        ops.nd_v.mat, ops.nd_v.cols, ops.nd_w.mat, ops.nd_w.cols, ops.nd_tx.mat, ops.nd_tx.cols,
        ops.nd_ty.mat, ops.nd_ty.cols, ops.nd_tz.mat, ops.nd_tz.cols,
        ops.node_J, ops.contact_nodes, ops.bit_u, ops.bit_tx, ops.re_Mu, ops.re_Ku, ops.re_Mt, ops.re_Kt,
    )


@dataclass
class IntegrationResult:
    t_out: np.ndarray
    eta: np.ndarray
    etad: np.ndarray
    etadd: np.ndarray
    energy: np.ndarray  # (n_out, 2) cumulative energy injected at x = 0 and dissipated at the bit
    shocks_per_bin: np.ndarray
    shocks_per_node: np.ndarray
    t_snap: np.ndarray
    eta_snap: np.ndarray
    energy_in: float
    energy_bit: float
    max_lateral: float
    stats: dict = field(default_factory=dict)


_CAUSES = {
    nk.STATUS_NOT_CONVERGED: "the Newmark iteration did not converge even at the minimum time step",
    nk.STATUS_NONFINITE: "the state became non-finite (diverging realisation)",
    nk.STATUS_STUCK: "the step control made no progress (a step was rejected again and again)",
}


def integrate(
    ops: ReducedOperators,
    params: Parameters,
    settings: SolverSettings,
    t_end: float,
    t_out: np.ndarray,
    t_snap: np.ndarray | None = None,
    progress=None,
    chunk: float | None = None,
    kernel: str = "numba",
    eta0: np.ndarray | None = None,
    etad0: np.ndarray | None = None,
) -> IntegrationResult:
    """Integrate from rest (elastic part) over [0, t_end]; outputs at t_out, snapshots at t_snap.

    progress: optional callable(t_done) called after each chunk of simulated time.
    kernel: "numba" (compiled) or "numpy" (the reference twin, slow).
    """
    m = ops.m
    t_out = np.ascontiguousarray(t_out, dtype=float)
    t_snap = np.ascontiguousarray(np.sort(np.asarray([] if t_snap is None else t_snap, dtype=float)))
    n_out = t_out.size
    sf = np.zeros(nk.N_SF)
    si = np.zeros(nk.N_SI, dtype=np.int64)
    sf[nk.S_DT] = settings.dt
    sf[nk.S_DTMINUSED] = settings.dt
    eta = np.zeros(m) if eta0 is None else np.array(eta0, dtype=float)
    etad = np.zeros(m) if etad0 is None else np.array(etad0, dtype=float)
    etadd = np.zeros(m)
    delta_prev = np.zeros(ops.n_nodes)
    KG = np.zeros((m, m))
    prm = pack_parameters(params, ops)
    cfg = pack_settings(settings)
    opa = operator_args(ops)
    out_eta = np.zeros((n_out, m))
    out_etad = np.zeros((n_out, m))
    out_etadd = np.zeros((n_out, m))
    out_energy = np.zeros((n_out, 2))
    out_shocks = np.zeros(n_out, dtype=np.int64)
    node_shocks = np.zeros(ops.n_nodes, dtype=np.int64)
    snap_eta = np.zeros((t_snap.size, m))
    if kernel == "numba":
        init, run = nk.initialise, nk.run
    elif kernel == "numpy":
        from . import reference

        init, run = reference.initialise, reference.run
    else:
        raise ValueError(f"kernel {kernel!r} unknown; use 'numba' or 'numpy'")
    init(sf, si, eta, etad, etadd, delta_prev, KG, ops.Kr, ops.Gr, ops.f_const, prm, *opa)
    # the t = 0 output sample
    k0 = 0
    while k0 < n_out and t_out[k0] <= 1e-15:
        out_eta[k0], out_etad[k0], out_etadd[k0] = eta, etad, etadd
        k0 += 1
    si[nk.I_KOUT] = k0
    ks = 0
    while ks < t_snap.size and t_snap[ks] <= 1e-15:
        snap_eta[ks] = eta
        ks += 1
    si[nk.I_KSNAP] = ks
    chunk = chunk or max(t_end / 50.0, 0.05)
    wall0 = _time.perf_counter()
    t_stop = 0.0
    while sf[nk.S_T] < t_end * (1 - 1e-12):
        t_stop = min(t_end, t_stop + chunk)
        status = run(
            t_stop, t_end, sf, si, eta, etad, etadd, delta_prev, KG, ops.Kr, ops.Gr, ops.f_const, prm, cfg, *opa,
            t_out, out_eta, out_etad, out_etadd, out_energy, out_shocks, node_shocks, t_snap, snap_eta,
        )
        if status != nk.STATUS_OK:
            t_err = float(sf[nk.S_ERRT])
            cause = _CAUSES.get(int(status), f"status {status}")
            raise SimulationError(
                f"simulation failed at t = {t_err:.6g} s: {cause} "
                f"(step {int(si[nk.I_STEPS])}, dt_min = {settings.dt_min:g} s, method {settings.method})",
                time=t_err,
                cause=cause,
            )
        if progress is not None:
            progress(float(sf[nk.S_T]))
    wall = _time.perf_counter() - wall0
    steps = int(si[nk.I_STEPS])
    stats = {
        "steps": steps,
        "rejected_steps": int(si[nk.I_REJ]),
        "rejected_for_contact": int(si[nk.I_REJCONT]),
        "iterations": int(si[nk.I_ITER]),
        "iterations_per_step": float(si[nk.I_ITER]) / max(steps, 1),
        "tangent_refreshes": int(si[nk.I_REFRESH]),
        "geometric_tangents": int(si[nk.I_GEOTAN]),
        "min_step": float(sf[nk.S_DTMINUSED]),
        "wall_time": wall,
        "kernel": kernel,
        "method": settings.method,
    }
    return IntegrationResult(
        t_out=t_out,
        eta=out_eta,
        etad=out_etad,
        etadd=out_etadd,
        energy=out_energy,
        shocks_per_bin=out_shocks,
        shocks_per_node=node_shocks,
        t_snap=t_snap,
        eta_snap=snap_eta,
        energy_in=float(sf[nk.S_EIN]),
        energy_bit=float(sf[nk.S_EBIT]),
        max_lateral=float(sf[nk.S_MAXR]),
        stats=stats,
    )
