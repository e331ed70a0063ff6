"""Compiled Newmark time integration of the reduced drillstring model (numba).

Unknowns: reduced coordinates eta(t) of the elastic motion; the imposed motion is
lifted (u = V0 t + u~, theta_x = Omega t + theta_x~), the basis is mass-normalised:

    eta_dd + (c I + Omega Gr) eta_d + Kr eta = F(eta, eta_d) + f_const

F collects the nonlinear forces, all evaluated at points and projected with the
rows of the basis there (see `uqdrill.rom.operators`):

* geometric (von Karman) force of the elements, at Gauss points:
  N = EA (u' + (v'^2 + w'^2)/2), internal force  N (v' dv' + w' dw') + EA (v'^2+w'^2)/2 du'
* Hunt-Crossley wall shock and Coulomb torsional friction, at the nodes;
* bit-rock force and torque, at x = L;
* the non-linear part of the gyroscopic force (spin theta_x~_dot beyond Omega), at nodes.

Each step solves the Newmark (gamma = 1/2, beta = 1/4) equations for the new
acceleration, by Newton iterations with the tangents of the contact, friction and bit
terms (updated every iteration) and of the geometric force (updated every few steps:
modified Newton), or by the published fixed-point iteration (linear part implicit,
nonlinear forces lagged). The step adapts: halved when the iteration does not
converge, set to the contact step when a node enters the wall during the step
(so the impact is resolved), doubled back to the nominal step after a number of quiet
steps. Outputs are written on a uniform time grid by cubic Hermite interpolation
inside each step.

The loop is written with explicit loops so it compiles to tight code; its NumPy twin,
`uqdrill.integrate.reference`, implements the same algorithm with array operations
and is the oracle of the tests.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

# ---- indices of the packed parameter vector `prm`
P_C, P_OMEGA, P_V0, P_K1, P_K2, P_CFS, P_MUFS, P_RBH, P_GAP, P_EPSF, P_FSIGN = range(11)
P_GBR, P_ABR, P_MUBR, P_BITREG, P_BITEPS, P_LIFTU, P_LIFTT, P_DNU0 = range(11, 19)
N_PRM = 19
# ---- indices of the solver settings `cfg`
C_DT, C_DTC, C_DTMIN, C_TOL, C_MAXIT, C_METHOD, C_COARSEN, C_GEOAGE, C_BETA, C_GAMMA = range(10)
N_CFG = 10
# ---- float state `sf`
S_T, S_DT, S_EIN, S_EBIT, S_PIN, S_PBIT, S_DTMINUSED, S_MAXR, S_ERRT = range(9)
N_SF = 9
# ---- integer state `si`
I_STEPS, I_REJ, I_ITER, I_QUIET, I_KOUT, I_SHOCKS, I_STATUS, I_GEOAGE, I_KSNAP, I_REJCONT, I_REFRESH, I_GEOTAN = range(12)
N_SI = 12
# ---- per-step diagnostics `dg` of the force evaluation
D_FBR, D_TBR, D_UDBIT, D_TXDBIT, D_NCONT, D_MAXR = range(6)
N_DG = 6

STATUS_OK, STATUS_NOT_CONVERGED, STATUS_NONFINITE, STATUS_STUCK = 0, 1, 2, 3
MAX_REJECTIONS_IN_A_ROW = 200


# --------------------------------------------------------------------------- helpers
@njit(cache=True, inline="always")
def _val(M, cols, x, i):
    s = 0.0
    for k in range(cols.size):
        s += M[i, k] * x[cols[k]]
    return s


@njit(cache=True, inline="always")
def _add(F, M, cols, i, v):
    for k in range(cols.size):
        F[cols[k]] += M[i, k] * v


@njit(cache=True)
def bit_regularisation(w, kind):
    """xi(w) and xi'(w): Ritto et al. 2009 tanh(w) + 2w/(1+w^2) (kind 0) or tanh(w) (kind 1)."""
    th = math.tanh(w)
    if kind == 0:
        d = 1.0 + w * w
        return th + 2.0 * w / d, (1.0 - th * th) + 2.0 * (1.0 - w * w) / (d * d)
    return th, 1.0 - th * th


