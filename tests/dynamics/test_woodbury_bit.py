"""The kernel's Newton increment with the local tangents (`phases.woodbury`: the Woodbury update summed
over the non-zero rows of U, the bit's part cached per inverse of the iteration matrix, an LU of M of
its own; the dense inverse beyond `WOODBURY_NODES` nodes in contact) solves (A + U S U^T) da = r, with
A, U and S built here from the operators by dense NumPy: for every rank from the bit alone to the
dense fallback, for inverses met again, evicted from the cache and dropped by a new geometric tangent."""

from __future__ import annotations

import numba
import numpy as np

import uqdrill
from uqdrill.physics.integrate import contract as kc
from uqdrill.physics.integrate import newmark as nk
from uqdrill.physics.integrate.phases import cachekey, solve, woodbury
from uqdrill.physics.integrate.solver import SolverSettings, _initial_state, kernel_operators, kernel_settings
from uqdrill.physics.simulation import Drillstring

if cachekey.LINKING:  # the harness calls functions for compiled callers only: an entry links them
    from uqdrill.physics.integrate.phases.linking import EntryCompiler

    _njit = numba.njit(pipeline_class=EntryCompiler)
else:
    _njit = numba.njit


@_njit
def _increments(dts, refresh, kicks, ntans, nodes, coefs, bit_tans, res, st, ops, cfg, w):
    """For each case j: the iteration matrix for dts[j] (the geometric tangent refreshed first at the
    state eta + kicks[j] when refresh[j]), the update for the ntans[j] nodes nodes[j] with tangents
    coefs[j] and the bit's bit_tans[j], and the increment of the residual res[j]; also the KG of each
    case and the rank `factor` returned."""
    n, m = dts.size, st.eta.size
    da, KG, ranks = np.zeros((n, m)), np.zeros((n, m, m)), np.zeros(n, dtype=np.int64)
    for j in range(n):
        if refresh[j]:
            for k in range(m):
                st.eta[k] += kicks[j, k]
            st.si[kc.I_GEOAGE] = cfg.geo_every
        solve.iteration_matrix(dts[j], st, ops, cfg, w)
        w.dg[kc.D_NTAN] = ntans[j]
        for q in range(ntans[j]):
            w.tan_nodes[q] = nodes[j, q]
            for k in range(10):
                w.tan_coef[q, k] = coefs[j, q, k]
        for k in range(3):
            w.bit_tan[k] = bit_tans[j, k]
        rank = woodbury.factor(dts[j], st, ops, cfg, w)
        Ainv = w.inv_full if rank == -1 else w.inv_store[w.inv_at[1]]
        for k in range(m):
            w.r[k] = res[j, k]
            w.a[k] = 0.0
        solve.newton_increment(Ainv, rank, ops, w)
        for k in range(m):
            da[j, k] = -w.a[k]
            for l in range(m):
                KG[j, k, l] = st.KG[k, l]
        ranks[j] = rank
    return da, KG, ranks


def _dense(ops, m, dt, beta, gam, nodes, coef, bt):
    """U, S of the local tangents from the operators, dense (the layout of `phases.woodbury`: the bit's
    columns u, theta_x, then v, w, theta_x of each node)."""
    def row(mat, cols, i):
        u = np.zeros(m)
        u[cols] = mat[i]
        return u

    cols = [ops.bit_u, ops.bit_tx]
    for i in nodes:
        cols += [row(ops.nd_v_mat, ops.nd_v_cols, i), row(ops.nd_w_mat, ops.nd_w_cols, i),
                 row(ops.nd_tx_mat, ops.nd_tx_cols, i)]
    U = np.column_stack(cols)
    g, b2 = gam * dt, beta * dt * dt
    S = np.zeros((U.shape[1], U.shape[1]))
    S[0, 0], S[1, 0], S[1, 1] = -g * bt[0], -g * bt[1], -g * bt[2]
    for j, t in enumerate(coef):
        c = 2 + 3 * j
        S[c:c + 3, c:c + 3] = [[b2 * t[0] + g * t[3], b2 * t[2] + g * t[5], 0.0],
                               [b2 * t[9] + g * t[5], b2 * t[1] + g * t[4], 0.0],
                               [b2 * t[7], b2 * t[8], g * t[6]]]
    return U, S


