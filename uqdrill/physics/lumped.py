"""A lumped axial-torsional model of the drillstring and its bit: the cheap model of a multifidelity study.

    from uqdrill.physics.lumped import LumpedDrillstringModel
    model = LumpedDrillstringModel(Parameters.preset("enoc2014"), t_end=20.0, transient=1.5)
    model({"alpha_br": 190.0, "mu_br": 0.05})   # -> {"rop": ..., "mean_weight_on_bit": ..., ...}

The string is a fixed-free chain of ``segments`` equal springs (axial EA / h, torsional G I_p / h,
h = L / segments) between lumped masses (rho A h and rho I_p h at the inner nodes, half of them at
the bit; the half-node at x = 0 moves with the drive). The drive imposes u = V0 t and
theta = Omega t at x = 0; the bit-rock force and torque (`uqdrill.physics.forces.laws`, the very
functions of the finite-element kernel) act at the last node. Damping is the FE model's C = c M on
the absolute velocities. The torsional wall friction of the FE model (ENOC Eq. 3) acts at every
node with the normal force of the string's own weight m_i g (the string resting on the low side of
the borehole; ``wall_normal="none"`` turns it off). No lateral motion: no buckling, no shocks, no
whirl (docs/model.md, "Lumped axial-torsional model").

It starts from the FE model's initial state: no deformation, every node moving with the drive
(velocity V0 and Omega). The quantities of interest over the window [transient, t_end] are
computed by the FE model's own code (`uqdrill.physics.collect._quantities`, which calls
`uqdrill.physics.window.window_quantities`) from the bit series on the same output grid: same
definitions, formulas and units.
"""

from __future__ import annotations

import dataclasses
import math
from types import SimpleNamespace
from typing import Any, Mapping

import numba
import numpy as np

from .collect import _quantities
from .forces import laws
from .outputs import QOI_UNITS
from .params import Parameters
from .rom.random_reduced import DISPERSION_INPUTS
from .simulation import SimulationError, SimulationSettings

__all__ = ["LumpedDrillstringModel", "LumpedSeries", "LUMPED_QOIS", "LUMPED_SETTINGS", "IGNORED_PARAMETERS",
           "chain_frequencies"]

#: the SimulationSettings fields the lumped model uses (any other is refused, named)
LUMPED_SETTINGS = ("t_end", "transient", "output_interval", "stick_speed")

#: the quantities of interest it gives (the FE model's definitions, over the window)
LUMPED_QOIS = ("rop", "mean_weight_on_bit", "mean_torque_on_bit", "stick_slip_severity", "efficiency",
               "axial_efficiency", "bit_speed_cov", "stick_fraction", "stored_energy_share",
               "rop_se", "mean_weight_on_bit_se", "mean_torque_on_bit_se", "stick_fraction_se",
               "axial_efficiency_se", "efficiency_se", "bit_speed_cov_se")

#: Parameters fields accepted in ``values`` but without effect on the lumped model (lateral only)
IGNORED_PARAMETERS = ("k_fs1", "k_fs2", "c_fs", "I", "kappa", "gravity_direction", "strain_model", "left_end")

WALL_NORMALS = ("weight", "none")
MASS_MODELS = ("lumped", "first_mode")


def chain_frequencies(segments: int, stiffness_per_length: float, mass_per_length: float, length: float,
                      n: int | None = None) -> np.ndarray:
    """Natural frequencies [Hz] of the fixed-free chain of the model (closed form).

    The chain of N springs k = S / h and masses m = mu h (m / 2 at the free end) is half of a
    fixed-fixed chain of 2N springs, whose symmetric modes give
    omega_j = 2 sqrt(k / m) sin((2j - 1) pi / (4N)), j = 1 .. N; they tend to the rod's
    (2j - 1) pi c / (2L), c = sqrt(S / mu), with a relative error ~ -((2j - 1) pi / (4N))^2 / 6.
    """
    h = length / segments
    j = np.arange(1, (n or segments) + 1)
    k, m = stiffness_per_length / h, mass_per_length * h
    return 2.0 * math.sqrt(k / m) * np.sin((2 * j - 1) * math.pi / (4 * segments)) / (2 * math.pi)


