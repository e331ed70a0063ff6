"""Phase "local forces": the forces at points, one function per force family.

`local_forces` evaluates, at the end state (x, xd) of a step, every non-linear force but the
geometric one (`phases.geometric`), and adds it to F:

* candidates: the contact nodes that can touch the wall (`_screened_candidates`; by blocks,
  `_screened_blocks` and `screen_blocks`, in a Newton iteration), or all of them;
* wall contact (Hunt-Crossley, ENOC 2014 Eq. 2): `wall_gradient` (the elastic part as the discrete
  gradient over the step) and `wall_endpoint` (the rest, at the end point);
* friction (Eq. 3): `friction_node`, driven by the wall's normal force;
* gyroscopic (spin beyond Omega): `gyroscopic_force`;
* bit-rock (Eqs. 4-5): `bit_rock_force`.

The results of an evaluation go to the Work group (contract.Work): indentations ``dnew``, nodal
v, w ``vnew``, ``wnew``, modal force parts ``pnew``, diagnostics ``dg`` and the factored local
tangents ``tan_nodes``, ``tan_coef``, ``bit_tan`` (see `local_forces`).
"""

from __future__ import annotations

import math

from ..contract import (
    D_FBR, D_MAXR, D_NCONT, D_NTAN, D_TBR, D_TFRIC, D_TXDBIT, D_UDBIT, D_UWALL, F_BIT, F_FRIC, F_WALL_DG,
    F_WALL_DISS, F_WALL_EL, SB_KEEP, SB_NV, SB_NW, SB_R, SCREEN_BLOCK, SCREEN_CANDIDATES, SCREEN_NODES,
    WALL_DISCRETE_GRADIENT,
)
from .jit import (bit_force, bit_regularisation, bit_torque, friction_torque, hunt_crossley, jcall, jcompile, jinline,
                  wall_divided_difference, wall_potential)
from .rows import _add, _col_distance, _dot2, _val, _val2, _values, planes


