"""Driver of the time integration: settings, the kernel contract, chunked calls of the kernel."""

from __future__ import annotations

import math
import time as _time
from dataclasses import asdict, dataclass, field

import numpy as np

from ..determinism import one_blas_thread
from ..forces.laws import BIT_REGULARISATION_CODES
from ..params import Parameters
from ..rom.operators import ReducedOperators, RowBlock
from . import contract as kc
from . import newmark as nk

METHODS = ("newton", "fixed_point")
WALL_SCHEMES = ("discrete_gradient", "trapezoidal")
#: SolverSettings.onset_lookahead -> contract.Settings.onset_lookahead
ONSET_LOOKAHEAD = {"off": kc.LOOKAHEAD_OFF, "on": kc.LOOKAHEAD_ON, "count": kc.LOOKAHEAD_COUNT}
#: the range of SolverSettings.onset_margin [m]
ONSET_MARGIN_RANGE = (-1e-3, 1e-3)
#: solver settings of the step control's cost: the onset look-ahead takes at dt_contact the steps the
#: contact step control would redo at dt_contact, the Newton damping converges steps that would be halved
#: after max_iter iterations (docs/model.md). They change the trajectories only where they take other
#: steps (the ensemble means over 5-20 s within the spread of the step settings, docs/model.md,
#: far less than a window check resolves). The settings match of a window check
#: (`uqdrill.report.window.match_record`) leaves them out, so that the checks recorded before they existed hold.
COST_ONLY_SETTINGS = ("onset_lookahead", "onset_margin", "newton_damping")
#: Solver settings of the kernel before the contact audit (issue 8), for comparisons only: the
#: trapezoidal wall with its 0.1 ms contact step and geometric tangent every 5 steps, without the step
#: control added since (the onset look-ahead, the Newton damping). (With
#: today's 0.25 ms contact step the trapezoidal wall injects ~6x more energy per release and the
#: 20 s paper run turns into a different, far more violent and slower simulation.)
BEFORE_AUDIT = {"wall_scheme": "trapezoidal", "dt_contact": 1e-4, "geometric_tangent_every": 5, "onset_lookahead": "off",
                "newton_damping": False}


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
    wall_scheme: how the elastic wall force enters a step. "discrete_gradient" (default): its
        step average is the discrete gradient of the wall potential, so its work is exactly
        minus the change of that potential, through impacts and releases alike (energy
        consistent); "trapezoidal": the average of its end values, as plain Newmark, which
        makes or loses about k delta_n |delta_n+1| / 2 of energy whenever a node enters or
        leaves the wall inside a step (docs/model.md).
    refine_release: a step in which a node leaves the wall is redone with dt_contact too, as
        a step in which a node enters it is.
    onset_lookahead: "on": a step longer than dt_contact whose predicted end (the Taylor step
        eta + dt etad + dt^2/2 etadd, the Newton iteration's first iterate) puts a node that is out
        of the wall now within onset_margin of it (indentation > -onset_margin) is taken at
        dt_contact at once, instead of being solved, found to enter the wall and redone; the onsets
        it misses are still redone (the default). "off": every onset is found on the solved step. "count": as
        "off", the prediction only counted against the solved steps (stats lookahead_*).
    onset_margin: [m], in ONSET_MARGIN_RANGE: how near the wall the predicted end must come
        (negative: how far into it).
    newton_damping: True (default): from the third Newton iteration on, an increment at least half
        as long as the last one is taken at half its length (the iteration of a long step can cycle
        between two iterates, a node's contact switching on and off, until the step is halved after
        max_iter iterations; `control.newton_damping`). False: every increment taken whole. Not used by
        the fixed-point method.
    t_startup, dt_startup: steps are at most dt_startup (but not below dt_min, nor above dt) while
        t < t_startup (0: no start-up phase), to resolve the
        switch-on of the bit force and the first fall of the whole string onto the wall
        (~55 ms) with its impact (docs/model.md).
    """

    method: str = "newton"
    dt: float = 2.5e-3
    dt_contact: float = 2.5e-4
    dt_min: float = 1e-8
    tol: float = 1e-6
    max_iter: int = 30
    coarsen_after: int = 4
    geometric_tangent_every: int = 20
    n_gauss_nl: int = 1
    beta: float = 0.25
    gamma: float = 0.5
    wall_scheme: str = "discrete_gradient"
    refine_release: bool = False
    onset_lookahead: str = "on"
    onset_margin: float = 0.0
    newton_damping: bool = True
    t_startup: float = 0.1
    dt_startup: float = 2.5e-5

    def __post_init__(self):
        if self.method not in METHODS:
            raise ValueError(f"solver method {self.method!r} unknown; choose one of {METHODS}")
        if self.wall_scheme not in WALL_SCHEMES:
            raise ValueError(f"solver setting 'wall_scheme' = {self.wall_scheme!r} unknown; choose one of {WALL_SCHEMES}")
        for name in ("dt", "dt_contact", "dt_min", "tol", "dt_startup"):
            v = getattr(self, name)
            if isinstance(v, bool) or not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise ValueError(f"solver setting {name!r} = {v!r} must be a positive finite number")
        if self.dt_contact > self.dt:
            raise ValueError(f"solver setting 'dt_contact' = {self.dt_contact} must be <= dt = {self.dt}")
        if self.dt_min > self.dt_contact:
            raise ValueError(f"solver setting 'dt_min' = {self.dt_min} must be <= dt_contact = {self.dt_contact}")
        if isinstance(self.t_startup, bool) or not (isinstance(self.t_startup, (int, float)) and math.isfinite(self.t_startup) and self.t_startup >= 0):
            raise ValueError(f"solver setting 't_startup' = {self.t_startup!r} s must be a finite number >= 0")
        if not isinstance(self.onset_lookahead, str) or self.onset_lookahead not in ONSET_LOOKAHEAD:
            raise ValueError(f"solver setting 'onset_lookahead' = {self.onset_lookahead!r} unknown; choose one of "
                             f"{tuple(ONSET_LOOKAHEAD)}")
        lo, hi = ONSET_MARGIN_RANGE
        m = self.onset_margin
        if isinstance(m, bool) or not (isinstance(m, (int, float)) and math.isfinite(m) and lo <= m <= hi):
            raise ValueError(f"solver setting 'onset_margin' = {m!r} m must be a finite number in [{lo:g}, {hi:g}] m")
        for name in ("refine_release", "newton_damping"):
            if not isinstance(getattr(self, name), bool):
                raise ValueError(f"solver setting {name!r} = {getattr(self, name)!r} must be True or False")
        for name in ("max_iter", "coarsen_after", "geometric_tangent_every", "n_gauss_nl"):
            v = getattr(self, name)
            if isinstance(v, bool) or not (isinstance(v, int) and v >= 1):
                raise ValueError(f"solver setting {name!r} = {v!r} must be an integer >= 1")

    def to_dict(self) -> dict:
        return asdict(self)


def kernel_operators(ops: ReducedOperators, p: Parameters) -> kc.Operators:
    """The `contract.Operators` of a built model for the force-side parameters `p`.

    Every field but the parameters is the field of `ops` of the same name (`_operator_field`)."""
    fields = {name: _operator_field(ops, name) for name in kc.Operators._fields if name not in kc.PARAMETER_OPERATORS}
    return kc.Operators(**fields, **_parameter_operators(p))


def _operator_field(ops: ReducedOperators, name: str):
    """The field `name` of `contract.Operators` from `ops`: the field of that name, the matrix or
    columns of a RowBlock (``X_mat``, ``X_cols``), or a derived one (`contract.DERIVED_OPERATORS`)."""
    if name in kc.DERIVED_OPERATORS:
        base, how = kc.DERIVED_OPERATORS[name]
        mat = getattr(ops, base).mat
        return _f64(mat.T) if how == "transpose" else _f64(np.linalg.norm(mat, axis=1))
    base, _, part = name.rpartition("_")
    block = getattr(ops, base, None) if part in ("mat", "cols") else None
    if isinstance(block, RowBlock):
        return _f64(block.mat) if part == "mat" else _i64(block.cols)
    if not hasattr(ops, name):
        raise AttributeError(f"contract.Operators.{name}: no field of that name in ReducedOperators (nor a RowBlock "
                             f"{base!r}, nor a derived field of contract.DERIVED_OPERATORS)")
    v = getattr(ops, name)
    if name in kc.INTEGER_OPERATORS:
        return _i64(v)
    return float(v) if np.ndim(v) == 0 else _f64(v)


def _f64(a):
    return np.ascontiguousarray(a, dtype=np.float64)


def _i64(a):
    return np.ascontiguousarray(a, dtype=np.int64)


def _parameter_operators(p: Parameters) -> dict:
    """The parameter fields of `contract.Operators` (`contract.PARAMETER_OPERATORS`), SI."""
    return dict(
        c=float(p.c), omega=float(p.omega), v0=float(p.v0), k1=float(p.k_fs1), k2=float(p.k_fs2),
        cfs=float(p.c_fs), mufs=float(p.mu_fs), rbh=float(p.R_bh), gap=float(p.gap), epsf=float(p.friction_eps),
        fsign=1.0 if p.friction_sign == "dissipative" else -1.0,
        # the bit-torque coefficient mu_BR l [m] (T_BR = mu_BR l F_BR xi; l = bit_torque_length, 1 m by default:
        # mu_BR * 1.0 is mu_BR exactly, so default runs are unchanged bit for bit)
        gbr=float(p.gamma_br), abr=float(p.alpha_br), mubr=float(p.mu_br) * float(p.bit_torque_length),
        bitreg=float(BIT_REGULARISATION_CODES[p.bit_regularisation]), biteps=float(p.bit_velocity_eps),
    )


def kernel_settings(s: SolverSettings, shock_separation: float, shock_release: float) -> kc.Settings:
    return kc.Settings(
        dt=float(s.dt), dt_contact=float(s.dt_contact), dt_min=float(s.dt_min), tol=float(s.tol),
        max_iter=int(s.max_iter), method=0 if s.method == "newton" else 1, coarsen_after=int(s.coarsen_after),
        geo_every=int(s.geometric_tangent_every), beta=float(s.beta), gamma=float(s.gamma),
        t_startup=float(s.t_startup), dt_startup=float(s.dt_startup), refine_release=int(s.refine_release),
        onset_lookahead=ONSET_LOOKAHEAD[s.onset_lookahead], onset_margin=float(s.onset_margin),
        newton_damping=int(s.newton_damping),
        wall_scheme=kc.WALL_DISCRETE_GRADIENT if s.wall_scheme == "discrete_gradient" else kc.WALL_TRAPEZOIDAL,
        shock_separation=float(shock_separation), shock_release=float(shock_release),
    )


@dataclass
class IntegrationResult:
    t_out: np.ndarray
    eta: np.ndarray
    etad: np.ndarray
    reaction: np.ndarray  # (n_out, 2) reaction force [N] and torque [N m] at x = 0 (drive on string)
    energy: np.ndarray  # (n_out, N_E) energy balance, columns contract.ENERGY_COLUMNS
    entries_per_bin: np.ndarray  # node entries into the wall per output bin
    entries_per_node: np.ndarray
    episode_time: np.ndarray  # impact episodes
    episode_node: np.ndarray
    episode_speed: np.ndarray
    t_snap: np.ndarray
    eta_snap: np.ndarray
    energy_error: float  # max |energy residual| over all accepted steps [J]
    max_lateral: float
    stats: dict = field(default_factory=dict)

    def energy_column(self, name: str) -> np.ndarray:
        return self.energy[:, kc.ENERGY_COLUMNS.index(name)]


_CAUSES = {
    kc.STATUS_NOT_CONVERGED: "the Newmark iteration did not converge even at the minimum time step",
    kc.STATUS_NONFINITE: "the state became non-finite (diverging realisation)",
    kc.STATUS_STUCK: "the step control made no progress (a step was rejected again and again)",
}


def _grow(out: kc.Outputs) -> kc.Outputs:
    n = max(2 * out.ep_time.size, 1024)

    def grown(a):
        b = np.zeros(n, dtype=a.dtype)
        b[: a.size] = a
        return b

    return out._replace(ep_time=grown(out.ep_time), ep_node=grown(out.ep_node), ep_speed=grown(out.ep_speed))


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
    shock_separation: float = 1.0,
    shock_release: float = 5e-4,
    stop: float | None = None,
    marks: tuple = (),
) -> IntegrationResult:
    """Integrate from rest (elastic part) over [0, t_end]; outputs at t_out, snapshots at t_snap.

    stop: end the run at the first step boundary at or after this time (< t_end) instead of at
    t_end. The steps are those of the run to t_end (the step control aims at t_end; steps are
    cut only there), so every output sample up to ``stop`` equals that of the full run bit for
    bit; the samples after it stay zero (`truncate` the result). marks: times at which the wall
    time of the run so far is recorded (``stats["mark_wall_time"]``, one per mark; NaN for a
    mark the run did not reach).

    progress: optional callable(t_done) called after each chunk of simulated time.
    kernel: "numba" (compiled) or "numpy" (the reference twin, slow).
    shock_separation [m], shock_release [m]: the impact-episode definition (docs/model.md).
    The kernel runs with one BLAS thread whatever the environment, so that results do not
    depend on the thread count.
    """
    init, run = _kernel_functions(kernel)
    t_out = np.ascontiguousarray(t_out, dtype=float)
    t_snap = np.ascontiguousarray(np.sort(np.asarray([] if t_snap is None else t_snap, dtype=float)))
    st = _initial_state(ops, settings, eta0, etad0)
    out = _new_outputs(t_out, t_snap, ops.m, ops.n_nodes)
    kops = kernel_operators(ops, params)
    cfg = kernel_settings(settings, shock_separation, shock_release)
    t_run = t_end if stop is None else min(float(stop), t_end)
    with one_blas_thread():
        init(st, kops, cfg)
        _record_start(st, out)
        def call(t_stop, out):
            return run(t_stop, t_end, st, kops, cfg, out)

        out, wall, mark_wall = _run_chunks(call, st, out, t_run, chunk or max(t_end / 50.0, 0.05), marks, progress, settings)
    stats = _run_stats(st, wall, mark_wall, kernel, settings.method)
    nep = stats["episodes"]
    return IntegrationResult(
        t_out=t_out,
        eta=out.eta,
        etad=out.etad,
        reaction=out.reaction,
        energy=out.energy,
        entries_per_bin=out.entries,
        entries_per_node=out.node_entries,
        episode_time=out.ep_time[:nep].copy(),
        episode_node=out.ep_node[:nep].copy(),
        episode_speed=out.ep_speed[:nep].copy(),
        t_snap=t_snap,
        eta_snap=out.snap_eta,
        energy_error=float(st.sf[kc.S_MAXRES]),
        max_lateral=float(st.sf[kc.S_MAXR]),
        stats=stats,
    )


def _kernel_functions(kernel: str):
    """(initialise, run) of the compiled kernel or of its NumPy twin."""
    if kernel == "numba":
        return nk.initialise, nk.run
    if kernel == "numpy":
        from . import reference

        return reference.initialise, reference.run
    raise ValueError(f"kernel {kernel!r} unknown; use 'numba' or 'numpy'")


def _initial_state(ops: ReducedOperators, settings: SolverSettings, eta0, etad0) -> kc.State:
    """The kernel state at t = 0: the given (or zero) elastic coordinates, the first step."""
    m, nn = ops.m, ops.n_nodes
    st = kc.State(
        sf=np.zeros(kc.N_SF), si=np.zeros(kc.N_SI, dtype=np.int64),
        eta=np.zeros(m) if eta0 is None else np.array(eta0, dtype=float),
        etad=np.zeros(m) if etad0 is None else np.array(etad0, dtype=float),
        etadd=np.zeros(m), KG=np.zeros((m, m)), accel=np.zeros(m), delta=np.zeros(nn), xv=np.zeros(nn), xw=np.zeros(nn),
        r_ref=np.zeros(nn), eta_ref=np.zeros(m),
        engaged=np.zeros(nn, dtype=np.int8),
        fparts=np.zeros((kc.N_PARTS, m)), axq=np.zeros(ops.gp_u.cols.size), erow=np.zeros(kc.N_E),
    )
    st.sf[kc.S_DT] = min(settings.dt, max(settings.dt_startup, settings.dt_min)) if settings.t_startup > 0 else settings.dt
    st.sf[kc.S_DTMINUSED] = settings.dt
    st.sf[kc.S_ETA] = 1.0  # contraction estimate of the Newton iteration (first step: pessimistic)
    return st


def _new_outputs(t_out: np.ndarray, t_snap: np.ndarray, m: int, nn: int) -> kc.Outputs:
    """The output arrays of a run (the episode buffers grow as needed, `_grow`)."""
    n_out = t_out.size
    return kc.Outputs(
        t_out=t_out, eta=np.zeros((n_out, m)), etad=np.zeros((n_out, m)), reaction=np.zeros((n_out, 2)),
        energy=np.zeros((n_out, kc.N_E)), entries=np.zeros(n_out, dtype=np.int64),
        node_entries=np.zeros(nn, dtype=np.int64), t_snap=t_snap, snap_eta=np.zeros((t_snap.size, m)),
        ep_time=np.zeros(1024), ep_node=np.zeros(1024, dtype=np.int64), ep_speed=np.zeros(1024),
    )


def _record_start(st: kc.State, out: kc.Outputs) -> None:
    """The output samples and snapshots at t = 0, from the initialised state."""
    k0 = 0
    while k0 < out.t_out.size and out.t_out[k0] <= 1e-15:
        out.eta[k0], out.etad[k0] = st.eta, st.etad
        out.reaction[k0] = st.sf[kc.S_RU], st.sf[kc.S_RT]
        out.energy[k0] = st.erow
        k0 += 1
    st.si[kc.I_KOUT] = k0
    ks = 0
    while ks < out.t_snap.size and out.t_snap[ks] <= 1e-15:
        out.snap_eta[ks] = st.eta
        ks += 1
    st.si[kc.I_KSNAP] = ks


def _run_chunks(call, st, out, t_run, chunk, marks, progress, settings):
    """Call the kernel (``call(t_stop, out)``) chunk by chunk to t_run; returns (outputs, wall time,
    wall time at each mark).

    The chunk ends fall on the marks; a chunk end never cuts a step, so the steps stay those of
    the run to t_end."""
    marks = tuple(sorted(float(m) for m in marks))
    mark_wall = [math.nan] * len(marks)
    wall0 = _time.perf_counter()
    t_stop = 0.0
    while st.sf[kc.S_T] < t_run * (1 - 1e-12):
        t_stop = min([t_run, t_stop + chunk] + [m for m in marks if m > t_stop * (1 + 1e-12)])
        out = _run_to(call, t_stop, st, out, settings)
        for j, m in enumerate(marks):
            if math.isnan(mark_wall[j]) and st.sf[kc.S_T] >= m * (1 - 1e-12):
                mark_wall[j] = _time.perf_counter() - wall0
        if progress is not None:
            progress(float(st.sf[kc.S_T]))
    return out, _time.perf_counter() - wall0, mark_wall


def _run_to(call, t_stop, st, out, settings) -> kc.Outputs:
    """One chunk: the kernel to t_stop, growing the episode buffers when they fill; a failed
    step raises `SimulationError`. Returns the (possibly grown) outputs."""
    while True:
        try:
            status = call(t_stop, out)
        except np.linalg.LinAlgError as exc:  # a matrix of the step could not be inverted
            t_err = float(st.sf[kc.S_T])
            raise SimulationError(
                f"simulation failed after t = {t_err:.6g} s: a matrix of the step is not invertible ({exc}); "
                f"{_CAUSES[kc.STATUS_NONFINITE]}", time=t_err, cause=_CAUSES[kc.STATUS_NONFINITE]) from exc
        if status != kc.STATUS_BUFFER_FULL:
            break
        out = _grow(out)
    if status != kc.STATUS_OK:
        t_err = float(st.sf[kc.S_ERRT])
        cause = _CAUSES.get(int(status), f"status {status}")
        raise SimulationError(
            f"simulation failed at t = {t_err:.6g} s: {cause} "
            f"(step {int(st.si[kc.I_STEPS])}, dt_min = {settings.dt_min:g} s, method {settings.method})",
            time=t_err,
            cause=cause,
        )
    return out


def _run_stats(st: kc.State, wall: float, mark_wall: list, kernel: str, method: str) -> dict:
    """The counters of the run (`IntegrationResult.stats`)."""
    steps = int(st.si[kc.I_STEPS])
    return {
        "steps": steps,
        "rejected_steps": int(st.si[kc.I_REJ]),
        "rejected_for_contact": int(st.si[kc.I_REJCONT]),
        "rejected_for_release": int(st.si[kc.I_REJREL]),
        # the onset look-ahead (SolverSettings.onset_lookahead; `control.onset_ahead`, `tally_lookahead`)
        "lookahead_fired": int(st.si[kc.I_LAFIRE]),
        "lookahead_false": int(st.si[kc.I_LAFALSE]),
        "lookahead_missed": int(st.si[kc.I_LAMISS]),
        "iterations": int(st.si[kc.I_ITER]),
        "damped_iterations": int(st.si[kc.I_DAMPED]),  # SolverSettings.newton_damping
        "iterations_per_step": float(st.si[kc.I_ITER]) / max(steps, 1),
        "tangent_refreshes": int(st.si[kc.I_REFRESH]),
        "geometric_tangents": int(st.si[kc.I_GEOTAN]),
        "min_step": float(st.sf[kc.S_DTMINUSED]),
        "node_entries": int(st.si[kc.I_ENTRIES]),
        "episodes": int(st.si[kc.I_NEP]),
        "energy_error": float(st.sf[kc.S_MAXRES]),
        "wall_time": wall,
        "mark_wall_time": mark_wall,
        "kernel": kernel,
        "method": method,
    }