@dataclasses.dataclass
class LumpedSeries:
    """The series of one lumped run on the output grid (SI units) and its energy balance.

    ``bit_twist`` [rad] is the bit's rotation relative to the drive's, theta(L) - Omega t.

    ``energy_*`` are cumulative works [J] from t = 0 (``energy_injected`` by the drive at x = 0,
    ``energy_bit`` dissipated at the bit, ``work_damping`` and ``work_friction`` <= 0 done on the
    string), ``energy_mechanical`` [J] the kinetic plus strain energy; ``energy_residual`` is
    E_mech(t) - E_mech(0) - (injected - bit + damping + friction works), zero up to the
    integration tolerance.
    """

    time: np.ndarray
    bit_displacement: np.ndarray
    bit_twist: np.ndarray
    bit_velocity: np.ndarray
    bit_rotation_speed: np.ndarray
    weight_on_bit: np.ndarray
    torque_on_bit: np.ndarray
    reaction_force: np.ndarray
    reaction_torque: np.ndarray
    energy_injected: np.ndarray
    energy_bit: np.ndarray
    work_damping: np.ndarray
    work_friction: np.ndarray
    energy_mechanical: np.ndarray
    stats: dict

    @property
    def energy_residual(self) -> np.ndarray:
        works = self.energy_injected - self.energy_bit + self.work_damping + self.work_friction
        return self.energy_mechanical - self.energy_mechanical[0] - works


_bit_force = numba.njit(laws.bit_force)
_bit_regularisation = numba.njit(laws.bit_regularisation)
_bit_torque = numba.njit(laws.bit_torque)
_friction_torque = numba.njit(laws.friction_torque)

# the scalars of one realisation, in the order of the array `pr` of the kernel
_V0, _OMEGA, _C, _GAMMA, _ALPHA, _BEPS, _KIND, _MUT, _MUFS, _RBH, _FEPS, _FSIGN, _KA, _KT, _M0, _J0 = range(16)


@numba.njit(cache=False)
def _rhs(y, pr, m, j, normal, n, out):
    """dy/dt of the chain (`_Chain`) at state y, written into `out` (no allocation)."""
    v0, om, c, ka, kt = pr[_V0], pr[_OMEGA], pr[_C], pr[_KA], pr[_KT]
    fb, _ = _bit_force(v0 + y[2 * n - 1], pr[_GAMMA], pr[_ALPHA], pr[_BEPS])
    xi, dxi = _bit_regularisation(om + y[4 * n - 1], int(pr[_KIND]))
    tb, _, _ = _bit_torque(fb, xi, dxi, pr[_MUT])
    pdamp = c * (pr[_M0] * v0 * v0 + pr[_J0] * om * om)
    pfric = 0.0
    for i in range(n):
        x, th = y[i], y[2 * n + i]
        xl = y[i - 1] if i > 0 else 0.0
        tl = y[2 * n + i - 1] if i > 0 else 0.0
        fa = -ka * (x - xl)
        ft = -kt * (th - tl)
        if i < n - 1:
            fa += ka * (y[i + 1] - x)
            ft += kt * (y[2 * n + i + 1] - th)
        v = v0 + y[n + i]
        w = om + y[3 * n + i]
        tf, _, _ = _friction_torque(normal[i], w, pr[_MUFS], pr[_RBH], pr[_FEPS], pr[_FSIGN])
        fa -= c * m[i] * v
        ft += tf - c * j[i] * w
        pdamp += c * (m[i] * v * v + j[i] * w * w)
        pfric += tf * w
        if i == n - 1:
            fa += fb
            ft += tb
            out[4 * n + 1] = -(fb * v + tb * w)
        out[i] = y[n + i]
        out[n + i] = fa / m[i]
        out[2 * n + i] = y[3 * n + i]
        out[3 * n + i] = ft / j[i]
    rf = -ka * y[0] + c * pr[_M0] * v0
    rt = -kt * y[2 * n] + c * pr[_J0] * om
    out[4 * n] = rf * v0 + rt * om
    out[4 * n + 2] = -pdamp
    out[4 * n + 3] = pfric


