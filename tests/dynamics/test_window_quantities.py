"""Issue 18, items 2 and 5: the within-window errors of the time averages and the
window-independent counterparts of the extremes, recorded by every simulation.

* each ``<name>_se`` is the batch-means formula (25 batches, sd ddof 1 / sqrt(B)) of the series
  docs/time-averages.md names for it (rop: the end difference of the bit lag; the weight on bit: with
  its telescoping part in the bit velocity taken out), and ``<name>_tau`` its tau_int in seconds;
* on AR(1) series of known autocorrelation fed to the helper the se matches the exact sd of the
  mean (and the iid se, which ignores the autocorrelation, fails the same check);
* bit_speed_cov, stick_fraction and impact_speed_p90 against hand computations on the run's own
  series; the new quantities reach the study model and a study's kept quantities.
"""

from __future__ import annotations

import math

import chaospy
import numpy as np
import pytest

from uqdrill import Parameters
from uqdrill.physics.model import DrillstringModel
from uqdrill.physics.simulation import (BIT_REGULARISATION_SPEED, EXTREME_QOIS, QOI_NAMES, QOI_UNITS, TIME_AVERAGE_QOIS,
                                        SimulationSettings, simulate, window_quantities)
from uqdrill.physics.window_stats import integrated_time
from uqdrill.stats import timeaverage as T

T_END, TRANSIENT = 2.0, 0.5


@pytest.fixture(scope="module")
def run():
    return simulate(Parameters.preset("enoc2014"), t_end=T_END, n_elements=12, transient=TRANSIENT, progress=False)


def _window(ds, name):
    return ds[name].values[ds.time.values >= TRANSIENT - 1e-12]


def _batch_se(x):
    """sd(batch means, ddof 1) / sqrt(B), 25 batches of floor(n / 25) samples, by hand."""
    b = x.size // 25
    bm = x[: 25 * b].reshape(25, b).mean(axis=1)
    return bm.std(ddof=1) / math.sqrt(25)


def _args(ds):
    """The arguments of `window_quantities` from a simulation Dataset (window from TRANSIENT)."""
    t = ds.time.values
    i0 = int(np.argmax(t >= TRANSIENT - 1e-12))
    ep = ds.episode_time.values >= t[i0] - 1e-12
    return dict(t=t, i0=i0, bit_displacement=ds.bit_displacement.values, bit_rotation_speed=ds.bit_rotation_speed.values,
                weight_on_bit=ds.weight_on_bit.values, torque_on_bit=ds.torque_on_bit.values,
                axial_bit_power=ds.weight_on_bit.values * ds.bit_velocity.values,
                energy_injected=ds.energy_injected.values, energy_bit=ds.energy_bit.values,
                energy_mechanical=ds.energy_mechanical.values,
                episode_time=ds.episode_time.values[ep], episode_speed=ds.episode_speed.values[ep],
                bit_lag=ds.bit_lag.values)


