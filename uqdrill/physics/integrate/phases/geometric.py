"""Phase "local forces", family geometric: the von Karman (large-displacement) force and tangent.

Evaluated at the Gauss points (rows gp_u, gp_v, gp_w) or, with the static axial correction, in
modal-tensor form (geo_Tv, geo_Tw); see `geometric_force` and docs/model.md.
"""

from __future__ import annotations

import numpy as np

from .jit import jcall, jcompile, jinline
from .rows import _at_points, _dot, _project, _weighted_gram


@jcall
def _geometric_modal(eta, ops, axq, Yv, Yw, p, Pv, Pw):
    """Yv[a, :] = Tv_a eta_v, Yw[a, :] = Tw_a eta_w (stored flat: Yv[a * nv + i]), p_a = (eta_v.Yv[a] +
    eta_w.Yw[a]) / 2, axq = Lambda^-1 p.

    Pv, Pw: the tensors as planes (`rows.planes` of geo_Tv, geo_Tw: P[j, a * n + i] = T[a, j, i]), so
    that the sum over the modes runs over whole contiguous planes of nax * nv entries (it vectorises)."""
    cv, cw = ops.gp_v_cols, ops.gp_w_cols
    nax, nv, nw = ops.gp_u_cols.size, cv.size, cw.size
    _plane_sum(eta, cv, Pv, Yv, nax * nv)
    _plane_sum(eta, cw, Pw, Yw, nax * nw)
    for a in range(nax):
        sv = 0.0
        sw = 0.0
        if nv == nw:  # the two sums side by side (each in its own order)
            for i in range(nv):
                sv += eta[cv[i]] * Yv[a * nv + i]
                sw += eta[cw[i]] * Yw[a * nw + i]
        else:
            for i in range(nv):
                sv += eta[cv[i]] * Yv[a * nv + i]
            for i in range(nw):
                sw += eta[cw[i]] * Yw[a * nw + i]
        p[a] = 0.5 * (sv + sw)
        axq[a] = p[a] * ops.ax_lam_inv[a]


@jinline
def _plane_sum(eta, cols, P, Y, n):
    """Y[:n] = sum_j eta[cols[j]] P[j, :n], the terms added in the order of j."""
    for k in range(n):
        Y[k] = 0.0
    for j in range(cols.size):
        e = eta[cols[j]]
        for k in range(n):
            Y[k] += P[j, k] * e


@jcall
def geometric_force(eta, ops, F, axq, Yv, Yw, p, Pv, Pw):
    """F -= projected von Karman internal force (beyond the linear Kr eta); returns its energy.

    At each Gauss point s = (v'^2 + w'^2)/2. With the static axial correction (ops.ax_lam_inv
    not empty), the dropped axial modes follow s quasi-statically: p = B_u^T (EA w s) on the kept
    axial columns, axq = Lambda^-1 p, N = EA (u' + B_u axq), energy eta_a . p + p . axq / 2
    (docs/model.md, "static correction"); this energy is a polynomial of the modes, evaluated
    through the modal tensors ops.geo_Tv, geo_Tw (`rom.operators.modal_tensors`): the force on
    the axial columns is -p, on the bending ones -sum_a (eta_a + axq_a) Tv_a eta_v. Without the
    correction N = EA (u' + s) and the energy sum EA w (u' s + s^2/2), evaluated at the points.
    Yv (nax * nv), Yw (nax * nw), p (nax): work arrays (`contract.Work` geo_Yv, geo_Yw, geo_p); Pv, Pw: the
    tensors as planes (`rows.planes`; `contract.Work` geo_Pv, geo_Pw).
    """
    if ops.geo_Tv.shape[0]:
        cu, cv, cw = ops.gp_u_cols, ops.gp_v_cols, ops.gp_w_cols
        _geometric_modal(eta, ops, axq, Yv, Yw, p, Pv, Pw)
        nv, nw = cv.size, cw.size
        energy = 0.0
        for a in range(cu.size):
            ca = eta[cu[a]] + axq[a]
            energy += eta[cu[a]] * p[a] + 0.5 * p[a] * axq[a]
            F[cu[a]] -= p[a]
            for i in range(nv):
                F[cv[i]] -= ca * Yv[a * nv + i]
            for i in range(nw):
                F[cw[i]] -= ca * Yw[a * nw + i]
        return energy
    return _geometric_force_points(eta, ops, F, axq)


