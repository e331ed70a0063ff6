"""The near-wall screening of the local forces: the three modes of `phases.local.local_forces` give the
same forces and tangents, bit for bit, and the two screened ones the same candidates.

A node left out by the screening has a bound on its radius below the gap, so it has no force: the
forces of every mode are the same sums in the same order. SCREEN_CANDIDATES (a Newton iteration)
finds the candidates of SCREEN_NODES (the end of a step) by blocks of contact nodes; a block is
skipped when its bound stays below the gap, which must never drop a node whose own bound does not.
"""

from __future__ import annotations

import math

import numba
import numpy as np
import pytest

import uqdrill
from uqdrill.physics.integrate import contract as kc
from uqdrill.physics.integrate import newmark as nk
from uqdrill.physics.integrate.phases import cachekey, local
from uqdrill.physics.integrate.solver import kernel_operators
from uqdrill.physics.simulation import Drillstring

if cachekey.LINKING:  # the harness calls functions for compiled callers only: an entry links them
    from uqdrill.physics.integrate.phases.linking import EntryCompiler

    _njit = numba.njit(pipeline_class=EntryCompiler)
else:
    _njit = numba.njit


@_njit
def _forces(x, xd, ops, st, w, scheme, screen):
    F = np.zeros(x.size)
    local.screen_blocks(ops.contact_nodes, st.r_ref, st.engaged, st.delta, w.screen_blk)
    local.local_forces(x, xd, ops, st, w, F, scheme, True, False, screen)
    return F


def _distance(x, ref, cols):
    """|x[cols] - ref[cols]| summed in the order of cols, as the kernel sums it (no BLAS norm)."""
    s = 0.0
    for k in cols:
        e = float(x[k] - ref[k])
        s += e * e
    return math.sqrt(s)


def _radii(d, eta):
    return np.hypot(d.ops.nd_v.mat @ eta[d.ops.nd_v.cols], d.ops.nd_w.mat @ eta[d.ops.nd_w.cols])


@pytest.fixture(scope="module")
def model():
    p = uqdrill.Parameters.preset("enoc2014")
    d = Drillstring(p, 100)
    return p, d, kernel_operators(d.ops, p)


def _state(p, d, ops, eta_ref, rng):
    """A state at the start of a step: the screening reference eta_ref, a few nodes engaged, a few in
    contact at the start (their indentation and v, w at eta_ref)."""
    m, nn = d.ops.m, d.ops.n_nodes
    r0 = _radii(d, eta_ref)
    v0, w0 = d.ops.nd_v.mat @ eta_ref[d.ops.nd_v.cols], d.ops.nd_w.mat @ eta_ref[d.ops.nd_w.cols]
    engaged = np.zeros(nn, np.int8)
    engaged[rng.choice(ops.contact_nodes, 3, replace=False)] = 1
    delta = np.full(nn, -ops.gap)
    delta[ops.contact_nodes] = r0[ops.contact_nodes] - ops.gap
    return kc.State(
        sf=np.zeros(kc.N_SF), si=np.zeros(kc.N_SI, np.int64), eta=eta_ref.copy(), etad=np.zeros(m),
        etadd=np.zeros(m), KG=np.zeros((m, m)), accel=np.zeros(m), delta=delta, xv=v0, xw=w0, r_ref=r0,
        eta_ref=eta_ref.copy(), engaged=engaged, fparts=np.zeros((kc.N_PARTS, m)), axq=np.zeros(ops.gp_u_cols.size),
        erow=np.zeros(kc.N_E))


