"""The reproducibility uqdrill promises (docs/store-format.md, "Reproducibility").

Bit-identical within one environment: checked here by two runs compared to each other (and
throughout the study and fault suites: 1 and N workers, kill + resume). Across machines,
statistically equal: another CPU or BLAS kernel changes the rounding, which the chaotic
dynamics amplifies into another trajectory. Rounding-level perturbations of the inputs stand
in for the other machine: the trajectories part, the ensemble means agree within their
standard errors, and the same test sees a real change of a parameter.
"""

from __future__ import annotations

import numpy as np
import pytest

from uqdrill import Parameters
from uqdrill.simulation import run_simulation

QOIS = ("rop", "mean_weight_on_bit", "mean_torque_on_bit", "n_shocks")
RUN = dict(t_end=1.5, n_elements=12, transient=0.5)
#: |Welch z| above which two ensembles of 6 differ (t with ~10 dof: P(|t| > 4.5) ~ 1e-3 per quantity)
Z_DIFFERENT = 4.5


def _ensemble(p: Parameters, sign: int, n: int = 6) -> np.ndarray:
    """n runs whose mu_fs differ from p's by k 1e-13 (relative): rounding-level differences."""
    rows = []
    for k in range(1, n + 1):
        ds = run_simulation(p.replace(mu_fs=p.mu_fs * (1 + sign * k * 1e-13)), **RUN).to_dataset()
        rows.append([float(ds[q]) for q in QOIS])
    return np.array(rows)


def _z(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return (a.mean(0) - b.mean(0)) / np.sqrt(a.var(0, ddof=1) / len(a) + b.var(0, ddof=1) / len(b))


def test_same_inputs_in_one_environment_give_the_same_bits():
    a = run_simulation(Parameters(), **RUN).to_dataset()
    b = run_simulation(Parameters(), **RUN).to_dataset()
    for q in (*QOIS, "bit_velocity", "weight_on_bit"):
        np.testing.assert_array_equal(a[q].values, b[q].values, err_msg=q)


@pytest.mark.timeout(300)
def test_rounding_level_differences_part_the_trajectories_but_not_the_ensemble_statistics():
    p = Parameters()
    a, b = _ensemble(p, +1), _ensemble(p, -1)
    # chaos: a 1e-13 difference has grown by many orders of magnitude within 1.5 s, so rows of two
    # machines cannot be compared bit for bit (nor to 1e-6)
    spread = np.abs(a[:, 0] - a[0, 0]).max() / abs(a[0, 0])
    assert spread > 1e-5, spread
    z = _z(a, b)
    assert np.all(np.abs(z) < Z_DIFFERENT), dict(zip(QOIS, z))
    # the same comparison sees a physical change: bit-rock alpha_BR + 20 % moves rop, WOB and TOB
    c = _ensemble(p.replace(alpha_br=1.2 * p.alpha_br), +1)
    zc = _z(a, c)
    assert np.all(np.abs(zc[:3]) > Z_DIFFERENT), dict(zip(QOIS, zc))