def test_the_increment_solves_the_iteration_matrix_with_the_local_tangents():
    p = uqdrill.Parameters.preset("enoc2014")
    d = Drillstring(p, 30)
    ops = kernel_operators(d.ops, p)
    settings = SolverSettings(geometric_tangent_every=1000)
    cfg = kernel_settings(settings, 1.0, 5e-4)
    rng = np.random.default_rng(3)
    m = d.ops.m
    st = _initial_state(d.ops, settings, 1e-3 * rng.standard_normal(m), None)
    nk.initialise(st, ops, cfg)
    w = nk.new_work(st, ops)
    # more step sizes than cached inverses (slots evicted and made again), some met again, the geometric
    # tangent refreshed at new states in between (every inverse dropped), and ranks from the bit alone to
    # more nodes in contact than the update takes (the dense inverse)
    sizes = 2.5e-3 / 2.0 ** np.arange(solve.N_INV_CACHE + 3)
    dts = np.concatenate([sizes, sizes[::-1], sizes[:3], sizes[-2:], sizes[::2], sizes[5:]])
    n = dts.size
    refresh = np.zeros(n, dtype=np.bool_)
    refresh[[sizes.size + 4, 2 * sizes.size + 2, n - 3]] = True
    kicks = 1e-3 * rng.standard_normal((n, m))
    nmax = kc.WOODBURY_NODES + 3
    ntans = np.array([(0, 1, 2, 5, kc.WOODBURY_NODES, kc.WOODBURY_NODES + 1, nmax)[j % 7] for j in range(n)])
    nodes = np.array([np.sort(rng.choice(ops.contact_nodes, nmax, replace=False)) for _ in range(n)])
    # wall stiffness and damping scales of a Hunt-Crossley contact and its friction, asymmetric (S is not)
    coefs = rng.uniform(0.2, 1.0, (n, nmax, 10)) * np.array([1e7, 1e7, 3e6, 1e3, 1e3, 3e2, 1e2, 1e5, 1e5, 2e6])
    bit_tans = rng.standard_normal((n, 3)) * np.array([1e5, 1e4, 1e3])
    for j in range(n):  # scaled so that the update is of the size of A (about I)
        U, S = _dense(ops, m, dts[j], cfg.beta, cfg.gamma, nodes[j, :ntans[j]], coefs[j, :ntans[j]], bit_tans[j])
        f = np.sqrt(m) / np.linalg.norm(U @ S @ U.T)
        coefs[j] *= f
        bit_tans[j] *= f
    res = rng.standard_normal((n, m))
    da, KG, ranks = _increments(dts, refresh, kicks, ntans, nodes, coefs, bit_tans, res, st, ops, cfg, w)
    assert st.si[kc.I_GEOTAN] == 3 and st.si[kc.I_REFRESH] > solve.N_INV_CACHE + 3
    expected_ranks = np.where(ntans > kc.WOODBURY_NODES, -1, 2 + 3 * ntans)
    np.testing.assert_array_equal(ranks, expected_ranks)
    D = ops.c * np.eye(m) + ops.omega * ops.Gr
    for j in range(n):
        dt = dts[j]
        A = np.eye(m) + cfg.gamma * dt * D + cfg.beta * dt * dt * (ops.Kr + KG[j])
        U, S = _dense(ops, m, dt, cfg.beta, cfg.gamma, nodes[j, :ntans[j]], coefs[j, :ntans[j]], bit_tans[j])
        B = A + U @ S @ U.T
        want = np.linalg.solve(B, res[j])
        assert np.linalg.norm(U @ S @ U.T) > 0.2 * np.linalg.norm(A)  # the update matters
        err = np.linalg.norm(da[j] - want) / np.linalg.norm(want)
        assert err < 1e-14 * np.linalg.cond(B), (j, ntans[j], err, np.linalg.cond(B))


def test_the_lu_of_m_solves_it_and_refuses_an_exact_zero_pivot():
    """`woodbury._lu` (partial pivoting, in place) and `_lu_solve` solve M x = b as a dense solve does, on
    the leading r x r block of a larger work array; an exactly singular M (a zero pivot) is refused, which
    `woodbury.factor` reports as a diverging state (-2), as the twin does when it cannot invert M."""
    rng = np.random.default_rng(5)
    r = 7
    M = rng.standard_normal((r, r)) + 0.1 * np.eye(r)
    b = rng.standard_normal(r)
    work, piv, x = np.zeros((r + 3, r + 3)), np.zeros(r + 3, dtype=np.int64), np.zeros(r + 3)
    work[:r, :r], x[:r] = M, b
    assert woodbury._lu(work, r, piv)
    woodbury._lu_solve(work, r, piv, x)
    np.testing.assert_allclose(x[:r], np.linalg.solve(M, b), rtol=1e-10, atol=1e-12)
    singular = M.copy()
    singular[:, 2] = 0.0  # a zero column: every pivot candidate of that step is exactly zero
    work[:r, :r] = singular
    assert not woodbury._lu(work, r, piv)
    with np.testing.assert_raises(np.linalg.LinAlgError):  # what the twin's inverse of such an M does
        np.linalg.inv(singular)


def test_the_twin_treats_a_singular_m_as_the_kernel_does(monkeypatch):
    """When the Woodbury matrix M cannot be inverted, the twin stops the iteration as a diverging state (the
    step halved down to dt_min, then the realisation fails as non-finite, with its time), as the kernel does
    for a zero pivot of its LU (`woodbury.factor` returns -2): no LinAlgError escapes as 'not invertible'.
    Every M is made singular here (np.linalg.inv refuses every matrix but the m x m iteration matrix)."""
    from uqdrill.physics.integrate.solver import SimulationError, integrate

    p = uqdrill.Parameters.preset("enoc2014")
    d = Drillstring(p, 10)
    m, inv = d.ops.m, np.linalg.inv

    def refusing(a):
        if a.shape != (m, m):
            raise np.linalg.LinAlgError("Singular matrix")
        return inv(a)

    monkeypatch.setattr(np.linalg, "inv", refusing)
    t = np.arange(0, 0.002 + 1e-12, 1e-3)
    try:
        integrate(d.ops, p, SolverSettings(dt_min=1e-6), t[-1], t, kernel="numpy")
    except SimulationError as exc:
        assert "non-finite" in str(exc) and exc.time == 0.0, str(exc)
        assert "not invertible" not in str(exc) and exc.__cause__ is None, str(exc)
    else:
        raise AssertionError("the run with every M singular did not fail")
