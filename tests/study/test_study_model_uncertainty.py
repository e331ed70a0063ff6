"""Model uncertainty declared in a Study: checked before any work, part of the study identity,
recorded in the store and the report, reproducible for 1 and 2 workers and after a SIGKILL of
the driver and --resume (the germs come from each realisation's own stream)."""

from __future__ import annotations

import json
import signal
import textwrap
import time

import chaospy
import numpy as np
import pytest
import xarray as xr
import zarr
from study_helpers import PYTHON, wait_for, write_study

from uqdrill.study import Study, load_study, run

SIM = {"n_elements": 12, "t_end": 0.1, "transient": 0.02, "series_interval": 0.01}


def _study(**kw):
    args = dict(name="mu", random={"mu_fs": chaospy.Uniform(2.5e-4, 7.5e-4)}, n_samples=3, seed=4,
                qois=["rop", "n_shocks", "energy_error"], series=["bit_velocity"], simulation=SIM)
    args.update(kw)
    return Study(**args)


def test_model_uncertainty_is_part_of_the_identity_only_when_declared():
    plain = _study()
    assert "model_uncertainty" not in plain.identity() and "model_uncertainty" not in plain.to_dict()
    a = _study(model_uncertainty={"stiffness": 0.1, "mass": 0.05})
    b = _study(model_uncertainty={"mass": 0.05, "stiffness": 0.1})
    c = _study(model_uncertainty={"stiffness": 0.2, "mass": 0.05})
    assert a.hash == b.hash != c.hash != plain.hash
    assert a.to_dict()["model_uncertainty"] == {"stiffness": 0.1, "mass": 0.05, "axial_correction": "nominal",
                                                "gravity": "nominal"}
    assert "model uncertainty" in a.summary()


def test_a_random_dispersion_is_an_input_of_the_study():
    s = _study(model_uncertainty={"stiffness": chaospy.Uniform(0.0, 0.3)}).validate()
    assert s.input_names == ("mu_fs", "dispersion_stiffness")
    assert s.model_uncertainty_spec["stiffness"] == {"random_variable": "dispersion_stiffness"}
    assert s.output_units()["dispersion_stiffness"] == "1"


@pytest.mark.parametrize("mu, match", [
    ({"stiffness": 0.97}, r"model_uncertainty\['stiffness'\] = 0\.97 is outside the admissible range \[0, 0\.964274\) "
                          r"= \[0, sqrt\(\(n\+1\)/\(n\+5\)\)\) .* n = 52"),
    ({"mass": -0.01}, r"model_uncertainty\['mass'\] = -0\.01 is outside the admissible range"),
    ({"stifness": 0.1}, r"unknown key 'stifness' \(did you mean 'stiffness'\?\)"),
    ({"damping": 0.1}, r"model_uncertainty\['damping'\]: the damping of this model is C = c M"),
    ({"mass": chaospy.Uniform(0.5, 0.98)}, r"support of the random dispersion 'dispersion_mass' reaches 0\.98, "
                                          r"outside the admissible range \[0, 0\.964274\)"),
    ({"mass": chaospy.Normal(0.1, 0.01)}, r"support of Normal.* leaves the admissible range"),
    ({"axial_correction": "maybe"}, r"'axial_correction'\] = 'maybe' unknown; choose one of \('nominal', 'off'\)"),
    ("0.1", r"model_uncertainty must be a dict"),
])
def test_bad_model_uncertainty_is_refused_before_any_work(mu, match, tmp_path):
    with pytest.raises(ValueError, match=r"study 'mu': (.*)?" + match):
        _study(model_uncertainty=mu).validate()
    assert not list(tmp_path.iterdir())


def test_model_uncertainty_needs_the_drillstring():
    with pytest.raises(ValueError, match="applies to the drillstring model only"):
        Study(name="f", model=lambda v: {"y": v["a"]}, random={"a": chaospy.Uniform(0, 1)}, qois=["y"],
              model_uncertainty={"stiffness": 0.1})
    with pytest.raises(ValueError, match="declare it as model_uncertainty"):
        _study(random={"dispersion_mass": chaospy.Uniform(0, 0.1)})