@njit(cache=True)
def bit_force(ud, gamma, alpha, eps):
    """ENOC Eq. 4: F = Gamma (exp(-alpha ud) - 1) for ud > 0, else 0; and dF/dud.

    eps > 0 blends the force in smoothly over 0 < ud < eps (C1 at ud = 0)."""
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


# --------------------------------------------------------------------------- forces
@njit(cache=True, inline="always")
def _gather(x, cols):
    out = np.empty(cols.size)
    for k in range(cols.size):
        out[k] = x[cols[k]]
    return out


@njit(cache=True, inline="always")
def _scatter(F, cols, vals):
    for k in range(cols.size):
        F[cols[k]] += vals[k]


@njit(cache=True)
def _at_points(M, cols, x):
    """Values at all points of a row block: M @ x[cols] (BLAS gemv)."""
    if cols.size == 0:
        return np.zeros(M.shape[0])
    return np.dot(M, _gather(x, cols))


@njit(cache=True)
def _project(F, M, cols, f):
    """F[cols] += M^T f: nodal / Gauss-point forces back onto the modes (BLAS gemv)."""
    if cols.size:
        _scatter(F, cols, np.dot(M.T, f))


@njit(cache=True)
def _add_block(T, ca, cb, B):
    for k in range(ca.size):
        for l in range(cb.size):
            T[ca[k], cb[l]] += B[k, l]


@njit(cache=True)
def _weighted_gram(Ma, ca, Mb, cb, wgt, T):
    """T[ca, cb] += Ma^T diag(wgt) Mb (BLAS gemm)."""
    if ca.size == 0 or cb.size == 0:
        return
    W = np.empty_like(Mb)
    for g in range(Mb.shape[0]):
        for l in range(Mb.shape[1]):
            W[g, l] = wgt[g] * Mb[g, l]
    _add_block(T, ca, cb, np.dot(Ma.T, W))


@njit(cache=True)
def geometric_force(eta, gpu_M, gpu_c, gpv_M, gpv_c, gpw_M, gpw_c, EAw, F):
    """F -= projected von Karman internal force (beyond the linear Kr eta).

    At each Gauss point: s = (v'^2 + w'^2)/2, N = EA (u' + s); internal virtual work
    EA s du' + N (v' dv' + w' dw').
    """
    up = _at_points(gpu_M, gpu_c, eta)
    vp = _at_points(gpv_M, gpv_c, eta)
    wp = _at_points(gpw_M, gpw_c, eta)
    ng = EAw.size
    fu = np.empty(ng)
    fv = np.empty(ng)
    fw = np.empty(ng)
    for g in range(ng):
        s = 0.5 * (vp[g] * vp[g] + wp[g] * wp[g])
        n = EAw[g] * (up[g] + s)
        fu[g] = -EAw[g] * s
        fv[g] = -n * vp[g]
        fw[g] = -n * wp[g]
    _project(F, gpu_M, gpu_c, fu)
    _project(F, gpv_M, gpv_c, fv)
    _project(F, gpw_M, gpw_c, fw)


@njit(cache=True)
def geometric_tangent(eta, gpu_M, gpu_c, gpv_M, gpv_c, gpw_M, gpw_c, EAw, KG):
    """KG = d(internal geometric force)/d eta (symmetric).

    KG = sum_g EA [de de^T - du du^T + eps (dv dv^T + dw dw^T)], de = du + v' dv + w' dw.
    """
    KG[:, :] = 0.0
    up = _at_points(gpu_M, gpu_c, eta)
    vp = _at_points(gpv_M, gpv_c, eta)
    wp = _at_points(gpw_M, gpw_c, eta)
    ng = EAw.size
    a_uv = np.empty(ng)
    a_uw = np.empty(ng)
    a_vv = np.empty(ng)
    a_ww = np.empty(ng)
    a_vw = np.empty(ng)
    for g in range(ng):
        eps = up[g] + 0.5 * (vp[g] * vp[g] + wp[g] * wp[g])
        a_uv[g] = EAw[g] * vp[g]
        a_uw[g] = EAw[g] * wp[g]
        a_vv[g] = EAw[g] * (vp[g] * vp[g] + eps)
        a_ww[g] = EAw[g] * (wp[g] * wp[g] + eps)
        a_vw[g] = EAw[g] * vp[g] * wp[g]
    _weighted_gram(gpu_M, gpu_c, gpv_M, gpv_c, a_uv, KG)
    _weighted_gram(gpv_M, gpv_c, gpu_M, gpu_c, a_uv, KG)
    _weighted_gram(gpu_M, gpu_c, gpw_M, gpw_c, a_uw, KG)
    _weighted_gram(gpw_M, gpw_c, gpu_M, gpu_c, a_uw, KG)
    _weighted_gram(gpv_M, gpv_c, gpv_M, gpv_c, a_vv, KG)
    _weighted_gram(gpw_M, gpw_c, gpw_M, gpw_c, a_ww, KG)
    _weighted_gram(gpv_M, gpv_c, gpw_M, gpw_c, a_vw, KG)
    _weighted_gram(gpw_M, gpw_c, gpv_M, gpv_c, a_vw, KG)