# ------------------------------------------------------------------ the run's own series
def test_se_and_tau_are_the_batch_means_formula_on_the_same_series(run):
    ds = run
    dt = float(ds.attrs["output_interval"])
    v = np.diff(_window(ds, "bit_displacement")) / dt  # the interval velocities: their mean is rop exactly
    assert v.mean() == pytest.approx(float(ds.rop), rel=1e-12)
    # rop telescopes (V0 - lag change / window): its se is the end difference sqrt(2) sd(lag) / window,
    # and the weight on bit's is the batch se of wob - beta v with beta rop_se in quadrature (item 4)
    tw, lag = _window(ds, "time"), _window(ds, "bit_lag")
    detrended = lag - np.polyval(np.polyfit(tw, lag, 1), tw)  # the lag's drift is a bias of the window
    end = math.sqrt(2.0) * detrended.std() / float(tw[-1] - tw[0])
    assert float(ds.rop_se) == pytest.approx(end, rel=1e-9) and 0 < end < math.sqrt(2.0) * lag.std() / float(tw[-1] - tw[0])
    w = _window(ds, "weight_on_bit")
    beta = np.polyfit(v, w[:-1], 1)[0]
    assert 0.5e7 < beta < 1e8  # near Gamma alpha exp(-alpha V0) = 3.5e7 N s/m: a faster bit meets more rock force
    assert float(ds.mean_weight_on_bit_se) == pytest.approx(math.hypot(_batch_se(w[:-1] - beta * v), beta * end),
                                                            rel=1e-9)
    assert float(ds.rop_tau) == pytest.approx(integrated_time(v)[0] * dt, rel=1e-12)
    for q, series in (("mean_weight_on_bit", "weight_on_bit"), ("mean_torque_on_bit", "torque_on_bit")):
        x = _window(ds, series)
        assert x.mean() == pytest.approx(float(ds[q]), rel=1e-12)
        if q == "mean_torque_on_bit":
            assert float(ds[f"{q}_se"]) == pytest.approx(_batch_se(x), rel=1e-12)
        assert float(ds[f"{q}_tau"]) == pytest.approx(integrated_time(x)[0] * dt, rel=1e-12)
        # the same as stats.timeaverage on that series (one implementation, re-exported)
        a = T.time_average(ds[series].values, dt, window=(TRANSIENT, T_END + dt))
        if q == "mean_torque_on_bit":
            assert a.se_batch == pytest.approx(float(ds[f"{q}_se"]), rel=1e-12)
        assert a.tau_int_seconds == pytest.approx(float(ds[f"{q}_tau"]), rel=1e-12)
    # the ratio quantities: batch means of the linearised series (delta method), built by hand,
    # with the injected power net of the stored energy (its share recorded on its own)
    p_in = np.diff(_window(ds, "energy_injected")) / dt
    e_mech = _window(ds, "energy_mechanical")
    p_net = p_in - np.diff(e_mech) / dt
    pa = _window(ds, "weight_on_bit") * _window(ds, "bit_velocity")
    p_ax = 0.5 * (pa[1:] + pa[:-1])
    # and the end effect of the stored energy, r sqrt(2) sd(E_mech) / E_in, in quadrature
    end = math.sqrt(2) * e_mech.std() / (p_in.sum() * dt)
    r = p_ax.mean() / p_in.mean()
    assert r == pytest.approx(float(ds.axial_efficiency), rel=1e-9)
    assert float(ds.axial_efficiency_se) == pytest.approx(
        math.hypot(_batch_se((p_ax - r * p_net) / p_in.mean()), r * end), rel=1e-9)
    assert float(ds.axial_efficiency_tau) == pytest.approx(integrated_time((p_ax - r * p_net) / p_in.mean())[0] * dt,
                                                           rel=1e-9)
    p_bit = np.diff(_window(ds, "energy_bit")) / dt
    r = p_bit.mean() / p_in.mean()
    assert r == pytest.approx(float(ds.efficiency), rel=1e-9)
    net = _batch_se((p_bit - r * p_net) / p_in.mean())
    assert float(ds.efficiency_se) == pytest.approx(math.hypot(net, r * end), rel=1e-9)
    assert float(ds.stored_energy_share) == pytest.approx((e_mech[-1] - e_mech[0]) / (p_in.sum() * dt), rel=1e-9)
    # left in the series, the stored energy (an exact derivative) would be counted as noise: a se many times larger
    assert _batch_se((p_bit - r * p_in) / p_in.mean()) > 5 * float(ds.efficiency_se)


def test_window_independent_measures_against_hand_computations(run):
    ds = run
    x = _window(ds, "bit_rotation_speed")
    assert float(ds.bit_speed_cov) == pytest.approx(np.std(x) / np.mean(x), rel=1e-12)
    assert float(ds.stick_fraction) == pytest.approx(np.mean(np.abs(x) < BIT_REGULARISATION_SPEED), abs=1e-15)
    ind = (np.abs(x) < BIT_REGULARISATION_SPEED).astype(float)
    assert float(ds.stick_fraction_se) == pytest.approx(_batch_se(ind), rel=1e-12)
    # another threshold through the helper: the hand count again
    q = window_quantities(**_args(ds), stick_speed=3.0)
    assert q["stick_fraction"] == pytest.approx(np.mean(np.abs(x) < 3.0), abs=1e-15)
    assert q["stick_fraction"] >= float(ds.stick_fraction)
    speeds = ds.episode_speed.values[ds.episode_time.values >= TRANSIENT - 1e-12]
    assert speeds.size == int(ds.n_shocks) >= 2
    assert float(ds.impact_speed_p90) == pytest.approx(np.percentile(speeds, 90), rel=1e-12)
    assert float(ds.mean_impact_speed) <= float(ds.impact_speed_p90) <= float(ds.max_impact_speed)
    assert float(ds.mean_impact_speed_se) == pytest.approx(speeds.std(ddof=1) / math.sqrt(speeds.size), rel=1e-12)
    span = T_END - TRANSIENT
    assert float(ds.shock_rate) == pytest.approx(int(ds.n_shocks) / span, rel=1e-12)
    # the helper reproduces every recorded quantity from the Dataset's series
    q = window_quantities(**_args(ds))
    for k, v in q.items():
        assert v == pytest.approx(float(ds[k]), rel=1e-9, abs=1e-300), k


