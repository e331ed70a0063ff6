"""Replicate trajectories (issue 18, item 3): ``Study(replicates=R)``.

A synthetic stochastic model Q = g(X) + s eps, eps drawn from the row's own stream: the store holds
R rows per input sample with equal inputs, the streams are SeedSequence(seed, spawn_key=(i, r)),
the intrinsic / parametric split of the report recovers the closed form within its interval, an
extension equals the store created at the final size, verification passes, and R = 1 is the study
without replicates (same store, same hash). Kills and resumes: tests/faults/test_fault_replicates.py.
"""

from __future__ import annotations

import json

import chaospy
import numpy as np
import pytest
import zarr

from uqdrill.store import Store
from uqdrill.store.verify import verify
from uqdrill.study import Study, run
from uqdrill.study.sampling import generate, realisation_rng

S_NOISE = 0.3  # Q = a + S_NOISE * eps: V_p = Var(a) = 1/12, V_i = S_NOISE^2
RUN_DEPENDENT = ("wall_time", "worker", "finished_at", "attempts", "environment")


def noisy(v, rng):
    eps = rng.standard_normal()
    return {"y": v["a"] + S_NOISE * eps, "eps": eps}


def study(**kw):
    kw.setdefault("name", "rep")
    kw.setdefault("model", noisy)
    kw.setdefault("random", {"a": chaospy.Uniform(0, 1)})
    kw.setdefault("qois", ["y", "eps"])
    kw.setdefault("n_samples", 24)
    kw.setdefault("seed", 5)
    return Study(**kw)


def arrays(path) -> dict:
    g = zarr.open_group(path, mode="r")
    out = {}
    for k in sorted(g.array_keys()):
        if k in RUN_DEPENDENT:
            continue
        a = np.asarray(g[k][...])
        out[k] = (a.shape, str(a.dtype), [str(x) for x in a.ravel()] if a.dtype.kind in "OTU" else a.tobytes())
    return out


def test_the_store_has_r_rows_per_sample_with_equal_inputs_and_their_own_streams(tmp_path):
    s = study(replicates=3)
    ds = run(s, store=tmp_path / "r.zarr", scheduler="synchronous")
    assert ds.sizes["realization"] == 24 and (ds.status.values == 1).all()
    np.testing.assert_array_equal(ds.trajectory.values, np.tile(np.arange(3), 8))
    np.testing.assert_array_equal(ds.input_sample.values, np.repeat(np.arange(8), 3))
    assert ds.trajectory.dtype == np.int32 and ds.input_sample.dtype == np.int64
    assert ds.trajectory.attrs["role"] == "meta" and ds.input_sample.attrs["role"] == "meta"
    a = ds.a.values.reshape(8, 3)
    assert (a == a[:, :1]).all() and len(np.unique(a[:, 0])) == 8
    # the inputs of sample i are realisation i of the study without replicates
    np.testing.assert_array_equal(a[:, 0], generate(study(n_samples=8), 0, 8).values[:, 0])
    # the stream of row i*R + r is SeedSequence(seed, spawn_key=(i, r))
    expected = [realisation_rng(5, i, r).standard_normal() for i in range(8) for r in range(3)]
    np.testing.assert_array_equal(ds.eps.values, expected)
    meta = json.loads(ds.attrs["replicates"])
    assert meta["replicates"] == 3 and "spawn_key=(i, r)" in meta["stream"]
    assert json.loads(ds.attrs["uqdrill_study"])["replicates"] == 3
    assert ds.attrs["uqdrill_study_hash"] == s.hash != study().hash
    assert verify(Store.open(tmp_path / "r.zarr", writable=False)).ok


