"""Bit-rock interaction (ENOC 2014 Eqs. 4-5)."""

from __future__ import annotations

import numpy as np


def bit_force(ud, gamma_br: float, alpha_br: float, eps: float = 0.0):
    """Axial bit force F_BR(u_dot) [N] (<= 0: it resists the advance) and dF/du_dot.

    F = Gamma (exp(-alpha u_dot) - 1) for u_dot > 0, 0 otherwise. With eps > 0 the force
    is blended in by a smoothstep over 0 < u_dot < eps.
    """
    ud = np.asarray(ud, dtype=float)
    pos = ud > 0
    e = np.exp(-alpha_br * np.where(pos, ud, 0.0))
    f = np.where(pos, gamma_br * (e - 1.0), 0.0)
    df = np.where(pos, -gamma_br * alpha_br * e, 0.0)
    if eps > 0:
        s = np.clip(ud / eps, 0.0, 1.0)
        sm, dsm = s * s * (3 - 2 * s), np.where((ud > 0) & (ud < eps), 6 * s * (1 - s) / eps, 0.0)
        f, df = f * sm, df * sm + f * dsm
    return f, df


def bit_regularisation(w, kind: str = "ritto2009"):
    """xi(w) and xi'(w); 'ritto2009': tanh(w) + 2w/(1+w^2); 'tanh': tanh(w). w in rad/s."""
    w = np.asarray(w, dtype=float)
    th = np.tanh(w)
    if kind == "ritto2009":
        d = 1.0 + w * w
        return th + 2 * w / d, 1 - th * th + 2 * (1 - w * w) / d**2
    if kind == "tanh":
        return th, 1 - th * th
    raise ValueError(f"bit_regularisation {kind!r} unknown")


def bit_torque(f_br, w, mu_br: float, kind: str = "ritto2009"):
    """T_BR = -mu_BR |F_BR| xi(theta_x_dot) [N m]."""
    xi, _ = bit_regularisation(w, kind)
    return -mu_br * np.abs(f_br) * xi