def test_new_quantities_are_finite_and_consistent_on_a_short_run(run):
    ds = run
    for k in QOI_NAMES:
        assert np.isfinite(float(ds[k])), k
        assert ds[k].attrs["units"] == QOI_UNITS[k][0]
    assert 0.0 <= float(ds.stick_fraction) <= 1.0
    assert float(ds.bit_speed_cov) > 0
    for q in TIME_AVERAGE_QOIS:
        assert float(ds[f"{q}_tau"]) > 0, q
    for q in ("rop", "mean_weight_on_bit", "mean_torque_on_bit", "shock_rate", "axial_efficiency", "efficiency",
              "bit_speed_cov"):
        assert float(ds[f"{q}_se"]) > 0, q
    assert float(ds.rop_se) < abs(float(ds.rop))
    # the extremes say so and carry their window
    for k in EXTREME_QOIS:
        assert "extreme over the window" in QOI_UNITS[k][1]
        assert ds[k].attrs["extreme_over_window"] == [TRANSIENT, T_END]
    assert "counterpart" in QOI_UNITS["stick_slip_severity"][1] and "impact_speed_p90" in QOI_UNITS["max_impact_speed"][1]


# ------------------------------------------------------------------ synthetic series with closed forms
def _ar1(rng, n, phi, mu, sigma):
    e = rng.normal(size=n) * sigma
    x = np.empty(n)
    x[0] = mu + e[0] / math.sqrt(1 - phi**2)  # stationary start
    for i in range(1, n):
        x[i] = mu + phi * (x[i - 1] - mu) + e[i]
    return x


def _synthetic(x, dt, speeds=np.zeros(0), times=None):
    n = x.size + 1
    t = np.arange(n) * dt
    ones = np.ones(n)
    return window_quantities(
        t, 0, bit_displacement=np.concatenate([[0.0], np.cumsum(x) * dt]), bit_rotation_speed=5.0 + 0 * ones,
        weight_on_bit=np.concatenate([x, x[-1:]]), torque_on_bit=ones, axial_bit_power=ones,
        energy_injected=2.0 * t, energy_bit=t, energy_mechanical=0 * t, episode_time=np.zeros(speeds.size) if times is None else times,
        episode_speed=speeds)


def test_se_of_an_ar1_series_matches_the_exact_error_of_its_mean():
    """AR(1), phi = 0.9 (tau_int = 19 samples), n = 5000: the recorded se (rop from the interval
    velocities, mean_weight_on_bit from the samples) against Var(xbar) in closed form; the iid se
    (autocorrelation ignored) is 4.4 times too small and fails the check."""
    rng = np.random.default_rng(18)
    phi, mu, sigma, n, dt, paths = 0.9, 1.4e-3, 1e-4, 5000, 1e-3, 200
    g0 = sigma**2 / (1 - phi**2)
    tau = (1 + phi) / (1 - phi)
    exact_sd = math.sqrt(g0 / n * (tau - 2 * phi * (1 - phi**n) / (n * (1 - phi) ** 2)))
    se, se_w, tau_s, iid, cover = [], [], [], [], 0
    for _ in range(paths):
        x = _ar1(rng, n, phi, mu, sigma)
        q = _synthetic(x, dt)
        assert q["rop_se"] == pytest.approx(_batch_se(x), rel=1e-9)  # the interval velocities are x itself
        se.append(q["rop_se"])
        se_w.append(q["mean_weight_on_bit_se"])
        tau_s.append(q["rop_tau"])
        iid.append(x.std(ddof=1) / math.sqrt(n))
        cover += abs(x.mean() - mu) <= 2.064 * q["rop_se"]  # t(24) 95 % interval
    se, iid = np.asarray(se), np.asarray(iid)
    assert se.mean() / exact_sd == pytest.approx(1.0, abs=0.06)
    assert np.mean(se_w) / exact_sd == pytest.approx(1.0, abs=0.06)
    assert np.mean(tau_s) == pytest.approx(tau * dt, rel=0.1)
    assert abs(cover / paths - 0.95) < 3 * math.sqrt(0.95 * 0.05 / paths)
    assert iid.mean() / exact_sd < 0.3  # ignoring the autocorrelation fails


