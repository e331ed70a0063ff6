"""Phase "energy balance" of an accepted step: reaction at x = 0, energies, works, residual.

`energy_balance` fills the step's energy row (contract.E_*, W_*): the mechanical energy of the
end state (`energy_row`), the cumulative works of the imposed motion, damping, wall, friction and
bit (`update_works`), the energy injected at x = 0 and the residual (`control.close_balance`).
"""

from __future__ import annotations

import numpy as np

from ..contract import (
    D_FBR, D_TBR, D_TFRIC, D_UWALL, E_GRAVITY, E_KINETIC, E_MECHANICAL, E_STRAIN, E_WALL, F_BIT, F_FRIC,
    F_WALL_DISS, S_FBIT, S_TBIT, S_TFRIC, W_BIT, W_DAMPING, W_FRICTION, W_IMPOSED, W_WALL,
)
from .jit import close_balance, jcall, jinline
from .rows import _val

@jinline
def reaction_power(x, xd, a, ops, axq):
    """Reaction force and torque at x = 0 (drive on string) and the power R_u V0 + R_t Omega.

    Rows of M, C, K at the constrained u, theta_x of node 0, plus the non-linear part of the
    axial force of element 0 (EA s, or EA c with the static axial correction).
    """
    c, v0, om = ops.c, ops.v0, ops.omega
    ru = c * ops.re_lift_u * v0
    rt = c * ops.re_lift_t * om
    for k in range(x.size):
        ru += ops.re_Mu[k] * (a[k] + c * xd[k]) + ops.re_Ku[k] * x[k]
        rt += ops.re_Mt[k] * (a[k] + c * xd[k]) + ops.re_Kt[k] * x[k]
    for j in range(ops.gp_first.size):
        g = ops.gp_first[j]
        if ops.ax_lam_inv.size:
            nl = 0.0  # the row of g on the kept axial columns, at axq
            for k in range(ops.gp_u_cols.size):
                nl += ops.gp_u_mat[g, k] * axq[k]
        else:
            vp = _val(ops.gp_v_mat, ops.gp_v_cols, x, g)
            wp = _val(ops.gp_w_mat, ops.gp_w_cols, x, g)
            nl = 0.5 * (vp * vp + wp * wp)
        ru += ops.gp_EAw[g] * nl * ops.gp_first_dNu0
    return ru, rt, ru * v0 + rt * om


@jinline
def _plus_strain(K, x, strain):
    """strain + sum over k of 0.5 x[k] (K x)[k], each (K x)[k] summed over l in order: four rows of K at a
    time (four independent sums, not one chain of additions), the same arithmetic as one row at a time."""
    m = x.size
    k = 0
    while k + 4 <= m:
        s0 = s1 = s2 = s3 = 0.0
        for l in range(m):
            s0 += K[k, l] * x[l]
            s1 += K[k + 1, l] * x[l]
            s2 += K[k + 2, l] * x[l]
            s3 += K[k + 3, l] * x[l]
        strain += 0.5 * x[k] * s0
        strain += 0.5 * x[k + 1] * s1
        strain += 0.5 * x[k + 2] * s2
        strain += 0.5 * x[k + 3] * s3
        k += 4
    while k < m:
        s = 0.0
        for l in range(m):
            s += K[k, l] * x[l]
        strain += 0.5 * x[k] * s
        k += 1
    return strain