@jcall
def local_forces(x, xd, ops, st, w, F, scheme, want_tangent, want_parts, screen):
    """Wall shock + friction at the nodes, bit-rock at x = L, non-linear gyroscopic part.

    Adds the forces of the state (x, xd) at the end of a step to F; w.dnew[i] receives the
    indentation r - gap of every node (-gap at the ends; with SCREEN_CANDIDATES, of the nodes
    evaluated only), w.vnew[i], w.wnew[i] the lateral displacements of the nodes evaluated. `screen` (SCREEN_*): SCREEN_OFF evaluates every node;
    SCREEN_NODES only those that can touch the wall (`_screened_candidates`), the others get their
    bound; SCREEN_CANDIDATES the same nodes, found by blocks, and writes nothing of the others (in
    dnew, vnew, wnew, nor in dg[D_MAXR]): for the iterations of a step, whose forces need the
    candidates only. The elastic part of the wall force enters according
    to `scheme`: WALL_TRAPEZOIDAL, its value at (x, xd); or WALL_DISCRETE_GRADIENT, twice its
    discrete gradient over the step from the state st at its start (see `wall_gradient`).

    When want_tangent, records the local tangents in factored form: w.tan_nodes[j] is the j-th
    node with a wall force (dg[D_NTAN] of them), w.tan_coef[j] its [kvv, kww, kvw, cvv, cww, cvw,
    ctx, c0v, c0w, kwv] (stiffness -dF/d(v, w), damping -dF/d(v_dot, w_dot), friction damping
    -dT/d theta_x_dot, friction stiffness -dT/d(v, w)); w.bit_tan = [dF/du_dot, dT/dF dF/du_dot,
    dT/d theta_x_dot]. When want_parts, w.pnew[F_*] receives the modal forces of the wall
    damping, of the friction, of the bit, the elastic wall force at (x, xd) and its discrete
    gradient. w.dg receives the bit force and torque and velocities, the number of nodes in
    contact, the largest radial displacement, the wall potential energy and the summed
    friction torque.
    """
    gap = ops.gap
    dgrad = scheme == WALL_DISCRETE_GRADIENT
    # the arrays the per-node phases need, in small groups: a call binds every array of the groups
    # it takes (a reference count each), so they do not take ops, st or w whole
    rows = (ops.nd_v_mat, ops.nd_v_cols, ops.nd_w_mat, ops.nd_w_cols, ops.nd_tx_mat, ops.nd_tx_cols)
    nodes = (w.dnew, w.vnew, w.wnew, st.delta, st.xv, st.xw, st.eta)
    law = (ops.k1, ops.k2, ops.cfs, gap, ops.omega, ops.mufs, ops.rbh, ops.epsf, ops.fsign)
    dnew, cand, delta0, pnew, tan_coef = w.dnew, w.cand, st.delta, w.pnew, w.tan_coef
    if screen != SCREEN_CANDIDATES:
        dnew[:] = -gap
    if want_parts:
        pnew[:, :] = 0.0
    norms, ref = (ops.nd_v_norm, ops.nd_w_norm), (st.r_ref, st.eta_ref, st.engaged)
    if screen == SCREEN_CANDIDATES:
        ncand, maxr = _screened_blocks(x, rows, nodes, law, norms, w.screen_blk, ops.contact_nodes, ref, cand)
    elif screen == SCREEN_NODES:
        ncand, maxr = _screened_candidates(x, rows, nodes, law, norms, ops.contact_nodes, ref, cand)
    else:
        ncand, maxr = _all_candidates(x, ops, w)
    ncont = 0
    ntan = 0
    uwall = 0.0
    tfric = 0.0
    for j in range(ncand):
        i = cand[j]
        d = dnew[i]
        r = d + gap
        if r > maxr:
            maxr = r
        stepping = dgrad and (d > 0.0 or delta0[i] > 0.0)  # the discrete gradient acts over this step
        if d <= 0.0 and not stepping:
            continue
        uw, tq = _contact_node(i, xd, rows, nodes, law, F, pnew, dgrad, want_parts, tan_coef[ntan])
        if d > 0.0:
            uwall += uw
            tfric += tq
            ncont += 1
        if want_tangent:
            w.tan_nodes[ntan] = i
            ntan += 1
    gyroscopic_force(xd, w.gyro_T, ops.nd_tx_cols, ops.nd_ty_cols, ops.nd_tz_cols, F, w.gyro_h)
    bit_rock_force(xd, ops.bit_u, ops.bit_tx, (ops.v0, ops.omega, ops.gbr, ops.abr, ops.biteps, ops.bitreg, ops.mubr),
                   F, pnew, w.bit_tan, w.dg, want_parts)
    dg = w.dg
    dg[D_NCONT] = ncont
    dg[D_NTAN] = ntan
    dg[D_MAXR] = maxr
    dg[D_UWALL] = uwall
    dg[D_TFRIC] = tfric


@jinline
def _screened_candidates(x, rows, nodes, law, norms, contact_nodes, ref, cand):
    """The contact nodes that can touch the wall: |r(x) - r_ref| <= |P_v[i]| |x_v - eta_ref_v| +
    |P_w[i]| |x_w - eta_ref_w| (Cauchy-Schwarz on its rows), so a node whose bound stays below the
    gap gets that bound minus the gap as its (conservative, <= 0) indentation and no force; nodes
    engaged in an episode or in contact at the start of the step are always evaluated. Returns
    (number of candidates in cand, largest bound of the nodes left out)."""
    dnew, delta0 = nodes[0], nodes[3]
    nv_norm, nw_norm = norms
    r_ref, eta_ref, engaged = ref
    gap = law[3]
    dv = _col_distance(x, eta_ref, rows[1])
    dw = _col_distance(x, eta_ref, rows[3])
    ncand = 0
    maxr = 0.0
    for j in range(contact_nodes.size):
        i = contact_nodes[j]
        bound = _node_bound(r_ref[i], nv_norm[i], nw_norm[i], dv, dw)
        if bound > gap or engaged[i] or delta0[i] > 0.0:
            _evaluate_node(i, x, rows, nodes, gap)
            cand[ncand] = i
            ncand += 1
        else:
            dnew[i] = bound - gap
            if bound > maxr:
                maxr = bound
    return ncand, maxr