@numba.njit(cache=False)
def _bit_series(ud, w, pr):
    """Bit force and torque (on the string) at the absolute bit velocities ud, w (arrays)."""
    fb, tb = np.empty_like(ud), np.empty_like(ud)
    for i in range(ud.size):
        fb[i], _ = _bit_force(ud[i], pr[_GAMMA], pr[_ALPHA], pr[_BEPS])
        xi, dxi = _bit_regularisation(w[i], int(pr[_KIND]))
        tb[i], _, _ = _bit_torque(fb[i], xi, dxi, pr[_MUT])
    return fb, tb


@numba.njit(cache=False)
def _integrate(y, pr, m, j, normal, n, dt, sub, n_out, rec):
    """Classical Runge-Kutta (RK4) with the fixed step dt from y; rec[k] = y at t = k sub dt."""
    k1, k2, k3, k4, z = np.empty_like(y), np.empty_like(y), np.empty_like(y), np.empty_like(y), np.empty_like(y)
    rec[0] = y
    for k in range(1, n_out):
        for _ in range(sub):
            _rhs(y, pr, m, j, normal, n, k1)
            z[:] = y + 0.5 * dt * k1
            _rhs(z, pr, m, j, normal, n, k2)
            z[:] = y + 0.5 * dt * k2
            _rhs(z, pr, m, j, normal, n, k3)
            z[:] = y + dt * k3
            _rhs(z, pr, m, j, normal, n, k4)
            y += dt / 6.0 * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
        rec[k] = y
        if not np.all(np.isfinite(y)):
            return k
    return n_out


class _Chain:
    """The chain of one realisation: its masses, stiffnesses and scalars (the kernel's `pr`).

    State y = [x (N), x_dot (N), th (N), th_dot (N), E_in, W_bit, W_damp, W_fric]: x, th the axial
    displacement and the twist of nodes 1..N relative to the drive's rigid motion
    (u_i = V0 t + x_i, theta_i = Omega t + th_i); node N is the bit; then the cumulative works of
    the drive, at the bit (<= 0), of the damping and of the friction.
    """

    def __init__(self, p: Parameters, segments: int, wall_normal: str, masses: str = "lumped"):
        n = self.n = segments
        h = p.L / n
        self.p = p
        w = np.ones(n)
        w[-1] = 0.5  # the bit carries half a segment
        weight = p.rho * p.area * h * w * p.g
        if masses == "first_mode":  # scaled so that the first frequency is the rod's (`chain_frequencies`)
            w = w * ((4 * n / math.pi) * math.sin(math.pi / (4 * n))) ** 2
        self.m = p.rho * p.area * h * w
        self.j = p.rho * p.polar_inertia * h * w
        self.m0, self.j0 = 0.5 * p.rho * p.area * h, 0.5 * p.rho * p.polar_inertia * h  # the drive's half-node
        self.ka = p.E * p.area / h
        self.kt = p.G * p.polar_inertia / h
        self.normal = weight if wall_normal == "weight" else np.zeros(n)
        self.kind = laws.BIT_REGULARISATION_CODES[p.bit_regularisation]
        self.mu_t = p.mu_br * p.bit_torque_length
        fsign = 1.0 if p.friction_sign == "dissipative" else -1.0
        self.pr = np.array([p.v0, p.omega, p.c, p.gamma_br, p.alpha_br, p.bit_velocity_eps, self.kind, self.mu_t,
                            p.mu_fs, p.R_bh, p.friction_eps, fsign, self.ka, self.kt, self.m0, self.j0])

    def stable_step(self) -> float:
        """A step inside RK4's stability region: its amplification stays below 0.66 on the left half-disk
        |lambda dt| <= 2.2 (below 1 up to 2.5). The fastest rates are the bit dashpots dF/du_dot <= Gamma alpha
        (x 1.5 with the smoothstep of bit_velocity_eps) and dT/dtheta_dot <= 3 mu_BR l Gamma on the bit's
        half masses, the friction mu_FS m g R_bh / eps, and the chain's highest frequency 2 sqrt(k / m)
        (Gershgorin; 2 sqrt(2 k / m) for one segment)."""
        p = self.p
        one = 2.0 if self.n == 1 else 1.0
        rates = [(1.5 if p.bit_velocity_eps > 0 else 1.0) * p.gamma_br * p.alpha_br / self.m[-1],
                 3.0 * self.mu_t * p.gamma_br / self.j[-1],
                 float(np.max(p.mu_fs * self.normal * p.R_bh / p.friction_eps / self.j)),
                 2.0 * math.sqrt(one * self.ka / self.m[0]), 2.0 * math.sqrt(one * self.kt / self.j[0])]
        return 2.2 / max(max(rates), 1e-12)

    def reaction(self, x1, th1):
        """Force and torque of the drive on the string at x = 0 (its half-node moves at constant speed)."""
        p = self.p
        return -self.ka * x1 + p.c * self.m0 * p.v0, -self.kt * th1 + p.c * self.j0 * p.omega

    def mechanical(self, y: np.ndarray) -> np.ndarray:
        """Kinetic plus strain energy [J] of states y (columns)."""
        n, p = self.n, self.p
        x, xd, th, thd = y[:n], y[n:2 * n], y[2 * n:3 * n], y[3 * n:4 * n]
        dx = np.diff(x, axis=0, prepend=0.0)
        dth = np.diff(th, axis=0, prepend=0.0)
        kin = 0.5 * (self.m @ (p.v0 + xd) ** 2 + self.j @ (p.omega + thd) ** 2
                     + self.m0 * p.v0**2 + self.j0 * p.omega**2)
        return kin + 0.5 * (self.ka * (dx * dx).sum(axis=0) + self.kt * (dth * dth).sum(axis=0))

    def initial_state(self) -> np.ndarray:
        return np.zeros(4 * self.n + 4)  # undeformed, every node with the drive


