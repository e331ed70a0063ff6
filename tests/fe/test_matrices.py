"""Structure of the assembled matrices and the rigid-body modes."""

import numpy as np
import pytest
import scipy.linalg

from uqdrill import Parameters
from uqdrill.fe import assemble, element_matrices, free_dofs, SectionProperties
from uqdrill.rom import compute_modes


@pytest.fixture(scope="module")
def small():
    return assemble(Parameters.preset("enoc2014"), 12)


def test_mass_and_stiffness_symmetric_and_definite(small):
    M, K = small.M.toarray(), small.K.toarray()
    np.testing.assert_allclose(M, M.T, atol=1e-12 * abs(M).max())
    np.testing.assert_allclose(K, K.T, atol=1e-12 * abs(K).max())
    assert np.linalg.eigvalsh(M).min() > 0
    lam = scipy.linalg.eigh(K, M, eigvals_only=True)
    # positive semi-definite: six rigid-body modes at zero, the rest strictly positive
    scale = lam.max()
    assert np.all(lam > -1e-10 * scale)
    assert np.sum(lam < 1e-10 * scale) == 6


def test_gyroscopic_matrix_is_skew_symmetric(small):
    G = small.G.toarray()
    np.testing.assert_allclose(G, -G.T, atol=1e-15)
    assert abs(G).max() > 0


def test_element_mass_sums_to_the_element_mass():
    p = Parameters()
    sec = SectionProperties.from_parameters(p)
    h = 0.7
    Me, Ke, _ = element_matrices(h, sec)
    # a rigid translation in v: kinetic energy 1/2 rho A h
    t = np.zeros(12)
    t[[1, 7]] = 1.0
    assert t @ Me @ t == pytest.approx(p.rho * p.area * h, rel=1e-12)
    assert abs(t @ Ke @ t) < 1e-6 * np.abs(Ke).max()
    # a rigid rotation about z: v = x theta, theta_z = theta -> strain-free
    r = np.zeros(12)
    r[[5, 11]] = 1.0
    r[7] = h
    assert abs(r @ Ke @ r) < 1e-9 * np.abs(Ke).max()


def test_gravity_load_sums_to_the_weight():
    p = Parameters()
    fe = assemble(p, 20)
    fz = fe.f_gravity[2::6].sum()
    assert fz == pytest.approx(-p.rho * p.area * p.g * p.L, rel=1e-12)
    assert abs(fe.f_gravity[1::6].sum()) < 1e-9


@pytest.mark.parametrize("bc, n_rigid", [("free", 6), ("transverse", 2), ("lifting", 0)])
def test_number_of_rigid_modes(bc, n_rigid):
    fe = assemble(Parameters(), 30)
    ma = compute_modes(fe, bc=bc, f_max_hz=1.0, min_modes=8)
    kinds = [m.kind for m in ma.modes]
    assert kinds.count("rigid") == n_rigid
    assert ma.modes[n_rigid].frequency_hz > 1e-2


def test_modes_are_mass_normalised_and_orthogonal():
    fe = assemble(Parameters(), 40)
    ma = compute_modes(fe, f_max_hz=60.0)
    P = ma.shapes
    np.testing.assert_allclose(P.T @ (fe.M @ P), np.eye(P.shape[1]), atol=1e-8)
    np.testing.assert_allclose(np.diag(P.T @ (fe.K @ P)), ma.eigenvalues, rtol=1e-8)
    fixed = np.setdiff1d(np.arange(fe.n_dof), free_dofs(fe))
    assert np.all(P[fixed] == 0)
