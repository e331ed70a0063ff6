"""Linear finite-element model against closed-form frequencies (model.md section 10)."""

import math

import numpy as np
import pytest
from scipy.optimize import brentq

from uqdrill import Parameters
from uqdrill.fe import assemble
from uqdrill.rom import compute_modes

PRESETS = ["enoc2014", "consistent"]


@pytest.fixture(scope="module", params=PRESETS)
def paper_modes(request):
    p = Parameters.preset(request.param)
    fe = assemble(p, 200)
    return p, compute_modes(fe, bc="lifting", f_max_hz=40.0, min_modes=8)


def clamped_pinned_roots(n):
    """beta_n L of tan(x) = tanh(x)."""
    return np.array([brentq(lambda x: math.tan(x) - math.tanh(x), (k + 0.25) * math.pi - 0.3, (k + 0.25) * math.pi + 0.3) for k in range(1, n + 1)])


def test_clamped_pinned_roots_are_the_textbook_values():
    assert clamped_pinned_roots(3) == pytest.approx([3.9266, 7.0686, 10.2102], abs=1e-4)


def test_axial_frequencies_fixed_free_match_bar_closed_form(paper_modes):
    p, ma = paper_modes
    c = math.sqrt(p.E / p.rho)
    exact = (2 * np.arange(1, 6) - 1) * c / (4 * p.L)
    assert exact[0] == pytest.approx(12.673, abs=1e-3)
    np.testing.assert_allclose(ma.frequencies("axial")[:5], exact, rtol=5e-3)


def test_torsional_frequencies_fixed_free_match_shaft_closed_form(paper_modes):
    p, ma = paper_modes
    c = math.sqrt(p.G / p.rho)
    exact = (2 * np.arange(1, 6) - 1) * c / (4 * p.L)
    assert exact[0] == pytest.approx(7.855, abs=1e-3)
    np.testing.assert_allclose(ma.frequencies("torsional")[:5], exact, rtol=5e-3)


@pytest.mark.parametrize("plane", ["xy", "xz"])
def test_clamped_pinned_bending_frequencies_match_analytic(paper_modes, plane):
    p, ma = paper_modes
    bl = clamped_pinned_roots(5)
    exact = bl**2 * math.sqrt(p.E * p.inertia / (p.rho * p.area)) / (2 * math.pi * p.L**2)
    published = {"enoc2014": [0.0494, 0.1601, 0.3341], "consistent": [0.0587, 0.1901, 0.3967]}[p.preset_name]
    np.testing.assert_allclose(exact[:3], published, atol=1e-4)
    np.testing.assert_allclose(ma.frequencies("bending", plane)[:5], exact, rtol=5e-3)


def timoshenko_pinned_pinned(p: Parameters, L: float, n: int) -> float:
    """Lowest root of the Timoshenko simply-supported frequency equation, mode n [Hz].

    (rho^2 I / kappa G) w^4 - (rho A + rho I k^2 (1 + E / kappa G)) w^2 + E I k^4 = 0, k = n pi / L
    """
    k = n * math.pi / L
    A, I, kG = p.area, p.inertia, p.shear_factor * p.G
    a = p.rho**2 * I / kG
    b = p.rho * A + p.rho * I * k**2 * (1.0 + p.E / kG)
    c = p.E * I * k**4
    w2 = (b - math.sqrt(b * b - 4 * a * c)) / (2 * a)
    return math.sqrt(w2) / (2 * math.pi)


def euler_bernoulli_pinned_pinned(p: Parameters, L: float, n: int) -> float:
    return (n * math.pi / L) ** 2 * math.sqrt(p.E * p.inertia / (p.rho * p.area)) / (2 * math.pi)


PINNED_PINNED = [(0, "u"), (0, "theta_x"), (0, "v"), (0, "w"), (-1, "v"), (-1, "w")]


@pytest.mark.parametrize("preset", PRESETS)
def test_short_thick_beam_matches_timoshenko_closed_form(preset):
    p = Parameters.preset(preset, L=1.5)
    fe = assemble(p, 40)
    ma = compute_modes(fe, bc=PINNED_PINNED, f_max_hz=1e5, min_modes=12)
    fem = ma.frequencies("bending", "xz")[:5]
    timo = np.array([timoshenko_pinned_pinned(p, p.L, n) for n in range(1, 6)])
    eb = np.array([euler_bernoulli_pinned_pinned(p, p.L, n) for n in range(1, 6)])
    np.testing.assert_allclose(fem, timo, rtol=5e-3)
    # shear and rotatory inertia are visible: Euler-Bernoulli is off by > 10 % at mode 5
    assert eb[4] / timo[4] > 1.10
    assert abs(fem[4] / eb[4] - 1) > 0.09


def _pp_errors(p, mode, meshes):
    exact = timoshenko_pinned_pinned(p, p.L, mode)
    errors = []
    for n in meshes:
        ma = compute_modes(assemble(p, n), bc=PINNED_PINNED, f_max_hz=1e4, min_modes=mode + 2)
        errors.append((ma.frequencies("bending", "xy")[mode - 1] - exact) / exact)
    errors = np.array(errors)
    return errors, np.log2(errors[:-1] / errors[1:])


def test_slender_bending_frequency_converges_at_fourth_order():
    # Hermite-like regime (shear energy negligible): eigenvalue error O(h^4), from above
    errors, rates = _pp_errors(Parameters.preset("consistent"), 3, (4, 8, 16, 32))
    assert np.all(errors > 0) and errors[0] > 1e-3
    np.testing.assert_allclose(rates, 4.0, atol=0.3)


def test_thick_bending_frequency_converges_at_second_order_asymptotically():
    # IIE elements have a constant shear strain per element: once the mesh resolves the
    # bending part, the shear-strain error O(h) gives an O(h^2) frequency error.
    errors, rates = _pp_errors(Parameters.preset("consistent", L=10.0), 3, (24, 48, 96))
    assert np.all(errors > 0)
    assert rates[-1] == pytest.approx(2.0, abs=0.25)
    assert rates[0] > rates[-1]  # pre-asymptotic regime is faster