def test_store_records_the_dispersions_and_the_report_states_them(tmp_path):
    from uqdrill.report import build_report

    s = _study(model_uncertainty={"stiffness": 0.1, "mass": chaospy.Uniform(0.0, 0.2)})
    ds = run(s, store=tmp_path / "mu.zarr", scheduler="synchronous")
    assert (ds.status.values == 1).all() and np.all((ds.dispersion_mass.values >= 0) & (ds.dispersion_mass.values < 0.2))
    rec = json.loads(ds.attrs["model_uncertainty"])
    assert rec["stiffness"] == 0.1 and rec["mass"] == {"random_variable": "dispersion_mass"}
    assert rec["matrix_size"] == {"stiffness": 52, "mass": 52}
    assert rec["admissible_dispersion"]["stiffness"] == pytest.approx((53 / 57) ** 0.5)
    assert rec["frequency_cov_first_order"]["stiffness"] == pytest.approx(0.1 / (2 * 53) ** 0.5)
    assert json.loads(ds.attrs["uqdrill_study"])["model_uncertainty"]["stiffness"] == 0.1
    rep = build_report(tmp_path / "mu.zarr", tmp_path / "rep", bootstrap=False)
    assert rep["summary"]["model_uncertainty"]["matrix_size"]["mass"] == 52
    html = (tmp_path / "rep" / "report.html").read_text()
    assert "Model uncertainty" in html and "random variable dispersion_mass" in html
    # the same realisations without the stiffness dispersion differ (the matrices are random)...
    s0 = _study(model_uncertainty={"stiffness": 0.0, "mass": chaospy.Uniform(0.0, 0.2)})
    ds0 = run(s0, store=tmp_path / "mu0.zarr", scheduler="synchronous")
    assert not np.array_equal(ds0.rop.values, ds.rop.values)


def test_a_realisation_with_unusable_random_matrices_is_recorded_failed_with_the_cause(tmp_path, monkeypatch):
    import uqdrill.rom.random_reduced as rr

    real = rr.sample_germ

    def sometimes_indefinite(n, delta, rng, size=None):
        g = real(n, delta, rng, size)
        if delta == 0.15:  # the mass germ of this study
            g[0, 0] = -1.0
        return g

    monkeypatch.setattr(rr, "sample_germ", sometimes_indefinite)
    ds = run(_study(model_uncertainty={"stiffness": 0.1, "mass": 0.15}), store=tmp_path / "bad.zarr",
             scheduler="synchronous", max_failure_rate=1.0)  # every row fails: no fail-fast stop here
    assert (ds.status.values == 2).all()
    assert all(e.startswith("SimulationError: random reduced matrices of this realisation unusable: the random "
                            "reduced mass matrix is not positive-definite") for e in ds.error.values)


REPRO = textwrap.dedent("""
    import chaospy
    from uqdrill.study import Study

    study = Study(name="repro", random={"mu_fs": chaospy.Uniform(2.5e-4, 7.5e-4)}, n_samples=16, seed=13,
                  qois=["rop", "n_shocks", "stick_slip_severity", "energy_error"], series=["bit_velocity"],
                  simulation={"n_elements": 12, "t_end": 0.15, "transient": 0.05, "series_interval": 0.01},
                  model_uncertainty={"stiffness": 0.1, "mass": chaospy.Uniform(0.0, 0.1)})
""")


@pytest.mark.timeout(720)
def test_in_process_two_workers_and_a_killed_then_resumed_driver_give_the_same_store(tmp_path, procs):
    study_file = write_study(tmp_path, REPRO, "repro.py")
    t0 = time.perf_counter()
    ref = run(load_study(study_file), store=tmp_path / "one.zarr", scheduler="synchronous")  # in this process
    print(f"in process: {time.perf_counter() - t0:.1f} s")
    assert (ref.status.values == 1).all()
    store = tmp_path / "two.zarr"
    cmd = [PYTHON, "-m", "uqdrill", "run", str(study_file), "--store", str(store), "--workers", "2",
           "--batch-size", "2"]
    p = procs.start(cmd, cwd=str(tmp_path))

    def ok_count():
        try:
            return int((zarr.open_group(store, mode="r")["status"][:] == 1).sum())
        except Exception:
            return 0

    wait_for(lambda: ok_count() >= 4, timeout=420, what="4 finished realisations")  # 2 workers compile the kernel: minutes on a loaded machine
    procs.kill(p, signal.SIGKILL)  # the driver and its local cluster
    p.wait(timeout=10)
    time.sleep(0.2)
    done = ok_count()
    assert 4 <= done < 16
    r = procs.start(cmd + ["--resume"], cwd=str(tmp_path))
    assert r.wait(timeout=240) == 0, r.stderr.read().decode()
    ds = xr.open_zarr(store, consolidated=False)
    assert ds.attrs["model_uncertainty"] == ref.attrs["model_uncertainty"]
    for k in ("mu_fs", "dispersion_mass", "rop", "n_shocks", "stick_slip_severity", "energy_error", "bit_velocity",
              "status"):
        np.testing.assert_array_equal(ds[k].values, ref[k].values, err_msg=k)
