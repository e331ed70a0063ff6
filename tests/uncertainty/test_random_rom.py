"""Random reduced matrices applied to the drillstring ROM (uqdrill.rom.random_reduced).

Checks the construction against what it claims to be (docs/model-uncertainty.md): the random
reduced mass and stiffness are the restriction to the basis of the rank-n modifications
M~ = M + M Phi ([M] - I) Phi^T M and K~ = K + K Phi Kr^-1 ([K] - Kr) Kr^-1 Phi^T K of the FE
operators, built here from the full FE matrices (independent of the reduced formulas); the
change of coordinates to a unit mass changes no physical quantity; the static reaction is the
load; and the random natural frequencies have the mean and dispersion that perturbation theory
of the ensemble, and an independent Wishart Monte Carlo, predict.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
import scipy.linalg as sl
from scipy import stats
from threadpoolctl import threadpool_limits

from uqdrill import Parameters
from uqdrill.fe import assemble
from uqdrill.fe.assembly import dof
from uqdrill.random_matrices import frequency_perturbation
from uqdrill.rom import Bands, reduced_basis
from uqdrill.rom.operators import build_operators, lifted_load
from uqdrill.rom.random_reduced import (
    ModelUncertainty,
    RandomMatrixError,
    apply,
    families,
    family_blocks,
    randomise,
    tracked_frequencies,
)
from uqdrill.study.sampling import realisation_rng

P = Parameters.preset("enoc2014")


@pytest.fixture(scope="module")
def rom12():
    fe = assemble(P, 12)
    rb = reduced_basis(fe, Bands())
    return fe, rb, build_operators(rb, P)


@pytest.fixture(scope="module")
def ops40():
    fe = assemble(P, 40)
    return build_operators(reduced_basis(fe, Bands()), P)


def _physical(ops, x):
    """Point values of the state x: u' and v' at the Gauss points, w and theta_x at the nodes, bit u."""
    rows = lambda b: b.mat @ x[b.cols]  # noqa: E731
    return np.concatenate([rows(ops.gp_u), rows(ops.gp_v), rows(ops.nd_w), rows(ops.nd_tx), [ops.bit_u @ x]])


def _slaving(ops, x):
    """Quasi-static axial strain c of the static axial correction and its energy, at the state x."""
    vp = ops.gp_v.mat @ x[ops.gp_v.cols]
    wp = ops.gp_w.mat @ x[ops.gp_w.cols]
    p = ops.gp_u.mat.T @ (ops.gp_EAw * 0.5 * (vp**2 + wp**2))
    return ops.gp_u.mat @ (p * ops.ax_lam_inv), 0.5 * p @ (p * ops.ax_lam_inv)


def test_random_operators_are_the_reduced_fe_operators_of_the_modified_mass_and_stiffness(rom12):
    fe, rb, ops = rom12
    r = randomise(ops, {"stiffness": 0.3, "mass": 0.3, "gravity": "random_mass"}, np.random.default_rng(4))
    o, C, K, M = r.ops, r.C, r.matrices.stiffness, r.matrices.mass
    m = ops.m
    Phi, Mf, Kf = rb.Phi, fe.M.toarray(), fe.K.toarray()
    Mt = Mf + Mf @ Phi @ (M - np.eye(m)) @ Phi.T @ Mf
    Kt = Kf + Kf @ Phi @ np.linalg.solve(rb.Kr, K - rb.Kr) @ np.linalg.solve(rb.Kr, Phi.T @ Kf)
    nodes = np.arange(fe.n_nodes)
    e_u, e_t, e_g = (np.zeros(fe.n_dof) for _ in range(3))
    e_u[dof(nodes, "u")] = 1.0
    e_t[dof(nodes, "theta_x")] = 1.0
    e_g[dof(nodes, "w")] = -P.g  # gravity "-z": the weight is the mass operator on the rigid translation
    u0, t0 = int(dof(0, "u")), int(dof(0, "theta_x"))
    close = lambda a, b: np.testing.assert_allclose(a, b, rtol=1e-9, atol=1e-9 * np.abs(b).max())  # noqa: E731
    # the reduced matrices, in the new coordinates xi (eta = C xi): unit mass, C^T [K] C
    close(C.T @ (Phi.T @ Mt @ Phi) @ C, np.eye(m))
    close(o.Kr, C.T @ (Phi.T @ Kt @ Phi) @ C)
    # the rigid motions have no stiffness in the modified operator
    assert np.abs(Kt @ e_u).max() < 1e-9 * np.abs(Kf).max() and np.abs(Kt @ e_t).max() < 1e-9 * np.abs(Kf).max()
    # the lifted motion's couplings and rigid masses, the weight, the reaction rows at x = 0
    close(o.m_lu, C.T @ Phi.T @ Mt @ e_u)
    close(o.m_lt, C.T @ Phi.T @ Mt @ e_t)
    assert o.mass_u == pytest.approx(e_u @ Mt @ e_u, rel=1e-12) and o.mass_t == pytest.approx(e_t @ Mt @ e_t, rel=1e-12)
    close(o.f_gravity, C.T @ Phi.T @ Mt @ e_g)
    # the constant load the kernel forms from them: gravity minus the damping of the lifted motion
    fconst = lifted_load(o.f_gravity, o.m_lu, o.m_lt, P.c, P.v0, P.omega, np.empty(m))
    close(fconst, C.T @ Phi.T @ (Mt @ e_g - P.c * Mt @ (P.v0 * e_u + P.omega * e_t)))
    close(o.re_Mu, C.T @ Phi.T @ Mt[u0])
    close(o.re_Mt, C.T @ Phi.T @ Mt[t0])
    close(o.re_Ku, C.T @ Phi.T @ Kt[u0])
    close(o.re_Kt, C.T @ Phi.T @ Kt[t0])
    assert o.re_lift_u == pytest.approx(Mt[u0] @ e_u, rel=1e-12) and o.re_lift_t == pytest.approx(Mt[t0] @ e_t, rel=1e-12)
    # default: gravity stays the nominal load
    r2 = randomise(ops, {"mass": 0.3}, np.random.default_rng(4))
    close(r2.C.T @ ops.f_gravity, r2.ops.f_gravity)


def test_the_change_of_coordinates_changes_no_physical_quantity(rom12):
    _, _, ops = rom12
    r = randomise(ops, {"stiffness": 0.2, "mass": 0.4}, np.random.default_rng(8))
    o, C, K, M = r.ops, r.C, r.matrices.stiffness, r.matrices.mass
    rng = np.random.default_rng(1)
    eta, etad = 1e-3 * rng.standard_normal(ops.m), rng.standard_normal(ops.m)
    xi, xid = np.linalg.solve(C, eta), np.linalg.solve(C, etad)
    np.testing.assert_allclose(_physical(o, xi), _physical(ops, eta), rtol=1e-9, atol=1e-15)
    assert 0.5 * xid @ xid == pytest.approx(0.5 * etad @ M @ etad, rel=1e-12)  # kinetic energy
    assert 0.5 * xi @ o.Kr @ xi == pytest.approx(0.5 * eta @ K @ eta, rel=1e-12)  # strain energy
    assert xid @ o.Gr @ xid == pytest.approx(0.0, abs=1e-9 * abs(etad @ etad))  # gyroscopic: no work
    # the static axial correction slaves the same strain with the same energy (nominal slaving)
    for a, b in zip(_slaving(o, xi), _slaving(ops, eta)):
        np.testing.assert_allclose(a, b, rtol=1e-9, atol=1e-20)
    # the kernel's geometric force (modal tensors of the transformed rows): same energy, and the
    # generalised force transforms as C^T F; the gyroscopic tensor force alike
    from uqdrill.integrate import newmark
    from uqdrill.integrate.solver import kernel_operators

    geo = []
    for op, x in ((ops, eta), (o, xi)):
        F, axq = np.zeros(ops.m), np.zeros(op.gp_u.cols.size)
        geo.append((newmark.geometric_force(x, kernel_operators(op, P), F, axq), F))
    assert o.geo_Tv.size and geo[1][0] == pytest.approx(geo[0][0], rel=1e-9)
    np.testing.assert_allclose(geo[1][1], C.T @ geo[0][1], rtol=1e-8, atol=1e-10 * np.abs(geo[0][1]).max())

    def gyro(op, xd):
        tx, ty, tz = xd[op.nd_tx.cols], xd[op.nd_ty.cols], xd[op.nd_tz.cols]
        F = np.zeros(ops.m)
        F[op.nd_ty.cols] -= np.einsum("kab,a,b->k", op.gyro_G, tx, tz)
        F[op.nd_tz.cols] += np.einsum("kab,a,k->b", op.gyro_G, tx, ty)
        return F

    np.testing.assert_allclose(gyro(o, xid), C.T @ gyro(ops, etad), rtol=1e-8, atol=1e-10 * np.abs(gyro(ops, etad)).max())
    # u' rows still involve the axial coordinates only; the frequencies are those of (K, M)
    np.testing.assert_array_equal(o.gp_u.cols, ops.gp_u.cols)
    np.testing.assert_allclose(np.linalg.eigvalsh(o.Kr), sl.eigh(K, M, eigvals_only=True), rtol=1e-6)
    # "off": no slaving, and no modal tensors of the corrected geometric energy
    for mu in ({"mass": 0.1, "axial_correction": "off"}, {"stiffness": 0.1, "axial_correction": "off"}):
        off = randomise(ops, mu, np.random.default_rng(0)).ops
        assert off.ax_lam_inv.size == 0 and off.geo_Tv.size == 0 and off.gyro_G.size


def test_random_stiffness_keeps_the_static_reaction_equal_to_the_load(rom12):
    """Statics with the bit force F: K eta = bit_u F; the reaction at x = 0 read from the
    reduced elastic force is the nominal model's (F, up to its truncation), whatever [K]."""
    _, _, ops = rom12
    F = -5.0e4
    ref = ops.re_Ku @ np.linalg.solve(ops.Kr, ops.bit_u * F)
    assert ref == pytest.approx(-F, rel=1e-6)  # the static correction vector carries the bit load
    for i in range(5):
        o = randomise(ops, {"stiffness": 0.5}, np.random.default_rng(i)).ops
        eta = np.linalg.solve(o.Kr, o.bit_u * F)
        assert o.re_Ku @ eta == pytest.approx(ref, rel=1e-9)
        assert abs(o.bit_u @ eta / (ops.bit_u @ np.linalg.solve(ops.Kr, ops.bit_u * F)) - 1) > 1e-4  # compliance is random


