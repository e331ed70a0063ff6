"""Reduced basis of the paper configuration and the `uqdrill modes` command."""

import json
import subprocess
import sys

import numpy as np
import pytest

from uqdrill import Parameters
from uqdrill.fe import assemble
from uqdrill.rom import Bands, cached_reduced_basis, reduced_basis


@pytest.fixture(scope="module")
def paper_basis():
    return reduced_basis(assemble(Parameters.preset("enoc2014"), 500))


def test_paper_configuration_basis_count(paper_basis):
    rb = paper_basis
    # continuum counts (model.md section 6): 17 bending per plane below 10 Hz,
    # fixed-free axial (2n-1) 12.67 Hz <= 200 -> 8, torsion (2n-1) 7.855 Hz <= 200 -> 13
    # plus the two static correction vectors of the bit force and torque (docs/model.md)
    assert rb.counts() == {"bending_xy": 17, "bending_xz": 17, "axial": 8, "torsional": 13, "axial_static": 1, "torsional_static": 1}
    assert rb.size == 57
    eigen = [m for m in rb.modes if m.origin == "eigen"]
    assert len(eigen) == 55 and max(m.frequency_hz for m in eigen if m.kind != "bending") <= 200.0
    f = np.array([m.frequency_hz for m in rb.modes])
    assert np.all(np.diff(f) >= -1e-9 * f.max())
    assert max(m.frequency_hz for m in rb.modes if m.kind == "bending") <= 10.0


def test_projected_matrices_are_modal(paper_basis):
    rb = paper_basis
    np.testing.assert_allclose(rb.Mr, np.eye(rb.size), atol=1e-8)
    np.testing.assert_allclose(rb.Kr, np.diag(rb.omega**2), atol=1e-6 * rb.omega.max() ** 2)
    np.testing.assert_allclose(rb.Gr, -rb.Gr.T)


@pytest.mark.parametrize("static", [True, False])
def test_the_projected_stiffness_is_exactly_diagonal(static):
    """Kr is diag(Phi^T K Phi): the eigenmodes and the static correction vectors are K-orthogonal, so the
    projection's other entries are its rounding (here checked to be below 1e-12 of the diagonal) and are
    dropped; the diagonal is the projection's (the Rayleigh quotients, omega^2 of each mode)."""
    from uqdrill.physics.rom.basis import _diagonal_stiffness

    fe = assemble(Parameters.preset("enoc2014"), 60)
    rb = reduced_basis(fe, Bands(static_correction=static))
    assert rb.static_corrected == static
    full = rb.Phi.T @ (fe.K @ rb.Phi)
    assert np.abs(full - np.diag(np.diag(full))).max() <= 1e-12 * np.diag(full).max()
    assert np.count_nonzero(rb.Kr - np.diag(np.diag(rb.Kr))) == 0
    np.testing.assert_allclose(np.diag(rb.Kr), np.diag(full), rtol=1e-12)  # (BLAS threads may round it otherwise)
    np.testing.assert_allclose(np.diag(rb.Kr), rb.omega**2, rtol=1e-7)  # (the eigensolver's omega to ~5e-9)
    skew = np.diag(np.diag(full))
    skew[0, 1] = skew[1, 0] = 1e-6 * np.diag(full).max()  # a basis that is not K-orthogonal
    with pytest.raises(RuntimeError, match="not diagonal"):
        _diagonal_stiffness(skew)


def test_bands_are_parameters():
    fe = assemble(Parameters.preset("enoc2014"), 100)
    rb = reduced_basis(fe, Bands(bending_hz=1.0, axial_hz=30.0, torsional_hz=30.0))
    # bending (n + 1/4)^2 pi^2 0.0320 Hz <= 1 Hz -> 5 per plane; axial 12.7 Hz -> 1; torsion 7.9, 23.6 Hz -> 2
    assert rb.counts() == {"bending_xy": 5, "bending_xz": 5, "axial": 1, "torsional": 2, "axial_static": 1, "torsional_static": 1}
    rb1 = reduced_basis(fe, Bands(bending_hz=1.0, axial_hz=30.0, torsional_hz=30.0, static_correction=False))
    assert rb1.counts() == {"bending_xy": 5, "bending_xz": 5, "axial": 1, "torsional": 2}
    rb2 = reduced_basis(assemble(Parameters.preset("enoc2014"), 100), bc="transverse")
    assert rb2.counts()["rigid"] == 2
    with pytest.raises(ValueError, match="bending_hz"):
        Bands(bending_hz=-1.0)


def test_basis_is_reused_when_only_force_parameters_change():
    p = Parameters.preset("enoc2014")
    a = cached_reduced_basis(p, 20)
    b = cached_reduced_basis(p.replace(mu_fs=0.1, alpha_br=100.0, omega=3.0), 20)
    c = cached_reduced_basis(p.replace(E=190e9), 20)
    assert a is b and a is not c


def run_cli(*args):
    return subprocess.run([sys.executable, "-m", "uqdrill", *args], capture_output=True, text=True, timeout=300)


def test_modes_command_json_lists_modes_ascending_with_basis_flag():
    r = run_cli("modes", "--elements", "200", "--json")
    assert r.returncode == 0, r.stderr
    modes = json.loads(r.stdout)
    f = np.array([m["frequency_hz"] for m in modes])
    assert np.all(np.diff(f) >= -1e-9 * f.max())
    assert {m["kind"] for m in modes} <= {"rigid", "axial", "torsional", "bending"}
    assert sum(m["in_basis"] for m in modes) == 55
    assert any(not m["in_basis"] for m in modes)
    r = run_cli("modes", "--elements", "200", "--json", "--max-modes", "70")
    modes = json.loads(r.stdout)
    assert len(modes) == 70 and modes[0]["kind"] == "bending" and modes[0]["frequency_hz"] == pytest.approx(0.0494, abs=1e-4)


def test_modes_command_table_and_errors():
    r = run_cli("modes", "--elements", "40", "--preset", "consistent", "--set", "mu_fs=0.01")
    assert r.returncode == 0, r.stderr
    # consistent preset: lighter section, higher bending frequencies, 16 per plane below 10 Hz
    assert "reduced basis: 5" in r.stdout and "bending" in r.stdout
    r = run_cli("modes", "--set", "R_bh=0.05")
    assert r.returncode != 0 and "R_bh" in r.stderr and "R_bh > R_ext" in r.stderr
    r = run_cli("modes", "--set", "nope=1")
    assert r.returncode != 0 and "unknown parameter name 'nope'" in r.stderr
    r = run_cli("modes", "--elements", "1")
    assert r.returncode != 0 and "n_elements" in r.stderr


def test_basis_is_deterministic():
    # ARPACK starts from a random vector by default; the basis (and, through the chaotic
    # dynamics, every result) must not depend on it
    a = reduced_basis(assemble(Parameters.preset("enoc2014"), 500))
    b = reduced_basis(assemble(Parameters.preset("enoc2014"), 500))
    np.testing.assert_array_equal(a.Phi, b.Phi)
    big = np.argmax(np.abs(a.Phi), axis=0)
    assert np.all(a.Phi[big, np.arange(a.size)] > 0)
