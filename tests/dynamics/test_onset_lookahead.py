"""The contact onset located from the step's predictor (SolverSettings.onset_lookahead)."""

import numpy as np
import pytest

from uqdrill import Parameters
from uqdrill.physics.integrate.solver import SolverSettings, integrate

from dyn_helpers import point_mass_operators

OUTPUTS = ("eta", "etad", "energy", "reaction", "entries_per_node", "episode_time", "episode_speed")


def approach(kernel="numba", **solver):
    """A unit mass in free flight towards the wall (gap 15 mm) at 0.5 m/s, 1 ms steps: its entry falls
    inside the 14th step, which the look-ahead sees from the predictor; 0.1 ms contact steps after."""
    p = Parameters.preset("enoc2014", k_fs1=1e4, k_fs2=0.0, c_fs=0.0, mu_fs=0.0, gamma_br=0.0, g=0.0, c=0.0)
    ops = point_mass_operators()
    t = np.arange(0, 0.03 + 1e-12, 1e-4)
    s = SolverSettings(dt=1e-3, dt_contact=1e-4, dt_min=1e-9, t_startup=0.0, coarsen_after=10**6, **solver)
    return integrate(ops, p, s, t[-1], t, eta0=np.array([0.0, 0.0083]), etad0=np.array([0.0, 0.5]), kernel=kernel)


def test_lookahead_takes_the_contact_step_the_rejection_would_redo():
    off = approach(onset_lookahead="off")
    on = approach()  # the default
    count = approach(onset_lookahead="count")
    # without it: the step with the entry is solved, found to enter the wall, and redone at dt_contact
    assert off.stats["rejected_for_contact"] == 1 and off.stats["rejected_steps"] == 1
    assert off.stats["lookahead_fired"] == 0 and off.entries_per_node.sum() == 1
    # the look-ahead takes that step at dt_contact at once: nothing rejected, the same steps
    assert on.stats["rejected_steps"] == 0 and on.stats["rejected_for_contact"] == 0
    assert on.stats["lookahead_fired"] == 1 and on.stats["lookahead_false"] == 0 and on.stats["lookahead_missed"] == 0
    assert on.stats["steps"] == off.stats["steps"]
    assert on.stats["iterations"] < off.stats["iterations"]  # the rejected attempt's iterations saved
    # when it is right, the step taken is the redone one: the trajectory is the same, bit for bit
    for k in OUTPUTS:
        np.testing.assert_array_equal(getattr(on, k), getattr(off, k), err_msg=k)
    # counted only: the run of "off", with the prediction scored against the solved step
    assert count.stats["lookahead_fired"] == 1 and count.stats["lookahead_false"] == 0
    assert count.stats["lookahead_missed"] == 0
    for k in ("steps", "iterations", "rejected_for_contact"):
        assert count.stats[k] == off.stats[k], k
    for k in OUTPUTS:
        np.testing.assert_array_equal(getattr(count, k), getattr(off, k), err_msg=k)


def test_lookahead_margin_moves_the_prediction():
    # 20 mm into the wall demanded of the predicted end: the entry is missed and redone as before
    far = approach(onset_lookahead="count", onset_margin=-1e-3)
    assert far.stats["lookahead_fired"] == 0 and far.stats["lookahead_missed"] == 1
    # a 1 mm margin fires on the steps before as well: counted as false, the run unchanged
    near = approach(onset_lookahead="count", onset_margin=1e-3)
    assert near.stats["lookahead_fired"] >= 2 and near.stats["lookahead_false"] == near.stats["lookahead_fired"] - 1
    assert near.stats["lookahead_missed"] == 0


@pytest.mark.parametrize("mode", ["on", "count"])
def test_lookahead_kernel_matches_twin(mode):
    a = approach(onset_lookahead=mode)
    b = approach("numpy", onset_lookahead=mode)
    for k in ("steps", "iterations", "rejected_steps", "rejected_for_contact", "lookahead_fired", "lookahead_false",
              "lookahead_missed"):
        assert a.stats[k] == b.stats[k], k
    np.testing.assert_allclose(a.eta, b.eta, rtol=0, atol=1e-9 * np.abs(a.eta).max())


@pytest.mark.parametrize("field, value, message", [
    ("onset_lookahead", "yes", "'onset_lookahead' = 'yes' unknown"),
    ("onset_lookahead", True, "'onset_lookahead' = True unknown"),
    ("onset_lookahead", ["on"], r"'onset_lookahead' = \['on'\] unknown; choose one of"),
    ("onset_margin", 2e-3, r"'onset_margin' = 0.002 m must be a finite number in \[-0.001, 0.001\] m"),
    ("onset_margin", float("nan"), "'onset_margin' = nan m"),
    ("onset_margin", True, "'onset_margin' = True m"),
])
def test_lookahead_settings_are_validated(field, value, message):
    with pytest.raises(ValueError, match=message):
        SolverSettings(**{field: value})


def test_window_checks_recorded_before_the_lookahead_still_match():
    # the settings match of a window check leaves the look-ahead out: the checks recorded before it
    # existed (the packaged reference among them) lack it, and hold with or without it
    from uqdrill.report.window import load_reference, match_record

    for mode in ("off", "on"):
        rec = match_record({"model": "uqdrill.model.DrillstringModel",
                            "simulation": {"solver": {"onset_lookahead": mode, "onset_margin": 1e-6}}})
        solver = rec["simulation"]["solver"]
        assert "onset_lookahead" not in solver and "onset_margin" not in solver
        assert set(solver) == set(load_reference()["settings"]["match"]["simulation"]["solver"])