def test_germs_come_from_the_stream_one_child_per_matrix(rom12):
    _, _, ops = rom12
    a = randomise(ops, {"stiffness": 0.2}, realisation_rng(3, 7))
    b = randomise(ops, {"stiffness": 0.2, "mass": 0.1}, realisation_rng(3, 7))
    c = randomise(ops, {"stiffness": 0.2}, realisation_rng(3, 8))
    assert np.array_equal(a.matrices.germ_stiffness, b.matrices.germ_stiffness)  # independent of the mass
    assert not np.array_equal(a.matrices.germ_stiffness, c.matrices.germ_stiffness)
    assert np.array_equal(a.ops.Kr, randomise(ops, {"stiffness": 0.2}, realisation_rng(3, 7)).ops.Kr)


def test_unusable_random_matrices_raise_a_clear_error(rom12):
    _, _, ops = rom12
    bad = np.eye(ops.m)
    bad[0, 0] = -1.0
    with pytest.raises(RandomMatrixError, match="mass matrix is not positive-definite"):
        apply(ops, M=bad)
    with pytest.raises(RandomMatrixError, match="finite"):
        apply(ops, K=np.full((ops.m, ops.m), np.nan))
    with pytest.raises(ValueError, match=r"'damping'.*C = c M"):
        ModelUncertainty.from_mapping({"damping": 0.1})
    with pytest.raises(ValueError, match=r"unknown key 'stifness' \(did you mean 'stiffness'"):
        ModelUncertainty.from_mapping({"stifness": 0.1})
    with pytest.raises(ValueError, match=r"model_uncertainty\['stiffness'\] = 0\.97 is outside .*n = 52"):
        ModelUncertainty(stiffness=0.97).check_sizes(ops)


