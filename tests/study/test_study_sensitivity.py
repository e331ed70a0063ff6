"""A saltelli design through the study runner: the store layout, extension, kill and resume with
bit-identical indices, a model failing for 5 % of its inputs accounted for in the report."""

from __future__ import annotations

import json
import math
import signal
import textwrap
import time

import chaospy
import numpy as np
import pytest
import xarray as xr
import zarr

from uqdrill.cli import main
from uqdrill.report import build_report
from uqdrill.stats.sensitivity import sobol_indices
from uqdrill.study import Study, load_study, run

from study_helpers import PYTHON, Procs, wait_for

N_BASE = 64
FAIL_X1 = 0.9 * math.pi  # the model fails for x1 > 0.9 pi: 5 % of U(-pi, pi)

STUDY = textwrap.dedent(f"""
    import math
    import os
    import time

    import chaospy
    import numpy as np
    from uqdrill.study import Study

    def ishigami_flaky(v):
        time.sleep(float(os.environ.get("UQDRILL_TEST_SLEEP", "0")))
        if v["x1"] > {FAIL_X1!r}:
            raise RuntimeError(f"no convergence at x1 = {{v['x1']:.3f}}")
        return {{"y": math.sin(v["x1"]) + 7 * math.sin(v["x2"]) ** 2 + 0.1 * v["x3"] ** 4 * math.sin(v["x1"])}}

    study = Study(name="flaky_sobol", model=ishigami_flaky,
                  random={{k: chaospy.Uniform(-math.pi, math.pi) for k in ("x1", "x2", "x3")}}, qois=["y"],
                  rule="sobol", sensitivity=True, n_samples={N_BASE * 5}, seed=21)
""")


@pytest.fixture
def study_file(tmp_path):
    p = tmp_path / "flaky_sobol.py"
    p.write_text(STUDY)
    return p


def _expected_incomplete(ds) -> int:
    x1 = ds.x1.values.reshape(-1, 5)
    return int(np.sum((x1[:, 0] > FAIL_X1) | (x1[:, 1] > FAIL_X1)))  # A's x1 is in A, AB_2, AB_3; B's in B, AB_1