@njit(cache=True)
def local_forces(
    eta, etad, prm,
    ndv_M, ndv_c, ndw_M, ndw_c, ndtx_M, ndtx_c, ndty_M, ndty_c, ndtz_M, ndtz_c,
    node_J, contact_nodes, bit_u, bit_tx,
    F, tan_nodes, tan_coef, bit_tan, want_tangent, delta, dg,
):
    """Wall shock + friction at the nodes, bit-rock at x = L, non-linear gyroscopic part.

    Adds the forces to F. When want_tangent, records the local tangents in factored
    form (they are low rank: three basis rows per node in contact, two at the bit):
    tan_nodes[j] is the j-th node in contact (dg[D_NCONT] of them) and tan_coef[j] its
    [kvv, kww, kvw, cvv, cww, cvw, ctx, c0v, c0w]: stiffness -dF/d(v, w) (radial),
    damping -dF/d(v_dot, w_dot), friction damping -dT/d theta_x_dot and friction
    stiffness -dT/d(v, w); bit_tan = [dF/du_dot, mu xi dF/du_dot, mu F xi'].
    delta[i] receives the indentation r - gap of every node i (-gap at the ends).
    """
    omega = prm[P_OMEGA]
    k1, k2, cfs = prm[P_K1], prm[P_K2], prm[P_CFS]
    mufs, rbh, gap, epsf, fsign = prm[P_MUFS], prm[P_RBH], prm[P_GAP], prm[P_EPSF], prm[P_FSIGN]
    m = eta.size
    ncont = 0
    maxr = 0.0
    delta[:] = -gap
    v_all = _at_points(ndv_M, ndv_c, eta)
    w_all = _at_points(ndw_M, ndw_c, eta)
    nn = v_all.size
    fv = np.zeros(nn)
    fw = np.zeros(nn)
    ft = np.zeros(nn)
    for j in range(contact_nodes.size):
        i = contact_nodes[j]
        v = v_all[i]
        w = w_all[i]
        r = math.sqrt(v * v + w * w)
        if r > maxr:
            maxr = r
        d = r - gap
        delta[i] = d
        if d <= 0.0:
            continue
        ncont += 1
        vd = _val(ndv_M, ndv_c, etad, i)
        wd = _val(ndw_M, ndw_c, etad, i)
        nv, nw = v / r, w / r
        dd = nv * vd + nw * wd
        d3 = d * d * d
        fm = k1 * d + k2 * d3 + cfs * d3 * dd
        kd = k1 + 3.0 * k2 * d * d + 3.0 * cfs * d * d * dd
        cd = cfs * d3
        if fm < 0.0:  # no adhesion: the Hunt-Crossley force is compressive only
            fm, kd, cd = 0.0, 0.0, 0.0
        fv[i] = -fm * nv
        fw[i] = -fm * nw
        # Coulomb torsional friction, sign regularised by tanh(w / eps)
        txd = omega + _val(ndtx_M, ndtx_c, etad, i)
        th = math.tanh(txd / epsf)
        ft[i] = -fsign * mufs * fm * rbh * th
        if want_tangent:
            # radial stiffness kd n n^T + (fm / r)(I - n n^T); radial damping cd n n^T;
            # friction: d tq / d txd and d tq / d(v, w) through fm
            j_ = ncont - 1
            tan_nodes[j_] = i
            c0 = fsign * mufs * rbh * th * kd
            tan_coef[j_, 0] = kd * nv * nv + fm / r * (1.0 - nv * nv)
            tan_coef[j_, 1] = kd * nw * nw + fm / r * (1.0 - nw * nw)
            tan_coef[j_, 2] = (kd - fm / r) * nv * nw
            tan_coef[j_, 3] = cd * nv * nv
            tan_coef[j_, 4] = cd * nw * nw
            tan_coef[j_, 5] = cd * nv * nw
            tan_coef[j_, 6] = fsign * mufs * fm * rbh * (1.0 - th * th) / epsf
            tan_coef[j_, 7] = c0 * nv
            tan_coef[j_, 8] = c0 * nw
    # non-linear gyroscopic part: spin beyond Omega (lumped rotary inertia)
    if ndtx_c.size and ndty_c.size and ndtz_c.size:
        txd_all = _at_points(ndtx_M, ndtx_c, etad)
        tyd_all = _at_points(ndty_M, ndty_c, etad)
        tzd_all = _at_points(ndtz_M, ndtz_c, etad)
        fy = np.empty(nn)
        fz = np.empty(nn)
        for i in range(nn):
            fy[i] = -node_J[i] * txd_all[i] * tzd_all[i]
            fz[i] = node_J[i] * txd_all[i] * tyd_all[i]
        _project(F, ndty_M, ndty_c, fy)
        _project(F, ndtz_M, ndtz_c, fz)
    if ncont:
        _project(F, ndv_M, ndv_c, fv)
        _project(F, ndw_M, ndw_c, fw)
        _project(F, ndtx_M, ndtx_c, ft)
    # bit-rock interaction at x = L
    ud = prm[P_V0]
    txb = omega
    for k in range(m):
        ud += bit_u[k] * etad[k]
        txb += bit_tx[k] * etad[k]
    fbr, dfbr = bit_force(ud, prm[P_GBR], prm[P_ABR], prm[P_BITEPS])
    xi, dxi = bit_regularisation(txb, int(prm[P_BITREG]))
    mubr = prm[P_MUBR]
    tbr = mubr * fbr * xi  # = -mu |F| xi since F <= 0
    for k in range(m):
        F[k] += bit_u[k] * fbr + bit_tx[k] * tbr
    bit_tan[0] = dfbr
    bit_tan[1] = mubr * xi * dfbr
    bit_tan[2] = mubr * fbr * dxi
    dg[D_FBR] = fbr
    dg[D_TBR] = tbr
    dg[D_UDBIT] = ud
    dg[D_TXDBIT] = txb
    dg[D_NCONT] = ncont
    dg[D_MAXR] = maxr


