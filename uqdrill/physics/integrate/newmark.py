"""Compiled Newmark time integration of the reduced drillstring model (numba).

Contract (the five groups are NamedTuples of `uqdrill.physics.integrate.contract`)::

    status = run(t_stop, t_end, state, ops, cfg, out)
    initialise(state, ops, cfg)

Unknowns: reduced coordinates eta(t) of the elastic motion; the imposed motion is lifted
(u = V0 t + u~, theta_x = Omega t + theta_x~), the basis is mass-normalised:

    eta_dd + (c I + Omega Gr) eta_d + Kr eta = F(eta, eta_d) + fconst

F collects the nonlinear forces, evaluated at points and projected with the rows of the
basis there (`uqdrill.physics.rom.operators`):

* geometric (von Karman) force at the Gauss points, N = EA (u' + s), s = (v'^2 + w'^2)/2,
  optionally with the static correction of the truncated axial family (N = EA (u' + c),
  c = the quasi-static response of the dropped axial modes to s; docs/model.md);
* Hunt-Crossley wall shock and Coulomb torsional friction at the nodes in contact;
* bit-rock force and torque at x = L;
* the non-linear part of the gyroscopic force (spin beyond Omega).

The force laws themselves are `uqdrill.physics.forces.laws`, compiled here.

Each step solves the Newmark (gamma = 1/2, beta = 1/4) equations for the new acceleration
by Newton iterations (contact, friction and bit tangents as a low-rank Woodbury update of the
dense iteration matrix; geometric tangent refreshed every few steps) or by the published
fixed-point iteration. The step adapts: halved when the iteration does not converge; redone
with the contact step when a node enters the wall during it (and when a node leaves it, by
default: a release inside a long step injects energy); capped during the start-up; doubled
back to the nominal step after quiet steps. Every accepted step updates the energy balance
(mechanical energy, cumulative works of the imposed motion, damping, wall, friction and bit,
their residual) and the impact episodes. Outputs are written on a uniform time grid by cubic
Hermite interpolation inside each step.

The NumPy twin `uqdrill.physics.integrate.reference` implements the same algorithm with array
operations and is the oracle of the tests.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from ..forces import laws
from .contract import (
    D_FBR, D_MAXR, D_NCONT, D_NTAN, D_TBR, D_TFRIC, D_TXDBIT, D_UDBIT, D_UWALL, E_GRAVITY, E_INJECTED_X0,
    E_KINETIC, E_MECHANICAL, E_RESIDUAL, E_STRAIN, E_WALL, F_BIT, F_FRIC, F_WALL_DG, F_WALL_DISS, F_WALL_EL, I_ENTRIES,
    I_GEOAGE, I_GEOTAN, I_ITER, I_KOUT, I_KSNAP, I_NEP, I_QUIET, I_REFRESH, I_REJ, I_REJCONT,
    I_REJREL, I_STATUS, I_STEPS, MAX_REJECTIONS_IN_A_ROW, N_DG, N_E, N_PARTS, S_DT, S_DTMINUSED, S_ETA,
    S_E0, S_ERRT, S_FBIT, S_MAXR, S_MAXRES, S_PIN, S_RT, S_RU, S_T, S_TBIT, S_TFRIC, STATUS_BUFFER_FULL,
    STATUS_NONFINITE, STATUS_NOT_CONVERGED, STATUS_OK, STATUS_STUCK, W_BIT, W_DAMPING, W_FRICTION,
    W_IMPOSED, W_WALL, WALL_DISCRETE_GRADIENT,
)

N_INV_CACHE = 8  # inverses of the iteration matrix kept per geometric tangent
SCREEN_SLACK = 5e-4  # [m] looseness of the near-wall bound before its reference is refreshed

hunt_crossley = njit(cache=True)(laws.hunt_crossley)
wall_potential = njit(cache=True)(laws.wall_potential)
wall_divided_difference = njit(cache=True)(laws.wall_divided_difference)
friction_torque = njit(cache=True)(laws.friction_torque)
bit_force = njit(cache=True)(laws.bit_force)
bit_torque = njit(cache=True)(laws.bit_torque)
bit_regularisation = njit(cache=True)(laws.bit_regularisation)
free_flight_crossing = njit(cache=True)(laws.free_flight_crossing)


# --------------------------------------------------------------------------- row helpers
@njit(cache=True)
def _val(M, cols, x, i):
    """Value at point i of a row block: M[i] . x[cols]."""
    s = 0.0
    for k in range(cols.size):
        s += M[i, k] * x[cols[k]]
    return s


@njit(cache=True)
def _add(F, M, cols, i, v):
    """F[cols] += v M[i]: a point force projected on the modes."""
    for k in range(cols.size):
        F[cols[k]] += M[i, k] * v


@njit(cache=True)
def _gather(x, cols):
    out = np.empty(cols.size)
    for k in range(cols.size):
        out[k] = x[cols[k]]
    return out


@njit(cache=True)
def _at_points(M, cols, x):
    """Values at all points of a row block: M @ x[cols]."""
    if cols.size == 0:
        return np.zeros(M.shape[0])
    return np.dot(M, _gather(x, cols))


@njit(cache=True)
def _values(MT, cols, x):
    """Values at all points of a row block stored transposed (MT: columns x points): MT^T x[cols]."""
    out = np.zeros(MT.shape[1])
    for k in range(cols.size):
        e = x[cols[k]]
        for i in range(out.size):
            out[i] += MT[k, i] * e
    return out


@njit(cache=True)
def _project(F, M, cols, f):
    """F[cols] += M^T f: point forces back onto the modes."""
    if cols.size:
        g = np.dot(M.T, f)
        for k in range(cols.size):
            F[cols[k]] += g[k]


@njit(cache=True)
def _weighted_gram(Ma, ca, Mb, cb, wgt, T):
    """T[ca, cb] += Ma^T diag(wgt) Mb."""
    if ca.size == 0 or cb.size == 0:
        return
    W = np.empty_like(Mb)
    for g in range(Mb.shape[0]):
        for l in range(Mb.shape[1]):
            W[g, l] = wgt[g] * Mb[g, l]
    B = np.dot(Ma.T, W)
    for k in range(ca.size):
        for l in range(cb.size):
            T[ca[k], cb[l]] += B[k, l]


@njit(cache=True)
def _dot(a, b):
    s = 0.0
    for k in range(a.size):
        s += a[k] * b[k]
    return s


# --------------------------------------------------------------------------- forces
@njit(cache=True)
def _geometric_modal(eta, ops, axq, Yv, Yw, p):
    """Yv[a] = Tv_a eta_v, Yw[a] = Tw_a eta_w, p_a = (eta_v.Yv[a] + eta_w.Yw[a]) / 2, axq = Lambda^-1 p.

    (Tv_a is symmetric: Yv[a] is accumulated as sum_j eta_v[j] Tv_a[j, :], contiguous rows.)"""
    nax, nv, nw = ops.gpu_c.size, ops.gpv_c.size, ops.gpw_c.size
    ev = _gather(eta, ops.gpv_c)
    ew = _gather(eta, ops.gpw_c)
    Yv[:, :] = 0.0
    Yw[:, :] = 0.0
    for a in range(nax):
        for j in range(nv):
            e = ev[j]
            for i in range(nv):
                Yv[a, i] += ops.geo_Tv[a, j, i] * e
        for j in range(nw):
            e = ew[j]
            for i in range(nw):
                Yw[a, i] += ops.geo_Tw[a, j, i] * e
        p[a] = 0.5 * (_dot(ev, Yv[a]) + _dot(ew, Yw[a]))
        axq[a] = p[a] * ops.ax_lam_inv[a]


@njit(cache=True)
def geometric_force(eta, ops, F, axq):
    """F -= projected von Karman internal force (beyond the linear Kr eta); returns its energy.

    At each Gauss point s = (v'^2 + w'^2)/2. With the static axial correction (ops.ax_lam_inv
    not empty), the dropped axial modes follow s quasi-statically: p = B_u^T (EA w s) on the kept
    axial columns, axq = Lambda^-1 p, N = EA (u' + B_u axq), energy eta_a . p + p . axq / 2
    (docs/model.md, "static correction"); this energy is a polynomial of the modes, evaluated
    through the modal tensors ops.geo_Tv, geo_Tw (`rom.operators.modal_tensors`): the force on
    the axial columns is -p, on the bending ones -sum_a (eta_a + axq_a) Tv_a eta_v. Without the
    correction N = EA (u' + s) and the energy sum EA w (u' s + s^2/2), evaluated at the points.
    """
    if ops.geo_Tv.shape[0]:
        nax, nv, nw = ops.gpu_c.size, ops.gpv_c.size, ops.gpw_c.size
        Yv = np.empty((nax, nv))
        Yw = np.empty((nax, nw))
        p = np.empty(nax)
        _geometric_modal(eta, ops, axq, Yv, Yw, p)
        energy = 0.0
        for a in range(nax):
            ca = eta[ops.gpu_c[a]] + axq[a]
            energy += eta[ops.gpu_c[a]] * p[a] + 0.5 * p[a] * axq[a]
            F[ops.gpu_c[a]] -= p[a]
            for i in range(nv):
                F[ops.gpv_c[i]] -= ca * Yv[a, i]
            for i in range(nw):
                F[ops.gpw_c[i]] -= ca * Yw[a, i]
        return energy
    return _geometric_force_points(eta, ops, F, axq)


@njit(cache=True)
def _geometric_force_points(eta, ops, F, axq):
    """`geometric_force` evaluated at the Gauss points (any strain model and correction)."""
    EAw = ops.EAw
    up = _at_points(ops.gpu_M, ops.gpu_c, eta)
    vp = _at_points(ops.gpv_M, ops.gpv_c, eta)
    wp = _at_points(ops.gpw_M, ops.gpw_c, eta)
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
        p = np.dot(ops.gpu_M.T, fu)
        for k in range(p.size):
            axq[k] = p[k] * ops.ax_lam_inv[k]
        cg = np.dot(ops.gpu_M, axq)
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
    _project(F, ops.gpu_M, ops.gpu_c, fu)
    _project(F, ops.gpv_M, ops.gpv_c, fv)
    _project(F, ops.gpw_M, ops.gpw_c, fw)
    return energy


@njit(cache=True)
def geometric_tangent(eta, ops, KG):
    """KG = d(internal geometric force)/d eta (symmetric).

    Uncorrected: sum_g EA w [de de^T - du du^T + (u' + s)(dv dv^T + dw dw^T)],
    de = du + v' dv + w' dw. With the static axial correction the local ds ds^T term is
    replaced by its quasi-static projection (dp)^T Lambda^-1 (dp) and u' + s by u' + c; in
    modal-tensor form: KG[a, v] = Yv[a], KG[v, v] = sum_a (eta_a + axq_a) Tv_a + Yv^T Lambda^-1 Yv,
    KG[v, w] = Yv^T Lambda^-1 Yw.
    """
    if not ops.geo_Tv.shape[0]:
        _geometric_tangent_points(eta, ops, KG)
        return
    KG[:, :] = 0.0
    nax, nv, nw = ops.gpu_c.size, ops.gpv_c.size, ops.gpw_c.size
    Yv = np.empty((nax, nv))
    Yw = np.empty((nax, nw))
    p = np.empty(nax)
    axq = np.empty(nax)
    _geometric_modal(eta, ops, axq, Yv, Yw, p)
    for a in range(nax):
        ia = ops.gpu_c[a]
        ca = eta[ia] + axq[a]
        li = ops.ax_lam_inv[a]
        for i in range(nv):
            KG[ia, ops.gpv_c[i]] += Yv[a, i]
            KG[ops.gpv_c[i], ia] += Yv[a, i]
        for i in range(nw):
            KG[ia, ops.gpw_c[i]] += Yw[a, i]
            KG[ops.gpw_c[i], ia] += Yw[a, i]
        for i in range(nv):
            ii = ops.gpv_c[i]
            for j in range(nv):
                KG[ii, ops.gpv_c[j]] += ca * ops.geo_Tv[a, i, j] + li * Yv[a, i] * Yv[a, j]
            for j in range(nw):
                KG[ii, ops.gpw_c[j]] += li * Yv[a, i] * Yw[a, j]
                KG[ops.gpw_c[j], ii] += li * Yv[a, i] * Yw[a, j]
        for i in range(nw):
            ii = ops.gpw_c[i]
            for j in range(nw):
                KG[ii, ops.gpw_c[j]] += ca * ops.geo_Tw[a, i, j] + li * Yw[a, i] * Yw[a, j]


@njit(cache=True)
def _geometric_tangent_points(eta, ops, KG):
    """`geometric_tangent` evaluated at the Gauss points."""
    KG[:, :] = 0.0
    EAw = ops.EAw
    up = _at_points(ops.gpu_M, ops.gpu_c, eta)
    vp = _at_points(ops.gpv_M, ops.gpv_c, eta)
    wp = _at_points(ops.gpw_M, ops.gpw_c, eta)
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
        q = np.dot(ops.gpu_M.T, ws) * ops.ax_lam_inv
        cg = np.dot(ops.gpu_M, q)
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
    _weighted_gram(ops.gpu_M, ops.gpu_c, ops.gpv_M, ops.gpv_c, a_uv, KG)
    _weighted_gram(ops.gpv_M, ops.gpv_c, ops.gpu_M, ops.gpu_c, a_uv, KG)
    _weighted_gram(ops.gpu_M, ops.gpu_c, ops.gpw_M, ops.gpw_c, a_uw, KG)
    _weighted_gram(ops.gpw_M, ops.gpw_c, ops.gpu_M, ops.gpu_c, a_uw, KG)
    _weighted_gram(ops.gpv_M, ops.gpv_c, ops.gpv_M, ops.gpv_c, a_vv, KG)
    _weighted_gram(ops.gpw_M, ops.gpw_c, ops.gpw_M, ops.gpw_c, a_ww, KG)
    if not corrected:
        _weighted_gram(ops.gpv_M, ops.gpv_c, ops.gpw_M, ops.gpw_c, a_vw, KG)
        _weighted_gram(ops.gpw_M, ops.gpw_c, ops.gpv_M, ops.gpv_c, a_vw, KG)
        return
    # (dp)^T Lambda^-1 (dp), dp = B_u^T diag(EA w v') B_v on v columns (and w' on w columns)
    nax = ops.gpu_c.size
    Pv = np.zeros((nax, ops.gpv_c.size))
    Pw = np.zeros((nax, ops.gpw_c.size))
    _weighted_gram(ops.gpu_M, np.arange(nax), ops.gpv_M, np.arange(ops.gpv_c.size), a_uv, Pv)
    _weighted_gram(ops.gpu_M, np.arange(nax), ops.gpw_M, np.arange(ops.gpw_c.size), a_uw, Pw)
    for k in range(nax):
        li = ops.ax_lam_inv[k]
        for a in range(ops.gpv_c.size):
            ia = ops.gpv_c[a]
            pa = li * Pv[k, a]
            for b in range(ops.gpv_c.size):
                KG[ia, ops.gpv_c[b]] += pa * Pv[k, b]
            for b in range(ops.gpw_c.size):
                KG[ia, ops.gpw_c[b]] += pa * Pw[k, b]
                KG[ops.gpw_c[b], ia] += pa * Pw[k, b]
        for a in range(ops.gpw_c.size):
            ia = ops.gpw_c[a]
            pa = li * Pw[k, a]
            for b in range(ops.gpw_c.size):
                KG[ia, ops.gpw_c[b]] += pa * Pw[k, b]


@njit(cache=True)
def local_forces(x, xd, ops, F, want_tangent, tan_nodes, tan_coef, bit_tan, delta, dg, want_parts, parts,
                 scheme, d0, v0n, w0n, vn, wn, screen, r_ref, eta_ref, engaged, cand, eta0):
    """Wall shock + friction at the nodes, bit-rock at x = L, non-linear gyroscopic part.

    Adds the forces of the state (x, xd) at the end of a step to F; delta[i] receives the
    indentation r - gap of every node (-gap at the ends), vn[i], wn[i] the lateral displacements
    of the nodes evaluated. With `screen`, a node is evaluated only when it can touch the wall:
    |r(x) - r_ref| <= |P_v[i]| |x_v - eta_ref_v| + |P_w[i]| |x_w - eta_ref_w| (Cauchy-Schwarz on
    its rows), so a node whose bound stays below the gap gets that bound minus the gap as its
    (conservative, <= 0) indentation and no force; nodes engaged in an episode or in contact at
    the start of the step are always evaluated. The elastic part of the wall force
    enters according to `scheme`: WALL_TRAPEZOIDAL, its value at (x, xd); or
    WALL_DISCRETE_GRADIENT, twice its discrete gradient over the step from the nodal positions
    (v0n, w0n) with indentations d0 (see `run`: the step average of the wall force is then the
    discrete gradient, whose work is exactly minus the change of the wall potential).

    When want_tangent, records the local tangents in factored form: tan_nodes[j] is the j-th
    node with a wall force (dg[D_NTAN] of them), tan_coef[j] its [kvv, kww, kvw, cvv, cww, cvw,
    ctx, c0v, c0w, kwv] (stiffness -dF/d(v, w), damping -dF/d(v_dot, w_dot), friction damping
    -dT/d theta_x_dot, friction stiffness -dT/d(v, w)); bit_tan = [dF/du_dot, dT/dF dF/du_dot,
    dT/d theta_x_dot]. When want_parts, parts[F_*] receives the modal forces of the wall
    damping, of the friction, of the bit, the elastic wall force at (x, xd) and its discrete
    gradient. dg receives the bit force and torque and velocities, the number of nodes in
    contact, the largest radial displacement, the wall potential energy and the summed
    friction torque.
    """
    omega, gap = ops.omega, ops.gap
    dgrad = scheme == WALL_DISCRETE_GRADIENT
    ncont = 0
    ntan = 0
    maxr = 0.0
    uwall = 0.0
    tfric = 0.0
    delta[:] = -gap
    if want_parts:
        parts[:, :] = 0.0
    ncand = 0
    if screen:
        dv = 0.0
        for k in range(ops.ndv_c.size):
            e = x[ops.ndv_c[k]] - eta_ref[ops.ndv_c[k]]
            dv += e * e
        dw = 0.0
        for k in range(ops.ndw_c.size):
            e = x[ops.ndw_c[k]] - eta_ref[ops.ndw_c[k]]
            dw += e * e
        dv = math.sqrt(dv)
        dw = math.sqrt(dw)
        for j in range(ops.contact_nodes.size):
            i = ops.contact_nodes[j]
            bound = r_ref[i] + ops.ndv_norm[i] * dv + ops.ndw_norm[i] * dw
            if bound > gap or engaged[i] or d0[i] > 0.0:
                v = _val(ops.ndv_M, ops.ndv_c, x, i)
                w = _val(ops.ndw_M, ops.ndw_c, x, i)
                delta[i] = math.sqrt(v * v + w * w) - gap
                vn[i] = v
                wn[i] = w
                cand[ncand] = i
                ncand += 1
            else:
                delta[i] = bound - gap
                if bound > maxr:
                    maxr = bound
    else:
        # v, w at every node (AXPY over the mode columns of the transposed rows: vectorises)
        v_all = _values(ops.ndv_MT, ops.ndv_c, x)
        w_all = _values(ops.ndw_MT, ops.ndw_c, x)
        for j in range(ops.contact_nodes.size):
            i = ops.contact_nodes[j]
            delta[i] = math.sqrt(v_all[i] * v_all[i] + w_all[i] * w_all[i]) - gap
            vn[i] = v_all[i]
            wn[i] = w_all[i]
            cand[ncand] = i
            ncand += 1
    for j in range(ncand):
        i = cand[j]
        v = vn[i]
        w = wn[i]
        d = delta[i]
        r = d + gap
        if r > maxr:
            maxr = r
        stepping = dgrad and (d > 0.0 or d0[i] > 0.0)  # the discrete gradient acts over this step
        if d <= 0.0 and not stepping:
            continue
        nv, nw = v / r, w / r
        # ---- elastic wall force: twice its discrete gradient over the step, or its end value
        kvv = kww = kvw = kwv = 0.0
        if stepping:
            # the node at the start of the step: kept when it was in contact then; otherwise
            # from the start state eta0 (its stored indentation may be a screening bound)
            if d0[i] > 0.0:
                a0, v0, w0 = d0[i], v0n[i], w0n[i]
            else:
                v0 = _val(ops.ndv_M, ops.ndv_c, eta0, i)
                w0 = _val(ops.ndw_M, ops.ndw_c, eta0, i)
                a0 = math.sqrt(v0 * v0 + w0 * w0) - gap
            dd_, ddd = wall_divided_difference(a0, d, ops.k1, ops.k2)
            if dd_ != 0.0 or ddd != 0.0:
                g = 1.0 / (r + a0 + gap)
                sv = v0 + v
                sw = w0 + w
                _add(F, ops.ndv_M, ops.ndv_c, i, -2.0 * dd_ * g * sv)
                _add(F, ops.ndw_M, ops.ndw_c, i, -2.0 * dd_ * g * sw)
                if want_parts:
                    _add(parts[F_WALL_DG], ops.ndv_M, ops.ndv_c, i, -dd_ * g * sv)
                    _add(parts[F_WALL_DG], ops.ndw_M, ops.ndw_c, i, -dd_ * g * sw)
                # its tangent -2 d(G)/dX1 = 2 D g I + 2 (D' g - D g^2)(X0 + X1) n1^T (not symmetric)
                b = 2.0 * (ddd * g - dd_ * g * g)
                kvv = 2.0 * dd_ * g + b * sv * nv
                kww = 2.0 * dd_ * g + b * sw * nw
                kvw = b * sv * nw
                kwv = b * sw * nv
        # ---- end-point forces: the rest of the wall force (all of it without the discrete
        # gradient), friction
        fm = cd = fr = kr = tq = dtq_dtxd = c0 = 0.0
        if d > 0.0:
            vd = _val(ops.ndv_M, ops.ndv_c, xd, i)
            wd = _val(ops.ndw_M, ops.ndw_c, xd, i)
            fm, kd, cd, fe, ke = hunt_crossley(d, nv * vd + nw * wd, ops.k1, ops.k2, ops.cfs)
            uwall += wall_potential(d, ops.k1, ops.k2)
            txd = omega + _val(ops.ndtx_M, ops.ndtx_c, xd, i)
            tq, dtq_dtxd, dtq_dfm = friction_torque(fm, txd, ops.mufs, ops.rbh, ops.epsf, ops.fsign)
            tfric += tq
            c0 = -dtq_dfm * kd
            fr, kr = (fm - fe, kd - ke) if dgrad else (fm, kd)  # the radial force at the end point
            _add(F, ops.ndv_M, ops.ndv_c, i, -fr * nv)
            _add(F, ops.ndw_M, ops.ndw_c, i, -fr * nw)
            _add(F, ops.ndtx_M, ops.ndtx_c, i, tq)
            if want_parts:
                fdm = fm - fe  # the damping part of the radial force (with the no-adhesion clip)
                _add(parts[F_WALL_DISS], ops.ndv_M, ops.ndv_c, i, -fdm * nv)
                _add(parts[F_WALL_DISS], ops.ndw_M, ops.ndw_c, i, -fdm * nw)
                _add(parts[F_WALL_EL], ops.ndv_M, ops.ndv_c, i, -fe * nv)
                _add(parts[F_WALL_EL], ops.ndw_M, ops.ndw_c, i, -fe * nw)
                _add(parts[F_FRIC], ops.ndtx_M, ops.ndtx_c, i, tq)
            # radial stiffness kr n n^T + (fr / r)(I - n n^T)
            kvv += kr * nv * nv + fr / r * (1.0 - nv * nv)
            kww += kr * nw * nw + fr / r * (1.0 - nw * nw)
            kvw += (kr - fr / r) * nv * nw
            kwv += (kr - fr / r) * nv * nw
            ncont += 1
        if want_tangent:
            # stiffness -dF/d(v, w), radial damping cd n n^T, friction: d tq / d txd and
            # d tq / d(v, w) through fm
            t = tan_coef[ntan]
            tan_nodes[ntan] = i
            t[0] = kvv
            t[1] = kww
            t[2] = kvw
            t[3] = cd * nv * nv
            t[4] = cd * nw * nw
            t[5] = cd * nv * nw
            t[6] = -dtq_dtxd
            t[7] = c0 * nv
            t[8] = c0 * nw
            t[9] = kwv
            ntan += 1
    # non-linear gyroscopic part: spin beyond Omega (lumped rotary inertia), in modal-tensor form
    # (F_ty[k] = -G[k, a, b] txd_a tzd_b, F_tz[b] = G[k, a, b] txd_a tyd_k); it does no work
    G = ops.gyro_G
    nty, ntx, ntz = G.shape
    if nty and ntx and ntz:
        tx = _gather(xd, ops.ndtx_c)
        ty = _gather(xd, ops.ndty_c)
        tz = _gather(xd, ops.ndtz_c)
        h = np.empty(ntz)
        for k in range(nty):
            for b in range(ntz):
                h[b] = 0.0
            for a_ in range(ntx):
                e = tx[a_]
                for b in range(ntz):
                    h[b] += G[k, a_, b] * e
            s = 0.0
            for b in range(ntz):
                s += h[b] * tz[b]
            F[ops.ndty_c[k]] -= s
            tk = ty[k]
            for b in range(ntz):
                F[ops.ndtz_c[b]] += h[b] * tk
    # bit-rock interaction at x = L
    ud = ops.v0 + _dot(ops.bit_u, xd)
    txb = omega + _dot(ops.bit_tx, xd)
    fbr, dfbr = bit_force(ud, ops.gbr, ops.abr, ops.biteps)
    xi, dxi = bit_regularisation(txb, int(ops.bitreg))
    tbr, dtb_df, dtb_dw = bit_torque(fbr, xi, dxi, ops.mubr)
    for k in range(F.size):
        F[k] += ops.bit_u[k] * fbr + ops.bit_tx[k] * tbr
    if want_parts:
        for k in range(F.size):
            parts[F_BIT, k] = ops.bit_u[k] * fbr + ops.bit_tx[k] * tbr
    bit_tan[0] = dfbr
    bit_tan[1] = dtb_df * dfbr
    bit_tan[2] = dtb_dw
    dg[D_FBR] = fbr
    dg[D_TBR] = tbr
    dg[D_UDBIT] = ud
    dg[D_TXDBIT] = txb
    dg[D_NCONT] = ncont
    dg[D_NTAN] = ntan
    dg[D_MAXR] = maxr
    dg[D_UWALL] = uwall
    dg[D_TFRIC] = tfric


@njit(cache=True)
def _low_rank_tangent(dt, beta, gam, ncont, tan_nodes, tan_coef, bit_tan, ops, m):
    """U (m x r) and S (r x r) with U S U^T = gamma dt CT + beta dt^2 KT of the local forces.

    Columns of U: the bit rows u(L), theta_x(L), then v, w, theta_x of each node in contact.
    """
    r = 2 + 3 * ncont
    U = np.zeros((m, r))
    S = np.zeros((r, r))
    for k in range(m):
        U[k, 0] = ops.bit_u[k]
        U[k, 1] = ops.bit_tx[k]
    gdt = gam * dt
    bdt2 = beta * dt * dt
    S[0, 0] = -gdt * bit_tan[0]
    S[1, 0] = -gdt * bit_tan[1]
    S[1, 1] = -gdt * bit_tan[2]
    for j in range(ncont):
        i = tan_nodes[j]
        c = 2 + 3 * j
        for k in range(ops.ndv_c.size):
            U[ops.ndv_c[k], c] = ops.ndv_M[i, k]
        for k in range(ops.ndw_c.size):
            U[ops.ndw_c[k], c + 1] = ops.ndw_M[i, k]
        for k in range(ops.ndtx_c.size):
            U[ops.ndtx_c[k], c + 2] = ops.ndtx_M[i, k]
        t = tan_coef[j]
        S[c, c] = bdt2 * t[0] + gdt * t[3]
        S[c + 1, c + 1] = bdt2 * t[1] + gdt * t[4]
        S[c, c + 1] = bdt2 * t[2] + gdt * t[5]
        S[c + 1, c] = bdt2 * t[9] + gdt * t[5]
        S[c + 2, c + 2] = gdt * t[6]
        S[c + 2, c] = bdt2 * t[7]
        S[c + 2, c + 1] = bdt2 * t[8]
    return U, S


@njit(cache=True)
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
            nl = _val(ops.gpu_M, np.arange(ops.gpu_c.size), axq, g)
        else:
            vp = _val(ops.gpv_M, ops.gpv_c, x, g)
            wp = _val(ops.gpw_M, ops.gpw_c, x, g)
            nl = 0.5 * (vp * vp + wp * wp)
        ru += ops.EAw[g] * nl * ops.dNu0
    return ru, rt, ru * v0 + rt * om


@njit(cache=True)
def energy_row(x, xd, ops, ugeo, uwall, erow):
    """Mechanical energy of the state (x, xd) into erow[E_KINETIC .. E_MECHANICAL].

    Kinetic energy of the absolute motion (lifted rigid motion included), linear strain
    energy plus the geometric energy ugeo, wall potential uwall, gravity potential.
    """
    v0, om = ops.v0, ops.omega
    kin = 0.5 * (v0 * v0 * ops.mass_u + om * om * ops.mass_t)
    strain = ugeo
    grav = 0.0
    m = x.size
    for k in range(m):
        kin += 0.5 * xd[k] * xd[k] + (v0 * ops.m_lu[k] + om * ops.m_lt[k]) * xd[k]
        grav -= ops.fgrav[k] * x[k]
        s = 0.0
        for l in range(m):
            s += ops.Kr[k, l] * x[l]
        strain += 0.5 * x[k] * s
    erow[E_KINETIC] = kin
    erow[E_STRAIN] = strain
    erow[E_WALL] = uwall
    erow[E_GRAVITY] = grav
    erow[E_MECHANICAL] = kin + strain + uwall + grav


@njit(cache=True)
def _update_works(erow, prev, eta, etad, x, xd, dt, ops, fold, fnew, fbit0, tbit0, tfric0, dg):
    """Cumulative works of the step eta -> x into erow[W_*], E_RESIDUAL (prev: last row).

    Discrete works consistent with Newmark (gamma = 1/2, beta = 1/4): a force's work over a
    step is its step average times the displacement increment, F_avg . (x - eta); with it the
    kinetic and linear strain energies balance exactly, so the residual is the energy made
    or lost by the time discretisation of the non-linear conservative forces (wall, geometric)
    and of the workless gyroscopic force, plus the Newton tolerance.
    """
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
    fbar = 0.5 * (fbit0 + dg[D_FBR])
    tbar = 0.5 * (tbit0 + dg[D_TBR])
    tfbar = 0.5 * (tfric0 + dg[D_TFRIC])
    erow[W_DAMPING] = prev[W_DAMPING] - c * (dt * lml + 2.0 * ml_dx + dt * vbar2)
    erow[W_WALL] = prev[W_WALL] + w_wall
    erow[W_FRICTION] = prev[W_FRICTION] + w_fric + om * dt * tfbar
    erow[W_BIT] = prev[W_BIT] + w_bit + dt * (v0 * fbar + om * tbar)
    erow[W_IMPOSED] = prev[W_IMPOSED] + ml_dv + c * (dt * lml + ml_dx) - dt * (v0 * fbar + om * tbar + om * tfbar)


@njit(cache=True)
def _episodes(t, dt, st, ops, cfg, out, x, xd, dnew, onset):
    """Impact episodes of an accepted step (t -> t + dt); node entries per node and bin.

    A node is engaged from its entry into the wall until its indentation falls below
    -shock_release; an entry starts an episode when no node within shock_separation (itself
    included) is engaged. Each episode records its entry time and radial entry speed, from the
    free flight of the node between the start of the step and the wall
    (`forces.laws.free_flight_crossing`).
    """
    dold = st.delta
    eng = st.engaged
    cn = ops.contact_nodes
    for j in range(cn.size):
        i = cn[j]
        if eng[i] and dnew[i] < -cfg.shock_release:
            eng[i] = 0
    if onset == 0:
        return
    kb = min(max(st.si[I_KOUT] - 1, 0), out.entries.size - 1)
    nx = ops.node_x
    for j in range(cn.size):
        i = cn[j]
        if not (dold[i] <= 0.0 and dnew[i] > 0.0):
            continue
        st.si[I_ENTRIES] += 1
        out.node_entries[i] += 1
        out.entries[kb] += 1
        new = True
        k = i
        while k >= 0 and nx[i] - nx[k] <= cfg.shock_separation:
            if eng[k]:
                new = False
                break
            k -= 1
        k = i + 1
        while new and k < nx.size and nx[k] - nx[i] <= cfg.shock_separation:
            if eng[k]:
                new = False
                break
            k += 1
        eng[i] = 1
        if new:
            # entry time and radial speed from the free side (state at the start of the step)
            v = _val(ops.ndv_M, ops.ndv_c, st.eta, i)
            w = _val(ops.ndw_M, ops.ndw_c, st.eta, i)
            vd = _val(ops.ndv_M, ops.ndv_c, st.etad, i)
            wd = _val(ops.ndw_M, ops.ndw_c, st.etad, i)
            r = math.sqrt(v * v + w * w)
            rd = rdd = 0.0
            if r > 0.0:
                rd = (v * vd + w * wd) / r
                rdd = (v * _val(ops.ndv_M, ops.ndv_c, st.accel, i) + w * _val(ops.ndw_M, ops.ndw_c, st.accel, i)) / r \
                    + (vd * vd + wd * wd - rd * rd) / r
            # (from the state: dold may be a screening bound)
            tau, speed = free_flight_crossing(r - ops.gap, rd, rdd, dt, dnew[i])
            ne = st.si[I_NEP]
            out.ep_time[ne] = t + tau
            out.ep_node[ne] = i
            out.ep_speed[ne] = speed
            st.si[I_NEP] = ne + 1


# --------------------------------------------------------------------------- kernel
@njit(cache=True)
def run(t_stop, t_end, st, ops, cfg, out):
    """Advance the state from st.sf[S_T] to t_stop.

    Steps are not cut at t_stop (only at t_end), so the sequence of steps does not depend on
    how the window is split into calls. Returns a STATUS_* code; STATUS_BUFFER_FULL means the
    episode buffers of `out` need room (the state is left at a step boundary: grow them and
    call again).
    """
    sf, si = st.sf, st.si
    eta, etad, etadd = st.eta, st.etad, st.etadd
    m = eta.size
    beta, gam = cfg.beta, cfg.gamma
    dt_nom, dt_c, dt_min = cfg.dt, cfg.dt_contact, cfg.dt_min
    tol, maxit, method = cfg.tol, cfg.max_iter, cfg.method
    coarsen_after, geo_every = cfg.coarsen_after, cfg.geo_every
    D = ops.c * np.eye(m) + ops.omega * ops.Gr
    F = np.empty(m)
    Fgeo = np.empty(m)
    nn = st.delta.size
    tan_nodes = np.zeros(nn, dtype=np.int64)
    tan_coef = np.zeros((nn, 10))
    bit_tan = np.zeros(3)
    A = np.empty((m, m))
    inv_dt = np.full(N_INV_CACHE, -1.0)  # step size of each cached inverse (-1: empty)
    inv_store = np.zeros((N_INV_CACHE, m, m))
    inv_next = 0
    Ainv = inv_store[0]
    dt_a = -1.0  # step size of the current Ainv (-1: none yet)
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
    dnew = np.empty(nn)
    vnew = np.zeros(nn)
    wnew = np.zeros(nn)
    cand = np.zeros(nn, dtype=np.int64)
    # slack of the near-wall screening before its reference is refreshed [m]
    nvmax = np.max(ops.ndv_norm) if ops.ndv_norm.size else 0.0
    nwmax = np.max(ops.ndw_norm) if ops.ndw_norm.size else 0.0
    aphys = np.empty(m)
    scheme = cfg.wall_scheme
    pnew = np.zeros((N_PARTS, m))
    erow = np.zeros(N_E)
    dg = np.zeros(N_DG)
    fnorm = math.sqrt(np.sum(ops.fconst * ops.fconst)) + 1.0
    n_out = out.t_out.size
    n_snap = out.t_snap.size
    t_end_tol = 1e-12 * max(1.0, t_stop)
    rejected_in_a_row = 0
    while sf[S_T] < t_stop - t_end_tol:
        if si[I_NEP] + ops.contact_nodes.size > out.ep_time.size:
            return STATUS_BUFFER_FULL
        t = sf[S_T]
        dt_cap = min(max(cfg.dt_startup, dt_min), dt_nom) if t < cfg.t_startup else dt_nom
        dt = min(sf[S_DT], dt_cap, t_end - t)
        if t_end - t - dt < 1e-3 * dt:  # do not leave a sliver before t_end
            dt = t_end - t
        # ---- predictor
        for k in range(m):
            xp[k] = eta[k] + dt * etad[k] + dt * dt * (0.5 - beta) * etadd[k]
            xdp[k] = etad[k] + dt * (1.0 - gam) * etadd[k]
            a[k] = etadd[k]
        # ---- dense part of the iteration matrix, A = I + gamma dt D + beta dt^2 (Kr + KG). The
        # geometric tangent is refreshed every geo_every steps (and after a rejected step); the
        # inverses of A for the step sizes met since then are kept in a small cache (the step
        # size takes few values: the nominal, contact and start-up steps and their doublings)
        if method == 0 and si[I_GEOAGE] >= geo_every:
            geometric_tangent(eta, ops, st.KG)
            si[I_GEOAGE] = 0
            si[I_GEOTAN] += 1
            for c in range(N_INV_CACHE):
                inv_dt[c] = -1.0
            dt_a = -1.0
        if dt != dt_a:
            slot = -1
            for c in range(N_INV_CACHE):
                if inv_dt[c] == dt:
                    slot = c
            if slot < 0:
                slot = inv_next
                inv_next = (inv_next + 1) % N_INV_CACHE
                for k in range(m):
                    for l in range(m):
                        A[k, l] = gam * dt * D[k, l] + beta * dt * dt * ops.Kr[k, l]
                        if method == 0:
                            A[k, l] += beta * dt * dt * st.KG[k, l]
                    A[k, k] += 1.0
                inv_store[slot] = np.linalg.inv(A)
                inv_dt[slot] = dt
                si[I_REFRESH] += 1
            Ainv = inv_store[slot]
            dt_a = dt
        converged = False
        it = 0
        an = 0.0
        ugeo = 0.0
        refresh = True  # Newton: new local tangents at the first iteration; reused after
        dn_prev = np.inf
        while it < maxit:
            it += 1
            for k in range(m):
                x[k] = xp[k] + beta * dt * dt * a[k]
                xd[k] = xdp[k] + gam * dt * a[k]
            Fgeo[:] = 0.0
            ugeo = geometric_force(x, ops, Fgeo, st.axq)
            F[:] = Fgeo
            want = method == 0 and refresh
            local_forces(x, xd, ops, F, want, tan_nodes, tan_coef, bit_tan, dnew, dg, False, pnew,
                         scheme, st.delta, st.xv, st.xw, vnew, wnew, True, st.r_ref, st.eta_ref, st.engaged, cand, eta)
            r[:] = a - F - ops.fconst + np.dot(D, xd) + np.dot(ops.Kr, x)
            if want:
                # Woodbury: (A + U S U^T)^-1 = A^-1 - Z S (I + U^T Z S)^-1 U^T A^-1, Z = A^-1 U
                U, S = _low_rank_tangent(dt, beta, gam, int(dg[D_NTAN]), tan_nodes, tan_coef, bit_tan, ops, m)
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
            # error of the iterate (Hairer & Wanner II, IV.8): rho / (1 - rho) |da| with the
            # contraction rho of the last two increments (so at least two iterations); with
            # rho <= 1/2 this is the plain test |da| <= tol
            if it == 1:
                eta_c = np.inf
            else:
                rho = math.sqrt(dn / dn_prev) if dn_prev > 0.0 else 0.0
                eta_c = max(rho / (1.0 - rho), 1.0) if rho < 1.0 else np.inf
                sf[S_ETA] = eta_c
            if eta_c * math.sqrt(dn) <= tol * (math.sqrt(an) + fnorm):
                converged = True
                break
            # keep the factorised tangent while it contracts fast (modified Newton)
            refresh = dn > 1e-2 * dn_prev
            dn_prev = dn
        si[I_ITER] += it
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
        # ---- state at the end of the step with the converged acceleration; the geometric
        # energy there to first order from the last evaluation (the change is within tol)
        for k in range(m):
            dxk = beta * dt * dt * a[k] + xp[k] - x[k]
            ugeo -= Fgeo[k] * dxk
            x[k] += dxk
            xd[k] = xdp[k] + gam * dt * a[k]
        F[:] = 0.0
        local_forces(x, xd, ops, F, False, tan_nodes, tan_coef, bit_tan, dnew, dg, True, pnew,
                     scheme, st.delta, st.xv, st.xw, vnew, wnew, True, st.r_ref, st.eta_ref, st.engaged, cand, eta)
        # ---- contact events within the step: redo it with the contact step
        onset = 0
        release = 0
        for j in range(ops.contact_nodes.size):
            i = ops.contact_nodes[j]
            if st.delta[i] <= 0.0 and dnew[i] > 0.0:
                onset += 1
            elif st.delta[i] > 0.0 and dnew[i] <= 0.0:
                release += 1
        refine = onset > 0 or (cfg.refine_release != 0 and release > 0)
        # (the tolerance admits the last step stretched by up to 1e-3 to land on t_end)
        if refine and dt > dt_c * (1.0 + 2e-3):
            si[I_REJ] += 1
            if onset > 0:
                si[I_REJCONT] += 1
            else:
                si[I_REJREL] += 1
            sf[S_DT] = dt_c
            si[I_QUIET] = 0
            rejected_in_a_row += 1
            if rejected_in_a_row > MAX_REJECTIONS_IN_A_ROW:
                sf[S_ERRT] = t
                si[I_STATUS] = STATUS_STUCK
                return STATUS_STUCK
            continue
        rejected_in_a_row = 0
        # ---- accept the step. With the discrete-gradient wall the unknown `a` is the scheme's
        # end acceleration b = g + 2 G (G: discrete gradient of the wall force over the step, g:
        # the acceleration from every other force at the end); the step average is then
        # (g_n + b) / 2 = (g_n + g) / 2 + G. The state keeps g as etadd and the physical
        # acceleration g + (elastic wall force at the end) as accel.
        for k in range(m):
            if scheme == WALL_DISCRETE_GRADIENT:
                a[k] -= 2.0 * pnew[F_WALL_DG, k]
                aphys[k] = a[k] + pnew[F_WALL_EL, k]
            else:
                aphys[k] = a[k]
        t_new = t + dt
        ru, rt, pin = reaction_power(x, xd, aphys, ops, st.axq)
        energy_row(x, xd, ops, ugeo, dg[D_UWALL], erow)
        _update_works(erow, st.erow, eta, etad, x, xd, dt, ops, st.fparts, pnew, sf[S_FBIT], sf[S_TBIT], sf[S_TFRIC], dg)
        erow[E_INJECTED_X0] = st.erow[E_INJECTED_X0] + 0.5 * dt * (sf[S_PIN] + pin)
        erow[E_RESIDUAL] = erow[E_MECHANICAL] - sf[S_E0] - (
            erow[W_IMPOSED] + erow[W_DAMPING] + erow[W_WALL] + erow[W_FRICTION] + erow[W_BIT]
        )
        if abs(erow[E_RESIDUAL]) > sf[S_MAXRES]:
            sf[S_MAXRES] = abs(erow[E_RESIDUAL])
        sf[S_PIN] = pin
        if dg[D_MAXR] > sf[S_MAXR]:
            sf[S_MAXR] = dg[D_MAXR]
        if dt < sf[S_DTMINUSED] and t_new < t_end - t_end_tol:
            sf[S_DTMINUSED] = dt
        # ---- outputs on the uniform grid: cubic Hermite inside the step
        while si[I_KOUT] < n_out and out.t_out[si[I_KOUT]] <= t_new + t_end_tol:
            ko = si[I_KOUT]
            s = (out.t_out[ko] - t) / dt
            _hermite(s, dt, eta, etad, x, xd, out.eta[ko], out.etad[ko])
            out.reaction[ko, 0] = (1.0 - s) * sf[S_RU] + s * ru
            out.reaction[ko, 1] = (1.0 - s) * sf[S_RT] + s * rt
            for e in range(N_E):
                out.energy[ko, e] = (1.0 - s) * st.erow[e] + s * erow[e]
            si[I_KOUT] += 1
        while si[I_KSNAP] < n_snap and out.t_snap[si[I_KSNAP]] <= t_new + t_end_tol:
            ks = si[I_KSNAP]
            s = (out.t_snap[ks] - t) / dt
            _hermite(s, dt, eta, etad, x, xd, out.snap_eta[ks], out.etad[0, :0])
            si[I_KSNAP] += 1
        _episodes(t, dt, st, ops, cfg, out, x, xd, dnew, onset)
        # ---- advance the state
        for k in range(m):
            eta[k] = x[k]
            etad[k] = xd[k]
            etadd[k] = a[k]
            st.accel[k] = aphys[k]
        st.delta[:] = dnew
        st.xv[:] = vnew
        st.xw[:] = wnew
        _refresh_screen(st, ops, nvmax, nwmax)
        st.fparts[:, :] = pnew
        st.erow[:] = erow
        sf[S_FBIT] = dg[D_FBR]
        sf[S_TBIT] = dg[D_TBR]
        sf[S_TFRIC] = dg[D_TFRIC]
        sf[S_RU] = ru
        sf[S_RT] = rt
        sf[S_T] = t_new
        si[I_STEPS] += 1
        si[I_GEOAGE] += 1
        # ---- step growth back to nominal
        if onset > 0 or release > 0 or it > maxit // 2:
            si[I_QUIET] = 0
        else:
            si[I_QUIET] += 1
        if si[I_QUIET] >= coarsen_after and sf[S_DT] < dt_cap:
            sf[S_DT] = min(2.0 * sf[S_DT], dt_cap)
            si[I_QUIET] = 0
        if not math.isfinite(an):
            sf[S_ERRT] = t_new
            si[I_STATUS] = STATUS_NONFINITE
            return STATUS_NONFINITE
    return STATUS_OK


@njit(cache=True)
def _refresh_screen(st, ops, nvmax, nwmax):
    """Reference of the near-wall screening: exact radii at the current state when the bound of
    `local_forces` has loosened by more than SCREEN_SLACK (negative maxima: always)."""
    dv = 0.0
    for k in range(ops.ndv_c.size):
        e = st.eta[ops.ndv_c[k]] - st.eta_ref[ops.ndv_c[k]]
        dv += e * e
    dw = 0.0
    for k in range(ops.ndw_c.size):
        e = st.eta[ops.ndw_c[k]] - st.eta_ref[ops.ndw_c[k]]
        dw += e * e
    if nvmax >= 0.0 and nvmax * math.sqrt(dv) + nwmax * math.sqrt(dw) <= SCREEN_SLACK:
        return
    v_all = _values(ops.ndv_MT, ops.ndv_c, st.eta)
    w_all = _values(ops.ndw_MT, ops.ndw_c, st.eta)
    for j in range(ops.contact_nodes.size):
        i = ops.contact_nodes[j]
        st.r_ref[i] = math.sqrt(v_all[i] * v_all[i] + w_all[i] * w_all[i])
    st.eta_ref[:] = st.eta


@njit(cache=True)
def _hermite(s, dt, x0, v0, x1, v1, xo, vo):
    """Cubic Hermite interpolation of position (and, if vo is not empty, velocity) at fraction s of the step."""
    s2, s3 = s * s, s * s * s
    h00 = 2 * s3 - 3 * s2 + 1
    h10 = s3 - 2 * s2 + s
    h01 = -2 * s3 + 3 * s2
    h11 = s3 - s2
    for k in range(x0.size):
        xo[k] = h00 * x0[k] + h10 * dt * v0[k] + h01 * x1[k] + h11 * dt * v1[k]
    if vo.size:
        d00 = (6 * s2 - 6 * s) / dt
        d10 = 3 * s2 - 4 * s + 1
        d01 = (-6 * s2 + 6 * s) / dt
        d11 = 3 * s2 - 2 * s
        for k in range(x0.size):
            vo[k] = d00 * x0[k] + d10 * v0[k] + d01 * x1[k] + d11 * v1[k]


@njit(cache=True)
def initialise(st, ops, cfg):
    """Initial acceleration from the equation of motion; indentations, forces, energies, tangent."""
    m = st.eta.size
    F = np.zeros(m)
    nn = st.delta.size
    dg = np.zeros(N_DG)
    ugeo = geometric_force(st.eta, ops, F, st.axq)
    local_forces(st.eta, st.etad, ops, F, False, np.zeros(nn, dtype=np.int64), np.zeros((nn, 10)), np.zeros(3),
                 st.delta, dg, True, st.fparts, 0, st.delta, st.xv, st.xw, st.xv, st.xw, False, st.r_ref, st.eta_ref,
                 st.engaged, np.zeros(nn, dtype=np.int64), st.eta)
    _refresh_screen(st, ops, -1.0, -1.0)
    for k in range(m):
        s = F[k] + ops.fconst[k]
        for l in range(m):
            s -= (ops.c * (k == l) + ops.omega * ops.Gr[k, l]) * st.etad[l] + ops.Kr[k, l] * st.eta[l]
        st.accel[k] = s
        # the scheme's acceleration leaves out the elastic wall force with the discrete gradient
        st.etadd[k] = s - st.fparts[F_WALL_EL, k] if cfg.wall_scheme == WALL_DISCRETE_GRADIENT else s
    ru, rt, pin = reaction_power(st.eta, st.etad, st.accel, ops, st.axq)
    st.erow[:] = 0.0
    energy_row(st.eta, st.etad, ops, ugeo, dg[D_UWALL], st.erow)
    st.sf[S_E0] = st.erow[E_MECHANICAL]
    st.sf[S_PIN] = pin
    st.sf[S_RU] = ru
    st.sf[S_RT] = rt
    st.sf[S_FBIT] = dg[D_FBR]
    st.sf[S_TBIT] = dg[D_TBR]
    st.sf[S_TFRIC] = dg[D_TFRIC]
    st.sf[S_MAXR] = dg[D_MAXR]
    for j in range(ops.contact_nodes.size):
        i = ops.contact_nodes[j]
        st.engaged[i] = 1 if st.delta[i] > 0.0 else 0
    geometric_tangent(st.eta, ops, st.KG)
    st.si[I_GEOAGE] = 0
