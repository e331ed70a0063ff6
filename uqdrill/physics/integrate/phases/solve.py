"""Phases "iteration matrix" and "residual and solve" of a Newmark step.

The step's unknown is the end acceleration a; x = xp + beta dt^2 a, xd = xdp + gamma dt a. Each
iteration evaluates the residual r = a - F(x, xd) - fconst + D xd + Kr x (`residual`) and solves
with the iteration matrix A = I + gamma dt D + beta dt^2 (Kr + KG) (`iteration_matrix`: dense, its
inverse cached by step size) corrected by the low-rank local tangents (`woodbury`), until the
stop criterion `control.newton_stop` holds (`newton_solve`).
"""

from __future__ import annotations

import math

import numpy as np

from ..contract import D_NTAN, I_GEOAGE, I_GEOTAN, I_REFRESH, L_FNORM, SCREEN_CANDIDATES
from .geometric import geometric_force, geometric_tangent
from .jit import jcall, jcompile, jinline, newton_stop
from .local import local_forces
from .rows import _copy, _copy2

N_INV_CACHE = 8  # inverses of the iteration matrix kept per geometric tangent


@jcompile
def _invert_into(A, dst):
    """dst = A^-1."""
    _copy2(np.linalg.inv(A), dst)


@jcall
def iteration_matrix(dt, st, ops, cfg, w):
    """The inverse of the dense part of the iteration matrix for the step dt, in w.inv_store[w.inv_at[1]].

    A = I + gamma dt D + beta dt^2 (Kr + KG). The geometric tangent is refreshed every geo_every
    steps (and after a rejected step); the inverses of A for the step sizes met since then are
    kept in a small cache (the step size takes few values: the nominal, contact and start-up
    steps and their doublings)."""
    si = st.si
    m = st.eta.size
    beta, gam, newton = cfg.beta, cfg.gamma, cfg.method == 0
    if newton and si[I_GEOAGE] >= cfg.geo_every:
        geometric_tangent(st.eta, ops, st.KG, w.geo_Pv, w.geo_Pw)
        si[I_GEOAGE] = 0
        si[I_GEOTAN] += 1
        for c in range(N_INV_CACHE):
            w.inv_dt[c] = -1.0
        w.dt_a[0] = -1.0
    if dt == w.dt_a[0]:
        return
    slot = -1
    for c in range(N_INV_CACHE):
        if w.inv_dt[c] == dt:
            slot = c
    if slot < 0:
        slot = w.inv_at[0]
        w.inv_at[0] = (w.inv_at[0] + 1) % N_INV_CACHE
        A = w.A
        total = 0.0  # the sum of the off-identity entries: finite when every entry is
        for k in range(m):
            for l in range(m):
                A[k, l] = gam * dt * w.D[k, l] + beta * dt * dt * ops.Kr[k, l]
                if newton:
                    A[k, l] += beta * dt * dt * st.KG[k, l]
                total += A[k, l]
            A[k, k] += 1.0
        if math.isfinite(total):
            _invert_into(A, w.inv_store[slot])
        else:  # a diverging state (its geometric tangent overflowed): the iteration gives a non-finite
            w.inv_store[slot][:, :] = math.nan  # increment, and the step is halved, as the twin does
        _bit_products(w.inv_store[slot], w.bit_U, w.bit_UT, w.bit_Z[slot], w.bit_UTZ[slot])
        w.inv_dt[slot] = dt
        si[I_REFRESH] += 1
    w.inv_at[1] = slot
    w.dt_a[0] = dt


@jcompile
def _bit_products(Ainv, U, UT, Z, UTZ):
    """Z = A^-1 U and UTZ = U^T Z for the bit's columns U of the low-rank tangents: the products
    `woodbury` forms when no node is in contact, by the same calls, made once per inverse."""
    _copy2(np.ascontiguousarray(np.dot(Ainv, U)), Z)
    _copy2(np.dot(UT, Z), UTZ)