# --------------------------------------------------------------------------- kernel
@njit(cache=True)
def _low_rank_tangent(dt, beta, gam, ncont, tan_nodes, tan_coef, bit_tan, bit_u, bit_tx,
                      ndv_M, ndv_c, ndw_M, ndw_c, ndtx_M, ndtx_c, m):
    """U (m x r) and S (r x r) with U S U^T = gamma dt CT + beta dt^2 KT of the local forces.

    Columns of U: the bit rows u(L), theta_x(L), then v, w, theta_x of each node in contact.
    """
    r = 2 + 3 * ncont
    U = np.zeros((m, r))
    S = np.zeros((r, r))
    for k in range(m):
        U[k, 0] = bit_u[k]
        U[k, 1] = bit_tx[k]
    gdt = gam * dt
    bdt2 = beta * dt * dt
    S[0, 0] = -gdt * bit_tan[0]
    S[1, 0] = -gdt * bit_tan[1]
    S[1, 1] = -gdt * bit_tan[2]
    for j in range(ncont):
        i = tan_nodes[j]
        c = 2 + 3 * j
        for k in range(ndv_c.size):
            U[ndv_c[k], c] = ndv_M[i, k]
        for k in range(ndw_c.size):
            U[ndw_c[k], c + 1] = ndw_M[i, k]
        for k in range(ndtx_c.size):
            U[ndtx_c[k], c + 2] = ndtx_M[i, k]
        t = tan_coef[j]
        S[c, c] = bdt2 * t[0] + gdt * t[3]
        S[c + 1, c + 1] = bdt2 * t[1] + gdt * t[4]
        S[c, c + 1] = bdt2 * t[2] + gdt * t[5]
        S[c + 1, c] = S[c, c + 1]
        S[c + 2, c + 2] = gdt * t[6]
        S[c + 2, c] = bdt2 * t[7]
        S[c + 2, c + 1] = bdt2 * t[8]
    return U, S