def test_replicates_1_is_the_study_without_replicates(tmp_path):
    plain, one = study(), study(replicates=1)
    assert one.hash == plain.hash and one.to_json() == plain.to_json() and one.identity() == plain.identity()
    run(plain, store=tmp_path / "plain.zarr", scheduler="synchronous")
    run(one, store=tmp_path / "one.zarr", scheduler="synchronous")
    assert arrays(tmp_path / "one.zarr") == arrays(tmp_path / "plain.zarr")
    ga, gb = (zarr.open_group(tmp_path / p, mode="r").attrs for p in ("one.zarr", "plain.zarr"))
    for k in ("uqdrill_study", "uqdrill_study_hash", "uqdrill_code", "sample_blocks"):
        assert ga[k] == gb[k], k
    assert "replicates" not in ga and "trajectory" not in zarr.open_group(tmp_path / "one.zarr", mode="r")
    # and a store of the plain study is continued by the replicates=1 one
    run(one, store=tmp_path / "plain.zarr", scheduler="synchronous", resume=True, n_samples=30)


@pytest.mark.parametrize("rule,kw", [("random", {}), ("latin_hypercube", {}), ("sobol", {"n_replicates": 2})])
def test_an_extension_adds_whole_samples_and_equals_the_store_made_at_once(tmp_path, rule, kw):
    s = study(replicates=4, rule=rule, n_samples=16, **kw)
    run(s, store=tmp_path / "grown.zarr", scheduler="synchronous", chunk_size=8)
    ds = run(s, store=tmp_path / "grown.zarr", scheduler="synchronous", chunk_size=8, resume=True, n_samples=32)
    np.testing.assert_array_equal(ds.input_sample.values, np.repeat(np.arange(8), 4))
    if rule == "latin_hypercube":  # a new block: the second Latin hypercube is its own
        assert list(ds.sample_block.values) == [0] * 16 + [1] * 16
        return
    run(s.replace(n_samples=32), store=tmp_path / "once.zarr", scheduler="synchronous", chunk_size=8)
    grown, once = arrays(tmp_path / "grown.zarr"), arrays(tmp_path / "once.zarr")
    assert grown.pop("sample_block") != once.pop("sample_block")  # the extension is block 1
    assert grown == once  # inputs, trajectories, streams, results: bit for bit
    msg = r"--n-samples 34 must be a multiple of \d+ for replicates = 4 \(4 trajectories per input sample"
    with pytest.raises(ValueError, match=msg):
        run(s, store=tmp_path / "grown.zarr", scheduler="synchronous", resume=True, n_samples=34)


def test_a_damaged_chunk_of_a_replicate_store_is_rebuilt_by_resume(tmp_path):
    s = study(replicates=4, n_samples=32)
    run(s, store=tmp_path / "ref.zarr", scheduler="synchronous", chunk_size=8)
    run(s, store=tmp_path / "dmg.zarr", scheduler="synchronous", chunk_size=8)
    for name in ("trajectory", "input_sample", "a", "y"):
        (tmp_path / "dmg.zarr" / name / "c" / "1").unlink()
    rep = verify(Store.open(tmp_path / "dmg.zarr", writable=False))
    assert not rep.ok and {d.name for d in rep.damage} == {"trajectory", "input_sample", "a", "y"}
    run(s, store=tmp_path / "dmg.zarr", scheduler="synchronous", chunk_size=8, resume=True)
    assert arrays(tmp_path / "dmg.zarr") == arrays(tmp_path / "ref.zarr")