def test_the_store_holds_the_tuples_and_the_failures_are_accounted_for(tmp_path, study_file):
    s = load_study(study_file)
    ds = run(s, store=tmp_path / "s.zarr", scheduler="synchronous", echo=lambda m: None)
    assert ds.sizes["realization"] == 320 and ds.attrs["sampling_rule"] == "saltelli"
    assert json.loads(ds.attrs["saltelli"]) == {"base": "sobol", "second_order": False, "tuple_size": 5,
                                                "matrices": ["A", "B", "AB_x1", "AB_x2", "AB_x3"]}
    assert ds.saltelli_matrix.attrs["role"] == "meta" and ds.saltelli_point.dtype == np.int64
    np.testing.assert_array_equal(ds.saltelli_matrix.values, np.tile(np.arange(5), N_BASE))
    failed = ds.status.values == 2
    np.testing.assert_array_equal(failed, ds.x1.values > FAIL_X1)
    assert 0.02 < failed.mean() < 0.09  # about 5 % of the realisations
    n_inc = _expected_incomplete(ds)
    assert n_inc > 0
    res = build_report(tmp_path / "s.zarr", out=tmp_path / "rep")
    sens = res["summary"]["sensitivity"]["quantities"]["y"]["sampling"]
    acc = sens["accounting"]
    assert acc["n_incomplete"] == n_inc and acc["n_complete"] == N_BASE - n_inc
    assert acc["n_rows_failed"] == int(failed.sum()) and acc["n_rows_pending"] == 0
    assert sens["n_used"] == [N_BASE - n_inc] * 3
    assert f"{n_inc} of {N_BASE} pick-freeze tuples have a failed" in sens["treatment"]
    html = res["html"].read_text()
    assert f"{n_inc} of {N_BASE} pick-freeze tuples are incomplete" in html
    assert "complete-case" in html and "Sensitivity indices" in html
    assert f"[{n_inc} of {N_BASE} tuples incomplete ({int(failed.sum())} failed" in sens["verdict"]
    # the summary.json indices are the estimator's on the complete tuples
    js = json.loads(res["json"].read_text())["sensitivity"]["quantities"]["y"]
    y = ds.y.values.reshape(-1, 5)
    ok = np.all(np.isfinite(y), axis=1)
    y = y - np.nanmean(np.r_[y[ok, 0], y[ok, 1]])  # the estimators centre by the pooled A, B mean
    V = np.var(np.r_[y[ok, 0], y[ok, 1]], ddof=1)
    assert js["sampling"]["first"]["x2"]["value"] == pytest.approx(np.mean(y[ok, 1] * (y[ok, 3] - y[ok, 0])) / V)
    assert js["sampling"]["total"]["x3"]["value"] == pytest.approx(np.mean((y[ok, 0] - y[ok, 4]) ** 2) / (2 * V))
    assert js["pce"]["q2"] is not None  # the PCE sits beside the sampling indices
    # moments from the A and B rows only
    assert res["summary"]["quantities"]["y"]["n"] == int(np.sum(np.isfinite(y[:, :2])))
    # pairwise: each input keeps the tuples whose A, B and AB_i are present
    pw = sobol_indices(ds, "y", incomplete="pairwise", convergence=False)
    assert pw["n_used"][1] == int(np.sum(np.all(np.isfinite(y[:, [0, 1, 3]]), axis=1))) >= N_BASE - n_inc
    assert "pairwise" in pw["treatment"] and f"{n_inc} tuples are incomplete" in pw["treatment"]


def test_n_samples_extends_the_design_by_whole_tuples_as_if_created_at_that_size(tmp_path, study_file):
    s = load_study(study_file)
    run(s, store=tmp_path / "e.zarr", scheduler="synchronous", n_samples=32 * 5, echo=lambda m: None)
    with pytest.raises(ValueError, match=r"multiple of 5 for the 'saltelli' rule \(2 \+ 3 inputs = 5 realisations"):
        run(s, store=tmp_path / "e.zarr", scheduler="synchronous", n_samples=322)
    ext = run(s, store=tmp_path / "e.zarr", scheduler="synchronous", n_samples=N_BASE * 5, echo=lambda m: None)
    ref = run(s, store=tmp_path / "r.zarr", scheduler="synchronous", echo=lambda m: None)
    for k in ("x1", "x2", "x3", "y", "status", "saltelli_matrix", "saltelli_point", "replicate"):
        np.testing.assert_array_equal(ext[k].values, ref[k].values, err_msg=k)
    assert list(np.unique(ext.sample_block.values)) == [0, 1]


def _ok_count(store) -> int:
    try:
        return int((zarr.open_group(store, mode="r")["status"][:] != 0).sum())
    except Exception:
        return 0


def test_kill_and_resume_a_sobol_design_gives_bit_identical_indices(tmp_path, study_file, monkeypatch):
    store = tmp_path / "k.zarr"
    cmd = [PYTHON, "-m", "uqdrill", "run", str(study_file), "--store", str(store), "--scheduler", "synchronous",
           "--no-progress"]
    procs = Procs()
    try:
        p = procs.start(cmd, cwd=str(tmp_path), env={"UQDRILL_TEST_SLEEP": "0.01"})
        wait_for(lambda: _ok_count(store) >= 60, timeout=60, what="60 finished realisations")
        procs.kill(p, signal.SIGKILL)
        p.wait(timeout=10)
    finally:
        procs.close()
    time.sleep(0.1)
    st = zarr.open_group(store, mode="r")["status"][:]
    assert 60 <= (st != 0).sum() < st.size  # killed mid-run
    partial = sobol_indices(xr.open_zarr(store, consolidated=False), "y", convergence=False)
    assert partial["accounting"]["n_tuples_with_pending"] > 0  # pending rows make tuples incomplete, said so
    assert "pending" in partial["verdict"]
    assert main(["run", str(study_file), "--store", str(store), "--resume", "--scheduler", "synchronous",
                 "--no-progress"]) == 0
    resumed = sobol_indices(xr.open_zarr(store, consolidated=False), "y")
    ref_ds = run(load_study(study_file), store=tmp_path / "ref.zarr", scheduler="synchronous", echo=lambda m: None)
    ref = sobol_indices(ref_ds, "y")
    assert json.dumps(resumed, sort_keys=True) == json.dumps(ref, sort_keys=True)  # every number, every interval


