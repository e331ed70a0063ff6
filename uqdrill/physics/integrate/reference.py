"""Plain NumPy twin of the compiled Newmark kernel (`uqdrill.physics.integrate.newmark`).

Same contract (`uqdrill.physics.integrate.contract`), same algorithm. What the kernel computes
with compiled loops (the forces, their tangents, the energies, the iteration matrix) is written
here again with array operations, as the oracle of the kernel: the geometric force and the nodal
kinematics are evaluated at all Gauss points / nodes at once with dense (full-column) rows. What
is plain scalar logic is not written twice: the local force laws (`uqdrill.physics.forces.laws`)
and the step control (`uqdrill.physics.integrate.control`: step size, Newton stop, rejections,
the contact step control, step growth, the closing of the energy balance) are the kernel's own
functions, called uncompiled. Tests use the twin as the oracle of the kernel; benchmarks report
the speed ratio. It is not meant to be fast.
"""

from __future__ import annotations

import math

import numpy as np

from ..forces import laws
from ..rom.operators import reaction_at_origin
from . import control
from .contract import (
    D_FBR, D_MAXR, D_NCONT, D_NTAN, D_TBR, D_TFRIC, D_TXDBIT, D_UDBIT, D_UWALL, E_MECHANICAL,
    F_BIT, F_FRIC, F_WALL_DG, F_WALL_DISS, F_WALL_EL, I_ENTRIES, I_GEOAGE, I_GEOTAN, I_ITER, I_KOUT, I_KSNAP,
    I_NEP, I_REFRESH, I_STATUS, I_STEPS, N_DG, N_E, N_PARTS, S_DT, S_E0, S_ERRT, S_FBIT, S_MAXR, S_PIN, S_RT, S_RU, S_T, S_TBIT,
    S_TFRIC, STATUS_BUFFER_FULL, STATUS_NONFINITE, STATUS_OK, W_BIT, W_DAMPING, W_FRICTION, W_IMPOSED, W_WALL, E_GRAVITY, E_KINETIC, E_STRAIN, E_WALL, WALL_DISCRETE_GRADIENT,
)


def _full(M, cols, m):
    out = np.zeros((M.shape[0], m))
    out[:, cols] = M
    return out


class _Dense:
    """Full-column versions of the row blocks of `ops`."""

    def __init__(self, ops, m):
        self.Bu, self.Bv, self.Bw = (_full(ops.gp_u_mat, ops.gp_u_cols, m), _full(ops.gp_v_mat, ops.gp_v_cols, m),
                                     _full(ops.gp_w_mat, ops.gp_w_cols, m))
        self.Pv, self.Pw = _full(ops.nd_v_mat, ops.nd_v_cols, m), _full(ops.nd_w_mat, ops.nd_w_cols, m)
        self.Ptx, self.Pty, self.Ptz = (_full(ops.nd_tx_mat, ops.nd_tx_cols, m), _full(ops.nd_ty_mat, ops.nd_ty_cols, m),
                                        _full(ops.nd_tz_mat, ops.nd_tz_cols, m))
        self.ml = ops.v0 * ops.m_lu + ops.omega * ops.m_lt  # Phi^T M (lifted velocity)
        self.lml = ops.v0**2 * ops.mass_u + ops.omega**2 * ops.mass_t


def geometric_force(eta, ops, o: _Dense, axq):
    """(F, energy): the projected von Karman force beyond Kr eta and its energy (see newmark)."""
    up, vp, wp = o.Bu @ eta, o.Bv @ eta, o.Bw @ eta
    s = 0.5 * (vp**2 + wp**2)
    if ops.ax_lam_inv.size:
        p = ops.gp_u_mat.T @ (ops.gp_EAw * s)
        axq[:] = p * ops.ax_lam_inv
        n = ops.gp_EAw * (up + ops.gp_u_mat @ axq)
        energy = float(np.sum(ops.gp_EAw * up * s) + 0.5 * p @ axq)
    else:
        n = ops.gp_EAw * (up + s)
        energy = float(np.sum(ops.gp_EAw * (up * s + 0.5 * s * s)))
    return -(o.Bu.T @ (ops.gp_EAw * s) + o.Bv.T @ (n * vp) + o.Bw.T @ (n * wp)), energy