def test_the_split_recovers_the_closed_form_intrinsic_share(tmp_path):
    from uqdrill.report import summarize
    from uqdrill.stats import load_columns, open_store

    R, N = 4, 150
    ds = run(study(replicates=R, n_samples=N * R, seed=2), store=tmp_path / "s.zarr", scheduler="synchronous")
    assert ds.sizes["realization"] == N * R
    s = summarize(load_columns(open_store(tmp_path / "s.zarr")), store=tmp_path / "s.zarr", n_resamples=499)
    vp, vi = 1 / 12, S_NOISE**2
    y = s["intrinsic"]["quantities"]["y"]
    e, lo, hi = y["intrinsic_share"]
    assert lo <= vi / (vp + vi) <= hi and hi - lo < 0.2, y["intrinsic_share"]
    assert y["intrinsic"][1] <= vi <= y["intrinsic"][2] and y["parametric"][1] <= vp <= y["parametric"][2]
    assert y["n_inputs"] == N and y["replicates"] == [R, R]
    assert y["line"].startswith(f"y: {100 * e:.3g} % of its variance is intrinsic (no input explains it) [")
    # eps does not depend on the input: all of its variance is intrinsic
    lo, hi = s["intrinsic"]["quantities"]["eps"]["intrinsic_share"][1:]
    assert lo <= 1.0 <= hi
    assert "trajectories per input sample" in s["quantities"]["y"]["verdict"]
    # the interval of the mean over the input samples: the mean of y is E[a] = 1/2
    m = y["mean_by_sample"]
    assert m["n_inputs"] == N and m["ci_low"] <= 0.5 <= m["ci_high"]
    assert m["se"] == pytest.approx(np.sqrt((vp + vi / R) / N), rel=0.25)  # Var(ybar_n) = V_p + V_i / R
    # the PCE of E[y|X] fitted to the trajectory means: one input, so its first-order index over the total
    # variance is 1 - eta, and the intrinsic share is its own entry
    pce = y["pce"]
    assert pce["degree"] == 3 and pce["n_train"] == N and pce["fitted_to"] == "trajectory means"
    assert pce["first"]["a"] == pytest.approx(1 - e) and pce["first"]["intrinsic"] == pytest.approx(e)
    assert pce["q2"] <= pce["q2_bound"] + 0.05 and pce["q2_conditional_mean"] > 0.9, pce


def test_the_report_and_status_verify_of_a_replicate_store(tmp_path, capsys):
    from uqdrill.cli import main

    store = tmp_path / "r.zarr"
    run(study(replicates=3, n_samples=30), store=store, scheduler="synchronous")
    assert main(["status", str(store), "--verify"]) == 0
    out = capsys.readouterr().out
    assert "no damage" in out and "total    30  (10 input samples x 3 trajectories)" in out, out
    assert main(["report", str(store), "--no-bootstrap", "--n-resamples", "99", "--out", str(tmp_path / "rep")]) == 0
    out = capsys.readouterr().out
    assert out.count("of its variance is intrinsic (no input explains it)") == 2, out
    summary = json.loads((tmp_path / "rep" / "summary.json").read_text())
    assert set(summary["intrinsic"]["quantities"]) == {"y", "eps"} and summary["intrinsic"]["replicates"] == 3
    import pandas as pd

    csv = pd.read_csv(tmp_path / "rep" / "summary.csv").set_index("quantity")
    assert csv.loc["y", "intrinsic_share"] == pytest.approx(summary["intrinsic"]["quantities"]["y"]["intrinsic_share"][0])
    assert csv.loc["eps", "intrinsic_share_low"] <= 1 <= csv.loc["eps", "intrinsic_share_high"]
    html = (tmp_path / "rep" / "report.html").read_text()
    assert html.count("of its variance is intrinsic") == 2
    assert html.count("PCE of E[") == 2


def test_a_study_without_replicates_has_no_split(tmp_path):
    from uqdrill.report import summarize
    from uqdrill.stats import load_columns, open_store

    run(study(), store=tmp_path / "p.zarr", scheduler="synchronous")
    s = summarize(load_columns(open_store(tmp_path / "p.zarr")), bootstrap=False, n_resamples=99)
    assert "intrinsic" not in s


@pytest.mark.parametrize("kw,match", [
    ({"replicates": 0}, r"replicates = 0 must be an integer >= 1"),
    ({"replicates": 2.0}, r"replicates = 2.0 must be an integer >= 1"),
    ({"replicates": True}, r"replicates = True must be an integer >= 1"),
    ({"replicates": 3, "n_samples": 10}, r"n_samples = 10 must be a multiple of 3 for replicates = 3"),
    ({"replicates": 2, "rule": "sobol", "n_replicates": 4, "n_samples": 12},
     r"n_samples = 12 must be a multiple of 8 for replicates = 2"),
    ({"replicates": 2, "design": {"c": (0, 1)}}, r"replicates = 2 cannot be combined with design variables"),
    ({"replicates": 2, "sensitivity": True, "rule": "random", "n_samples": 30},
     r"replicates = 2 cannot be combined with the 'saltelli' sensitivity design"),
])
def test_replicates_errors(kw, match):
    with pytest.raises(ValueError, match=match):
        study(**kw)