def test_germs_by_family_keep_the_families_uncoupled_and_spread_each_like_its_own_size(ops40):
    """germs="families": one SG+ germ per mode family. Entries between families stay nominal
    (zero: the straight tube keeps axial, torsional and the two bending planes apart), each
    block is an SG+ matrix of its own size (measured dispersion within 5 % of delta over 400
    draws), and the first axial and torsional frequencies spread like delta / sqrt(2 (n_f + 1))
    with n_f their family's size (within 12 %), more than with one germ for the whole matrix."""
    delta = 0.2
    blocks = family_blocks(ops40)
    assert sum(b.size for b in blocks) == ops40.m and len(blocks) == 4
    fam = families(ops40)
    lam = np.diag(ops40.Kr)
    nom = tracked_frequencies(ops40)
    dev = {i: [] for i in range(len(blocks))}
    freq = {"first_axial": [], "first_torsional": []}
    with threadpool_limits(limits=1):
        for i in range(400):
            r = randomise(ops40, {"stiffness": delta, "germs": "families"}, realisation_rng(5, i))
            K, G = r.matrices.stiffness, r.matrices.germ_stiffness
            for a, ca in enumerate(blocks):
                g = G[np.ix_(ca, ca)]
                dev[a].append(np.linalg.norm(g - np.eye(ca.size)) ** 2 / ca.size)
                for cb in blocks[a + 1:]:
                    assert not np.any(K[np.ix_(ca, cb)]) and not np.any(G[np.ix_(ca, cb)])
            if i < 300:
                f = tracked_frequencies(ops40, K)
                for k in freq:
                    freq[k].append(f[k] / nom[k])
    for a, ca in enumerate(blocks):
        assert math.sqrt(np.mean(dev[a])) == pytest.approx(delta, rel=0.05), ca.size
    for name, family in (("first_axial", "axial"), ("first_torsional", "torsional")):
        n_f = fam[family].size
        cov = np.std(freq[name], ddof=1)
        assert cov == pytest.approx(delta / math.sqrt(2 * (n_f + 1)), rel=0.12), (name, n_f)
        assert cov > 1.3 * delta / math.sqrt(2 * (lam.size + 1))
    # the admissible range is the smallest family's, and the option is checked
    n_min = min(b.size for b in blocks)
    bound = math.sqrt((n_min + 1) / (n_min + 5))
    with pytest.raises(ValueError, match=rf"n = {n_min}"):
        ModelUncertainty(stiffness=(bound + 1) / 2, germs="families").check_sizes(ops40)
    with pytest.raises(ValueError, match=r"'germs'.*choose one of \('full', 'families'\)"):
        ModelUncertainty(stiffness=0.1, germs="blocks")
    # the default is left out of the normal form (studies declared before the option keep their hash)
    assert "germs" not in ModelUncertainty(stiffness=0.1).to_dict()
    assert ModelUncertainty(stiffness=0.1, germs="families").to_dict()["germs"] == "families"


