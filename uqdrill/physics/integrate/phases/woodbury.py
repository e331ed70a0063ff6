"""The low-rank (Woodbury) update of the iteration matrix by the local tangents, without allocations.

The local forces (wall, friction, bit) have the tangent gamma dt CT + beta dt^2 KT = U S U^T of rank
r = 2 + 3 ncont: the columns of U are the bit's rows of u and theta_x
(dense) and, for each node in contact, its rows of v, w and theta_x (non-zero only on the mode
columns of their row block, `rom.operators.RowBlock`); S is block diagonal (the bit's 2 x 2 block,
a 3 x 3 block per node). With Z = A^-1 U,

    (A + U S U^T)^-1 r = y - Z S M^-1 U^T y,   y = A^-1 r,   M = I + U^T Z S.

`factor` forms Z (as its transpose, rows Z^T[c] = sum_k U[k, c] A^-T[k]: each a sum of the rows of A^-T
at the column's modes, not a product with the dense U), M and its LU factors, into the work arrays of
`contract.Work` (`wb_*`); `correct` applies the update to y at every iteration. Sums over the
non-zero entries of U only: a node's column costs its row block's width (17 of 57 modes for v and
w), not m. The bit's rows of Z^T are made once per cached inverse (`bit_products`), as they do not
change while the inverse holds.

More than `contract.WOODBURY_NODES` nodes in contact (a rank where the update costs about what an
inverse does): the matrix A + U S U^T is formed and inverted instead (`dense_update`, into
w.inv_full), as when the whole string lies on the wall.

The NumPy twin (`reference.newton_solve`) forms the same update with dense U, S and `np.linalg.inv`.
"""

from __future__ import annotations

import math

import numpy as np

from ..contract import D_NTAN, WOODBURY_NODES
from .jit import jcall, jcompile, jinline
from .rows import _copy2, _invert_into


@jinline
def _block(c):
    """(first column, size) of the block of S holding column c: the bit's 2 x 2, a node's 3 x 3."""
    if c < 2:
        return 0, 2
    return c - (c - 2) % 3, 3


@jcall
def _u_dot(vals, idx, vec):
    """U[:, c] . vec for a column c of U given by its non-zero entries (vals, idx: `columns`)."""
    s = 0.0
    for k in range(idx.size):
        s += vals[k] * vec[idx[k]]
    return s


@jinline
def _g_row(vals, idx, Z, r, g):
    """g[:r] = (U^T Z)[a] = sum_k U[k, a] Z[k, :r], over the non-zero entries (vals, idx) of U's column a
    (the rows of Z contiguous: the sums run along them)."""
    for b in range(r):
        g[b] = 0.0
    for k in range(idx.size):
        f = vals[k]
        zk = Z[idx[k]]
        for b in range(r):
            g[b] += f * zk[b]


@jcall
def _z_row(vals, idx, AinvT, out):
    """out = sum_k vals[k] A^-T[idx[k]]: the row of Z^T of a column of U (its non-zero entries vals on
    the modes idx)."""
    for l in range(out.size):
        out[l] = 0.0
    for k in range(idx.size):
        f = vals[k]
        row = AinvT[idx[k]]
        for l in range(out.size):
            out[l] += f * row[l]


@jcompile
def columns(ops, vals, idx):
    """The bit's columns of U (the rows u(L), theta_x(L), dense in `Operators`) by their non-zero
    entries, into vals[:2], idx[:2] (the rest of each row: coefficient 0 on mode 0). Each row of the
    table has the width of the widest column (a node's v, w, theta_x rows: their row blocks' widths)."""
    vals[:2] = 0.0
    idx[:2] = 0
    for c in range(2):
        row = ops.bit_u if c == 0 else ops.bit_tx
        n = 0
        for k in range(row.size):
            if row[k] != 0.0:
                vals[c, n] = row[k]
                idx[c, n] = k
                n += 1


@jcompile
def bit_products(AinvT, vals, idx, ZT):
    """The bit's rows Z^T[:2] = (A^-1 U_bit)^T, for a cached inverse (vals, idx: the column table of
    `columns`)."""
    for c in range(2):
        _z_row(vals[c], idx[c], AinvT, ZT[c])


