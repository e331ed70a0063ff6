"""The local force laws, written once (pvlib `spa.py` pattern).

Every function here is plain scalar Python (``math`` only, no NumPy, no numba, and no call of
another function of this module, so that each one compiles on its own). The compiled
kernel (`uqdrill.physics.integrate.newmark`) compiles these very functions with ``numba.njit``; the
NumPy twin (`uqdrill.physics.integrate.reference`) calls them uncompiled; post-processing uses the
vectorised wrappers of `uqdrill.physics.forces`. Adding or changing a force law is one edit here.

Sign conventions: forces and torques are those acting *on the string*; magnitudes are >= 0.
"""

from __future__ import annotations

import math

BIT_REGULARISATION_CODES = {"ritto2009": 0, "tanh": 1}


def hunt_crossley(d, ddot, k1, k2, c):
    """Hunt-Crossley wall law (ENOC 2014 Eq. 2) for indentation d > 0 and its rate ddot.

    Returns (fm, kd, cd, fe, ke): the radial force magnitude fm = k1 d + k2 d^3 + c d^3 ddot,
    clipped at zero (the wall never pulls), its derivatives kd = d fm / d d and
    cd = d fm / d ddot, the elastic (conservative) part fe = k1 d + k2 d^3 and its derivative
    ke. For d <= 0 everything is zero. fm - fe is the (dissipative) force of the damping term,
    including the clipping.
    """
    if d <= 0.0:
        return 0.0, 0.0, 0.0, 0.0, 0.0
    d2 = d * d
    d3 = d2 * d
    fe = k1 * d + k2 * d3
    ke = k1 + 3.0 * k2 * d2
    fm = fe + c * d3 * ddot
    if fm < 0.0:  # no adhesion
        return 0.0, 0.0, 0.0, fe, ke
    return fm, ke + 3.0 * c * d2 * ddot, c * d3, fe, ke


def wall_potential(d, k1, k2):
    """Potential energy of the elastic part of the wall law: k1 d^2 / 2 + k2 d^4 / 4 (d > 0)."""
    if d <= 0.0:
        return 0.0
    d2 = d * d
    return 0.5 * k1 * d2 + 0.25 * k2 * d2 * d2


def wall_divided_difference(d0, d1, k1, k2):
    """D = (phi(d1) - phi(d0)) / (d1 - d0) of the wall potential phi = `wall_potential`, and dD/dd1.

    The energy-consistent (discrete-gradient) wall force of a step from a section at X0
    (indentation d0, radius r0) to X1 (d1, r1) is -D (X0 + X1) / (r0 + r1): its work over the
    step, dotted with X1 - X0, is exactly -(phi(d1) - phi(d0)), whether the section stays in
    contact, enters or leaves the wall (Gonzalez 1996; docs/model.md). Computed without
    cancellation; D -> phi'(d) when d0 = d1 = d.
    """
    if d0 > 0.0 and d1 > 0.0:
        s = d0 + d1
        q = d0 * d0 + d1 * d1
        return 0.5 * k1 * s + 0.25 * k2 * s * q, 0.5 * k1 + 0.25 * k2 * (q + 2.0 * d1 * s)
    if d1 > 0.0:  # entering the wall during the step
        d2 = d1 * d1
        h = d1 - d0
        phi = 0.5 * k1 * d2 + 0.25 * k2 * d2 * d2
        return phi / h, (k1 * d1 + k2 * d2 * d1) / h - phi / (h * h)
    if d0 > 0.0:  # leaving it
        d2 = d0 * d0
        h = d0 - d1
        phi = 0.5 * k1 * d2 + 0.25 * k2 * d2 * d2
        return phi / h, phi / (h * h)
    return 0.0, 0.0


def friction_torque(fm, txd, mu, r_bh, eps, sign):
    """Coulomb torsional friction (ENOC 2014 Eq. 3), regularised: T = -sign mu fm R_bh tanh(txd / eps).

    fm: normal force magnitude, txd: absolute rotation speed of the section. sign = 1 is the
    dissipative form, -1 the form as printed. Returns (T, dT/dtxd, dT/dfm).
    """
    th = math.tanh(txd / eps)
    g = sign * mu * r_bh
    return -g * fm * th, -g * fm * (1.0 - th * th) / eps, -g * th


def bit_force(ud, gamma, alpha, eps):
    """Axial bit-rock force (ENOC 2014 Eq. 4) and dF/dud: Gamma (exp(-alpha ud) - 1) for ud > 0, else 0.

    F <= 0: it resists the advance. eps > 0 blends the force in by a smoothstep over
    0 < ud < eps (C1 at ud = 0); eps = 0 is the law as printed.
    """
    if ud <= 0.0:
        return 0.0, 0.0
    e = math.exp(-alpha * ud)
    f = gamma * (e - 1.0)
    df = -gamma * alpha * e
    if eps > 0.0 and ud < eps:
        s = ud / eps
        sm = s * s * (3.0 - 2.0 * s)
        dsm = 6.0 * s * (1.0 - s) / eps
        return f * sm, df * sm + f * dsm
    return f, df


def bit_regularisation(w, kind):
    """xi(w) and xi'(w) of the bit torque; kind 0: Ritto et al. 2009 tanh(w) + 2w/(1+w^2), kind 1: tanh(w).

    w in rad/s (the implicit unit length of the paper, see docs/model.md).
    """
    th = math.tanh(w)
    if kind == 0:
        d = 1.0 + w * w
        return th + 2.0 * w / d, (1.0 - th * th) + 2.0 * (1.0 - w * w) / (d * d)
    return th, 1.0 - th * th


def bit_torque(f, xi, dxi, mu):
    """Bit-rock torque (ENOC 2014 Eq. 5) T = -mu |F| xi = mu F xi (F <= 0), with dT/dF and dT/dtxd.

    xi, dxi: the regularisation xi(txd) and its derivative (`bit_regularisation`). mu [m] is the
    torque coefficient mu_BR l: the friction coefficient times `Parameters.bit_torque_length` l (the
    length the paper leaves implicit, 1 m by default; `integrate.solver.kernel_operators` forms it).
    """
    return mu * f * xi, mu * xi, mu * f * dxi


def free_flight_crossing(d0, r0dot, r0ddot, dt, d1):
    """Time tau in (0, dt] at which a section, free at the start of a step, reaches the wall, and its radial speed.

    d0 <= 0: indentation at the start of the step, r0dot, r0ddot: radial speed and acceleration
    there (the section is free, so these hold until it touches); d1 > 0: the indentation at the
    end. Solves d0 + r0dot tau + r0ddot tau^2 / 2 = 0 (uniformly accelerated free flight) for its
    first root in (0, dt]; without one (the flight is not uniformly accelerated over the step),
    interpolates d linearly between the ends. Returns (tau, radial speed at tau). Measured from
    the free side, the entry speed does not depend on how the step resolves the impact itself.
    """
    if r0ddot != 0.0:
        disc = r0dot * r0dot - 2.0 * r0ddot * d0
        if disc >= 0.0:
            q = math.sqrt(disc)
            best = -1.0
            for tau in ((-r0dot + q) / r0ddot, (-r0dot - q) / r0ddot):
                if 0.0 < tau <= dt and (best < 0.0 or tau < best):
                    best = tau
            if best > 0.0:
                return best, r0dot + r0ddot * best
    elif r0dot > 0.0 and -d0 / r0dot <= dt:
        return -d0 / r0dot, r0dot
    tau = dt * d0 / (d0 - d1)
    return tau, r0dot + r0ddot * tau
