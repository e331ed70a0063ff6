"""Plain NumPy twin of the compiled Newmark kernel (`uqdrill.integrate.newmark`).

Same algorithm, same inputs and state arrays, written with vectorised array
operations instead of loops: the forces are evaluated at all Gauss points / nodes at
once and projected with matrix products. Tests use it as the oracle of the kernel;
benchmarks report the speed ratio. It is not meant to be fast.
"""

from __future__ import annotations

import math

import numpy as np

from ..forces import bit_force as _bit_force
from ..forces import bit_regularisation as _bit_regularisation
from ..rom.operators import reaction_at_origin
from . import newmark as nk

BIT_REGULARISATIONS = ("ritto2009", "tanh")  # kernel codes 0, 1


def _full(M, cols, m):
    out = np.zeros((M.shape[0], m))
    out[:, cols] = M
    return out


class _Ops:
    """Dense (full-column) versions of the row blocks, cached per call site."""

    def __init__(self, m, gpu_M, gpu_c, gpv_M, gpv_c, gpw_M, gpw_c, EAw, gp_first,
                 ndv_M, ndv_c, ndw_M, ndw_c, ndtx_M, ndtx_c, ndty_M, ndty_c, ndtz_M, ndtz_c,
                 node_J, contact_nodes, bit_u, bit_tx, re_Mu, re_Ku, re_Mt, re_Kt):
        self.Bu, self.Bv, self.Bw = _full(gpu_M, gpu_c, m), _full(gpv_M, gpv_c, m), _full(gpw_M, gpw_c, m)
        self.EAw, self.gp_first = EAw, gp_first
        self.Pv, self.Pw = _full(ndv_M, ndv_c, m), _full(ndw_M, ndw_c, m)
        self.Ptx, self.Pty, self.Ptz = _full(ndtx_M, ndtx_c, m), _full(ndty_M, ndty_c, m), _full(ndtz_M, ndtz_c, m)
        self.J, self.cn = node_J, contact_nodes
        self.bu, self.btx = bit_u, bit_tx
        self.re = (re_Mu, re_Ku, re_Mt, re_Kt)


def geometric_force(eta, o: _Ops):
    up, vp, wp = o.Bu @ eta, o.Bv @ eta, o.Bw @ eta
    s = 0.5 * (vp**2 + wp**2)
    n = o.EAw * (up + s)
    return -(o.Bu.T @ (o.EAw * s) + o.Bv.T @ (n * vp) + o.Bw.T @ (n * wp))


def geometric_tangent(eta, o: _Ops):
    up, vp, wp = o.Bu @ eta, o.Bv @ eta, o.Bw @ eta
    eps = up + 0.5 * (vp**2 + wp**2)
    de = o.Bu + vp[:, None] * o.Bv + wp[:, None] * o.Bw
    K = de.T @ (o.EAw[:, None] * de) - o.Bu.T @ (o.EAw[:, None] * o.Bu)
    K += o.Bv.T @ ((o.EAw * eps)[:, None] * o.Bv) + o.Bw.T @ ((o.EAw * eps)[:, None] * o.Bw)
    return K