def test_the_stopping_rule_is_refused_with_replicates(tmp_path):
    with pytest.raises(ValueError, match=r"stopping rule .* not available with replicates = 2"):
        run(study(replicates=2), store=tmp_path / "x.zarr", scheduler="synchronous", target_rel_error=0.1)
    assert not (tmp_path / "x.zarr").exists()


def test_the_drillstring_trajectories_differ_by_the_declared_perturbation():
    from uqdrill.study.adapters import PerturbedDrillstring
    from uqdrill.study.spec import DRILLSTRING_PERTURBATION

    s = Study(name="d", random={"alpha_br": chaospy.Uniform(90, 110)}, n_samples=4, replicates=2,
              simulation={"n_elements": 10, "t_end": 0.2, "transient": 0.1})
    assert s.adapter.perturbation == DRILLSTRING_PERTURBATION and s.hash != s.replace(replicates=1).hash
    assert json.loads(s.store_layout().replicates.to_json())["perturbation"]["parameter"] == "mu_fs"
    assert s.replace(replicates=1).adapter.perturbation is None
    with pytest.raises(ValueError, match=r"perturbation of mu_fs, which is 0 here"):
        Study(name="d", n_samples=4, replicates=2, base={"mu_fs": 0.0})

    calls = []

    class Stub:  # stands for DrillstringModel (not run here)
        qoi_names = ("rop",)

        def __call__(self, values, rng=None):
            calls.append((dict(values), rng))
            return {"rop": 1.0}

    base = s.adapter.base_parameters
    w = PerturbedDrillstring(Stub(), base, DRILLSTRING_PERTURBATION)
    assert w.qoi_names == ("rop",)
    for vals in ({"alpha_br": 100.0}, {"alpha_br": 100.0, "mu_fs": 2e-4}):
        rng = realisation_rng(3, 7, 1)
        w(vals, rng=rng)
        got, passed = calls[-1]
        u = 2 * realisation_rng(3, 7, 1).random() - 1
        nominal = vals.get("mu_fs", base.mu_fs)
        assert got["mu_fs"] == nominal * (1 + 1e-9 * u) and got["mu_fs"] != nominal and passed is rng
        assert got["alpha_br"] == 100.0
    with pytest.raises(ValueError, match="need the row's stream"):
        w({"alpha_br": 100.0})
    # with the sample's stream, the model gets that one (what the R trajectories share)
    rng, shared = realisation_rng(3, 7, 1), realisation_rng(3, 7)
    w({"alpha_br": 100.0}, rng=rng, sample_rng=shared)
    assert calls[-1][1] is shared and w.shares_sample_stream


def test_replicates_under_model_uncertainty_share_the_samples_random_matrices(tmp_path):
    """The R trajectories of an input sample draw the random reduced matrices of that sample (the
    germ of realisation i of the study without replicates): over 0.3 s the 1e-9 perturbation has not
    grown, so the trajectories of one sample agree to 1e-6 with each other and with realisation i of
    the study without replicates, while different germs move the quantities by much more."""
    kw = dict(name="mu", random={"alpha_br": chaospy.Uniform(95, 105)}, n_samples=3, seed=11,
              qois=["mean_weight_on_bit", "mean_torque_on_bit", "max_lateral_displacement"],
              model_uncertainty={"stiffness": 0.3},
              simulation={"n_elements": 10, "t_end": 0.3, "transient": 0.1})
    one = run(Study(**kw), store=tmp_path / "one.zarr", scheduler="synchronous")
    rep = run(Study(**{**kw, "n_samples": 6}, replicates=2), store=tmp_path / "rep.zarr", scheduler="synchronous")
    assert (one.status.values == 1).all() and (rep.status.values == 1).all()
    for q in kw["qois"]:
        a = one[q].values
        b = rep[q].values.reshape(3, 2)
        np.testing.assert_allclose(b[:, 0], b[:, 1], rtol=1e-6)
        np.testing.assert_allclose(b[:, 0], a, rtol=1e-6)
    spread = np.ptp(one["max_lateral_displacement"].values) / np.mean(one["max_lateral_displacement"].values)
    assert spread > 1e-3  # the germs differ across samples: the agreement above is not trivial