@jinline
def _screened_blocks(x, rows, nodes, law, norms, blk, contact_nodes, ref, cand):
    """The candidates of `_screened_candidates` (the same nodes, in the same order), by blocks of
    SCREEN_BLOCK contact nodes, for a Newton iteration: the indentations of the other nodes are not
    written. A block whose bound (the largest reference radius and row norms of its nodes, blk from
    `screen_blocks` and `screen_block_norms`) stays below the gap holds no node whose own bound exceeds it: the bound's sums
    and products of non-negative terms are monotone in each term, in floating point too. Of such a
    block only the nodes always evaluated are, and a block without any is skipped. Returns (number
    of candidates in cand, 0.0)."""
    delta0 = nodes[3]
    nv_norm, nw_norm = norms
    r_ref, eta_ref, engaged = ref
    gap = law[3]
    dv = _col_distance(x, eta_ref, rows[1])
    dw = _col_distance(x, eta_ref, rows[3])
    n = contact_nodes.size
    ncand = 0
    for b in range(blk.shape[1]):
        near = _node_bound(blk[SB_R, b], blk[SB_NV, b], blk[SB_NW, b], dv, dw) > gap
        if not near and blk[SB_KEEP, b] == 0.0:
            continue
        for j in range(b * SCREEN_BLOCK, min((b + 1) * SCREEN_BLOCK, n)):
            i = contact_nodes[j]
            if (engaged[i] or delta0[i] > 0.0) or (near and _node_bound(r_ref[i], nv_norm[i], nw_norm[i], dv, dw) > gap):
                _evaluate_node(i, x, rows, nodes, gap)
                cand[ncand] = i
                ncand += 1
    return ncand, 0.0


@jinline
def _node_bound(r, nv, nw, dv, dw):
    """The screening bound r + |P_v| dv + |P_w| dw of a node (or of a block, from its largest terms):
    one expression for both screenings, so that they round alike."""
    return r + nv * dv + nw * dw


@jinline
def _evaluate_node(i, x, rows, nodes, gap):
    """The exact v, w and indentation of node i at x, into nodes (dnew, vnew, wnew)."""
    v, wv = _val2(rows[0], rows[1], rows[2], rows[3], x, i)
    nodes[0][i] = math.sqrt(v * v + wv * wv) - gap
    nodes[1][i] = v
    nodes[2][i] = wv


@jcall
def lookahead_indentations(dt, st, ops, cfg, w):
    """The candidates of the onset look-ahead (`control.onset_ahead`) and their indentations at the
    predicted end of the step, x = xp + beta dt^2 etadd (the Newton iteration's first iterate), into
    w.x, w.cand and w.dnew (scratch of the first iteration, which writes them again).

    The near-wall screening of a Newton iteration (`_screened_blocks`, `_node_bound`: the blocks of
    the state's reference radii and row norms), with the wall moved in by the margin: the nodes out of
    the wall now (delta <= 0) whose bound exceeds gap - onset_margin, evaluated exactly; a node left
    out has r <= its bound <= gap - margin at x, so its predicted indentation is at most -margin, as
    `onset_ahead` requires. Returns the number of candidates."""
    x = w.x
    b2 = cfg.beta * dt * dt
    for k in range(x.size):
        x[k] = w.xp[k] + b2 * w.a[k]
    rows = (ops.nd_v_mat, ops.nd_v_cols, ops.nd_w_mat, ops.nd_w_cols)
    nodes = (w.dnew, w.vnew, w.wnew)
    reach = ops.gap - cfg.onset_margin
    dv = _col_distance(x, st.eta_ref, ops.nd_v_cols)
    dw = _col_distance(x, st.eta_ref, ops.nd_w_cols)
    blk, cn, r_ref, delta = w.screen_blk, ops.contact_nodes, st.r_ref, st.delta
    nv_norm, nw_norm = ops.nd_v_norm, ops.nd_w_norm
    n = cn.size
    ncand = 0
    for b in range(blk.shape[1]):
        if not _node_bound(blk[SB_R, b], blk[SB_NV, b], blk[SB_NW, b], dv, dw) > reach:
            continue
        for j in range(b * SCREEN_BLOCK, min((b + 1) * SCREEN_BLOCK, n)):
            i = cn[j]
            if delta[i] <= 0.0 and _node_bound(r_ref[i], nv_norm[i], nw_norm[i], dv, dw) > reach:
                _evaluate_node(i, x, rows, nodes, ops.gap)
                w.cand[ncand] = i
                ncand += 1
    return ncand


