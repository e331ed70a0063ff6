"""Plain NumPy twin of the compiled Newmark kernel (`uqdrill.physics.integrate.newmark`).

Same contract (`uqdrill.physics.integrate.contract`), same algorithm. What the kernel computes
with compiled loops (the forces, their tangents, the energies, the iteration matrix) is written
here again with array operations, as the oracle of the kernel: the geometric force and the nodal
kinematics are evaluated at all Gauss points / nodes at once with dense (full-column) rows. What
is plain scalar logic is not written twice: the local force laws (`uqdrill.physics.forces.laws`) and
the step control (`uqdrill.physics.integrate.control`: step size, Newton stop and damping, rejections,
step growth, the closing of the energy balance) are the kernel's own functions, called uncompiled.
Tests use the twin as the oracle of the kernel; benchmarks report the speed ratio. Not meant to be fast.
"""

from __future__ import annotations

import math

import numpy as np

from ..forces import laws
from ..rom.operators import lifted_load, reaction_at_origin
from . import control
from .contract import (
    D_FBR, D_MAXR, D_NCONT, D_NTAN, D_TBR, D_TFRIC, D_TXDBIT, D_UDBIT, D_UWALL, E_MECHANICAL,
    F_BIT, F_FRIC, F_WALL_DG, F_WALL_DISS, F_WALL_EL, I_ENTRIES, I_GEOAGE, I_GEOTAN, I_ITER, I_KOUT, I_KSNAP,
    I_NEP, I_REFRESH, I_STATUS, I_STEPS, LOOKAHEAD_ON, N_DG, N_E, N_PARTS, S_DT, S_E0, S_ERRT, S_FBIT, S_MAXR, S_PIN, S_RT, S_RU, S_T, S_TBIT,
    S_TFRIC, STATUS_BUFFER_FULL, STATUS_NONFINITE, STATUS_OK, W_BIT, W_DAMPING, W_FRICTION, W_IMPOSED, W_WALL, E_GRAVITY, E_KINETIC, E_STRAIN, E_WALL, WALL_DISCRETE_GRADIENT,
    WOODBURY_NODES,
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
    txd = o.Ptx @ xd  # the non-linear gyroscopic part, then the bit
    F += o.Pty.T @ (-ops.node_J * txd * (o.Ptz @ xd)) + o.Ptz.T @ (ops.node_J * txd * (o.Pty @ xd))
    ud = ops.v0 + ops.bit_u @ xd
    txb = om + ops.bit_tx @ xd
    fbr, dfbr = laws.bit_force(ud, ops.gbr, ops.abr, ops.biteps)
    tbr, dtb_df, dtb_dw = laws.bit_torque(fbr, *laws.bit_regularisation(txb, int(ops.bitreg)), ops.mubr)
    parts[F_BIT] = ops.bit_u * fbr + ops.bit_tx * tbr
    F += parts[F_BIT]
    dg = np.zeros(N_DG)
    dg[D_FBR], dg[D_TBR], dg[D_UDBIT], dg[D_TXDBIT] = fbr, tbr, ud, txb
    dg[D_NCONT], dg[D_NTAN], dg[D_MAXR] = int(np.sum(delta[cn] > 0.0)), len(idx), r.max() if r.size else 0.0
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
    fconst = lifted_load(ops.f_gravity, ops.m_lu, ops.m_lt, ops.c, ops.v0, ops.omega, np.empty(m))
    st.accel[:] = F + Fl + fconst - D @ st.etad - ops.Kr @ st.eta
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


class _Work:
    """The twin's `contract.Work`: what lives for one call of `run`, one step or one iteration."""

    def __init__(self, st, ops):
        m = st.eta.size
        self.o = _Dense(ops, m)
        self.fconst = lifted_load(ops.f_gravity, ops.m_lu, ops.m_lt, ops.c, ops.v0, ops.omega, np.empty(m))
        self.D = ops.c * np.eye(m) + ops.omega * ops.Gr
        self.fnorm = np.linalg.norm(self.fconst) + 1.0
        self.in_a_row = np.zeros(1, dtype=np.int64)  # contact rejections in a row
        # the iteration matrix: its inverse, the step it is for, whether KG changed since
        self.Ainv, self.dt_a, self.kg_new = None, -1.0, True


def predictor(dt, st, cfg, w):
    """See `newmark.predictor`."""
    beta, gam = cfg.beta, cfg.gamma
    w.xp = st.eta + dt * st.etad + dt * dt * (0.5 - beta) * st.etadd
    w.xdp = st.etad + dt * (1 - gam) * st.etadd
    w.a = st.etadd.copy()


def lookahead_indentations(dt, st, ops, cfg, w):
    """See `phases.local.lookahead_indentations` (the twin evaluates every contact node: no screening).
    Returns (number of candidates, candidates, predicted indentations of every node)."""
    x = w.xp + cfg.beta * dt * dt * w.a
    cn = ops.contact_nodes
    dpred = np.full(st.delta.size, -ops.gap)
    dpred[cn] = np.hypot(w.o.Pv[cn] @ x, w.o.Pw[cn] @ x) - ops.gap
    return cn.size, cn, dpred


def iteration_matrix(dt, st, ops, cfg, w):
    """See `phases.solve.iteration_matrix` (the twin inverts again whenever the step changes)."""
    m, newton, si = st.eta.size, cfg.method == 0, st.si
    if newton and si[I_GEOAGE] >= cfg.geo_every:
        st.KG[:, :] = geometric_tangent(st.eta, ops, w.o)
        si[I_GEOAGE] = 0
        si[I_GEOTAN] += 1
        w.kg_new = True
    if dt != w.dt_a or w.kg_new:
        A = np.eye(m) + cfg.gamma * dt * w.D + cfg.beta * dt * dt * (ops.Kr + (st.KG if newton else 0.0))
        w.Ainv, w.dt_a, w.kg_new = np.linalg.inv(A), dt, False
        si[I_REFRESH] += 1


def residual(dt, st, ops, cfg, w):
    """See `phases.solve.residual`. Returns (the local tangents, the geometric energy)."""
    w.x, w.xd = w.xp + cfg.beta * dt * dt * w.a, w.xdp + cfg.gamma * dt * w.a
    w.Fgeo, ugeo = geometric_force(w.x, ops, w.o, st.axq)
    Fl, tan, _, _, _, _ = local_forces(w.x, w.xd, ops, w.o, cfg.wall_scheme, st.delta, st.xv, st.xw)
    w.r = w.a - w.Fgeo - Fl - w.fconst + w.D @ w.xd + ops.Kr @ w.x
    return tan, ugeo


def newton_solve(dt, st, ops, cfg, w):
    """See `phases.solve.newton_solve`. Returns (converged, iterations, |a|^2, geometric energy)."""
    it, an, ugeo, refresh, dn_prev = 0, 0.0, 0.0, True, np.inf
    U, Ainv = np.zeros((w.a.size, 0)), w.Ainv
    while it < cfg.max_iter:
        it += 1
        want = cfg.method == 0 and refresh
        tan, ugeo = residual(dt, st, ops, cfg, w)
        if want:  # Woodbury, see phases.woodbury.factor
            U, S = low_rank_tangent(dt, cfg.beta, cfg.gamma, tan, ops, w.o)
            dense = tan[0].size > WOODBURY_NODES  # the matrix with the local tangents inverted instead
            Mm = (np.eye(U.shape[0]) + cfg.gamma * dt * w.D + cfg.beta * dt * dt * (ops.Kr + st.KG) + U @ S @ U.T
                  if dense else np.eye(S.shape[0]) + U.T @ (Z := w.Ainv @ U) @ S)
            try:  # a non-finite or singular M (an exact zero pivot): a diverging state, see phases.woodbury.factor
                Minv = np.linalg.inv(Mm) if np.all(np.isfinite(Mm)) else None
            except np.linalg.LinAlgError:
                Minv = None
            if Minv is None:
                an = math.inf
                break
            Ainv, U = (Minv, U[:, :0]) if dense else (w.Ainv, U)
        y = Ainv @ w.r
        da = y - Z @ (S @ (Minv @ (U.T @ y))) if U.shape[1] else y
        w.a = w.a - da
        dn, an = float(da @ da), float(w.a @ w.a)
        if not (math.isfinite(dn) and math.isfinite(an)):
            break
        converged, refresh = control.newton_stop(it, dn, dn_prev, an, cfg.tol, w.fnorm, st.sf)
        if converged:
            return True, it, an, ugeo
        if (f := control.newton_damping(it, dn, dn_prev, st.si, cfg)) < 1.0:  # see phases.solve._take_back
            w.a = w.a + (1.0 - f) * da
            an = float(w.a @ w.a)
        dn_prev = dn
    return False, it, an, ugeo


def end_state(dt, ugeo, st, ops, cfg, w):
    """See `newmark.end_state`."""
    dx = w.xp + cfg.beta * dt * dt * w.a - w.x
    ugeo -= w.Fgeo @ dx
    w.x, w.xd = w.x + dx, w.xdp + cfg.gamma * dt * w.a
    _, _, w.dnew, w.dg, w.pnew, (w.vnew, w.wnew) = local_forces(w.x, w.xd, ops, w.o, cfg.wall_scheme, st.delta,
                                                                 st.xv, st.xw)
    return ugeo


def accept_acceleration(cfg, w):
    """See `newmark.accept_acceleration`."""
    if cfg.wall_scheme == WALL_DISCRETE_GRADIENT:
        w.a = w.a - 2.0 * w.pnew[F_WALL_DG]
        w.aphys = w.a + w.pnew[F_WALL_EL]
    else:
        w.aphys = w.a


def energy_balance(dt, ugeo, st, ops, w):
    """See `phases.balance.energy_balance`."""
    ru, rt, pin = reaction_power(w.x, w.xd, w.aphys, ops, w.o, st.axq)
    w.erow = np.zeros(N_E)
    energy_row(w.x, w.xd, ops, w.o, ugeo, w.dg[D_UWALL], w.erow)
    update_works(w.erow, st.erow, st.eta, st.etad, w.x, w.xd, dt, ops, w.o, st.fparts, w.pnew, st.sf, w.dg)
    control.close_balance(w.erow, st.erow, dt, pin, st.sf)
    return ru, rt


def write_outputs(t, dt, eps_t, st, out, w, ru, rt):
    """See `phases.outputs.write_outputs`."""
    sf, si, t_new = st.sf, st.si, t + dt
    while si[I_KOUT] < out.t_out.size and out.t_out[si[I_KOUT]] <= t_new + eps_t:
        k = si[I_KOUT]
        s_ = (out.t_out[k] - t) / dt
        out.eta[k], out.etad[k] = hermite(s_, dt, st.eta, st.etad, w.x, w.xd)
        out.reaction[k] = ((1 - s_) * sf[S_RU] + s_ * ru, (1 - s_) * sf[S_RT] + s_ * rt)
        out.energy[k] = (1 - s_) * st.erow + s_ * w.erow
        si[I_KOUT] += 1
    while si[I_KSNAP] < out.t_snap.size and out.t_snap[si[I_KSNAP]] <= t_new + eps_t:
        k = si[I_KSNAP]
        out.snap_eta[k] = hermite((out.t_snap[k] - t) / dt, dt, st.eta, st.etad, w.x, w.xd)[0]
        si[I_KSNAP] += 1


def advance(t_new, ru, rt, st, ops, w):
    """See `newmark.advance` (the twin evaluates every node: no screening reference)."""
    sf, si = st.sf, st.si
    st.eta[:], st.etad[:], st.etadd[:], st.accel[:] = w.x, w.xd, w.a, w.aphys
    st.delta[:] = w.dnew
    st.xv[:], st.xw[:] = w.vnew, w.wnew
    st.fparts[:] = w.pnew
    st.erow[:] = w.erow
    sf[S_FBIT], sf[S_TBIT], sf[S_TFRIC] = w.dg[D_FBR], w.dg[D_TBR], w.dg[D_TFRIC]
    sf[S_RU], sf[S_RT] = ru, rt
    sf[S_T] = t_new
    si[I_STEPS] += 1
    si[I_GEOAGE] += 1


def run(t_stop, t_end, st, ops, cfg, out):
    """`newmark.run`, phase for phase."""
    sf, si = st.sf, st.si
    w = _Work(st, ops)
    eps_t = 1e-12 * max(1.0, t_stop)
    while sf[S_T] < t_stop - eps_t:
        if si[I_NEP] + ops.contact_nodes.size > out.ep_time.size:
            return STATUS_BUFFER_FULL
        t = sf[S_T]
        dt, dt_cap = control.step_size(t, sf[S_DT], t_end, cfg)
        predictor(dt, st, cfg, w)
        looked = control.lookahead_applies(dt, cfg)
        ahead = 0
        if looked:
            ahead = control.onset_ahead(t, dt, *lookahead_indentations(dt, st, ops, cfg, w), st.delta, sf, si, cfg)
            if ahead and cfg.onset_lookahead == LOOKAHEAD_ON:
                dt, dt_cap = control.step_size(t, sf[S_DT], t_end, cfg)
                predictor(dt, st, cfg, w)
        iteration_matrix(dt, st, ops, cfg, w)
        converged, it, an, ugeo = newton_solve(dt, st, ops, cfg, w)
        si[I_ITER] += it
        if not converged:
            status = control.reject_unconverged(dt, t, an, sf, si, cfg)
            if status != STATUS_OK:
                return status
            continue
        ugeo = end_state(dt, ugeo, st, ops, cfg, w)
        onset, release = control.contact_events(st.delta, w.dnew, ops.contact_nodes)
        control.tally_lookahead(looked, ahead, onset, t + dt, sf, si, cfg)
        rejected, status = control.reject_for_contact(onset, release, dt, t, sf, si, cfg, w.in_a_row)
        if status != STATUS_OK:
            return status
        if rejected:
            continue
        accept_acceleration(cfg, w)
        t_new = t + dt
        ru, rt = energy_balance(dt, ugeo, st, ops, w)
        control.record_extremes(dt, t_new, t_end - eps_t, w.dg[D_MAXR], sf)
        write_outputs(t, dt, eps_t, st, out, w, ru, rt)
        episodes(t, dt, st, ops, cfg, out, w.x, w.xd, w.dnew, w.o)
        advance(t_new, ru, rt, st, ops, w)
        control.grow_step(onset, release, it, dt_cap, sf, si, cfg)
        if not math.isfinite(an):
            sf[S_ERRT] = t_new
            si[I_STATUS] = STATUS_NONFINITE
            return STATUS_NONFINITE
    return STATUS_OK