@njit(cache=True)
def _reaction_power(eta, etad, a, prm, re_Mu, re_Ku, re_Mt, re_Kt, gp_first, gpu_M, gpu_c, gpv_M, gpv_c, gpw_M, gpw_c, EAw):
    """Reaction force and torque at x = 0 and the power they inject (R_u V0 + R_t Omega)."""
    c, v0, om = prm[P_C], prm[P_V0], prm[P_OMEGA]
    ru = c * prm[P_LIFTU] * v0
    rt = c * prm[P_LIFTT] * om
    for k in range(eta.size):
        ru += re_Mu[k] * (a[k] + c * etad[k]) + re_Ku[k] * eta[k]
        rt += re_Mt[k] * (a[k] + c * etad[k]) + re_Kt[k] * eta[k]
    for j in range(gp_first.size):
        g = gp_first[j]
        vp = _val(gpv_M, gpv_c, eta, g)
        wp = _val(gpw_M, gpw_c, eta, g)
        ru += EAw[g] * 0.5 * (vp * vp + wp * wp) * prm[P_DNU0]
    return ru, rt, ru * v0 + rt * om


@njit(cache=True)
def run(
    t_stop, t_end, sf, si, eta, etad, etadd, delta_prev, KG,
    Kr, Gr, fconst, prm, cfg,
    gpu_M, gpu_c, gpv_M, gpv_c, gpw_M, gpw_c, EAw, gp_first,
    ndv_M, ndv_c, ndw_M, ndw_c, ndtx_M, ndtx_c, ndty_M, ndty_c, ndtz_M, ndtz_c,
    node_J, contact_nodes, bit_u, bit_tx, re_Mu, re_Ku, re_Mt, re_Kt,
    t_out, out_eta, out_etad, out_etadd, out_energy, out_shocks, node_shocks,
    t_snap, snap_eta,
):
    """Advance the state (sf, si, eta, etad, etadd, delta_prev, KG) from sf[S_T] to t_stop.

    Steps are not cut at t_stop (only at t_end), so the sequence of steps does not depend
    on how the window is split into calls.

    Returns the status (0 ok, 1 not converged at the minimum step, 2 non-finite state).
    """
    m = eta.size
    beta, gam = cfg[C_BETA], cfg[C_GAMMA]
    dt_nom, dt_c, dt_min = cfg[C_DT], cfg[C_DTC], cfg[C_DTMIN]
    tol, maxit, method = cfg[C_TOL], int(cfg[C_MAXIT]), int(cfg[C_METHOD])
    coarsen_after, geo_every = int(cfg[C_COARSEN]), int(cfg[C_GEOAGE])
    c, om = prm[P_C], prm[P_OMEGA]
    D = c * np.eye(m) + om * Gr
    F = np.empty(m)
    nn = delta_prev.size
    tan_nodes = np.zeros(nn, dtype=np.int64)
    tan_coef = np.zeros((nn, 9))
    bit_tan = np.zeros(3)
    A = np.empty((m, m))
    Ainv = np.empty((m, m))
    dt_a = -1.0  # step size of the current Ainv (-1: none yet)
    kg_new = True
    UT = np.zeros((0, m))
    S = np.zeros((0, 0))
    Z = np.zeros((m, 0))
    Minv = np.zeros((0, 0))
    r = np.empty(m)
    a = np.empty(m)
    x = np.empty(m)
    xd = np.empty(m)
    xp = np.empty(m)
    xdp = np.empty(m)
    delta = np.empty(delta_prev.size)
    dg = np.zeros(N_DG)
    fnorm = math.sqrt(np.sum(fconst * fconst)) + 1.0
    n_out = t_out.size
    n_snap = t_snap.size
    t_end_tol = 1e-12 * max(1.0, t_stop)
    rejected_in_a_row = 0
    while sf[S_T] < t_stop - t_end_tol:
        t = sf[S_T]
        dt = min(sf[S_DT], t_end - t)
        if t_end - t - dt < 1e-3 * dt:  # do not leave a sliver before t_end
            dt = t_end - t
        # ---- predictor
        for k in range(m):
            xp[k] = eta[k] + dt * etad[k] + dt * dt * (0.5 - beta) * etadd[k]
            xdp[k] = etad[k] + dt * (1.0 - gam) * etadd[k]
            a[k] = etadd[k]
        # ---- dense part of the iteration matrix, A = I + gamma dt D + beta dt^2 (Kr + KG):
        # rebuilt (and inverted) only when the step size or the geometric tangent changes
        if method == 0 and (si[I_GEOAGE] >= geo_every or dt != dt_a):
            geometric_tangent(eta, gpu_M, gpu_c, gpv_M, gpv_c, gpw_M, gpw_c, EAw, KG)
            si[I_GEOAGE] = 0
            si[I_GEOTAN] += 1
            kg_new = True
        if dt != dt_a or kg_new:
            for k in range(m):
                for l in range(m):
                    A[k, l] = gam * dt * D[k, l] + beta * dt * dt * Kr[k, l]
                    if method == 0:
                        A[k, l] += beta * dt * dt * KG[k, l]
                A[k, k] += 1.0
            Ainv[:, :] = np.linalg.inv(A)
            dt_a = dt
            kg_new = False
            si[I_REFRESH] += 1
        converged = False
        it = 0
        an = 0.0
        refresh = True  # Newton: new local tangents at the first iteration; reused after
        dn_prev = np.inf
        while it < maxit:
            it += 1
            for k in range(m):
                x[k] = xp[k] + beta * dt * dt * a[k]
                xd[k] = xdp[k] + gam * dt * a[k]
            F[:] = 0.0
            want = method == 0 and refresh
            geometric_force(x, gpu_M, gpu_c, gpv_M, gpv_c, gpw_M, gpw_c, EAw, F)
            local_forces(
                x, xd, prm, ndv_M, ndv_c, ndw_M, ndw_c, ndtx_M, ndtx_c, ndty_M, ndty_c, ndtz_M, ndtz_c,
                node_J, contact_nodes, bit_u, bit_tx, F, tan_nodes, tan_coef, bit_tan, want, delta, dg,
            )
            r[:] = a - F - fconst + np.dot(D, xd) + np.dot(Kr, x)
            if want:
                # Woodbury: (A + U S U^T)^-1 = A^-1 - Z S (I + U^T Z S)^-1 U^T A^-1, Z = A^-1 U
                U, S = _low_rank_tangent(dt, beta, gam, int(dg[D_NCONT]), tan_nodes, tan_coef, bit_tan, bit_u, bit_tx,
                                         ndv_M, ndv_c, ndw_M, ndw_c, ndtx_M, ndtx_c, m)
                UT = np.ascontiguousarray(U.T)
                Z = np.ascontiguousarray(np.dot(Ainv, U))
                Mm = np.eye(S.shape[0]) + np.dot(np.dot(UT, Z), S)
                Minv = np.ascontiguousarray(np.linalg.inv(Mm))
            y = np.dot(Ainv, r)
            if UT.shape[0]:
                da = y - np.dot(Z, np.dot(S, np.dot(Minv, np.dot(UT, y))))
            else:
                da = y
            dn = 0.0
            an = 0.0
            for k in range(m):
                a[k] -= da[k]
                dn += da[k] * da[k]
                an += a[k] * a[k]
            if not (math.isfinite(dn) and math.isfinite(an)):
                break
            if math.sqrt(dn) <= tol * (math.sqrt(an) + fnorm):
                converged = True
                break
            # keep the factorised tangent while it contracts fast (modified Newton)
            refresh = dn > 1e-2 * dn_prev
            dn_prev = dn
        si[I_ITER] += it
        if converged:
            # state at the end of the step with the converged acceleration
            for k in range(m):
                x[k] = xp[k] + beta * dt * dt * a[k]
                xd[k] = xdp[k] + gam * dt * a[k]
            F[:] = 0.0
            local_forces(
                x, xd, prm, ndv_M, ndv_c, ndw_M, ndw_c, ndtx_M, ndtx_c, ndty_M, ndty_c, ndtz_M, ndtz_c,
                node_J, contact_nodes, bit_u, bit_tx, F, tan_nodes, tan_coef, bit_tan, False, delta, dg,
            )
        if not converged:
            si[I_REJ] += 1
            si[I_GEOAGE] = geo_every  # refresh the geometric tangent (and A)
            sf[S_DT] = 0.5 * dt
            si[I_QUIET] = 0
            if sf[S_DT] < dt_min:
                sf[S_ERRT] = t
                si[I_STATUS] = STATUS_NONFINITE if not math.isfinite(an) else STATUS_NOT_CONVERGED
                return si[I_STATUS]
            continue
        # ---- contact onset within the step: redo it with the contact step
        onset = 0
        for j in range(contact_nodes.size):
            i = contact_nodes[j]
            if delta_prev[i] <= 0.0 and delta[i] > 0.0:
                onset += 1
        # (the tolerance admits the last step stretched by up to 1e-3 to land on t_end)
        if onset > 0 and dt > dt_c * (1.0 + 2e-3):
            si[I_REJ] += 1
            si[I_REJCONT] += 1
            sf[S_DT] = dt_c
            si[I_QUIET] = 0
            rejected_in_a_row += 1
            if rejected_in_a_row > MAX_REJECTIONS_IN_A_ROW:
                sf[S_ERRT] = t
                si[I_STATUS] = STATUS_STUCK
                return STATUS_STUCK
            continue
        rejected_in_a_row = 0
        # ---- accept the step
        t_new = t + dt
        fbr, tbr, udb, txb = dg[D_FBR], dg[D_TBR], dg[D_UDBIT], dg[D_TXDBIT]
        ru, rt, pin = _reaction_power(x, xd, a, prm, re_Mu, re_Ku, re_Mt, re_Kt, gp_first, gpu_M, gpu_c, gpv_M, gpv_c, gpw_M, gpw_c, EAw)
        pbit = -(fbr * udb + tbr * txb)
        ein0, ebit0 = sf[S_EIN], sf[S_EBIT]
        sf[S_EIN] += 0.5 * dt * (sf[S_PIN] + pin)
        sf[S_EBIT] += 0.5 * dt * (sf[S_PBIT] + pbit)
        sf[S_PIN] = pin
        sf[S_PBIT] = pbit
        if dg[D_MAXR] > sf[S_MAXR]:
            sf[S_MAXR] = dg[D_MAXR]
        if dt < sf[S_DTMINUSED] and t_new < t_end - t_end_tol:
            sf[S_DTMINUSED] = dt
        # outputs on the uniform grid: cubic Hermite inside the step
        while si[I_KOUT] < n_out and t_out[si[I_KOUT]] <= t_new + t_end_tol:
            ko = si[I_KOUT]
            s = (t_out[ko] - t) / dt
            _hermite(s, dt, eta, etad, etadd, x, xd, a, out_eta[ko], out_etad[ko], out_etadd[ko])
            out_energy[ko, 0] = (1.0 - s) * ein0 + s * sf[S_EIN]
            out_energy[ko, 1] = (1.0 - s) * ebit0 + s * sf[S_EBIT]
            si[I_KOUT] += 1
        while si[I_KSNAP] < n_snap and t_snap[si[I_KSNAP]] <= t_new + t_end_tol:
            ks = si[I_KSNAP]
            s = (t_snap[ks] - t) / dt
            _hermite(s, dt, eta, etad, etadd, x, xd, a, snap_eta[ks], out_etad[0, :0], out_etadd[0, :0])
            si[I_KSNAP] += 1
        if onset > 0:
            kb = min(max(si[I_KOUT] - 1, 0), n_out - 1)
            out_shocks[kb] += onset
            si[I_SHOCKS] += onset
            for j in range(contact_nodes.size):
                i = contact_nodes[j]
                if delta_prev[i] <= 0.0 and delta[i] > 0.0:
                    node_shocks[i] += 1
        for k in range(m):
            eta[k] = x[k]
            etad[k] = xd[k]
            etadd[k] = a[k]
        for i in range(delta.size):
            delta_prev[i] = delta[i]
        sf[S_T] = t_new
        si[I_STEPS] += 1
        si[I_GEOAGE] += 1
        # ---- step growth back to nominal
        if onset > 0 or it > maxit // 2:
            si[I_QUIET] = 0
        else:
            si[I_QUIET] += 1
        if si[I_QUIET] >= coarsen_after and sf[S_DT] < dt_nom:
            sf[S_DT] = min(2.0 * sf[S_DT], dt_nom)
            si[I_QUIET] = 0
        if not math.isfinite(an):
            sf[S_ERRT] = t_new
            si[I_STATUS] = STATUS_NONFINITE
            return STATUS_NONFINITE
    return STATUS_OK