@jcompile
def _geometric_force_points(eta, ops, F, axq):
    """`geometric_force` evaluated at the Gauss points (any strain model and correction)."""
    EAw = ops.gp_EAw
    up = _at_points(ops.gp_u_mat, ops.gp_u_cols, eta)
    vp = _at_points(ops.gp_v_mat, ops.gp_v_cols, eta)
    wp = _at_points(ops.gp_w_mat, ops.gp_w_cols, eta)
    ng = EAw.size
    s = np.empty(ng)
    for g in range(ng):
        s[g] = 0.5 * (vp[g] * vp[g] + wp[g] * wp[g])
    fu = np.empty(ng)
    n = np.empty(ng)
    energy = 0.0
    if ops.ax_lam_inv.size:
        for g in range(ng):
            fu[g] = EAw[g] * s[g]
        p = np.dot(ops.gp_u_mat.T, fu)
        for k in range(p.size):
            axq[k] = p[k] * ops.ax_lam_inv[k]
        cg = np.dot(ops.gp_u_mat, axq)
        for g in range(ng):
            n[g] = EAw[g] * (up[g] + cg[g])
            energy += EAw[g] * up[g] * s[g]
        energy += 0.5 * _dot(p, axq)
    else:
        for g in range(ng):
            n[g] = EAw[g] * (up[g] + s[g])
            energy += EAw[g] * (up[g] * s[g] + 0.5 * s[g] * s[g])
    fv = np.empty(ng)
    fw = np.empty(ng)
    for g in range(ng):
        fu[g] = -EAw[g] * s[g]
        fv[g] = -n[g] * vp[g]
        fw[g] = -n[g] * wp[g]
    _project(F, ops.gp_u_mat, ops.gp_u_cols, fu)
    _project(F, ops.gp_v_mat, ops.gp_v_cols, fv)
    _project(F, ops.gp_w_mat, ops.gp_w_cols, fw)
    return energy


@jcompile
def geometric_tangent(eta, ops, KG, Pv, Pw):
    """KG = d(internal geometric force)/d eta (symmetric).

    Uncorrected: sum_g EA w [de de^T - du du^T + (u' + s)(dv dv^T + dw dw^T)],
    de = du + v' dv + w' dw. With the static axial correction the local ds ds^T term is
    replaced by its quasi-static projection (dp)^T Lambda^-1 (dp) and u' + s by u' + c; in
    modal-tensor form: KG[a, v] = Yv[a], KG[v, v] = sum_a (eta_a + axq_a) Tv_a + Yv^T Lambda^-1 Yv,
    KG[v, w] = Yv^T Lambda^-1 Yw. Pv, Pw: geo_Tv, geo_Tw as planes (`rows.planes`; the kernel's are
    `contract.Work` geo_Pv, geo_Pw).
    """
    if not ops.geo_Tv.shape[0]:
        _geometric_tangent_points(eta, ops, KG)
        return
    KG[:, :] = 0.0
    nax, nv, nw = ops.gp_u_cols.size, ops.gp_v_cols.size, ops.gp_w_cols.size
    Yv = np.empty(nax * nv)
    Yw = np.empty(nax * nw)
    p = np.empty(nax)
    axq = np.empty(nax)
    _geometric_modal(eta, ops, axq, Yv, Yw, p, Pv, Pw)
    for a in range(nax):
        ia = ops.gp_u_cols[a]
        ca = eta[ia] + axq[a]
        li = ops.ax_lam_inv[a]
        for i in range(nv):
            KG[ia, ops.gp_v_cols[i]] += Yv[a * nv + i]
            KG[ops.gp_v_cols[i], ia] += Yv[a * nv + i]
        for i in range(nw):
            KG[ia, ops.gp_w_cols[i]] += Yw[a * nw + i]
            KG[ops.gp_w_cols[i], ia] += Yw[a * nw + i]
        for i in range(nv):
            ii = ops.gp_v_cols[i]
            for j in range(nv):
                KG[ii, ops.gp_v_cols[j]] += ca * ops.geo_Tv[a, i, j] + li * Yv[a * nv + i] * Yv[a * nv + j]
            for j in range(nw):
                KG[ii, ops.gp_w_cols[j]] += li * Yv[a * nv + i] * Yw[a * nw + j]
                KG[ops.gp_w_cols[j], ii] += li * Yv[a * nv + i] * Yw[a * nw + j]
        for i in range(nw):
            ii = ops.gp_w_cols[i]
            for j in range(nw):
                KG[ii, ops.gp_w_cols[j]] += ca * ops.geo_Tw[a, i, j] + li * Yw[a * nw + i] * Yw[a * nw + j]