@jcall
def _s_bit(gdt, bit_tan, S):
    """The bit's columns of S within their block, S[c, q] = S[q, c] (c, q < 2; gdt = gamma dt): minus the
    bit tangent's lower triangle [d(-F)/du, d(-T)/du, d(-T)/dtheta]."""
    S[0, 0], S[0, 1], S[0, 2] = -gdt * bit_tan[0], -gdt * bit_tan[1], 0.0
    S[1, 0], S[1, 1], S[1, 2] = 0.0, -gdt * bit_tan[2], 0.0


@jcall
def _s_node(gdt, bdt2, t, S, c):
    """A node's columns c, c + 1, c + 2 of S within their block, S[c + p, q] = S[c + q, c + p], from its
    factored tangent t = [kvv, kww, kvw, cvv, cww, cvw, ctx, ktv, ktw, kwv] (`local.local_forces`)."""
    S[c, 0], S[c, 1], S[c, 2] = bdt2 * t[0] + gdt * t[3], bdt2 * t[9] + gdt * t[5], bdt2 * t[7]
    S[c + 1, 0], S[c + 1, 1], S[c + 1, 2] = bdt2 * t[2] + gdt * t[5], bdt2 * t[1] + gdt * t[4], bdt2 * t[8]
    S[c + 2, 0], S[c + 2, 1], S[c + 2, 2] = 0.0, 0.0, gdt * t[6]


@jcall
def _node_columns(i, ops, vals, idx, c):
    """Node i's columns c, c + 1, c + 2 of U (its v, w, theta_x rows) into the column table, by their
    non-zero entries (padded with coefficient 0 on mode 0)."""
    vals[c:c + 3] = 0.0
    idx[c:c + 3] = 0
    for k in range(ops.nd_v_cols.size):
        vals[c, k], idx[c, k] = ops.nd_v_mat[i, k], ops.nd_v_cols[k]
    for k in range(ops.nd_w_cols.size):
        vals[c + 1, k], idx[c + 1, k] = ops.nd_w_mat[i, k], ops.nd_w_cols[k]
    for k in range(ops.nd_tx_cols.size):
        vals[c + 2, k], idx[c + 2, k] = ops.nd_tx_mat[i, k], ops.nd_tx_cols[k]


@jcall
def factor(dt, st, ops, cfg, w):
    """The update for the local tangents of the last evaluation (with the inverse w.inv_at[1]).

    Returns its rank r (Z^T in w.wb_ZT[:r], S by columns in w.wb_S[:r], the LU factors of M in
    w.wb_M[:r, :r] with the row pivots w.wb_piv[:r]); -1 when more than WOODBURY_NODES nodes are in
    contact (`dense_update` made (A + U S U^T)^-1 in w.inv_full instead); -2 when M is not finite or
    singular (a diverging state: its contact forces are huge; the iteration stops)."""
    ntan = int(w.dg[D_NTAN])
    if ntan > WOODBURY_NODES:
        return -1 if dense_update(dt, ntan, st, ops, cfg, w) else -2
    r = 2 + 3 * ntan
    slot = w.inv_at[1]
    AinvT, ZT, M, g = w.invT_store[slot], w.wb_ZT, w.wb_M, w.wb_t[0]
    gdt, bdt2 = cfg.gamma * dt, cfg.beta * dt * dt
    _s_bit(gdt, w.bit_tan, w.wb_S)
    _copy2(w.bit_ZT[slot], ZT[:2])
    vals, idx = w.wb_vals, w.wb_idx
    for j in range(ntan):
        _s_node(gdt, bdt2, w.tan_coef[j], w.wb_S, 2 + 3 * j)
        _node_columns(w.tan_nodes[j], ops, vals, idx, 2 + 3 * j)
    for c in range(2, r):
        _z_row(vals[c], idx[c], AinvT, ZT[c])
    Z = w.wb_Z
    for c in range(r):
        for l in range(Z.shape[0]):
            Z[l, c] = ZT[c, l]
    finite = True
    for a in range(r):  # M[a] = e_a + (U^T Z)[a] S, the row (U^T Z)[a] in g
        _g_row(vals[a], idx[a], Z, r, g)
        for c in range(r):
            first, size = _block(c)
            s = 1.0 if a == c else 0.0
            for q in range(size):
                s += g[first + q] * w.wb_S[c, q]
            M[a, c] = s
            finite = finite and math.isfinite(s)
    if not (finite and _lu(M, r, w.wb_piv)):
        return -2
    return r