# --------------------------------------------------------------------------- random frequencies
def _sample(ops, delta, n, seed):
    nom = tracked_frequencies(ops)
    with threadpool_limits(limits=1):
        f = [tracked_frequencies(ops, randomise(ops, {"stiffness": delta}, realisation_rng(seed, i)).matrices.stiffness)
             for i in range(n)]
    return {k: np.array([x[k] for x in f]) / nom[k] for k in nom}


@pytest.fixture(scope="module")
def frequencies(ops40):
    return {0.1: _sample(ops40, 0.1, 1500, 11), 0.2: _sample(ops40, 0.2, 800, 12)}


def test_random_frequencies_follow_the_perturbation_theory_of_the_ensemble(ops40, frequencies):
    """What is compared: the sample mean of each random frequency over its nominal value, with
    the second-order perturbation theory of the eigenvalues of Lambda^(1/2) G Lambda^(1/2)
    (`uqdrill.random_matrices.frequency_perturbation`; the same spectra are compared with an
    independent Wishart Monte Carlo below). It is not 1: the first bending pair splits, lowering
    its mean at first order in delta, and every mode is pushed by the others at second order.
    Tolerance: 4 standard errors plus 2 s2 for the neglected higher orders. The CoV:
    sqrt(s2/2) = delta / sqrt(2 (n + 1)) for the non-degenerate modes."""
    lam = np.diag(ops40.Kr)
    fam = families(ops40)
    ka = int(fam["axial"][np.argmin(lam[fam["axial"]])])
    kt = int(fam["torsional"][np.argmin(lam[fam["torsional"]])])
    bend = np.concatenate([fam["bending_xy"], fam["bending_xz"]])
    pair = [int(j) for j in bend[np.argsort(lam[bend])[:2]]]
    assert lam[pair[0]] == pytest.approx(lam[pair[1]], rel=1e-9)  # the two planes: a degenerate pair
    n = lam.size
    for delta, f in frequencies.items():
        s2 = delta**2 / (n + 1)
        for name, (mean, cov) in (("first_bending", frequency_perturbation(lam, pair[0], delta, pair)),
                                  ("first_axial", frequency_perturbation(lam, ka, delta)),
                                  ("first_torsional", frequency_perturbation(lam, kt, delta))):
            x = f[name]
            se = x.std(ddof=1) / math.sqrt(x.size)
            assert abs(x.mean() - mean) < 4 * se + 2 * s2, (delta, name, x.mean(), mean, se)
            if abs(mean - 1.0) > 6 * se:  # where the theory says so, the mean is measurably not the nominal one
                assert abs(x.mean() - 1.0) > 3 * se, (delta, name)
            if cov is not None:
                assert x.std(ddof=1) == pytest.approx(cov, rel=0.1), (delta, name)
    # the CoV grows linearly with delta
    for name in ("first_bending", "first_axial", "first_torsional"):
        ratio = frequencies[0.2][name].std() / frequencies[0.1][name].std()
        assert ratio == pytest.approx(2.0, rel=0.12), name