@jcompile
def screen_block_norms(contact_nodes, norms, blk):
    """The constant rows of the screening blocks (`_screened_blocks`): for each block of SCREEN_BLOCK
    contact nodes, the largest row norms (norms: |P_v[i]|, |P_w[i]|) of its nodes, into blk[SB_NV],
    blk[SB_NW]. Made once per call, with the work arrays (`newmark._new_work`)."""
    nv_norm, nw_norm = norms
    n = contact_nodes.size
    for b in range(blk.shape[1]):
        nvm = nwm = 0.0
        for j in range(b * SCREEN_BLOCK, min((b + 1) * SCREEN_BLOCK, n)):
            i = contact_nodes[j]
            nvm = max(nvm, nv_norm[i])
            nwm = max(nwm, nw_norm[i])
        blk[SB_NV, b] = nvm
        blk[SB_NW, b] = nwm


@jcompile
def screen_blocks(contact_nodes, r_ref, engaged, delta, blk):
    """The rows of the screening blocks that follow the state: for each block of SCREEN_BLOCK contact
    nodes, the largest reference radius r_ref of its nodes, and how many of them are always evaluated
    (engaged in an episode, or in contact: delta > 0), into blk[SB_R], blk[SB_KEEP] (the row norms:
    `screen_block_norms`). Made again whenever one of them changes: at the start of a call and after
    every accepted step (`newmark.advance`)."""
    n = contact_nodes.size
    for b in range(blk.shape[1]):
        rm = keep = 0.0
        for j in range(b * SCREEN_BLOCK, min((b + 1) * SCREEN_BLOCK, n)):
            i = contact_nodes[j]
            rm = max(rm, r_ref[i])
            if engaged[i] or delta[i] > 0.0:
                keep += 1.0
        blk[SB_R, b] = rm
        blk[SB_KEEP, b] = keep


@jcompile
def _all_candidates(x, ops, w):
    """Every contact node, evaluated (v, w at every node: AXPY over the mode columns of the
    transposed rows, which vectorises). Returns (number of candidates, 0.0)."""
    v_all = _values(ops.nd_v_matT, ops.nd_v_cols, x)
    w_all = _values(ops.nd_w_matT, ops.nd_w_cols, x)
    ncand = 0
    for j in range(ops.contact_nodes.size):
        i = ops.contact_nodes[j]
        w.dnew[i] = math.sqrt(v_all[i] * v_all[i] + w_all[i] * w_all[i]) - ops.gap
        w.vnew[i] = v_all[i]
        w.wnew[i] = w_all[i]
        w.cand[ncand] = i
        ncand += 1
    return ncand, 0.0


@jinline
def _contact_node(i, xd, rows, nodes, law, F, pnew, dgrad, want_parts, t):
    """Wall and friction forces of node i into F (and pnew); its tangent row into t. Returns
    (wall potential, friction torque) of the node (zero when it is not in contact).

    rows: the v, w, theta_x node rows (matrix, columns each); nodes: indentation, v and w of the
    nodes at the end of the step, then at its start, and the state there; law: k1, k2, c_fs, gap,
    Omega, mu_fs, R_bh, friction eps and sign."""
    dnew, vnew, wnew, delta0 = nodes[0], nodes[1], nodes[2], nodes[3]
    d = dnew[i]
    r = d + law[3]
    nv, nw = vnew[i] / r, wnew[i] / r
    kvv = kww = kvw = kwv = 0.0
    if dgrad and (d > 0.0 or delta0[i] > 0.0):
        kvv, kww, kvw, kwv = wall_gradient(i, rows, nodes, law, F, pnew, want_parts)
    cd = tq = dtq_dtxd = c0 = uw = 0.0
    if d > 0.0:
        fm, kd, cd, fr, kr, uw = wall_endpoint(i, xd, rows, nodes, law, F, pnew, dgrad, want_parts)
        tq, dtq_dtxd, c0 = friction_node(i, xd, fm, kd, rows, law, F, pnew, want_parts)
        # radial stiffness kr n n^T + (fr / r)(I - n n^T)
        kvv += kr * nv * nv + fr / r * (1.0 - nv * nv)
        kww += kr * nw * nw + fr / r * (1.0 - nw * nw)
        kvw += (kr - fr / r) * nv * nw
        kwv += (kr - fr / r) * nv * nw
    # stiffness -dF/d(v, w), radial damping cd n n^T, friction: d tq / d txd and d tq / d(v, w)
    # through fm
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
    return uw, tq