@jcompile
def _gemv(A, x, out):
    """out = A x, by the BLAS call of np.dot (for the callers compiled without reference counting)."""
    np.dot(A, x, out)


@jcall
def residual(dt, st, ops, cfg, w, want):
    """End state of the iterate w.a, its forces (w.F, geometric part w.Fgeo) and residual w.r.
    Returns the geometric energy. want: record the local tangents."""
    beta, gam = cfg.beta, cfg.gamma
    x, xd, a = w.x, w.xd, w.a
    for k in range(x.size):
        x[k] = w.xp[k] + beta * dt * dt * a[k]
        xd[k] = w.xdp[k] + gam * dt * a[k]
    w.Fgeo[:] = 0.0
    ugeo = geometric_force(x, ops, w.Fgeo, st.axq, w.geo_Yv, w.geo_Yw, w.geo_p, w.geo_Pv, w.geo_Pw)
    _copy(w.Fgeo, w.F)
    local_forces(x, xd, ops, st, w, w.F, cfg.wall_scheme, want, False, SCREEN_CANDIDATES)
    _gemv(w.D, xd, w.dxv)
    _gemv(ops.Kr, x, w.kxv)
    for k in range(x.size):
        w.r[k] = a[k] - w.F[k] - w.fconst[k] + w.dxv[k] + w.kxv[k]
    return ugeo


@jcompile
def low_rank_tangent(dt, beta, gam, ncont, tan_nodes, tan_coef, bit_tan, ops, m):
    """U (m x r) and S (r x r) with U S U^T = gamma dt CT + beta dt^2 KT of the local forces.

    Columns of U: the bit rows u(L), theta_x(L), then v, w, theta_x of each node in contact.
    """
    r = 2 + 3 * ncont
    U = np.zeros((m, r))
    S = np.zeros((r, r))
    bit_columns(ops, U)
    gdt = gam * dt
    bdt2 = beta * dt * dt
    _bit_block(gdt, bit_tan, S)
    for j in range(ncont):
        i = tan_nodes[j]
        c = 2 + 3 * j
        for k in range(ops.nd_v_cols.size):
            U[ops.nd_v_cols[k], c] = ops.nd_v_mat[i, k]
        for k in range(ops.nd_w_cols.size):
            U[ops.nd_w_cols[k], c + 1] = ops.nd_w_mat[i, k]
        for k in range(ops.nd_tx_cols.size):
            U[ops.nd_tx_cols[k], c + 2] = ops.nd_tx_mat[i, k]
        t = tan_coef[j]
        S[c, c] = bdt2 * t[0] + gdt * t[3]
        S[c + 1, c + 1] = bdt2 * t[1] + gdt * t[4]
        S[c, c + 1] = bdt2 * t[2] + gdt * t[5]
        S[c + 1, c] = bdt2 * t[9] + gdt * t[5]
        S[c + 2, c + 2] = gdt * t[6]
        S[c + 2, c] = bdt2 * t[7]
        S[c + 2, c + 1] = bdt2 * t[8]
    return U, S


@jinline
def bit_columns(ops, U):
    """U[:, 0], U[:, 1] = the rows of u and theta_x at the bit (the first columns of `low_rank_tangent`)."""
    for k in range(U.shape[0]):
        U[k, 0] = ops.bit_u[k]
        U[k, 1] = ops.bit_tx[k]


@jinline
def _bit_block(gdt, bit_tan, S):
    """The bit's block S[:2, :2] of `low_rank_tangent` (gdt = gamma dt)."""
    S[0, 0] = -gdt * bit_tan[0]
    S[1, 0] = -gdt * bit_tan[1]
    S[1, 1] = -gdt * bit_tan[2]


