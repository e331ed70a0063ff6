"""The drillstring with random reduced matrices through the kernel: delta = 0 is the
deterministic model bit for bit, the energy balance (the certificate that the transformed
operators are consistent) holds for random realisations, unusable matrices fail cleanly."""

from __future__ import annotations

import numpy as np
import pytest

from uqdrill import Parameters
from uqdrill.model import DrillstringModel
from uqdrill.simulation import SimulationError

P = Parameters.preset("enoc2014")
SIM = dict(n_elements=12, t_end=0.3, transient=0.1, series_interval=0.01)


def test_zero_dispersions_reproduce_the_deterministic_model_bit_for_bit():
    ref = DrillstringModel(P, **SIM)({"mu_fs": 4e-4}, rng=np.random.default_rng(0))
    for mu in ({"stiffness": 0.0, "mass": 0.0}, {"stiffness": 0.0, "axial_correction": "off", "gravity": "random_mass"}):
        out = DrillstringModel(P, model_uncertainty=mu, **SIM)({"mu_fs": 4e-4}, rng=np.random.default_rng(5))
        assert out.keys() == ref.keys()
        for k, v in ref.items():
            if k != "warnings":
                assert np.array_equal(np.asarray(out[k]), np.asarray(v)), k
    # and a dispersion given with the call (a random variable of a study) at 0 as well
    m = DrillstringModel(P, model_uncertainty={"stiffness": 0.2}, **SIM)
    out = m({"mu_fs": 4e-4, "dispersion_stiffness": 0.0, "dispersion_mass": 0.0}, rng=np.random.default_rng(1))
    assert all(np.array_equal(np.asarray(out[k]), np.asarray(ref[k])) for k in ref if k != "warnings")


@pytest.mark.parametrize("mu", [
    {"stiffness": 0.2},
    {"mass": 0.2},
    {"stiffness": 0.2, "mass": 0.2},
    {"stiffness": 0.2, "mass": 0.2, "axial_correction": "off", "gravity": "random_mass"},
], ids=["K", "M", "KM", "KM-off-gravity"])
def test_energy_balance_of_random_realisations_is_as_tight_as_the_nominal_one(mu):
    """The energy residual (mechanical energy change minus all works, computed by the kernel from
    the transformed operators) of random realisations stays at the level of the nominal run:
    a few 1e-6 of the energy injected at x = 0 with impacts (the time discretisation of the wall
    force), and the injected energy read from the reaction rows equals the work of the lifting
    (with the default nominal gravity; a weight that follows the random mass also works on the
    lifted rigid motion, which the lifting's work leaves out)."""
    nominal = DrillstringModel(P, **SIM).dataset({}, rng=None)
    rel_nominal = float(nominal.energy_error) / float(nominal.energy_injected[-1])
    m = DrillstringModel(P, model_uncertainty=mu, **SIM)
    for i in range(2):
        ds = m.dataset({}, rng=np.random.default_rng(10 + i))
        e_in = float(ds.work_imposed[-1])
        assert float(ds.energy_error) == pytest.approx(float(np.abs(ds.energy_residual).max()), rel=0.2)
        assert float(ds.energy_error) / e_in < max(10 * rel_nominal, 2e-5), (i, float(ds.energy_error), e_in)
        if mu.get("gravity", "nominal") == "nominal":
            # to the Newton tolerance: 2e-7 of the total nominally, ~1e-6 here
            assert np.abs(ds.energy_injected.values - ds.work_imposed.values).max() < 1e-5 * e_in
        assert "model_uncertainty" in ds.attrs and ds.attrs["basis_size"] == 52


def test_without_impacts_the_random_model_conserves_energy_to_rounding():
    quiet = P.replace(g=1e-6)  # no sag, no wall contact: the balance is exact up to the Newton tolerance
    m = DrillstringModel(quiet, model_uncertainty={"stiffness": 0.3, "mass": 0.3}, **SIM)
    ds = m.dataset({}, np.random.default_rng(2))
    assert int(ds.n_shocks) == 0
    assert float(ds.energy_error) < 1e-8 * float(ds.work_imposed[-1])


def test_unusable_random_matrices_fail_the_realisation_with_the_cause(monkeypatch):
    import uqdrill.rom.random_reduced as rr

    m = DrillstringModel(P, model_uncertainty={"mass": 0.1}, **SIM)

    def indefinite(n, delta, rng, size=None):
        g = np.eye(n)
        g[0, 0] = -1.0
        return g

    monkeypatch.setattr(rr, "sample_germ", indefinite)
    with pytest.raises(SimulationError, match="random reduced matrices of this realisation unusable") as exc:
        m({}, rng=np.random.default_rng(0))
    assert exc.value.cause == "random reduced matrices"


def test_a_random_realisation_needs_its_stream_and_admissible_dispersions():
    m = DrillstringModel(P, model_uncertainty={"stiffness": 0.1}, **SIM)
    with pytest.raises(ValueError, match="needs rng"):
        m({})
    with pytest.raises(ValueError, match=r"model_uncertainty\['mass'\] = 0\.97 is outside .*n = 52"):
        m({"dispersion_mass": 0.97}, rng=np.random.default_rng(0))
    with pytest.raises(ValueError, match=r"model_uncertainty\['stiffness'\] = 0\.97 is outside .*n = 52"):
        DrillstringModel(P, model_uncertainty={"stiffness": 0.97}, **SIM)