@jcompile
def _geometric_tangent_points(eta, ops, KG):
    """`geometric_tangent` evaluated at the Gauss points."""
    KG[:, :] = 0.0
    EAw = ops.gp_EAw
    up = _at_points(ops.gp_u_mat, ops.gp_u_cols, eta)
    vp = _at_points(ops.gp_v_mat, ops.gp_v_cols, eta)
    wp = _at_points(ops.gp_w_mat, ops.gp_w_cols, eta)
    ng = EAw.size
    a_uv = np.empty(ng)
    a_uw = np.empty(ng)
    a_vv = np.empty(ng)
    a_ww = np.empty(ng)
    a_vw = np.empty(ng)
    corrected = ops.ax_lam_inv.size > 0
    if corrected:
        ws = np.empty(ng)
        for g in range(ng):
            ws[g] = EAw[g] * 0.5 * (vp[g] * vp[g] + wp[g] * wp[g])
        q = np.dot(ops.gp_u_mat.T, ws) * ops.ax_lam_inv
        cg = np.dot(ops.gp_u_mat, q)
    for g in range(ng):
        a_uv[g] = EAw[g] * vp[g]
        a_uw[g] = EAw[g] * wp[g]
        if corrected:
            a_vv[g] = EAw[g] * (up[g] + cg[g])
            a_ww[g] = a_vv[g]
            a_vw[g] = 0.0
        else:
            eps = up[g] + 0.5 * (vp[g] * vp[g] + wp[g] * wp[g])
            a_vv[g] = EAw[g] * (vp[g] * vp[g] + eps)
            a_ww[g] = EAw[g] * (wp[g] * wp[g] + eps)
            a_vw[g] = EAw[g] * vp[g] * wp[g]
    _weighted_gram(ops.gp_u_mat, ops.gp_u_cols, ops.gp_v_mat, ops.gp_v_cols, a_uv, KG)
    _weighted_gram(ops.gp_v_mat, ops.gp_v_cols, ops.gp_u_mat, ops.gp_u_cols, a_uv, KG)
    _weighted_gram(ops.gp_u_mat, ops.gp_u_cols, ops.gp_w_mat, ops.gp_w_cols, a_uw, KG)
    _weighted_gram(ops.gp_w_mat, ops.gp_w_cols, ops.gp_u_mat, ops.gp_u_cols, a_uw, KG)
    _weighted_gram(ops.gp_v_mat, ops.gp_v_cols, ops.gp_v_mat, ops.gp_v_cols, a_vv, KG)
    _weighted_gram(ops.gp_w_mat, ops.gp_w_cols, ops.gp_w_mat, ops.gp_w_cols, a_ww, KG)
    if not corrected:
        _weighted_gram(ops.gp_v_mat, ops.gp_v_cols, ops.gp_w_mat, ops.gp_w_cols, a_vw, KG)
        _weighted_gram(ops.gp_w_mat, ops.gp_w_cols, ops.gp_v_mat, ops.gp_v_cols, a_vw, KG)
        return
    # (dp)^T Lambda^-1 (dp), dp = B_u^T diag(EA w v') B_v on v columns (and w' on w columns)
    nax = ops.gp_u_cols.size
    Pv = np.zeros((nax, ops.gp_v_cols.size))
    Pw = np.zeros((nax, ops.gp_w_cols.size))
    _weighted_gram(ops.gp_u_mat, np.arange(nax), ops.gp_v_mat, np.arange(ops.gp_v_cols.size), a_uv, Pv)
    _weighted_gram(ops.gp_u_mat, np.arange(nax), ops.gp_w_mat, np.arange(ops.gp_w_cols.size), a_uw, Pw)
    for k in range(nax):
        li = ops.ax_lam_inv[k]
        for a in range(ops.gp_v_cols.size):
            ia = ops.gp_v_cols[a]
            pa = li * Pv[k, a]
            for b in range(ops.gp_v_cols.size):
                KG[ia, ops.gp_v_cols[b]] += pa * Pv[k, b]
            for b in range(ops.gp_w_cols.size):
                KG[ia, ops.gp_w_cols[b]] += pa * Pw[k, b]
                KG[ops.gp_w_cols[b], ia] += pa * Pw[k, b]
        for a in range(ops.gp_w_cols.size):
            ia = ops.gp_w_cols[a]
            pa = li * Pw[k, a]
            for b in range(ops.gp_w_cols.size):
                KG[ia, ops.gp_w_cols[b]] += pa * Pw[k, b]