def geometric_tangent(eta, ops, o: _Dense):
    up, vp, wp = o.Bu @ eta, o.Bv @ eta, o.Bw @ eta
    EAw = ops.gp_EAw
    ds = vp[:, None] * o.Bv + wp[:, None] * o.Bw  # d s / d eta at each Gauss point
    if ops.ax_lam_inv.size:
        cg = ops.gp_u_mat @ ((ops.gp_u_mat.T @ (EAw * 0.5 * (vp**2 + wp**2))) * ops.ax_lam_inv)
        coef = EAw * (up + cg)
        dp = ops.gp_u_mat.T @ (EAw[:, None] * ds)
        K = o.Bu.T @ (EAw[:, None] * ds) + ds.T @ (EAw[:, None] * o.Bu) + dp.T @ (ops.ax_lam_inv[:, None] * dp)
    else:
        coef = EAw * (up + 0.5 * (vp**2 + wp**2))
        de = o.Bu + ds
        K = de.T @ (EAw[:, None] * de) - o.Bu.T @ (EAw[:, None] * o.Bu)
    return K + o.Bv.T @ (coef[:, None] * o.Bv) + o.Bw.T @ (coef[:, None] * o.Bw)


def local_forces(x, xd, ops, o: _Dense, scheme=0, d0=None, v0n=None, w0n=None):
    """Returns F, tan, delta, dg, parts, (v, w) at the nodes; tan = (nodes in contact, their 9 tangent
    coefficients, bit tangents). The elastic wall force enters as in `newmark.local_forces`."""
    m = x.size
    om, gap = ops.omega, ops.gap
    dgrad = scheme == WALL_DISCRETE_GRADIENT
    F = np.zeros(m)
    parts = np.zeros((N_PARTS, m))
    cn = ops.contact_nodes
    v_all, w_all = o.Pv @ x, o.Pw @ x
    delta = np.full(v_all.size, -gap)
    r = np.hypot(v_all[cn], w_all[cn])
    delta[cn] = r - gap
    idx, coef = [], []
    uwall = tfric = 0.0
    stepping = ((delta[cn] > 0.0) | (d0[cn] > 0.0)) if dgrad else np.zeros(cn.size, bool)
    for i in cn[(delta[cn] > 0.0) | stepping]:
        v, w = v_all[i], w_all[i]
        rr, d = math.hypot(v, w), delta[i]
        n = np.array([v, w]) / rr
        K = np.zeros((2, 2))  # stiffness -dF/d(v, w) of this node
        Pvw = np.vstack([o.Pv[i], o.Pw[i]])  # (2, m) rows of v and w
        if dgrad:
            dd_, ddd = laws.wall_divided_difference(d0[i], d, ops.k1, ops.k2)
            g = 1.0 / (rr + d0[i] + gap)
            xs = np.array([v0n[i] + v, w0n[i] + w])
            fdg = -dd_ * g * xs @ Pvw
            F += 2.0 * fdg
            parts[F_WALL_DG] += fdg
            K += 2.0 * dd_ * g * np.eye(2) + 2.0 * (ddd * g - dd_ * g * g) * np.outer(xs, n)
        fm = cd = tq = dtq_dtxd = c0 = 0.0
        if d > 0.0:
            fm, kd, cd, fe, ke = laws.hunt_crossley(d, n @ (Pvw @ xd), ops.k1, ops.k2, ops.cfs)
            uwall += laws.wall_potential(d, ops.k1, ops.k2)
            tq, dtq_dtxd, dtq_dfm = laws.friction_torque(fm, om + o.Ptx[i] @ xd, ops.mufs, ops.rbh, ops.epsf, ops.fsign)
            tfric += tq
            c0 = -dtq_dfm * kd
            fr, kr = (fm - fe, kd - ke) if dgrad else (fm, kd)
            F += -fr * n @ Pvw + tq * o.Ptx[i]
            parts[F_WALL_DISS] += -(fm - fe) * n @ Pvw
            parts[F_WALL_EL] += -fe * n @ Pvw
            parts[F_FRIC] += tq * o.Ptx[i]
            K += kr * np.outer(n, n) + fr / rr * (np.eye(2) - np.outer(n, n))
        idx.append(i)
        coef.append([K[0, 0], K[1, 1], K[0, 1], cd * n[0] ** 2, cd * n[1] ** 2, cd * n[0] * n[1], -dtq_dtxd,
                     c0 * n[0], c0 * n[1], K[1, 0]])
    # non-linear gyroscopic part
    txd = o.Ptx @ xd
    F += o.Pty.T @ (-ops.node_J * txd * (o.Ptz @ xd)) + o.Ptz.T @ (ops.node_J * txd * (o.Pty @ xd))
    # bit
    ud = ops.v0 + ops.bit_u @ xd
    txb = om + ops.bit_tx @ xd
    fbr, dfbr = laws.bit_force(ud, ops.gbr, ops.abr, ops.biteps)
    tbr, dtb_df, dtb_dw = laws.bit_torque(fbr, *laws.bit_regularisation(txb, int(ops.bitreg)), ops.mubr)
    parts[F_BIT] = ops.bit_u * fbr + ops.bit_tx * tbr
    F += parts[F_BIT]
    dg = np.zeros(N_DG)
    dg[D_FBR], dg[D_TBR], dg[D_UDBIT], dg[D_TXDBIT] = fbr, tbr, ud, txb
    dg[D_NCONT] = int(np.sum(delta[cn] > 0.0))
    dg[D_NTAN] = len(idx)
    dg[D_MAXR] = r.max() if r.size else 0.0
    dg[D_UWALL], dg[D_TFRIC] = uwall, tfric
    tan = (np.array(idx, dtype=np.int64), np.array(coef).reshape(-1, 10), np.array([dfbr, dtb_df * dfbr, dtb_dw]))
    return F, tan, delta, dg, parts, (v_all, w_all)


