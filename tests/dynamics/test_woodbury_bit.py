"""The Woodbury update with the bit alone (no node in contact) takes A^-1 U_bit and U_bit^T A^-1 U_bit from
the inverse cache (`phases.solve._bit_products`): for whichever inverse is in use -- a step size met again,
a new one evicting the oldest slot, the geometric tangent refreshed -- they are, bit for bit, the products
the general update forms from `low_rank_tangent` with that inverse by the same calls."""

from __future__ import annotations

import numba
import numpy as np

import uqdrill
from uqdrill.physics.integrate import contract as kc
from uqdrill.physics.integrate import newmark as nk
from uqdrill.physics.integrate.phases import cachekey, solve
from uqdrill.physics.integrate.solver import SolverSettings, _initial_state, kernel_operators, kernel_settings
from uqdrill.physics.simulation import Drillstring

if cachekey.LINKING:  # the harness calls functions for compiled callers only: an entry links them
    from uqdrill.physics.integrate.phases.linking import EntryCompiler

    _njit = numba.njit(pipeline_class=EntryCompiler)
else:
    _njit = numba.njit


@_njit
def _bit_alone(dts, refresh, kicks, st, ops, cfg, w, bit_tan):
    """For each step size dts[j] (the geometric tangent refreshed first at a new state eta + kicks[j]
    when refresh[j]): the iteration matrix, then the bit-alone update of `woodbury` (from the cache)
    and the general one formed anew from `low_rank_tangent` with the inverse in use."""
    n, m = dts.size, st.eta.size
    got, want = np.zeros((n, 2 * m + 4)), np.zeros((n, 2 * m + 4))
    for j in range(n):
        if refresh[j]:
            for k in range(m):
                st.eta[k] += kicks[j, k]
            st.si[kc.I_GEOAGE] = cfg.geo_every
        solve.iteration_matrix(dts[j], st, ops, cfg, w)
        Ainv = w.inv_store[w.inv_at[1]]
        w.dg[kc.D_NTAN] = 0.0
        for k in range(3):
            w.bit_tan[k] = bit_tan[j, k]
        lr, finite = solve.woodbury(dts[j], Ainv, ops, cfg, w)
        U, S = solve.low_rank_tangent(dts[j], cfg.beta, cfg.gamma, 0, w.tan_nodes, w.tan_coef, w.bit_tan, ops, m)
        UT = np.ascontiguousarray(U.T)
        Z = np.ascontiguousarray(np.dot(Ainv, U))
        Mm = np.dot(np.dot(UT, Z), S)
        for a in range(2):
            for b in range(2):
                Mm[a, b] = (1.0 if a == b else 0.0) + Mm[a, b]
        Minv = np.linalg.inv(Mm)
        for k in range(m):
            for c in range(2):
                got[j, 2 * k + c] = lr[2][k, c]
                want[j, 2 * k + c] = Z[k, c]
        for a in range(2):
            for b in range(2):
                got[j, 2 * m + 2 * a + b] = lr[3][a, b]
                want[j, 2 * m + 2 * a + b] = Minv[a, b]
    return got, want


def test_the_cached_bit_products_are_those_of_the_inverse_in_use():
    p = uqdrill.Parameters.preset("enoc2014")
    d = Drillstring(p, 30)
    ops = kernel_operators(d.ops, p)
    settings = SolverSettings(geometric_tangent_every=1000)
    cfg = kernel_settings(settings, 1.0, 5e-4)
    rng = np.random.default_rng(3)
    st = _initial_state(d.ops, settings, 1e-3 * rng.standard_normal(d.ops.m), None)
    nk.initialise(st, ops, cfg)
    w = nk.new_work(st, ops)
    # more step sizes than cached inverses (slots evicted and made again), some met again, and the
    # geometric tangent refreshed at new states in between (every inverse dropped)
    sizes = 2.5e-3 / 2.0 ** np.arange(solve.N_INV_CACHE + 3)
    dts = np.concatenate([sizes, sizes[::-1], sizes[:3], sizes[-2:], sizes[::2], sizes[5:]])
    refresh = np.zeros(dts.size, dtype=np.bool_)
    refresh[[sizes.size + 4, 2 * sizes.size + 2, dts.size - 3]] = True
    kicks = 1e-3 * rng.standard_normal((dts.size, d.ops.m))
    bit_tan = rng.standard_normal((dts.size, 3)) * np.array([1e5, 1e4, 1e3])
    got, want = _bit_alone(dts, refresh, kicks, st, ops, cfg, w, bit_tan)
    assert np.all(np.isfinite(want))
    assert np.array_equal(got, want)  # bit for bit
    assert st.si[kc.I_GEOTAN] == 3 and st.si[kc.I_REFRESH] > solve.N_INV_CACHE + 3
