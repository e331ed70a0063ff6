"""The damping of a Newton iteration that does not contract (SolverSettings.newton_damping)."""

import json
from collections import namedtuple

import numpy as np
import pytest

from uqdrill import Parameters
from uqdrill.physics.integrate import control
from uqdrill.physics.integrate.contract import DAMP_FACTOR, DAMP_FROM_ITERATION, I_DAMPED, N_SI
from uqdrill.physics.integrate.solver import COST_ONLY_SETTINGS, SolverSettings
from uqdrill.physics.simulation import run_simulation

Cfg = namedtuple("Cfg", "newton_damping method")


@pytest.mark.parametrize("it, dn, dn_prev, cfg, factor", [
    (DAMP_FROM_ITERATION, 1.0, 1.0, Cfg(1, 0), DAMP_FACTOR),  # no contraction at all: a cycle
    (DAMP_FROM_ITERATION, 0.25, 1.0, Cfg(1, 0), DAMP_FACTOR),  # |da| half the last one: damped
    (DAMP_FROM_ITERATION, 0.2499, 1.0, Cfg(1, 0), 1.0),  # contracting faster than 1/2
    (DAMP_FROM_ITERATION + 5, 4.0, 1.0, Cfg(1, 0), DAMP_FACTOR),  # growing
    (DAMP_FROM_ITERATION - 1, 1.0, 1.0, Cfg(1, 0), 1.0),  # too early: the first iterations are whole
    (DAMP_FROM_ITERATION, 1.0, 1.0, Cfg(0, 0), 1.0),  # off
    (DAMP_FROM_ITERATION, 1.0, 1.0, Cfg(1, 1), 1.0),  # the fixed-point method is not damped
])
def test_the_damping_decision(it, dn, dn_prev, cfg, factor):
    si = np.zeros(N_SI, dtype=np.int64)
    assert control.newton_damping(it, dn, dn_prev, si, cfg) == factor
    assert si[I_DAMPED] == (factor < 1.0)


def _run(damping):
    o = run_simulation(Parameters.preset("enoc2014"), t_end=0.5, n_elements=20, progress=False, snapshot_times=[],
                       solver={"newton_damping": damping})
    return json.loads(o.attrs["solver_stats"])


def test_damping_converges_the_steps_that_cycled():
    # 20 elements over 0.5 s: without it, long steps whose iteration cycles until max_iter are halved
    off, on = _run(False), _run(True)
    assert off["damped_iterations"] == 0 and off["rejected_steps"] >= 8 and off["rejected_for_contact"] == 0
    assert on["damped_iterations"] > 0
    assert on["rejected_steps"] <= off["rejected_steps"] / 4
    assert on["iterations"] < off["iterations"] + 30 * (off["rejected_steps"] - on["rejected_steps"])
    for s in (off, on):  # the converged steps satisfy the same stop: the energy balance closes alike
        assert s["energy_error"] < 0.05


def test_damping_setting_is_validated_and_left_out_of_window_matches():
    assert SolverSettings().newton_damping is True
    for bad in (1, "on", None):
        with pytest.raises(ValueError, match="'newton_damping' = .* must be True or False"):
            SolverSettings(newton_damping=bad)
    assert "newton_damping" in COST_ONLY_SETTINGS