def test_bad_sensitivity_studies_are_refused_before_any_work():
    U = chaospy.Uniform(0, 1)
    f = lambda v: {"y": 0.0}  # noqa: E731
    with pytest.raises(ValueError, match=r"needs independent random inputs, but 'a', 'b' are dependent"):
        Study(name="d", model=f, random={"a": U, "b": chaospy.Normal(U, 0.1)}, qois=["y"], rule="saltelli",
              n_samples=40)
    with pytest.raises(ValueError, match=r"n_samples = 50 must be a multiple of 4 .*e.g. 48 = 12 base points"):
        Study(name="n", model=f, random={"a": U, "b": chaospy.Uniform(0, 1)}, qois=["y"], rule="sobol",
              sensitivity=True, n_samples=50)
    with pytest.raises(ValueError, match=r"not 'latin_hypercube'"):
        Study(name="r", model=f, random={"a": U}, qois=["y"], rule="latin_hypercube", sensitivity=True, n_samples=30)
    with pytest.raises(ValueError, match=r"unknown key\(s\) \['order'\]; allowed: base, second_order"):
        Study(name="k", model=f, random={"a": U}, qois=["y"], rule="saltelli", sensitivity={"order": 2}, n_samples=30)
    with pytest.raises(ValueError, match=r"n_replicates applies .* not 'saltelli' with random base points"):
        Study(name="k", model=f, random={"a": U}, qois=["y"], rule="random", sensitivity=True, n_samples=30,
              n_replicates=4)
    s = Study(name="ok", model=f, random={"a": U}, qois=["y"], rule="saltelli", n_samples=30)
    assert s.sensitivity == {"base": "sobol", "second_order": False} and s.n_replicates == 1
    with pytest.raises(ValueError, match="stopping rule .* not available for the 'saltelli' design"):
        run(s, store="/nonexistent/never.zarr", scheduler="synchronous", target_rel_error=0.1, qoi="y")
    # the hash of a study without sensitivity is unchanged by the new field
    plain = Study(name="p", model=f, random={"a": U}, qois=["y"])
    assert "sensitivity" not in plain.identity()


def test_the_shipped_drillstring_sensitivity_study_is_a_valid_sobol_design():
    from study_helpers import REPO

    s = load_study(REPO / "studies" / "sensitivity.py")
    assert s.is_drillstring and s.is_saltelli and s.sensitivity == {"base": "sobol", "second_order": False}
    assert set(s.input_names) == {"mu_fs", "k_fs1", "c_fs", "alpha_br", "gamma_br", "mu_br", "c"}
    assert {"rop", "mean_weight_on_bit", "shock_rate", "stick_slip_severity", "bit_speed_cov", "efficiency"} <= set(
        s.qoi_names())
    assert s.tuple_size == 9 and s.n_samples == 32 * 9
    # the settled window of the window check, on the convergence study's mesh
    assert s.simulation["transient"] >= 13.0 and s.simulation["t_end"] - s.simulation["transient"] >= 20.0
    assert s.simulation["n_elements"] >= 100
    assert all(lo >= 0.0 for lo, hi in s.supports())
