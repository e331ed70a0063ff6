"""`Parameters.bit_torque_length` (the length the paper leaves implicit in xi) and `axial_efficiency`."""

from __future__ import annotations

import numpy as np
import pytest

from uqdrill import Parameters
from uqdrill.forces import bit_regularisation, bit_torque, laws

#: quantities of `run_simulation(Parameters(), t_end=0.3, n_elements=12, transient=0.1)` with the code of
#: main before bit_torque_length existed, recorded on an Intel Xeon (OpenBLAS SkylakeX). Another CPU or
#: library set rounds differently (an AMD EPYC gives rop -0.00044993272661351637, 1.5e-13 apart), so these
#: constants are compared at `ACROSS_MACHINES`, far above rounding over 0.3 s and far below any change of
#: the physics; the bit-for-bit claim is made within this environment (two runs compared to each other).
#: They are of the step control of that code: every onset of contact found on the solved step and the step
#: redone (`onset_lookahead="off"`), every Newton increment taken whole (`newton_damping=False`); the
#: defaults take other steps, hence another sample of the same dynamics.
ACROSS_MACHINES = 1e-7
BEFORE = {"rop": -0.0004499327266141707, "efficiency": 1.1123605633868625,
          "mean_torque_on_bit": 499.0531861643434, "stick_slip_severity": 0.91219717068282, "n_shocks": 33.0}


def test_the_force_law_scales_by_exactly_the_length():
    f = np.array([-55e3, -1.0, 0.0, -3e4])
    w = np.array([5.2, 0.3, 1.0, -0.2])
    base = bit_torque(f, w, 0.04)
    np.testing.assert_array_equal(bit_torque(f, w, 0.04, length=1.0), base)
    np.testing.assert_array_equal(bit_torque(f, w, 0.04, length=2.0), 2.0 * base)  # a power of 2: exact
    np.testing.assert_allclose(bit_torque(f, w, 0.04, length=0.0475), 0.0475 * base, rtol=1e-15, atol=0)
    # the scalar law the kernel compiles takes the coefficient mu_BR l
    xi, dxi = laws.bit_regularisation(5.2, 0)
    t1, dtf1, dtw1 = laws.bit_torque(-55e3, xi, dxi, 0.04)
    t2, dtf2, dtw2 = laws.bit_torque(-55e3, xi, dxi, 0.04 * 0.25)
    assert (t2, dtf2, dtw2) == pytest.approx((0.25 * t1, 0.25 * dtf1, 0.25 * dtw1), rel=1e-15)


def test_the_kernel_coefficient_is_mu_br_times_the_length_and_exactly_mu_br_by_default():
    from uqdrill.integrate.solver import kernel_operators
    from uqdrill.simulation import Drillstring

    p = Parameters()
    assert p.bit_torque_length == 1.0
    model = Drillstring(p, 8)
    assert kernel_operators(model.ops, p).mubr == p.mu_br  # bit for bit
    assert kernel_operators(model.ops, p.replace(bit_torque_length=0.1)).mubr == pytest.approx(0.1 * p.mu_br, rel=1e-15)
    with pytest.raises(ValueError, match="bit_torque_length"):
        p.replace(bit_torque_length=0.0)


def test_default_runs_are_unchanged_and_a_shorter_length_lowers_the_torque():
    from uqdrill.simulation import run_simulation

    before = run_simulation(Parameters(), t_end=0.3, n_elements=12, transient=0.1,
                            solver={"onset_lookahead": "off", "newton_damping": False}).to_dataset()
    for k, v in BEFORE.items():
        if k == "n_shocks":  # a count: a shock at its detection threshold may round either way elsewhere
            assert abs(float(before[k]) - v) <= 1, k
        else:
            assert float(before[k]) == pytest.approx(v, rel=ACROSS_MACHINES, abs=0), k
    ds = run_simulation(Parameters(), t_end=0.3, n_elements=12, transient=0.1).to_dataset()
    same = run_simulation(Parameters(bit_torque_length=1.0), t_end=0.3, n_elements=12, transient=0.1).to_dataset()
    np.testing.assert_array_equal(same.torque_on_bit.values, ds.torque_on_bit.values)
    short = run_simulation(Parameters(bit_torque_length=0.1), t_end=0.3, n_elements=12, transient=0.1).to_dataset()
    # the post-processed torque is the law with the length: TOB = mu_BR l WOB xi(theta_x_dot)
    xi, _ = bit_regularisation(short.bit_rotation_speed.values)
    np.testing.assert_allclose(short.torque_on_bit.values, 0.04 * 0.1 * short.weight_on_bit.values * xi,
                               rtol=1e-12, atol=1e-9)
    assert float(short.mean_torque_on_bit) < 0.5 * float(ds.mean_torque_on_bit)
    # axial efficiency: the trapezoidal integral of WOB x bit velocity over the window / injected energy
    for d in (ds, short):
        win = d.time.values >= 0.1 - 1e-12
        e_in = float(d.energy_injected.values[-1] - d.energy_injected.values[win][0])
        e_ax = np.trapezoid((d.weight_on_bit.values * d.bit_velocity.values)[win], d.time.values[win])
        assert float(d.axial_efficiency) == pytest.approx(e_ax / e_in, rel=1e-12)
        assert 0 <= float(d.axial_efficiency) < float(d.efficiency)