@jinline
def _lu(M, r, piv):
    """LU factors of M[:r, :r] in place, with partial pivoting (rows swapped, piv[k] the row taken at
    step k). False when a pivot is zero."""
    for k in range(r):
        p, big = k, abs(M[k, k])
        for i in range(k + 1, r):
            if abs(M[i, k]) > big:
                p, big = i, abs(M[i, k])
        if big == 0.0:
            return False
        piv[k] = p
        if p != k:
            for j in range(r):
                M[k, j], M[p, j] = M[p, j], M[k, j]
        for i in range(k + 1, r):
            f = M[i, k] / M[k, k]
            M[i, k] = f
            for j in range(k + 1, r):
                M[i, j] -= f * M[k, j]
    return True


@jinline
def _lu_solve(M, r, piv, x):
    """x = M^-1 x in place, from the factors of `_lu`."""
    for k in range(r):
        p = piv[k]
        if p != k:
            x[k], x[p] = x[p], x[k]
    for i in range(r):
        s = x[i]
        for j in range(i):
            s -= M[i, j] * x[j]
        x[i] = s
    for i in range(r - 1, -1, -1):
        s = x[i]
        for j in range(i + 1, r):
            s -= M[i, j] * x[j]
        x[i] = s / M[i, i]


@jcall
def correct(r, y, ops, w):
    """w.zv = Z S M^-1 U^T y for the update of rank r (`factor`): the part subtracted from y = A^-1 res."""
    t2, t3 = w.wb_t[1], w.wb_t[2]
    for a in range(r):
        t2[a] = _u_dot(w.wb_vals[a], w.wb_idx[a], y)
    _lu_solve(w.wb_M, r, w.wb_piv, t2)
    for b in range(r):
        t3[b] = 0.0
    for c in range(r):
        first, size = _block(c)
        for q in range(size):
            t3[first + q] += w.wb_S[c, q] * t2[c]
    z = w.zv
    for l in range(z.size):
        z[l] = 0.0
    for c in range(r):
        f = t3[c]
        row = w.wb_ZT[c]
        for l in range(z.size):
            z[l] += f * row[l]


@jcall
def _add_outer(B, vals, idx, S, first, size):
    """B += U_blk S_blk U_blk^T for the block of S of the columns first .. first + size - 1 of U (given
    by their non-zero entries, `columns`; S by columns within the block)."""
    n = idx.shape[1]
    for c in range(first, first + size):
        for q in range(size):
            s = S[c, q]
            if s != 0.0:
                b = first + q
                for k in range(n):
                    f = vals[b, k] * s
                    for l in range(n):
                        B[idx[b, k], idx[c, l]] += f * vals[c, l]


@jcall
def dense_update(dt, ntan, st, ops, cfg, w):
    """w.inv_full = (A + U S U^T)^-1, A = I + gamma dt D + beta dt^2 (Kr + KG), for many (ntan) nodes in
    contact, formed in w.A a block of S at a time (each node's columns in rows 2 to 4 of the column
    table). False when the matrix is not finite (a diverging state)."""
    gdt, bdt2 = cfg.gamma * dt, cfg.beta * dt * dt
    B, S, vals, idx = w.A, w.wb_S, w.wb_vals, w.wb_idx
    m = B.shape[0]
    for k in range(m):
        for l in range(m):
            B[k, l] = gdt * w.D[k, l] + bdt2 * (ops.Kr[k, l] + st.KG[k, l])
        B[k, k] += 1.0
    _s_bit(gdt, w.bit_tan, S)
    _add_outer(B, vals, idx, S, 0, 2)
    for j in range(ntan):
        _s_node(gdt, bdt2, w.tan_coef[j], S, 2)
        _node_columns(w.tan_nodes[j], ops, vals, idx, 2)
        _add_outer(B, vals, idx, S, 2, 3)
    total = 0.0
    for k in range(m):
        for l in range(m):
            total += B[k, l]
    if not math.isfinite(total):
        return False
    _invert_into(B, w.inv_full)
    return True
