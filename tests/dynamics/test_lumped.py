"""The lumped axial-torsional model (`uqdrill.physics.lumped`) against closed forms.

* the chain's natural frequencies: the closed form of the fixed-free chain, its convergence to the
  rod's (2j - 1) pi c / (2L), and the integrated free vibration of the kernel (axial and torsional);
* steady drilling without stick-slip (tanh regularisation far from zero speed): rop = V0, the weight
  on bit Gamma (1 - exp(-alpha V0)), the torque mu WOB tanh(Omega) l and the static compression and twist
  of the chain, segment force / (EA / h) and segment torque / (G I_p / h), damping drag included;
* the energy balance of a stick-slip run (drive = stored + damping + friction + bit);
* the quantities are the FE model's definitions, recomputed here from the series;
* the step: halving it moves nothing that matters;
* input validation: every refusal names the key.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from uqdrill import Parameters
from uqdrill.physics import lumped
from uqdrill.physics.lumped import IGNORED_PARAMETERS, LUMPED_QOIS, LumpedDrillstringModel, chain_frequencies
from uqdrill.physics.outputs import QOI_UNITS

P0 = Parameters.preset("enoc2014")


def _rod_frequency(p: Parameters, j: int, family: str) -> float:
    c = math.sqrt(p.E / p.rho) if family == "axial" else math.sqrt(p.G / p.rho)
    return (2 * j - 1) * c / (4 * p.L)


@pytest.mark.parametrize("segments", [1, 2, 4, 8, 16])
def test_chain_frequencies_closed_form_and_rod_limit(segments):
    p = P0
    ch = lumped._Chain(p, segments, "none")
    n = segments
    k = np.zeros((n, n))
    for i in range(n):
        k[i, i] = 2 * ch.ka if i < n - 1 else ch.ka
        if i > 0:
            k[i, i - 1] = k[i - 1, i] = -ch.ka
    w2 = np.sort(np.linalg.eigvals(k / ch.m[:, None]).real)
    closed = chain_frequencies(n, p.E * p.area, p.rho * p.area, p.L)
    np.testing.assert_allclose(np.sqrt(w2) / (2 * math.pi), closed, rtol=1e-10)
    for j in range(1, min(n, 3) + 1):
        rod = _rod_frequency(p, j, "axial")
        err = closed[j - 1] / rod - 1.0
        lead = ((2 * j - 1) * math.pi / (4 * n)) ** 2 / 6
        assert -1.02 * lead < err < 0.0, (j, err, lead)  # below the rod's, by the leading term of sin x / x
    if n == 16:
        assert abs(closed[0] / _rod_frequency(p, 1, "axial") - 1) < 1e-3


def _free_vibration_frequency(segments: int, family: str, masses: str = "lumped") -> float:
    """Frequency [Hz] of the integrated free vibration of mode 1 (no bit, no damping, no friction)."""
    p = P0.replace(gamma_br=0.0, c=0.0, mu_fs=0.0)
    ch = lumped._Chain(p, segments, "none", masses)
    n = segments
    y = ch.initial_state()
    shape = np.sin(math.pi * np.arange(1, n + 1) / (2 * n))
    y[:n] = 1e-3 * shape if family == "axial" else 0.0
    y[2 * n:3 * n] = 1e-2 * shape if family == "torsion" else 0.0
    dt_out, n_out = 2e-4, 20001
    sub = max(1, math.ceil(dt_out / ch.stable_step()))
    rec = np.empty((n_out, y.size))
    assert lumped._integrate(y, ch.pr, ch.m, ch.j, ch.normal, n, dt_out / sub, sub, n_out, rec) == n_out
    z = rec[:, n - 1] if family == "axial" else rec[:, 3 * n - 1]
    t = np.arange(n_out) * dt_out
    up = np.nonzero((z[:-1] < 0) & (z[1:] >= 0))[0]
    tc = t[up] - z[up] * dt_out / (z[up + 1] - z[up])  # upward zero crossings, interpolated
    return (tc.size - 1) / (tc[-1] - tc[0])


@pytest.mark.parametrize("segments", [1, 3])
@pytest.mark.parametrize("family", ["axial", "torsion"])
def test_integrated_free_vibration_at_the_chain_frequency(segments, family):
    p = P0
    if family == "axial":
        expected = chain_frequencies(segments, p.E * p.area, p.rho * p.area, p.L, 1)[0]
    else:
        expected = chain_frequencies(segments, p.G * p.polar_inertia, p.rho * p.polar_inertia, p.L, 1)[0]
    assert _free_vibration_frequency(segments, family) == pytest.approx(expected, rel=2e-4)


@pytest.mark.parametrize("segments", [1, 3])
@pytest.mark.parametrize("family", ["axial", "torsion"])
def test_first_mode_masses_give_the_rod_frequency(segments, family):
    # the masses scaled by ((4N / pi) sin(pi / 4N))^2: the chain's first mode at the rod's (2j - 1) c / (4L)
    assert _free_vibration_frequency(segments, family, "first_mode") == pytest.approx(
        _rod_frequency(P0, 1, family), rel=2e-4)


@pytest.mark.parametrize("masses", ["lumped", "first_mode"])
@pytest.mark.parametrize("segments", [1, 3])
def test_steady_drilling_matches_the_static_chain(segments, masses):
    # tanh regularisation at 20 rad/s: xi' ~ 0, no negative damping, no stick-slip; c = 2 / s damps the start
    # (the axial lag relaxes with the time constant (dF/du_dot) / (EA / L) ~ 1 s: a window from 20 s)
    p = P0.replace(bit_regularisation="tanh", omega=20.0, c=2.0, mu_fs=0.0)
    m = LumpedDrillstringModel(p, segments=segments, wall_normal="none", masses=masses, t_end=24.0, transient=20.0)
    q = m({})
    wob = p.gamma_br * (1 - math.exp(-p.alpha_br * p.v0))
    tob = p.mu_br * p.bit_torque_length * wob * math.tanh(p.omega)
    assert q["rop"] == pytest.approx(p.v0, rel=1e-6)
    assert q["mean_weight_on_bit"] == pytest.approx(wob, rel=1e-6)
    assert q["mean_torque_on_bit"] == pytest.approx(tob, rel=1e-6)
    assert q["stick_slip_severity"] < 1e-6 and q["stick_fraction"] == 0.0
    # the static chain: segment i carries the bit load plus the drag c m v of the nodes beyond it
    r = m.series({})
    ch = lumped._Chain(p, segments, "none", masses)
    tail_m = np.cumsum(ch.m[::-1])[::-1]
    tail_j = np.cumsum(ch.j[::-1])[::-1]
    lag = np.sum((wob + p.c * tail_m * p.v0) / ch.ka)
    twist = np.sum((tob + p.c * tail_j * p.omega) / ch.kt)
    assert p.v0 * r.time[-1] - r.bit_displacement[-1] == pytest.approx(lag, rel=1e-6)
    assert r.reaction_force[-1] == pytest.approx(wob + p.c * (tail_m[0] + ch.m0) * p.v0, rel=1e-6)
    assert r.reaction_torque[-1] == pytest.approx(tob + p.c * (tail_j[0] + ch.j0) * p.omega, rel=1e-6)
    assert -r.bit_twist[-1] == pytest.approx(twist, rel=1e-6)
    # without the drag, the twist is the rod's TOB L / (G I_p): the drag's share is c J Omega / TOB
    assert twist == pytest.approx(tob * p.L / (p.G * p.polar_inertia), rel=p.c * ch.j.sum() * p.omega / tob)
    kin = 0.5 * (ch.m.sum() + ch.m0) * p.v0**2 + 0.5 * (ch.j.sum() + ch.j0) * p.omega**2
    strain = (0.5 * np.sum((wob + p.c * tail_m * p.v0) ** 2 / ch.ka)
              + 0.5 * np.sum((tob + p.c * tail_j * p.omega) ** 2 / ch.kt))
    assert r.energy_mechanical[-1] == pytest.approx(kin + strain, rel=1e-6)


@pytest.fixture(scope="module")
def stick_slip():
    m = LumpedDrillstringModel(P0, segments=2, t_end=5.0, transient=1.5)
    return m, m.series({}), m({})


def test_energy_balance_of_a_stick_slip_run(stick_slip):
    _, r, q = stick_slip
    assert q["stick_fraction"] > 0.05 and q["stick_slip_severity"] > 1.0  # it does stick and slip
    assert r.energy_injected[-1] > 5e4 and r.energy_bit[-1] > 0 and r.work_damping[-1] < 0 and r.work_friction[-1] < 0
    assert np.max(np.abs(r.energy_residual)) < 1e-6 * r.energy_injected[-1]


def test_quantities_follow_the_fe_definitions(stick_slip):
    m, r, q = stick_slip
    assert m.qoi_names == LUMPED_QOIS and set(q) == set(LUMPED_QOIS)
    assert all(isinstance(v, float) for v in q.values())
    assert m.units == {k: QOI_UNITS[k][0] for k in LUMPED_QOIS}
    t = r.time
    i0 = int(np.argmax(t >= 1.5 - 1e-12))
    w = r.bit_rotation_speed[i0:]
    assert q["rop"] == pytest.approx((r.bit_displacement[-1] - r.bit_displacement[i0]) / (t[-1] - t[i0]), rel=1e-12)
    assert q["stick_slip_severity"] == pytest.approx((w.max() - w.min()) / w.mean(), rel=1e-12)
    assert q["bit_speed_cov"] == pytest.approx(np.std(w) / w.mean(), rel=1e-12)
    assert q["stick_fraction"] == pytest.approx(np.mean(np.abs(w) < 1.0), rel=1e-12)
    e_in = r.energy_injected[-1] - r.energy_injected[i0]
    assert q["efficiency"] == pytest.approx((r.energy_bit[-1] - r.energy_bit[i0]) / e_in, rel=1e-12)
    ax = np.trapezoid((r.weight_on_bit * r.bit_velocity)[i0:], t[i0:])
    assert q["axial_efficiency"] == pytest.approx(ax / e_in, rel=1e-12)
    assert q["mean_weight_on_bit"] == pytest.approx(np.mean(r.weight_on_bit[i0:]), rel=1e-12)
    assert q["mean_torque_on_bit"] == pytest.approx(np.mean(r.torque_on_bit[i0:]), rel=1e-12)


def test_halving_the_step_moves_the_quantities_little(stick_slip):
    _, _, q = stick_slip
    m = LumpedDrillstringModel(P0, segments=2, t_end=5.0, transient=1.5,
                               max_step=0.5 * lumped._Chain(P0, 2, "weight").stable_step())
    q2 = m({})
    for k in ("rop", "mean_weight_on_bit", "mean_torque_on_bit", "efficiency", "bit_speed_cov"):
        assert q2[k] == pytest.approx(q[k], rel=1e-4), k


def test_lateral_parameters_are_ignored_and_the_others_act():
    m = LumpedDrillstringModel(P0, segments=1, t_end=2.0, transient=0.5)
    q = m({})
    lateral = {"k_fs1": 3e10, "k_fs2": 1e15, "c_fs": 2e-3, "I": 1e-5, "kappa": 0.5, "gravity_direction": "+y",
               "strain_model": "linear"}
    assert set(lateral) <= set(IGNORED_PARAMETERS)
    assert m(lateral) == q
    for name, value in (("alpha_br", 200.0), ("gamma_br", 2.6e5), ("mu_br", 0.05), ("c", 0.02), ("mu_fs", 1e-2),
                        ("omega", 6.0), ("v0", 1.5e-3)):
        assert m({name: value}) != q, name
    none = LumpedDrillstringModel(P0, segments=1, wall_normal="none", t_end=2.0, transient=0.5)
    assert none({"mu_fs": 1e-2}) == none({})


@pytest.mark.parametrize("kwargs, message", [
    ({"n_elements": 100}, "'n_elements'"),
    ({"series_interval": 0.01}, "'series_interval'"),
    ({"segments": 0}, "'segments'"),
    ({"segments": 2.5}, "'segments'"),
    ({"wall_normal": "contact"}, "'wall_normal'"),
    ({"masses": "consistent"}, "'masses'"),
    ({"max_step": -1.0}, "'max_step'"),
    ({"t_end": -1.0}, "'t_end'"),
    ({"t_end": 1.0, "transient": 2.0}, "'transient'"),
])
def test_bad_settings_are_refused_by_name(kwargs, message):
    with pytest.raises(ValueError, match=message):
        LumpedDrillstringModel(P0, **kwargs)


@pytest.mark.parametrize("values, message", [
    ({"alpha_bra": 1.0}, "'alpha_bra'.*alpha_br"),
    ({"mu_br": -0.1}, "'mu_br'"),
    ({"gamma_br": float("nan")}, "'gamma_br'"),
    ({"dispersion_stiffness": 0.1}, "'dispersion_stiffness'"),
])
def test_bad_values_are_refused_by_name(values, message):
    m = LumpedDrillstringModel(P0, segments=1, t_end=1.0)
    with pytest.raises(ValueError, match=message):
        m(values)


def test_a_study_runs_the_lumped_model(tmp_path):
    import chaospy
    import xarray as xr

    from uqdrill.study import Study, run

    study = Study(name="lumped", model=LumpedDrillstringModel, rule="random", n_samples=3, seed=1, qois=None,
                  random={"alpha_br": chaospy.Uniform(160.0, 200.0), "k_fs1": chaospy.Uniform(5e9, 2e10)},
                  simulation={"t_end": 1.0, "transient": 0.5, "segments": 1})
    run(study, store=tmp_path / "l.zarr", scheduler="synchronous")
    ds = xr.open_zarr(tmp_path / "l.zarr", consolidated=False)
    m = LumpedDrillstringModel(t_end=1.0, transient=0.5)
    for i in range(3):
        q = m({"alpha_br": float(ds.alpha_br[i]), "k_fs1": float(ds.k_fs1[i])})
        assert float(ds.mean_weight_on_bit[i]) == q["mean_weight_on_bit"]
    assert set(LUMPED_QOIS) <= set(ds.data_vars)
