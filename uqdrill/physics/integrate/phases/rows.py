"""Row helpers of the kernel: values of row blocks at points and projections back on the modes.

A row block is a pair (M, cols): the rows of the basis at some points (M: points x columns)
restricted to the mode columns `cols` that are non-zero there (`rom.operators.RowBlock`).
"""

from __future__ import annotations

import math

import numpy as np

from .jit import jcompile, jinline


@jcompile
def _copy(src, dst):
    """dst[:] = src for 1-d arrays of one size, as a loop: numba compiles every array-to-array slice
    assignment with its shape-mismatch message (string formatting, about 1 s of compile per shape
    signature); the kernel's shapes agree by construction."""
    for k in range(dst.shape[0]):
        dst[k] = src[k]


@jcompile
def planes(T):
    """A 3-d tensor T (n1, n2, n3) as n2 planes, P[y, x * n3 + z] = T[x, y, z] (each plane C-contiguous):
    a sum over the second axis then runs over whole planes, which vectorises (the geometric and the
    gyroscopic modal tensors)."""
    n1, n2, n3 = T.shape
    P = np.empty((n2, n1 * n3))
    for x in range(n1):
        for y in range(n2):
            for z in range(n3):
                P[y, x * n3 + z] = T[x, y, z]
    return P


@jcompile
def _copy2(src, dst):
    """`_copy` for 2-d arrays (of any layout)."""
    for i in range(dst.shape[0]):
        for j in range(dst.shape[1]):
            dst[i, j] = src[i, j]


@jcompile
def _invert_into(A, dst):
    """dst = A^-1 (the inverse allocated and freed here: callable from the functions compiled without
    reference counting)."""
    _copy2(np.linalg.inv(A), dst)


@jcompile
def _col_distance(x, ref, cols):
    """|x[cols] - ref[cols]|, summed in the order of cols."""
    s = 0.0
    for k in range(cols.size):
        e = x[cols[k]] - ref[cols[k]]
        s += e * e
    return math.sqrt(s)


@jinline
def _val2(M, cols, N, ncols, x, i):
    """(`_val` of (M, cols), `_val` of (N, ncols)) at point i: the two sums in one loop where the two
    blocks have as many columns (each summed in its own order, as `_val`: the same values, two chains
    of additions side by side instead of one after the other)."""
    if cols.size != ncols.size:
        return _val(M, cols, x, i), _val(N, ncols, x, i)
    s = 0.0
    t = 0.0
    for k in range(cols.size):
        s += M[i, k] * x[cols[k]]
        t += N[i, k] * x[ncols[k]]
    return s, t


@jcompile
def _val(M, cols, x, i):
    """Value at point i of a row block: M[i] . x[cols]."""
    s = 0.0
    for k in range(cols.size):
        s += M[i, k] * x[cols[k]]
    return s


@jcompile
def _add(F, M, cols, i, v):
    """F[cols] += v M[i]: a point force projected on the modes."""
    for k in range(cols.size):
        F[cols[k]] += M[i, k] * v


@jcompile
def _gather(x, cols):
    out = np.empty(cols.size)
    for k in range(cols.size):
        out[k] = x[cols[k]]
    return out


@jcompile
def _at_points(M, cols, x):
    """Values at all points of a row block: M @ x[cols]."""
    if cols.size == 0:
        return np.zeros(M.shape[0])
    return np.dot(M, _gather(x, cols))


@jcompile
def _values(MT, cols, x):
    """Values at all points of a row block stored transposed (MT: columns x points): MT^T x[cols]."""
    out = np.zeros(MT.shape[1])
    for k in range(cols.size):
        e = x[cols[k]]
        for i in range(out.size):
            out[i] += MT[k, i] * e
    return out


@jcompile
def _project(F, M, cols, f):
    """F[cols] += M^T f: point forces back onto the modes."""
    if cols.size:
        g = np.dot(M.T, f)
        for k in range(cols.size):
            F[cols[k]] += g[k]


@jcompile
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


@jcompile
def _dot(a, b):
    s = 0.0
    for k in range(a.size):
        s += a[k] * b[k]
    return s


@jinline
def _dot2(a, b, x):
    """(`_dot`(a, x), `_dot`(b, x)) in one loop (a and b of one size): each summed in its own order."""
    s = 0.0
    t = 0.0
    for k in range(x.size):
        s += a[k] * x[k]
        t += b[k] * x[k]
    return s, t