@jinline
def woodbury(dt, Ainv, ops, cfg, w):
    """((UT, S, Z, Minv, t1, t2, t3), finite) of (A + U S U^T)^-1 = A^-1 - Z S (I + U^T Z S)^-1 U^T A^-1,
    Z = A^-1 U, for the local tangents of the last evaluation (t1, t2, t3: work of the rank's size).
    ``finite`` False: the tangents overflowed (a diverging state: its contact forces are huge),
    Minv is not formed and the iteration stops."""
    ncont = int(w.dg[D_NTAN])
    if ncont == 0:  # the bit alone: its products with this inverse were made with it (`_bit_products`)
        S = np.zeros((2, 2))
        _bit_block(cfg.gamma * dt, w.bit_tan, S)
        slot = w.inv_at[1]
        UT, Z = w.bit_UT, w.bit_Z[slot]
        Mm = np.dot(w.bit_UTZ[slot], S)
    else:
        U, S = low_rank_tangent(dt, cfg.beta, cfg.gamma, ncont, w.tan_nodes, w.tan_coef, w.bit_tan, ops, w.a.size)
        UT = np.ascontiguousarray(U.T)
        Z = np.ascontiguousarray(np.dot(Ainv, U))
        Mm = np.dot(np.dot(UT, Z), S)
    t = np.empty((3, S.shape[0]))
    if not _plus_identity(Mm):
        return (UT, S, Z, Mm, t[0], t[1], t[2]), False
    Minv = np.ascontiguousarray(np.linalg.inv(Mm))
    return (UT, S, Z, Minv, t[0], t[1], t[2]), True


@jinline
def _plus_identity(M):
    """M = I + M in place (0 + M[i, j] off the diagonal, as np.eye + M), and whether every entry is finite."""
    finite = True
    for i in range(M.shape[0]):
        for j in range(M.shape[1]):
            M[i, j] = (1.0 if i == j else 0.0) + M[i, j]
            finite = finite and math.isfinite(M[i, j])
    return finite


@jcall
def newton_increment(Ainv, lr, w):
    """w.a -= A^-1 w.r, with the Woodbury correction of the local tangents lr (`woodbury`; none
    when empty). Returns (|da|^2, |a|^2)."""
    UT, S, Z, Minv, t1, t2, t3 = lr
    y = w.yv
    _gemv(Ainv, w.r, y)
    low = UT.shape[0] > 0
    if low:
        _gemv(UT, y, t1)
        _gemv(Minv, t1, t2)
        _gemv(S, t2, t3)
        _gemv(Z, t3, w.zv)
    dn = 0.0
    an = 0.0
    for k in range(y.size):
        d = y[k] - w.zv[k] if low else y[k]
        w.a[k] -= d
        dn += d * d
        an += w.a[k] * w.a[k]
    return dn, an


@jcompile
def newton_solve(dt, st, ops, cfg, w):
    """Newton (or fixed-point) iterations on w.a. Returns (converged, iterations, |a|^2, geometric energy).

    Newton: new local tangents at the first iteration, reused while the iteration contracts fast
    (`control.newton_stop`)."""
    Ainv = w.inv_store[w.inv_at[1]]
    e2, e1 = np.zeros((0, 0)), np.zeros((1, 0))  # no low-rank part (`newton_increment`: UT has no row)
    lr = (e2, e2, e2, e2, e1[0], e1[0], e1[0])
    it = 0
    an = 0.0
    ugeo = 0.0
    refresh = True
    dn_prev = np.inf
    while it < cfg.max_iter:
        it += 1
        want = cfg.method == 0 and refresh
        ugeo = residual(dt, st, ops, cfg, w, want)
        if want:
            lr, finite = woodbury(dt, Ainv, ops, cfg, w)
            if not finite:  # a diverging state: reported as non-finite when halving the step cannot help
                an = math.inf
                break
        dn, an = newton_increment(Ainv, lr, w)
        if not (math.isfinite(dn) and math.isfinite(an)):
            break
        converged, refresh = newton_stop(it, dn, dn_prev, an, cfg.tol, w.lim[L_FNORM], st.sf)
        if converged:
            return True, it, an, ugeo
        dn_prev = dn
    return False, it, an, ugeo