def low_rank_tangent(dt, beta, gam, tan, ops, o: _Dense):
    """U, S with U S U^T = gamma dt CT + beta dt^2 KT (bit rows, then v, w, theta_x per contact node)."""
    idx, coef, bt = tan
    g, b2 = gam * dt, beta * dt * dt
    cols = [ops.bit_u, ops.bit_tx]
    for i in idx:
        cols += [o.Pv[i], o.Pw[i], o.Ptx[i]]
    U = np.column_stack(cols)
    S = np.zeros((2 + 3 * idx.size, 2 + 3 * idx.size))
    S[0, 0], S[1, 0], S[1, 1] = -g * bt[0], -g * bt[1], -g * bt[2]
    for j, t in enumerate(coef):
        c = 2 + 3 * j
        S[c:c + 3, c:c + 3] = [
            [b2 * t[0] + g * t[3], b2 * t[2] + g * t[5], 0.0],
            [b2 * t[9] + g * t[5], b2 * t[1] + g * t[4], 0.0],
            [b2 * t[7], b2 * t[8], g * t[6]],
        ]
    return U, S


def reaction_power(x, xd, a, ops, o: _Dense, axq):
    g = ops.gp_first
    nl = ops.gp_u_mat[g] @ axq if ops.ax_lam_inv.size else 0.5 * ((o.Bv[g] @ x) ** 2 + (o.Bw[g] @ x) ** 2)
    ru, rt = reaction_at_origin(x, xd, a, ops.c, ops.v0, ops.omega, ops.re_lift_u, ops.re_lift_t,
                                ops.re_Mu, ops.re_Ku, ops.re_Mt, ops.re_Kt, nl, ops.gp_EAw[g], ops.gp_first_dNu0)
    return ru, rt, ru * ops.v0 + rt * ops.omega


