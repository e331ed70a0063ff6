"""The force laws are one source, compiled for the kernel and plain for the twin (pvlib `spa.py`).

Each law of `uqdrill.forces.laws` is evaluated both ways, the numba-compiled function the
kernel calls (`uqdrill.integrate.newmark`) and the plain Python one the NumPy twin calls, on
the branches that matter (outside / inside the wall, entering / leaving it, the adhesion
clip, the bit off bottom and in its smoothstep), and checked against closed forms: the wall
divided difference is the secant of the potential and its derivative a finite difference,
the Hunt-Crossley derivatives finite differences of the force.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from uqdrill.forces import laws
from uqdrill.integrate import newmark

K1, K2, C = 1e8, 1e16, 1e-3

CASES = {
    "hunt_crossley": [(-1e-4, 0.3, K1, K2, C), (2e-4, 0.5, K1, K2, C), (2e-4, -1e20, K1, K2, C), (0.0, 1.0, K1, K2, C)],
    "wall_potential": [(-1e-3, K1, K2), (3e-4, K1, K2)],
    "wall_divided_difference": [(1e-4, 3e-4, K1, K2), (-2e-4, 1e-4, K1, K2), (2e-4, -1e-4, K1, K2),
                                (-1e-4, -2e-4, K1, K2), (2e-4, 2e-4, K1, K2)],
    "friction_torque": [(1e3, 5.0, 5e-4, 0.075, 1e-3, 1.0), (1e3, -2e-4, 5e-4, 0.075, 1e-3, -1.0)],
    "bit_force": [(-1e-3, 2.5e5, 180.0, 0.0), (3e-3, 2.5e5, 180.0, 0.0), (1e-6, 2.5e5, 180.0, 1e-5)],
    "bit_regularisation": [(0.3, 0), (6.0, 0), (-2.0, 1)],
    "bit_torque": [(-5e4, 1.2, -0.1, 0.04)],
    "free_flight_crossing": [(-1e-4, 0.5, -9.81, 1e-3, 2e-4), (-1e-4, 0.5, 0.0, 1e-3, 2e-4),
                             (-1e-4, 0.05, -1e3, 1e-3, 1e-5)],
}


def test_every_law_is_covered():
    public = {n for n, f in vars(laws).items() if callable(f) and not n.startswith("_") and f.__module__ == laws.__name__}
    assert public == set(CASES), public ^ set(CASES)


@pytest.mark.parametrize("name", sorted(CASES))
def test_the_compiled_law_is_the_plain_law(name):
    plain, compiled = getattr(laws, name), getattr(newmark, name)
    for args in CASES[name]:
        a = np.atleast_1d(np.asarray(plain(*args), dtype=float))
        b = np.atleast_1d(np.asarray(compiled(*args), dtype=float))
        np.testing.assert_allclose(b, a, rtol=1e-14, atol=0.0, err_msg=f"{name}{args}")


def test_the_wall_divided_difference_is_the_secant_of_the_potential_and_its_derivative():
    for d0, d1 in ((1e-4, 3e-4), (-2e-4, 1e-4), (2e-4, -1e-4)):
        D, dD = laws.wall_divided_difference(d0, d1, K1, K2)
        secant = (laws.wall_potential(d1, K1, K2) - laws.wall_potential(d0, K1, K2)) / (d1 - d0)
        assert D == pytest.approx(secant, rel=1e-12)
        h = 1e-10
        fd = (laws.wall_divided_difference(d0, d1 + h, K1, K2)[0] - laws.wall_divided_difference(d0, d1 - h, K1, K2)[0]) / (2 * h)
        assert dD == pytest.approx(fd, rel=1e-5)
    # equal ends: the derivative of the potential, k1 d + k2 d^3
    d = 2e-4
    assert laws.wall_divided_difference(d, d, K1, K2)[0] == pytest.approx(K1 * d + K2 * d**3, rel=1e-14)


def test_hunt_crossley_derivatives_and_the_adhesion_clip():
    d, v = 2e-4, 0.5
    fm, kd, cd, fe, ke = laws.hunt_crossley(d, v, K1, K2, C)
    assert fm == pytest.approx(K1 * d + K2 * d**3 + C * d**3 * v, rel=1e-14)
    h = 1e-10
    assert kd == pytest.approx((laws.hunt_crossley(d + h, v, K1, K2, C)[0] - laws.hunt_crossley(d - h, v, K1, K2, C)[0])
                               / (2 * h), rel=1e-6)
    assert cd == pytest.approx(C * d**3, rel=1e-14)
    assert (fe, ke) == (pytest.approx(K1 * d + K2 * d**3), pytest.approx(K1 + 3 * K2 * d**2))
    # a release fast enough for the damping term to exceed the elastic force would pull: clipped to zero force, the elastic part kept for the energy balance
    fm, kd, cd, fe, _ = laws.hunt_crossley(d, -1e20, K1, K2, C)
    assert (fm, kd, cd) == (0.0, 0.0, 0.0) and fe > 0.0
    assert laws.hunt_crossley(-d, v, K1, K2, C) == (0.0, 0.0, 0.0, 0.0, 0.0)


def test_free_flight_crossing_solves_the_uniformly_accelerated_flight():
    d0, v0, a0, dt = -1e-4, 0.5, -9.81, 1e-3
    tau, speed = laws.free_flight_crossing(d0, v0, a0, dt, 2e-4)
    assert d0 + v0 * tau + 0.5 * a0 * tau**2 == pytest.approx(0.0, abs=1e-18)
    assert speed == pytest.approx(v0 + a0 * tau, rel=1e-12)
    assert 0.0 < tau <= dt
    # no acceleration: the linear flight
    tau, speed = laws.free_flight_crossing(d0, v0, 0.0, dt, 2e-4)
    assert tau == pytest.approx(-d0 / v0, rel=1e-12) and speed == pytest.approx(v0)
    assert math.isfinite(laws.free_flight_crossing(d0, 0.05, -1e3, dt, 1e-5)[0])