def local_forces(eta, etad, prm, o: _Ops, want_tangent):
    """Returns F, tan, delta, dg; tan = (nodes in contact, their 9 tangent coefficients, bit tangents)."""
    m = eta.size
    om, gap = prm[nk.P_OMEGA], prm[nk.P_GAP]
    k1, k2, cfs = prm[nk.P_K1], prm[nk.P_K2], prm[nk.P_CFS]
    mufs, rbh, epsf, fsign = prm[nk.P_MUFS], prm[nk.P_RBH], prm[nk.P_EPSF], prm[nk.P_FSIGN]
    F = np.zeros(m)
    cn = o.cn
    v, w = o.Pv[cn] @ eta, o.Pw[cn] @ eta
    r = np.hypot(v, w)
    d = r - gap
    delta = np.full(o.Pv.shape[0], -gap)
    delta[cn] = d
    on = d > 0
    idx = cn[on]
    coef = np.zeros((idx.size, 9))
    if idx.size:
        rr, dd_ = r[on], d[on]
        nv, nw = v[on] / rr, w[on] / rr
        vd, wd = o.Pv[idx] @ etad, o.Pw[idx] @ etad
        ddot = nv * vd + nw * wd
        d3 = dd_**3
        fm = k1 * dd_ + k2 * d3 + cfs * d3 * ddot
        kd = k1 + 3 * k2 * dd_**2 + 3 * cfs * dd_**2 * ddot
        cd = cfs * d3
        neg = fm < 0
        fm, kd, cd = np.where(neg, 0.0, fm), np.where(neg, 0.0, kd), np.where(neg, 0.0, cd)
        Pv, Pw, Ptx = o.Pv[idx], o.Pw[idx], o.Ptx[idx]
        F += Pv.T @ (-fm * nv) + Pw.T @ (-fm * nw)
        txd = om + Ptx @ etad
        th = np.tanh(txd / epsf)
        F += Ptx.T @ (-fsign * mufs * fm * rbh * th)
        if want_tangent:
            c0 = fsign * mufs * rbh * th * kd
            coef = np.column_stack([
                kd * nv * nv + fm / rr * (1 - nv * nv),
                kd * nw * nw + fm / rr * (1 - nw * nw),
                (kd - fm / rr) * nv * nw,
                cd * nv * nv, cd * nw * nw, cd * nv * nw,
                fsign * mufs * fm * rbh * (1 - th * th) / epsf,
                c0 * nv, c0 * nw,
            ])
    # non-linear gyroscopic part
    txd = o.Ptx @ etad
    F += o.Pty.T @ (-o.J * txd * (o.Ptz @ etad)) + o.Ptz.T @ (o.J * txd * (o.Pty @ etad))
    # bit
    ud = prm[nk.P_V0] + o.bu @ etad
    txb = om + o.btx @ etad
    fbr, dfbr = (float(v) for v in _bit_force(ud, prm[nk.P_GBR], prm[nk.P_ABR], prm[nk.P_BITEPS]))
    xi, dxi = (float(v) for v in _bit_regularisation(txb, BIT_REGULARISATIONS[int(prm[nk.P_BITREG])]))
    mubr = prm[nk.P_MUBR]
    tbr = mubr * fbr * xi
    F += o.bu * fbr + o.btx * tbr
    bit_tan = np.array([dfbr, mubr * xi * dfbr, mubr * fbr * dxi])
    dg = np.zeros(nk.N_DG)
    dg[nk.D_FBR], dg[nk.D_TBR], dg[nk.D_UDBIT], dg[nk.D_TXDBIT] = fbr, tbr, ud, txb
    dg[nk.D_NCONT] = idx.size
    dg[nk.D_MAXR] = r.max() if r.size else 0.0
    return F, (idx, coef, bit_tan), delta, dg


def low_rank_tangent(dt, beta, gam, tan, o: _Ops):
    """U, S with U S U^T = gamma dt CT + beta dt^2 KT (bit rows, then v, w, theta_x per contact node)."""
    idx, coef, bt = tan
    g, b2 = gam * dt, beta * dt * dt
    nc = idx.size
    cols = [o.bu, o.btx]
    for i in idx:
        cols += [o.Pv[i], o.Pw[i], o.Ptx[i]]
    U = np.column_stack(cols)
    S = np.zeros((2 + 3 * nc, 2 + 3 * nc))
    S[0, 0], S[1, 0], S[1, 1] = -g * bt[0], -g * bt[1], -g * bt[2]
    for j, t in enumerate(coef):
        c = 2 + 3 * j
        S[c:c + 3, c:c + 3] = [
            [b2 * t[0] + g * t[3], b2 * t[2] + g * t[5], 0.0],
            [b2 * t[2] + g * t[5], b2 * t[1] + g * t[4], 0.0],
            [b2 * t[7], b2 * t[8], g * t[6]],
        ]
    return U, S


def reaction_power(eta, etad, a, prm, o: _Ops):
    v0, om = prm[nk.P_V0], prm[nk.P_OMEGA]
    g = o.gp_first
    ru, rt = reaction_at_origin(
        eta, etad, a, prm[nk.P_C], v0, om, prm[nk.P_LIFTU], prm[nk.P_LIFTT], *o.re,
        o.Bv[g] @ eta, o.Bw[g] @ eta, o.EAw[g], prm[nk.P_DNU0],
    )
    return ru, rt, ru * v0 + rt * om


def hermite(s, dt, x0, v0, a0, x1, v1, a1):
    h = np.array([2 * s**3 - 3 * s**2 + 1, s**3 - 2 * s**2 + s, -2 * s**3 + 3 * s**2, s**3 - s**2])
    dh = np.array([(6 * s**2 - 6 * s) / dt, 3 * s**2 - 4 * s + 1, (-6 * s**2 + 6 * s) / dt, 3 * s**2 - 2 * s])
    x = h[0] * x0 + h[1] * dt * v0 + h[2] * x1 + h[3] * dt * v1
    v = dh[0] * x0 + dh[1] * v0 + dh[2] * x1 + dh[3] * v1
    return x, v, (1 - s) * a0 + s * a1