@jinline
def wall_gradient(i, rows, nodes, law, F, pnew, want_parts):
    """Twice the discrete gradient of the wall potential over the step, at node i, into F.

    The node at the start of the step: kept when it was in contact then; otherwise from the
    start state (its stored indentation may be a screening bound). Returns its tangent
    -2 d(G)/dX1 = 2 D g I + 2 (D' g - D g^2)(X0 + X1) n1^T (not symmetric) as (kvv, kww, kvw, kwv)."""
    Pv, cv, Pw, cw = rows[0], rows[1], rows[2], rows[3]
    dnew, vnew, wnew, delta0, xv0, xw0, eta0 = nodes
    k1, k2, gap = law[0], law[1], law[3]
    v, wv, d = vnew[i], wnew[i], dnew[i]
    r = d + gap
    nv, nw = v / r, wv / r
    if delta0[i] > 0.0:
        a0, v0, w0 = delta0[i], xv0[i], xw0[i]
    else:
        v0, w0 = _val2(Pv, cv, Pw, cw, eta0, i)
        a0 = math.sqrt(v0 * v0 + w0 * w0) - gap
    dd_, ddd = wall_divided_difference(a0, d, k1, k2)
    if dd_ == 0.0 and ddd == 0.0:
        return 0.0, 0.0, 0.0, 0.0
    g = 1.0 / (r + a0 + gap)
    sv = v0 + v
    sw = w0 + wv
    _add(F, Pv, cv, i, -2.0 * dd_ * g * sv)
    _add(F, Pw, cw, i, -2.0 * dd_ * g * sw)
    if want_parts:
        _add(pnew[F_WALL_DG], Pv, cv, i, -dd_ * g * sv)
        _add(pnew[F_WALL_DG], Pw, cw, i, -dd_ * g * sw)
    b = 2.0 * (ddd * g - dd_ * g * g)
    return 2.0 * dd_ * g + b * sv * nv, 2.0 * dd_ * g + b * sw * nw, b * sv * nw, b * sw * nv


@jinline
def wall_endpoint(i, xd, rows, nodes, law, F, pnew, dgrad, want_parts):
    """The Hunt-Crossley force of node i (in contact) at the end of the step into F: all of it,
    or, with the discrete gradient, its dissipative part. Returns (fm, kd, cd, fr, kr, potential):
    the normal force and its derivatives, the radial force applied here and its stiffness."""
    Pv, cv, Pw, cw = rows[0], rows[1], rows[2], rows[3]
    dnew, vnew, wnew = nodes[0], nodes[1], nodes[2]
    k1, k2, cfs, gap = law[0], law[1], law[2], law[3]
    d = dnew[i]
    r = d + gap
    nv, nw = vnew[i] / r, wnew[i] / r
    vd, wd = _val2(Pv, cv, Pw, cw, xd, i)
    fm, kd, cd, fe, ke = hunt_crossley(d, nv * vd + nw * wd, k1, k2, cfs)
    fr, kr = (fm - fe, kd - ke) if dgrad else (fm, kd)  # the radial force at the end point
    _add(F, Pv, cv, i, -fr * nv)
    _add(F, Pw, cw, i, -fr * nw)
    if want_parts:
        fdm = fm - fe  # the damping part of the radial force (with the no-adhesion clip)
        _add(pnew[F_WALL_DISS], Pv, cv, i, -fdm * nv)
        _add(pnew[F_WALL_DISS], Pw, cw, i, -fdm * nw)
        _add(pnew[F_WALL_EL], Pv, cv, i, -fe * nv)
        _add(pnew[F_WALL_EL], Pw, cw, i, -fe * nw)
    return fm, kd, cd, fr, kr, wall_potential(d, k1, k2)