@pytest.mark.parametrize("scheme", [kc.WALL_TRAPEZOIDAL, kc.WALL_DISCRETE_GRADIENT])
def test_the_screening_modes_give_the_same_forces_and_candidates(model, scheme):
    p, d, ops = model
    rng = np.random.default_rng(7)
    m = d.ops.m
    # the reference: the string against the wall over its last quarter only (a least-squares fit of the
    # v rows to that profile), a few nodes in contact there
    xn = d.ops.node_x / d.ops.node_x.max()
    base = np.zeros(m)
    base[d.ops.nd_v.cols] = np.linalg.lstsq(d.ops.nd_v.mat, np.clip(4 * xn - 3, 0, None), rcond=None)[0]
    base *= 1.02 * ops.gap / _radii(d, base)[ops.contact_nodes].max()  # the reference: a few nodes in contact
    st = _state(p, d, ops, base, rng)
    w = nk.new_work(st, ops)
    assert np.any(st.delta > 0.0)
    skipped = evaluated = contacts = 0
    for scale in np.geomspace(1e-5, 0.5, 3000):  # the step's end from near the reference to far from it
        x = base + scale * np.abs(base).max() * rng.standard_normal(m)
        xd = 0.05 * rng.standard_normal(m)
        got = {}
        for screen in (kc.SCREEN_OFF, kc.SCREEN_NODES, kc.SCREEN_CANDIDATES):
            F = _forces(x, xd, ops, st, w, scheme, screen)
            ntan = int(w.dg[kc.D_NTAN])
            got[screen] = (F, w.cand.copy(), int(np.count_nonzero(F)), w.tan_nodes[:ntan].copy(),
                           w.tan_coef[:ntan].copy())
        off, nodes, cands = got[kc.SCREEN_OFF], got[kc.SCREEN_NODES], got[kc.SCREEN_CANDIDATES]
        for a in (nodes, cands):
            assert np.array_equal(a[0], off[0])  # bit for bit
            assert np.array_equal(a[3], off[3]) and np.array_equal(a[4], off[4])
        contacts += off[3].size
        # the same candidates, in the same order
        r = _radii(d, x)
        bound = st.r_ref + ops.nd_v_norm * _distance(x, base, ops.nd_v_cols) \
            + ops.nd_w_norm * _distance(x, base, ops.nd_w_cols)
        expected = [i for i in ops.contact_nodes if bound[i] > ops.gap or st.engaged[i] or st.delta[i] > 0.0]
        ncand = len(expected)
        assert list(nodes[1][:ncand]) == list(cands[1][:ncand]) == expected
        assert np.all(r[ops.contact_nodes] <= bound[ops.contact_nodes] * (1 + 1e-12))
        blk = w.screen_blk
        near = blk[kc.SB_R] + blk[kc.SB_NV] * _distance(x, base, ops.nd_v_cols) \
            + blk[kc.SB_NW] * _distance(x, base, ops.nd_w_cols) > ops.gap
        skipped += int(np.count_nonzero(~near & (blk[kc.SB_KEEP] == 0)))
        evaluated += int(np.count_nonzero(near))
    assert skipped > 0 and evaluated > 0 and contacts > 0  # both kinds of block were met, and contact


def test_a_nan_reference_radius_hides_no_candidate_of_its_block(model):
    """A node whose reference radius is NaN has a NaN bound, which the per-node screening leaves out; the
    block's bound must still be the largest of its other nodes' (numba's max(a, b) keeps a when b is NaN,
    max(b, a) would keep the NaN or lose the running maximum), so that no other node of the block is lost."""
    p, d, ops = model
    rng = np.random.default_rng(11)
    m = d.ops.m
    base = np.zeros(m)
    base[d.ops.nd_v.cols] = np.linalg.lstsq(d.ops.nd_v.mat, np.ones(d.ops.n_nodes), rcond=None)[0]
    base *= 0.999 * ops.gap / _radii(d, base)[ops.contact_nodes].max()  # every node just off the wall
    st = _state(p, d, ops, base, rng)
    st.engaged[:] = 0
    st.delta[:] = -ops.gap
    cn = ops.contact_nodes
    for first in (0, 1, kc.SCREEN_BLOCK - 1):  # the NaN first, second or last of each block
        r_ref = _radii(d, base)
        r_ref[cn[first::kc.SCREEN_BLOCK]] = np.nan
        st = st._replace(r_ref=r_ref)
        w = nk.new_work(st, ops)
        for scale in (1e-4, 1e-3, 1e-2):
            x = base + scale * np.abs(base).max() * rng.standard_normal(m)
            xd = 0.05 * rng.standard_normal(m)
            got = {}
            for screen in (kc.SCREEN_NODES, kc.SCREEN_CANDIDATES):
                F = _forces(x, xd, ops, st, w, kc.WALL_DISCRETE_GRADIENT, screen)
                got[screen] = (F, w.cand.copy())
            nodes, cands = got[kc.SCREEN_NODES], got[kc.SCREEN_CANDIDATES]
            assert np.array_equal(nodes[0], cands[0])
            bound = r_ref + ops.nd_v_norm * _distance(x, base, ops.nd_v_cols) \
                + ops.nd_w_norm * _distance(x, base, ops.nd_w_cols)
            expected = [i for i in cn if bound[i] > ops.gap]
            assert len(expected) > 0
            assert list(nodes[1][:len(expected)]) == list(cands[1][:len(expected)]) == expected