@jinline
def energy_row(x, xd, ops, kr_diag, ugeo, uwall, erow):
    """Mechanical energy of the state (x, xd) into erow[E_KINETIC .. E_MECHANICAL].

    Kinetic energy of the absolute motion (lifted rigid motion included), linear strain
    energy plus the geometric energy ugeo, wall potential uwall, gravity potential. kr_diag: the
    diagonal of Kr when it is diagonal, else empty (`contract.Work.kr_diag`).
    """
    v0, om = ops.v0, ops.omega
    kin = 0.5 * (v0 * v0 * ops.mass_u + om * om * ops.mass_t)
    grav = 0.0
    for k in range(x.size):
        kin += 0.5 * xd[k] * xd[k] + (v0 * ops.m_lu[k] + om * ops.m_lt[k]) * xd[k]
        grav -= ops.f_gravity[k] * x[k]
    if kr_diag.size:  # the same sum as _plus_strain's, whose other terms of (Kr x)[k] are zeros
        strain = ugeo
        for k in range(x.size):
            strain += 0.5 * x[k] * (kr_diag[k] * x[k])
    else:
        strain = _plus_strain(ops.Kr, x, ugeo)
    erow[E_KINETIC] = kin
    erow[E_STRAIN] = strain
    erow[E_WALL] = uwall
    erow[E_GRAVITY] = grav
    erow[E_MECHANICAL] = kin + strain + uwall + grav



@jinline
def update_works(st, ops, w, dt):
    """Cumulative works of the step st.eta -> w.x into w.erow[W_*] (st.erow: the last row).

    Discrete works consistent with Newmark (gamma = 1/2, beta = 1/4): a force's work over a
    step is its step average times the displacement increment, F_avg . (x - eta); with it the
    kinetic and linear strain energies balance exactly, so the residual is the energy made
    or lost by the time discretisation of the non-linear conservative forces (wall, geometric)
    and of the workless gyroscopic force, plus the Newton tolerance.
    """
    eta, etad, x, xd = st.eta, st.etad, w.x, w.xd
    fold, fnew, erow, prev, dg, sf = st.fparts, w.pnew, w.erow, st.erow, w.dg, st.sf
    c, v0, om = ops.c, ops.v0, ops.omega
    m = x.size
    lml = v0 * v0 * ops.mass_u + om * om * ops.mass_t
    ml_dx = 0.0
    ml_dv = 0.0
    vbar2 = 0.0
    w_wall = 0.0
    w_fric = 0.0
    w_bit = 0.0
    for k in range(m):
        dx = x[k] - eta[k]
        ml = v0 * ops.m_lu[k] + om * ops.m_lt[k]
        ml_dx += ml * dx
        ml_dv += ml * (xd[k] - etad[k])
        vb = 0.5 * (xd[k] + etad[k])
        vbar2 += vb * vb
        w_wall += 0.5 * (fold[F_WALL_DISS, k] + fnew[F_WALL_DISS, k]) * dx
        w_fric += 0.5 * (fold[F_FRIC, k] + fnew[F_FRIC, k]) * dx
        w_bit += 0.5 * (fold[F_BIT, k] + fnew[F_BIT, k]) * dx
    fbar = 0.5 * (sf[S_FBIT] + dg[D_FBR])
    tbar = 0.5 * (sf[S_TBIT] + dg[D_TBR])
    tfbar = 0.5 * (sf[S_TFRIC] + dg[D_TFRIC])
    erow[W_DAMPING] = prev[W_DAMPING] - c * (dt * lml + 2.0 * ml_dx + dt * vbar2)
    erow[W_WALL] = prev[W_WALL] + w_wall
    erow[W_FRICTION] = prev[W_FRICTION] + w_fric + om * dt * tfbar
    erow[W_BIT] = prev[W_BIT] + w_bit + dt * (v0 * fbar + om * tbar)
    erow[W_IMPOSED] = prev[W_IMPOSED] + ml_dv + c * (dt * lml + ml_dx) - dt * (v0 * fbar + om * tbar + om * tfbar)


@jcall
def energy_balance(dt, ugeo, st, ops, w):
    """The energy row of the accepted step st -> (w.x, w.xd) into w.erow. Returns the reaction
    force and torque at x = 0 at its end."""
    ru, rt, pin = reaction_power(w.x, w.xd, w.aphys, ops, st.axq)
    energy_row(w.x, w.xd, ops, w.kr_diag, ugeo, w.dg[D_UWALL], w.erow)
    update_works(st, ops, w, dt)
    close_balance(w.erow, st.erow, dt, pin, st.sf)
    return ru, rt