def test_degenerate_windows_no_impacts_no_stick_and_too_short():
    rng = np.random.default_rng(1)
    x = 1e-3 + 1e-4 * rng.normal(size=400)
    q = _synthetic(x, 1e-3)
    assert q["shock_rate"] == 0 and q["shock_rate_se"] == 0
    assert q["impact_speed_p90"] == 0 and q["mean_impact_speed_se"] == 0
    assert q["stick_fraction"] == 0 and q["stick_fraction_se"] == 0
    assert q["bit_speed_cov"] == 0 and q["bit_speed_cov_se"] == 0
    assert q["efficiency_se"] == pytest.approx(0.0, abs=1e-12)  # a constant power ratio has no error
    one = _synthetic(x, 1e-3, speeds=np.array([0.3]))
    assert one["impact_speed_p90"] == pytest.approx(0.3) and one["mean_impact_speed_se"] == 0
    # fewer than 20 output samples: no batch-means se (NaN, documented), no error
    short = _synthetic(x[:12], 1e-3)
    assert math.isnan(short["rop_se"]) and math.isfinite(short["rop_tau"])


def test_stick_speed_is_a_validated_setting():
    assert SimulationSettings().stick_speed == BIT_REGULARISATION_SPEED == 1.0
    assert SimulationSettings.from_dict({"stick_speed": 0.5}).stick_speed == 0.5
    for bad in (0.0, -1.0, float("nan")):
        with pytest.raises(ValueError, match="stick_speed"):
            SimulationSettings(stick_speed=bad)


# ------------------------------------------------------------------ the study face
def test_new_quantities_reach_the_study_model_and_are_kept_on_request():
    from uqdrill.study import Study

    new = [k for k in QOI_NAMES if k.endswith(("_se", "_tau"))] + ["shock_rate", "bit_speed_cov", "stick_fraction",
                                                                    "impact_speed_p90", "stored_energy_share"]
    assert set(new) <= set(DrillstringModel.qoi_names)
    assert all(DrillstringModel.units[k] == QOI_UNITS[k][0] for k in new)
    assert DrillstringModel.units["rop_tau"] == "s" and DrillstringModel.units["shock_rate"] == "1/s"
    random = {"mu_fs": chaospy.Uniform(1e-4, 1e-3)}
    # a study that names its quantities keeps only those; the new ones are there to ask for
    s = Study(name="d", random=random, qois=["rop", "rop_se", "stick_fraction"]).validate()
    assert s.qoi_names() == ("rop", "rop_se", "stick_fraction")
    assert s.output_units()["rop_se"] == "m/s"
    assert Study(name="e", random=random, qois=["rop"]).qoi_names() == ("rop",)
    # "everything the model provides" (qois=None) includes them in a new store
    assert set(new) <= set(Study(name="f", random=random).qoi_names())



@pytest.mark.timeout(600)
def test_the_new_quantities_flow_into_a_study_store_with_their_units(tmp_path):
    from uqdrill.stats import open_store
    from uqdrill.study import Study, run as run_study

    kept = ["rop", "rop_se", "rop_tau", "stick_fraction", "bit_speed_cov", "impact_speed_p90", "shock_rate_se"]
    study = Study(name="window_outputs", preset="enoc2014", random={"mu_fs": chaospy.Uniform(2.5e-4, 7.5e-4)},
                  rule="random", n_samples=2, seed=3, qois=kept,
                  simulation={"n_elements": 12, "t_end": 0.3, "transient": 0.1, "stick_speed": 2.0})
    ds = run_study(study, store=str(tmp_path / "w.zarr"), workers=1)
    assert (ds.status.values == 1).all()
    st = open_store(str(tmp_path / "w.zarr"))
    for k in kept:
        assert np.all(np.isfinite(st[k].values)), k
        assert st[k].attrs.get("units") == QOI_UNITS[k][0], k
    assert np.all(st.rop_se.values > 0) and np.all((st.stick_fraction.values >= 0) & (st.stick_fraction.values <= 1))
    assert "n_shocks" not in st  # only the kept quantities
