"""Local force laws: wall shock, torsional friction, bit-rock interaction.

The laws are written once, as scalar functions, in `uqdrill.physics.forces.laws`; the compiled kernel
compiles them, the NumPy twin calls them as they are. The functions below are their
vectorised forms (NumPy arrays in, arrays out) for post-processing and tests.
"""

from __future__ import annotations

import numpy as np

from . import laws

__all__ = ["bit_force", "bit_regularisation", "bit_torque", "hunt_crossley", "friction_torque", "laws"]

_bit_force = np.vectorize(laws.bit_force, otypes=[float, float])
_bit_reg = np.vectorize(laws.bit_regularisation, otypes=[float, float])
_hc = np.vectorize(laws.hunt_crossley, otypes=[float] * 5)
_friction = np.vectorize(laws.friction_torque, otypes=[float, float, float])


def _kind(kind) -> int:
    if isinstance(kind, str):
        if kind not in laws.BIT_REGULARISATION_CODES:
            raise ValueError(f"bit_regularisation {kind!r} unknown; allowed: {', '.join(laws.BIT_REGULARISATION_CODES)}")
        return laws.BIT_REGULARISATION_CODES[kind]
    return int(kind)


def bit_force(ud, gamma_br: float, alpha_br: float, eps: float = 0.0):
    """Axial bit force F_BR(u_dot) [N] (<= 0: it resists the advance) and dF/du_dot (ENOC Eq. 4)."""
    f, df = _bit_force(np.asarray(ud, dtype=float), gamma_br, alpha_br, eps)
    return f, df


def bit_regularisation(w, kind="ritto2009"):
    """xi(w) and xi'(w); 'ritto2009': tanh(w) + 2w/(1+w^2); 'tanh': tanh(w). w in rad/s."""
    return _bit_reg(np.asarray(w, dtype=float), _kind(kind))


def bit_torque(f_br, w, mu_br: float, kind="ritto2009", length: float = 1.0):
    """T_BR = -mu_BR |F_BR| xi(theta_x_dot) l [N m] (ENOC Eq. 5), l = `Parameters.bit_torque_length`
    (the paper's implicit 1 m by default; mu_BR * 1.0 is mu_BR exactly)."""
    xi, _ = bit_regularisation(w, kind)
    return -(mu_br * length) * np.abs(np.asarray(f_br, dtype=float)) * xi


def hunt_crossley(v, w, vd, wd, gap: float, k1: float, k2: float, c: float):
    """Radial wall force on a section at lateral position (v, w) moving at (vd, wd) (ENOC Eq. 2).

    Returns (f_v, f_w, magnitude, indentation); the magnitude k1 d + k2 d^3 + c |d|^3 d_dot
    acts for d = r - gap > 0 along -(v, w)/r and is never adhesive.
    """
    v, w, vd, wd = (np.asarray(a, dtype=float) for a in (v, w, vd, wd))
    r = np.hypot(v, w)
    d = r - gap
    rs = np.where(r > 0, r, 1.0)
    fm = _hc(d, (v * vd + w * wd) / rs, k1, k2, c)[0]
    return -fm * v / rs, -fm * w / rs, fm, d


def friction_torque(fm, txd, mu_fs: float, r_bh: float, eps: float, sign: float = 1.0):
    """Regularised Coulomb torque -sign mu |F| R_bh tanh(txd / eps) on a section in contact (ENOC Eq. 3)."""
    return _friction(np.asarray(fm, dtype=float), np.asarray(txd, dtype=float), mu_fs, r_bh, eps, sign)[0]