def test_random_frequencies_match_an_independent_wishart_monte_carlo(ops40, frequencies):
    """The same spectra from scipy.stats.wishart germs ([G] is Wishart(nu = (n+1)/delta^2,
    delta^2/(n+1) I)) through the nominal Lambda^(1/2): same means (two-sample z < 4.5) and
    same distributions (KS)."""
    lam = np.diag(ops40.Kr)
    n = lam.size
    nom = tracked_frequencies(ops40)
    delta = 0.1
    W = stats.wishart(df=(n + 1) / delta**2, scale=delta**2 / (n + 1) * np.eye(n)).rvs(1500, random_state=21)
    L = np.sqrt(lam)
    with threadpool_limits(limits=1):
        ref = [tracked_frequencies(ops40, L[:, None] * w * L[None, :]) for w in W]
    for name in nom:
        a = frequencies[delta][name]
        b = np.array([r[name] for r in ref]) / nom[name]
        z = (a.mean() - b.mean()) / math.hypot(a.std() / math.sqrt(a.size), b.std() / math.sqrt(b.size))
        assert abs(z) < 4.5, (name, z)
        assert stats.ks_2samp(a, b).pvalue > 1e-3, name


def _source_field(name):
    """The field of ReducedOperators a field of contract.Operators comes from (None: a parameter)."""
    from uqdrill.physics.integrate import contract as kc

    if name in kc.PARAMETER_OPERATORS:
        return None
    if name in kc.DERIVED_OPERATORS:
        return kc.DERIVED_OPERATORS[name][0]
    base, _, part = name.rpartition("_")
    return base if part in ("mat", "cols") else name


def test_every_operator_block_has_a_declared_transformation_under_random_matrices():
    """One table (rom.operators.OPERATOR_KINDS) says how each operator transforms under the random
    reduced matrices: a field of ReducedOperators, or a block of the kernel contract, without a kind
    (or with a kind rom.transform.apply does not know) fails here."""
    import dataclasses

    from uqdrill.physics.integrate import contract as kc
    from uqdrill.physics.rom import random_reduced as rr
    from uqdrill.physics.rom import transform
    from uqdrill.physics.rom.operators import OPERATOR_KINDS, ReducedOperators

    fields = {f.name for f in dataclasses.fields(ReducedOperators)}
    assert set(OPERATOR_KINDS) == fields, (sorted(fields - set(OPERATOR_KINDS)), sorted(set(OPERATOR_KINDS) - fields))
    assert set(OPERATOR_KINDS.values()) <= set(rr.TRANSFORMED_KINDS)
    for name in kc.Operators._fields:
        src = _source_field(name)
        assert src is None or src in OPERATOR_KINDS, f"contract.Operators.{name}: no kind declared for {src!r}"
    # and a kind apply does not know is an error, not a silent identity
    with pytest.raises(ValueError, match="no transformation"):
        transform._transform("bit_u", "unknown_kind", None)