def initialise(sf, si, eta, etad, etadd, delta_prev, KG, Kr, Gr, fconst, prm, *opa):
    o = _Ops(eta.size, *opa)
    F = geometric_force(eta, o)
    Fl, _, delta, dg = local_forces(eta, etad, prm, o, False)
    D = prm[nk.P_C] * np.eye(eta.size) + prm[nk.P_OMEGA] * Gr
    etadd[:] = F + Fl + fconst - D @ etad - Kr @ eta
    delta_prev[:] = delta
    sf[nk.S_PIN] = reaction_power(eta, etad, etadd, prm, o)[2]
    sf[nk.S_PBIT] = -(dg[nk.D_FBR] * dg[nk.D_UDBIT] + dg[nk.D_TBR] * dg[nk.D_TXDBIT])
    sf[nk.S_MAXR] = dg[nk.D_MAXR]
    KG[:, :] = geometric_tangent(eta, o)
    si[nk.I_GEOAGE] = 0


def run(t_stop, t_end, sf, si, eta, etad, etadd, delta_prev, KG, Kr, Gr, fconst, prm, cfg, *rest):
    opa = rest[:26]
    t_out, out_eta, out_etad, out_etadd, out_energy, out_shocks, node_shocks, t_snap, snap_eta = rest[26:]
    o = _Ops(eta.size, *opa)
    m = eta.size
    beta, gam = cfg[nk.C_BETA], cfg[nk.C_GAMMA]
    dt_nom, dt_c, dt_min = cfg[nk.C_DT], cfg[nk.C_DTC], cfg[nk.C_DTMIN]
    tol, maxit, newton = cfg[nk.C_TOL], int(cfg[nk.C_MAXIT]), int(cfg[nk.C_METHOD]) == 0
    coarsen_after, geo_every = int(cfg[nk.C_COARSEN]), int(cfg[nk.C_GEOAGE])
    D = prm[nk.P_C] * np.eye(m) + prm[nk.P_OMEGA] * Gr
    fnorm = np.linalg.norm(fconst) + 1.0
    cn = o.cn
    eps_t = 1e-12 * max(1.0, t_stop)
    rejected_in_a_row = 0
    # iteration-matrix state that lives for one call, like the kernel's local variables
    lag = {"Ainv": None, "dt_a": -1.0, "kg_new": True, "U": np.zeros((m, 0))}
    while sf[nk.S_T] < t_stop - eps_t:
        t = sf[nk.S_T]
        dt = min(sf[nk.S_DT], t_end - t)
        if t_end - t - dt < 1e-3 * dt:
            dt = t_end - t
        xp = eta + dt * etad + dt * dt * (0.5 - beta) * etadd
        xdp = etad + dt * (1 - gam) * etadd
        a = etadd.copy()
        if newton and (si[nk.I_GEOAGE] >= geo_every or dt != lag["dt_a"]):
            KG[:, :] = geometric_tangent(eta, o)
            si[nk.I_GEOAGE] = 0
            si[nk.I_GEOTAN] += 1
            lag["kg_new"] = True
        if dt != lag["dt_a"] or lag["kg_new"]:
            A = np.eye(m) + gam * dt * D + beta * dt * dt * (Kr + (KG if newton else 0.0))
            lag["Ainv"], lag["dt_a"], lag["kg_new"] = np.linalg.inv(A), dt, False
            si[nk.I_REFRESH] += 1
        Ainv = lag["Ainv"]
        converged, it, an, refresh, dn_prev = False, 0, 0.0, True, np.inf
        while it < maxit:
            it += 1
            x, xd = xp + beta * dt * dt * a, xdp + gam * dt * a
            want = newton and refresh
            Fl, tan, delta, dg = local_forces(x, xd, prm, o, want)
            r = a - geometric_force(x, o) - Fl - fconst + D @ xd + Kr @ x
            if want:
                U, S = low_rank_tangent(dt, beta, gam, tan, o)
                Z = Ainv @ U
                lag["U"], lag["S"], lag["Z"] = U, S, Z
                lag["Minv"] = np.linalg.inv(np.eye(S.shape[0]) + U.T @ Z @ S)
            y = Ainv @ r
            U = lag["U"]
            da = y - lag["Z"] @ (lag["S"] @ (lag["Minv"] @ (U.T @ y))) if U.shape[1] else y
            a = a - da
            dn, an = float(da @ da), float(a @ a)
            if not (math.isfinite(dn) and math.isfinite(an)):
                break
            if math.sqrt(dn) <= tol * (math.sqrt(an) + fnorm):
                converged = True
                break
            refresh = dn > 1e-2 * dn_prev
            dn_prev = dn
        si[nk.I_ITER] += it
        if converged:
            x, xd = xp + beta * dt * dt * a, xdp + gam * dt * a
            _, _, delta, dg = local_forces(x, xd, prm, o, False)
        else:
            si[nk.I_REJ] += 1
            si[nk.I_GEOAGE] = geo_every
            sf[nk.S_DT] = 0.5 * dt
            si[nk.I_QUIET] = 0
            if sf[nk.S_DT] < dt_min:
                sf[nk.S_ERRT] = t
                si[nk.I_STATUS] = nk.STATUS_NONFINITE if not math.isfinite(an) else nk.STATUS_NOT_CONVERGED
                return si[nk.I_STATUS]
            continue
        new_contact = cn[(delta_prev[cn] <= 0.0) & (delta[cn] > 0.0)]
        onset = new_contact.size
        if onset > 0 and dt > dt_c * (1 + 2e-3):
            si[nk.I_REJ] += 1
            si[nk.I_REJCONT] += 1
            sf[nk.S_DT] = dt_c
            si[nk.I_QUIET] = 0
            rejected_in_a_row += 1
            if rejected_in_a_row > nk.MAX_REJECTIONS_IN_A_ROW:
                sf[nk.S_ERRT] = t
                si[nk.I_STATUS] = nk.STATUS_STUCK
                return nk.STATUS_STUCK
            continue
        rejected_in_a_row = 0
        t_new = t + dt
        _, _, pin = reaction_power(x, xd, a, prm, o)
        pbit = -(dg[nk.D_FBR] * dg[nk.D_UDBIT] + dg[nk.D_TBR] * dg[nk.D_TXDBIT])
        e0 = (sf[nk.S_EIN], sf[nk.S_EBIT])
        sf[nk.S_EIN] += 0.5 * dt * (sf[nk.S_PIN] + pin)
        sf[nk.S_EBIT] += 0.5 * dt * (sf[nk.S_PBIT] + pbit)
        sf[nk.S_PIN], sf[nk.S_PBIT] = pin, pbit
        sf[nk.S_MAXR] = max(sf[nk.S_MAXR], dg[nk.D_MAXR])
        if t_new < t_end - eps_t:
            sf[nk.S_DTMINUSED] = min(sf[nk.S_DTMINUSED], dt)
        while si[nk.I_KOUT] < t_out.size and t_out[si[nk.I_KOUT]] <= t_new + eps_t:
            k = si[nk.I_KOUT]
            s_ = (t_out[k] - t) / dt
            out_eta[k], out_etad[k], out_etadd[k] = hermite(s_, dt, eta, etad, etadd, x, xd, a)
            out_energy[k] = ((1 - s_) * e0[0] + s_ * sf[nk.S_EIN], (1 - s_) * e0[1] + s_ * sf[nk.S_EBIT])
            si[nk.I_KOUT] += 1
        while si[nk.I_KSNAP] < t_snap.size and t_snap[si[nk.I_KSNAP]] <= t_new + eps_t:
            k = si[nk.I_KSNAP]
            snap_eta[k] = hermite((t_snap[k] - t) / dt, dt, eta, etad, etadd, x, xd, a)[0]
            si[nk.I_KSNAP] += 1
        if onset > 0:
            kb = min(max(si[nk.I_KOUT] - 1, 0), t_out.size - 1)
            out_shocks[kb] += onset
            si[nk.I_SHOCKS] += onset
            node_shocks[new_contact] += 1
        eta[:], etad[:], etadd[:] = x, xd, a
        delta_prev[:] = delta
        sf[nk.S_T] = t_new
        si[nk.I_STEPS] += 1
        si[nk.I_GEOAGE] += 1
        si[nk.I_QUIET] = 0 if (onset > 0 or it > maxit // 2) else si[nk.I_QUIET] + 1
        if si[nk.I_QUIET] >= coarsen_after and sf[nk.S_DT] < dt_nom:
            sf[nk.S_DT] = min(2 * sf[nk.S_DT], dt_nom)
            si[nk.I_QUIET] = 0
    return nk.STATUS_OK