@jinline
def friction_node(i, xd, fm, kd, rows, law, F, pnew, want_parts):
    """Torsional friction of node i under the normal force fm (dfm/dd = kd) into F. Returns
    (torque, d torque / d txd, -d torque / d fm * kd)."""
    Ptx, ctx = rows[4], rows[5]
    txd = law[4] + _val(Ptx, ctx, xd, i)
    tq, dtq_dtxd, dtq_dfm = friction_torque(fm, txd, law[5], law[6], law[7], law[8])
    _add(F, Ptx, ctx, i, tq)
    if want_parts:
        _add(pnew[F_FRIC], Ptx, ctx, i, tq)
    return tq, dtq_dtxd, -dtq_dfm * kd


@jcall
def gyroscopic_force(xd, GT, ctx, cty, ctz, F, M):
    """Non-linear gyroscopic part: spin beyond Omega (lumped rotary inertia), in modal-tensor form
    (F_ty[k] = -G[k, a, b] txd_a tzd_b, F_tz[b] = G[k, a, b] txd_a tyd_k); it does no work.

    GT: the tensor as planes (`gyroscopic_planes`), GT[a, k * ntz + b] = G[k, a, b], so that
    M[k, b] = sum_a G[k, a, b] txd_a runs over whole contiguous planes (it vectorises); ctx, cty,
    ctz: the mode columns of the theta_x, theta_y, theta_z node rows; M: work (nty * ntz). An empty
    tensor (no lumped rotary inertia) is no force, whatever the node rows."""
    ntx, nkb = GT.shape
    nty, ntz = cty.size, ctz.size
    if not (ntx and nkb):
        return
    for kb in range(nkb):
        M[kb] = 0.0
    for a_ in range(ntx):
        e = xd[ctx[a_]]
        for kb in range(nkb):
            M[kb] += GT[a_, kb] * e
    for k in range(nty):
        row = k * ntz
        s = 0.0
        for b in range(ntz):
            s += M[row + b] * xd[ctz[b]]
        F[cty[k]] -= s
        tk = xd[cty[k]]
        for b in range(ntz):
            F[ctz[b]] += M[row + b] * tk


@jcompile
def gyroscopic_planes(G, ctx, cty, ctz):
    """The gyroscopic tensor G (nty, ntx, ntz) as ntx planes: GT[a, k * ntz + b] = G[k, a, b]
    (`gyroscopic_force`); ctx, cty, ctz: the mode columns the tensor's axes must match."""
    nty, ntx, ntz = G.shape
    if G.size and (ntx != ctx.size or nty != cty.size or ntz != ctz.size):
        raise ValueError("gyro_G does not match the theta_x, theta_y, theta_z mode columns of the node rows")
    return planes(G)


@jcall
def bit_rock_force(xd, bit_u, bit_tx, bit, F, pnew, bit_tan, dg, want_parts):
    """Bit-rock force and torque at x = L into F (and pnew[F_BIT]); tangents into bit_tan, force,
    torque and velocities into dg. bit_u, bit_tx: the rows of u and theta_x at the bit; bit: V0,
    Omega, Gamma_BR, alpha_BR, the velocity blend eps, the regularisation code, mu_BR l."""
    v0, omega, gbr, abr, biteps, bitreg, mubr = bit
    ud, txb = _dot2(bit_u, bit_tx, xd)
    ud += v0
    txb += omega
    fbr, dfbr = bit_force(ud, gbr, abr, biteps)
    xi, dxi = bit_regularisation(txb, int(bitreg))
    tbr, dtb_df, dtb_dw = bit_torque(fbr, xi, dxi, mubr)
    for k in range(F.size):
        F[k] += bit_u[k] * fbr + bit_tx[k] * tbr
    if want_parts:
        for k in range(F.size):
            pnew[F_BIT, k] = bit_u[k] * fbr + bit_tx[k] * tbr
    bit_tan[0] = dfbr
    bit_tan[1] = dtb_df * dfbr
    bit_tan[2] = dtb_dw
    dg[D_FBR] = fbr
    dg[D_TBR] = tbr
    dg[D_UDBIT] = ud
    dg[D_TXDBIT] = txb