def energy_row(x, xd, ops, o: _Dense, ugeo, uwall, erow):
    erow[E_KINETIC] = 0.5 * o.lml + 0.5 * xd @ xd + o.ml @ xd
    erow[E_STRAIN] = 0.5 * x @ (ops.Kr @ x) + ugeo
    erow[E_WALL] = uwall
    erow[E_GRAVITY] = -ops.f_gravity @ x
    erow[E_MECHANICAL] = erow[E_KINETIC] + erow[E_STRAIN] + erow[E_WALL] + erow[E_GRAVITY]


def update_works(erow, prev, eta, etad, x, xd, dt, ops, o: _Dense, fold, fnew, sf, dg):
    dx = x - eta
    fbar = 0.5 * (sf[S_FBIT] + dg[D_FBR])
    tbar = 0.5 * (sf[S_TBIT] + dg[D_TBR])
    tfbar = 0.5 * (sf[S_TFRIC] + dg[D_TFRIC])
    favg = 0.5 * (fold + fnew) @ dx
    vbar = 0.5 * (xd + etad)
    c, v0, om = ops.c, ops.v0, ops.omega
    erow[W_DAMPING] = prev[W_DAMPING] - c * (dt * o.lml + 2.0 * o.ml @ dx + dt * vbar @ vbar)
    erow[W_WALL] = prev[W_WALL] + favg[F_WALL_DISS]
    erow[W_FRICTION] = prev[W_FRICTION] + favg[F_FRIC] + om * dt * tfbar
    erow[W_BIT] = prev[W_BIT] + favg[F_BIT] + dt * (v0 * fbar + om * tbar)
    erow[W_IMPOSED] = prev[W_IMPOSED] + o.ml @ (xd - etad) + c * (dt * o.lml + o.ml @ dx) - dt * (v0 * fbar + om * tbar + om * tfbar)


def episodes(t, dt, st, ops, cfg, out, x, xd, dnew, o: _Dense):
    cn, nx, eng, dold = ops.contact_nodes, ops.node_x, st.engaged, st.delta
    eng[cn[(eng[cn] != 0) & (dnew[cn] < -cfg.shock_release)]] = 0
    entering = cn[(dold[cn] <= 0.0) & (dnew[cn] > 0.0)]
    if entering.size == 0:
        return
    kb = min(max(st.si[I_KOUT] - 1, 0), out.entries.size - 1)
    for i in entering:
        st.si[I_ENTRIES] += 1
        out.node_entries[i] += 1
        out.entries[kb] += 1
        near = np.abs(nx - nx[i]) <= cfg.shock_separation
        new = not np.any(eng[near])
        eng[i] = 1
        if new:
            v, w = o.Pv[i] @ st.eta, o.Pw[i] @ st.eta
            vd, wd = o.Pv[i] @ st.etad, o.Pw[i] @ st.etad
            r = math.hypot(v, w)
            rd = (v * vd + w * wd) / r if r > 0 else 0.0
            rdd = ((v * (o.Pv[i] @ st.accel) + w * (o.Pw[i] @ st.accel)) / r + (vd * vd + wd * wd - rd * rd) / r) if r > 0 else 0.0
            tau, speed = laws.free_flight_crossing(r - ops.gap, rd, rdd, dt, dnew[i])
            ne = st.si[I_NEP]
            out.ep_time[ne] = t + tau
            out.ep_node[ne] = i
            out.ep_speed[ne] = speed
            st.si[I_NEP] = ne + 1


def hermite(s, dt, x0, v0, x1, v1):
    h = np.array([2 * s**3 - 3 * s**2 + 1, s**3 - 2 * s**2 + s, -2 * s**3 + 3 * s**2, s**3 - s**2])
    dh = np.array([(6 * s**2 - 6 * s) / dt, 3 * s**2 - 4 * s + 1, (-6 * s**2 + 6 * s) / dt, 3 * s**2 - 2 * s])
    return h[0] * x0 + h[1] * dt * v0 + h[2] * x1 + h[3] * dt * v1, dh[0] * x0 + dh[1] * v0 + dh[2] * x1 + dh[3] * v1