@njit(cache=True)
def _hermite(s, dt, x0, v0, a0, x1, v1, a1, xo, vo, ao):
    """Cubic Hermite interpolation of position (and its derivative) at fraction s of the step."""
    s2, s3 = s * s, s * s * s
    h00 = 2 * s3 - 3 * s2 + 1
    h10 = s3 - 2 * s2 + s
    h01 = -2 * s3 + 3 * s2
    h11 = s3 - s2
    d00 = (6 * s2 - 6 * s) / dt
    d10 = 3 * s2 - 4 * s + 1
    d01 = (-6 * s2 + 6 * s) / dt
    d11 = 3 * s2 - 2 * s
    for k in range(x0.size):
        xo[k] = h00 * x0[k] + h10 * dt * v0[k] + h01 * x1[k] + h11 * dt * v1[k]
    if vo.size:
        for k in range(x0.size):
            vo[k] = d00 * x0[k] + d10 * v0[k] + d01 * x1[k] + d11 * v1[k]
            ao[k] = (1.0 - s) * a0[k] + s * a1[k]


@njit(cache=True)
def initialise(
    sf, si, eta, etad, etadd, delta_prev, KG, Kr, Gr, fconst, prm,
    gpu_M, gpu_c, gpv_M, gpv_c, gpw_M, gpw_c, EAw, gp_first,
    ndv_M, ndv_c, ndw_M, ndw_c, ndtx_M, ndtx_c, ndty_M, ndty_c, ndtz_M, ndtz_c,
    node_J, contact_nodes, bit_u, bit_tx, re_Mu, re_Ku, re_Mt, re_Kt,
):
    """Initial acceleration from the equation of motion, indentations, powers, tangent."""
    m = eta.size
    F = np.zeros(m)
    nn = delta_prev.size
    dg = np.zeros(N_DG)
    geometric_force(eta, gpu_M, gpu_c, gpv_M, gpv_c, gpw_M, gpw_c, EAw, F)
    local_forces(
        eta, etad, prm, ndv_M, ndv_c, ndw_M, ndw_c, ndtx_M, ndtx_c, ndty_M, ndty_c, ndtz_M, ndtz_c,
        node_J, contact_nodes, bit_u, bit_tx, F, np.zeros(nn, dtype=np.int64), np.zeros((nn, 9)), np.zeros(3),
        False, delta_prev, dg,
    )
    c, om = prm[P_C], prm[P_OMEGA]
    for k in range(m):
        s = F[k] + fconst[k]
        for l in range(m):
            s -= (c * (k == l) + om * Gr[k, l]) * etad[l] + Kr[k, l] * eta[l]
        etadd[k] = s
    ru, rt, pin = _reaction_power(eta, etad, etadd, prm, re_Mu, re_Ku, re_Mt, re_Kt, gp_first, gpu_M, gpu_c, gpv_M, gpv_c, gpw_M, gpw_c, EAw)
    sf[S_PIN] = pin
    sf[S_PBIT] = -(dg[D_FBR] * dg[D_UDBIT] + dg[D_TBR] * dg[D_TXDBIT])
    sf[S_MAXR] = dg[D_MAXR]
    geometric_tangent(eta, gpu_M, gpu_c, gpv_M, gpv_c, gpw_M, gpw_c, EAw, KG)
    si[I_GEOAGE] = 0