class LumpedDrillstringModel:
    """Callable model for studies: ``model(values, rng=None) -> {qoi: float}`` (the interface of
    `uqdrill.physics.model.DrillstringModel`).

    base: the `Parameters` (None: the enoc2014 preset, so that a `Study` can build it as
    ``LumpedDrillstringModel(**simulation)``); ``values`` of a call replace some of their fields (validated, the
    field named on error). The fields in `IGNORED_PARAMETERS` are accepted and have no effect (they
    act laterally only); the dispersions of the random reduced matrices are refused (no reduced
    matrices here). segments: springs of the chain (>= 1); masses: "lumped" (rho A h per node, half at
    the bit) or "first_mode" (those scaled so that the first frequencies are the rod's); wall_normal: "weight" (torsional
    friction of the string's weight at every node) or "none"; max_step: an upper bound of the time
    step [s] (None: the stable step of the explicit scheme, `_Chain.stable_step`). simulation: the
    `SimulationSettings` fields in `LUMPED_SETTINGS` (t_end, transient, output_interval, stick_speed);
    any other is refused.
    """

    qoi_names = LUMPED_QOIS
    series_names: tuple[str, ...] = ()
    units = {k: QOI_UNITS[k][0] for k in LUMPED_QOIS}

    def __init__(self, base: Parameters | None = None, *, segments: int = 1, wall_normal: str = "weight",
                 masses: str = "lumped", max_step: float | None = None, **simulation):
        base = Parameters.preset("enoc2014") if base is None else base
        if not isinstance(base, Parameters):
            raise ValueError(f"base must be a uqdrill.Parameters, got {type(base).__name__}")
        for key in simulation:
            if key not in LUMPED_SETTINGS:
                raise ValueError(f"simulation setting {key!r} is not used by the lumped model; it accepts "
                                 f"{', '.join(LUMPED_SETTINGS)} (and segments, wall_normal, max_step)")
        if isinstance(segments, bool) or not isinstance(segments, (int, np.integer)) or segments < 1:
            raise ValueError(f"lumped setting 'segments' = {segments!r} must be an integer >= 1")
        if wall_normal not in WALL_NORMALS:
            raise ValueError(f"lumped setting 'wall_normal' = {wall_normal!r}; choose one of "
                             f"{', '.join(map(repr, WALL_NORMALS))}")
        if max_step is not None and (isinstance(max_step, bool) or not isinstance(max_step, (int, float))
                                     or not 0 < max_step < math.inf):
            raise ValueError(f"lumped setting 'max_step' = {max_step!r} must be a positive number of seconds or None")
        self.base = base
        self.settings = SimulationSettings.from_dict(simulation)
        if masses not in MASS_MODELS:
            raise ValueError(f"lumped setting 'masses' = {masses!r}; choose one of {', '.join(map(repr, MASS_MODELS))}")
        self.segments, self.wall_normal, self.masses, self.max_step = int(segments), wall_normal, masses, max_step

    def parameters(self, values: Mapping[str, Any]) -> Parameters:
        refused = [k for k in values if k in DISPERSION_INPUTS]
        if refused:
            raise ValueError(f"input {refused[0]!r} (a dispersion of the random reduced matrices) has no meaning in "
                             "the lumped model, which has no reduced matrices")
        return self.base.replace(**{k: (float(v) if isinstance(v, (np.floating, np.integer)) else v)
                                    for k, v in values.items()})

    def series(self, values: Mapping[str, Any]) -> LumpedSeries:
        """Integrate one realisation over [0, t_end]; its series on the output grid."""
        p = self.parameters(values)
        s = self.settings
        ch = _Chain(p, self.segments, self.wall_normal, self.masses)
        t = s.output_grid()
        n = ch.n
        dt_out = s.output_interval
        sub = max(1, math.ceil(dt_out / min(ch.stable_step(), self.max_step or math.inf) - 1e-9))
        rec = np.empty((t.size, 4 * n + 4))
        done = _integrate(ch.initial_state(), ch.pr, ch.m, ch.j, ch.normal, n, dt_out / sub, sub, t.size, rec)
        if done < t.size:
            raise SimulationError(f"lumped model: the state is not finite at t = {t[done]:g} s",
                                  cause="lumped integration")
        y = rec.T
        ud, w = p.v0 + y[2 * n - 1], p.omega + y[4 * n - 1]
        fb, tb = _bit_series(ud, w, ch.pr)
        rf, rt = ch.reaction(y[0], y[2 * n])
        return LumpedSeries(time=t, bit_displacement=p.v0 * t + y[n - 1], bit_twist=y[3 * n - 1],
                            bit_velocity=ud, bit_rotation_speed=w,
                            weight_on_bit=-fb, torque_on_bit=-tb, reaction_force=rf, reaction_torque=rt,
                            energy_injected=y[4 * n], energy_bit=y[4 * n + 1], work_damping=y[4 * n + 2],
                            work_friction=y[4 * n + 3], energy_mechanical=ch.mechanical(y[:4 * n]),
                            stats={"steps": int(sub * (t.size - 1)), "dt": dt_out / sub})

    def __call__(self, values: Mapping[str, Any], rng=None) -> dict[str, float]:
        r = self.series(values)
        s = self.settings
        t = r.time
        win = t >= s.transient - 1e-12
        i0 = int(np.argmax(win))
        v = {"bit_displacement": r.bit_displacement, "bit_velocity": r.bit_velocity,
             "bit_rotation_speed": r.bit_rotation_speed, "weight_on_bit": r.weight_on_bit,
             "torque_on_bit": r.torque_on_bit, "energy_injected": r.energy_injected, "work_bit": -r.energy_bit,
             "energy_bit": r.energy_bit, "energy_mechanical": r.energy_mechanical,
             "bit_lag": self.parameters(values).v0 * t - r.bit_displacement}
        none = np.zeros(0)
        res = SimpleNamespace(t_out=t, episode_time=none, episode_speed=none,
                              entries_per_bin=np.zeros(t.size, dtype=np.int64), energy_error=0.0)
        q = _quantities(v, res, win, i0, 0.0, s)
        return {k: float(q[k]) for k in LUMPED_QOIS}