def initialise(st, ops, cfg):
    m = st.eta.size
    o = _Dense(ops, m)
    F, ugeo = geometric_force(st.eta, ops, o, st.axq)
    Fl, _, delta, dg, parts, (v, w) = local_forces(st.eta, st.etad, ops, o)
    D = ops.c * np.eye(m) + ops.omega * ops.Gr
    st.accel[:] = F + Fl + ops.f_const - D @ st.etad - ops.Kr @ st.eta
    st.etadd[:] = st.accel - (parts[F_WALL_EL] if cfg.wall_scheme == WALL_DISCRETE_GRADIENT else 0.0)
    st.delta[:] = delta
    st.xv[:], st.xw[:] = v, w
    st.fparts[:] = parts
    st.erow[:] = 0.0
    energy_row(st.eta, st.etad, ops, o, ugeo, dg[D_UWALL], st.erow)
    st.sf[S_E0] = st.erow[E_MECHANICAL]
    st.sf[S_RU], st.sf[S_RT], st.sf[S_PIN] = reaction_power(st.eta, st.etad, st.accel, ops, o, st.axq)
    st.sf[S_FBIT], st.sf[S_TBIT], st.sf[S_TFRIC], st.sf[S_MAXR] = dg[D_FBR], dg[D_TBR], dg[D_TFRIC], dg[D_MAXR]
    cn = ops.contact_nodes
    st.engaged[cn] = (delta[cn] > 0.0).astype(np.int8)
    st.KG[:, :] = geometric_tangent(st.eta, ops, o)
    st.si[I_GEOAGE] = 0


