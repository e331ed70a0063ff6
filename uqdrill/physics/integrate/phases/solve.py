"""Phases "iteration matrix" and "residual and solve" of a Newmark step.

The step's unknown is the end acceleration a; x = xp + beta dt^2 a, xd = xdp + gamma dt a. Each
iteration evaluates the residual r = a - F(x, xd) - fconst + D xd + Kr x (`residual`) and solves
with the iteration matrix A = I + gamma dt D + beta dt^2 (Kr + KG) (`iteration_matrix`: dense, its
inverse cached by step size) corrected by the low-rank local tangents (`woodbury.factor` and
`woodbury.correct`), until the stop criterion `control.newton_stop` holds (`newton_solve`).
"""

from __future__ import annotations

import math

import numpy as np

from ..contract import I_GEOAGE, I_GEOTAN, I_REFRESH, L_FNORM, SCREEN_CANDIDATES
from .geometric import geometric_force, geometric_tangent
from .jit import jcall, jcompile, jinline, newton_damping, newton_stop
from .local import local_forces
from .rows import _copy, _invert_into
from .woodbury import bit_products, correct, factor

N_INV_CACHE = 8  # inverses of the iteration matrix kept per geometric tangent


@jinline
def _transpose_into(A, dst):
    """dst = A^T (the rows of A^-T are what the Woodbury update sums, `woodbury.factor`)."""
    for k in range(A.shape[0]):
        for l in range(A.shape[1]):
            dst[l, k] = A[k, l]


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
        _transpose_into(w.inv_store[slot], w.invT_store[slot])
        bit_products(w.invT_store[slot], w.wb_vals, w.wb_idx, w.bit_ZT[slot])
        w.inv_dt[slot] = dt
        si[I_REFRESH] += 1
    w.inv_at[1] = slot
    w.dt_a[0] = dt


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
    if w.kr_diag.size:  # Kr diagonal (contract.Work.kr_diag)
        for k in range(x.size):
            w.kxv[k] = w.kr_diag[k] * x[k]
    else:
        _gemv(ops.Kr, x, w.kxv)
    for k in range(x.size):
        w.r[k] = a[k] - w.F[k] - w.fconst[k] + w.dxv[k] + w.kxv[k]
    return ugeo


@jcall
def newton_increment(Ainv, rank, ops, w):
    """w.a -= A^-1 w.r, with the Woodbury correction of the local tangents of rank `rank`
    (`woodbury.factor`; none when 0). Returns (|da|^2, |a|^2)."""
    y = w.yv
    _gemv(Ainv, w.r, y)
    low = rank > 0
    if low:
        correct(rank, y, ops, w)
    dn = 0.0
    an = 0.0
    for k in range(y.size):
        d = y[k] - w.zv[k] if low else y[k]
        w.a[k] -= d
        dn += d * d
        an += w.a[k] * w.a[k]
    return dn, an


@jinline
def _take_back(f, low, w):
    """w.a += f da: a part f of the increment `newton_increment` took (da = w.yv - w.zv, or w.yv
    without a low-rank part) taken back. Returns |a|^2."""
    an = 0.0
    for k in range(w.a.size):
        d = w.yv[k] - w.zv[k] if low else w.yv[k]
        w.a[k] += f * d
        an += w.a[k] * w.a[k]
    return an


@jcall
def newton_solve(dt, st, ops, cfg, w):
    """Newton (or fixed-point) iterations on w.a. Returns (converged, iterations, |a|^2, geometric energy).

    Newton: new local tangents at the first iteration, reused while the iteration contracts fast
    (`control.newton_stop`); an iteration that does not contract is damped (`control.newton_damping`)."""
    Ainv = w.inv_store[w.inv_at[1]]
    rank = 0  # no low-rank part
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
            rank = factor(dt, st, ops, cfg, w)
            if rank == -2:  # a diverging state: reported as non-finite when halving the step cannot help
                an = math.inf
                break
            Ainv = w.inv_full if rank == -1 else w.inv_store[w.inv_at[1]]  # -1: many nodes in contact
        dn, an = newton_increment(Ainv, rank, ops, w)
        if not (math.isfinite(dn) and math.isfinite(an)):
            break
        converged, refresh = newton_stop(it, dn, dn_prev, an, cfg.tol, w.lim[L_FNORM], st.sf)
        if converged:
            return True, it, an, ugeo
        f = newton_damping(it, dn, dn_prev, st.si, cfg)
        if f < 1.0:
            an = _take_back(1.0 - f, rank > 0, w)
        dn_prev = dn
    return False, it, an, ugeo