def run(t_stop, t_end, st, ops, cfg, out):
    sf, si = st.sf, st.si
    m = st.eta.size
    o = _Dense(ops, m)
    beta, gam = cfg.beta, cfg.gamma
    tol, maxit, newton = cfg.tol, cfg.max_iter, cfg.method == 0
    D = ops.c * np.eye(m) + ops.omega * ops.Gr
    fnorm = np.linalg.norm(ops.f_const) + 1.0
    cn = ops.contact_nodes
    eps_t = 1e-12 * max(1.0, t_stop)
    in_a_row = np.zeros(1, dtype=np.int64)  # contact rejections in a row
    # iteration-matrix state that lives for one call, like the kernel's local variables
    lag = {"Ainv": None, "dt_a": -1.0, "kg_new": True, "U": np.zeros((m, 0))}
    while sf[S_T] < t_stop - eps_t:
        if si[I_NEP] + cn.size > out.ep_time.size:
            return STATUS_BUFFER_FULL
        t = sf[S_T]
        dt, dt_cap = control.step_size(t, sf[S_DT], t_end, cfg)
        eta, etad, etadd = st.eta, st.etad, st.etadd
        xp = eta + dt * etad + dt * dt * (0.5 - beta) * etadd
        xdp = etad + dt * (1 - gam) * etadd
        a = etadd.copy()
        if newton and si[I_GEOAGE] >= cfg.geo_every:
            st.KG[:, :] = geometric_tangent(eta, ops, o)
            si[I_GEOAGE] = 0
            si[I_GEOTAN] += 1
            lag["kg_new"] = True
        if dt != lag["dt_a"] or lag["kg_new"]:
            A = np.eye(m) + gam * dt * D + beta * dt * dt * (ops.Kr + (st.KG if newton else 0.0))
            lag["Ainv"], lag["dt_a"], lag["kg_new"] = np.linalg.inv(A), dt, False
            si[I_REFRESH] += 1
        Ainv = lag["Ainv"]
        converged, it, an, refresh, dn_prev = False, 0, 0.0, True, np.inf
        while it < maxit:
            it += 1
            x, xd = xp + beta * dt * dt * a, xdp + gam * dt * a
            want = newton and refresh
            Fgeo, ugeo = geometric_force(x, ops, o, st.axq)
            Fl, tan, delta, dg, _, _ = local_forces(x, xd, ops, o, cfg.wall_scheme, st.delta, st.xv, st.xw)
            r = a - Fgeo - Fl - ops.f_const + D @ xd + ops.Kr @ x
            if want:
                U, S = low_rank_tangent(dt, beta, gam, tan, ops, o)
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
            converged, refresh = control.newton_stop(it, dn, dn_prev, an, tol, fnorm, sf)
            if converged:
                break
            dn_prev = dn
        si[I_ITER] += it
        if not converged:
            status = control.reject_unconverged(dt, t, an, sf, si, cfg)
            if status != STATUS_OK:
                return status
            continue
        dx = xp + beta * dt * dt * a - x
        ugeo -= Fgeo @ dx
        x, xd = x + dx, xdp + gam * dt * a
        _, _, dnew, dg, pnew, (vnew, wnew) = local_forces(x, xd, ops, o, cfg.wall_scheme, st.delta, st.xv, st.xw)
        onset, release = control.contact_events(st.delta, dnew, cn)
        rejected, status = control.reject_for_contact(onset, release, dt, t, sf, si, cfg, in_a_row)
        if status != STATUS_OK:
            return status
        if rejected:
            continue
        if cfg.wall_scheme == WALL_DISCRETE_GRADIENT:  # see newmark.run
            a = a - 2.0 * pnew[F_WALL_DG]
            aphys = a + pnew[F_WALL_EL]
        else:
            aphys = a
        t_new = t + dt
        ru, rt, pin = reaction_power(x, xd, aphys, ops, o, st.axq)
        erow = np.zeros(N_E)
        energy_row(x, xd, ops, o, ugeo, dg[D_UWALL], erow)
        update_works(erow, st.erow, eta, etad, x, xd, dt, ops, o, st.fparts, pnew, sf, dg)
        control.close_balance(erow, st.erow, dt, pin, sf)
        control.record_extremes(dt, t_new, t_end - eps_t, dg[D_MAXR], sf)
        while si[I_KOUT] < out.t_out.size and out.t_out[si[I_KOUT]] <= t_new + eps_t:
            k = si[I_KOUT]
            s_ = (out.t_out[k] - t) / dt
            out.eta[k], out.etad[k] = hermite(s_, dt, eta, etad, x, xd)
            out.reaction[k] = ((1 - s_) * sf[S_RU] + s_ * ru, (1 - s_) * sf[S_RT] + s_ * rt)
            out.energy[k] = (1 - s_) * st.erow + s_ * erow
            si[I_KOUT] += 1
        while si[I_KSNAP] < out.t_snap.size and out.t_snap[si[I_KSNAP]] <= t_new + eps_t:
            k = si[I_KSNAP]
            out.snap_eta[k] = hermite((out.t_snap[k] - t) / dt, dt, eta, etad, x, xd)[0]
            si[I_KSNAP] += 1
        episodes(t, dt, st, ops, cfg, out, x, xd, dnew, o)
        st.eta[:], st.etad[:], st.etadd[:], st.accel[:] = x, xd, a, aphys
        st.delta[:] = dnew
        st.xv[:], st.xw[:] = vnew, wnew
        st.fparts[:] = pnew
        st.erow[:] = erow
        sf[S_FBIT], sf[S_TBIT], sf[S_TFRIC] = dg[D_FBR], dg[D_TBR], dg[D_TFRIC]
        sf[S_RU], sf[S_RT] = ru, rt
        sf[S_T] = t_new
        si[I_STEPS] += 1
        si[I_GEOAGE] += 1
        control.grow_step(onset, release, it, dt_cap, sf, si, cfg)
        if not math.isfinite(an):
            sf[S_ERRT] = t_new
            si[I_STATUS] = STATUS_NONFINITE
            return STATUS_NONFINITE
    return STATUS_OK
