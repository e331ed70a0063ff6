"""The runner: real LocalCluster, store contract, reproducibility, failures, resume, extension."""

from __future__ import annotations

import json
import warnings

import chaospy
import numpy as np
import pytest
import study_models as m
import xarray as xr
import zarr
from study_helpers import make_client, wait_for

from uqdrill.store.status import status
from uqdrill.study import Study, run
from uqdrill.study.failfast import FailureStop
from uqdrill.study.sampling import generate, realisation_rng

INPUTS_AND_RESULTS = ("status", "replicate", "sample_block")


def study(**kw):
    kw.setdefault("name", "t")
    kw.setdefault("model", m.quadratic)
    kw.setdefault("random", {"a": chaospy.Normal(1, 0.1), "b": chaospy.Uniform(0, 1)})
    kw.setdefault("qois", ["y", "z"])
    kw.setdefault("n_samples", 40)
    kw.setdefault("seed", 11)
    return Study(**kw)


def same_quantities(a: xr.Dataset, b: xr.Dataset, names) -> None:
    assert a.sizes == b.sizes
    for k in (*names, *INPUTS_AND_RESULTS):
        np.testing.assert_array_equal(a[k].values, b[k].values, err_msg=k)


def test_store_follows_the_documented_layout(tmp_path):
    s = study(model=m.curve, qois=["y"], series={"curve": {"dim": "x", "grid": np.linspace(0, 1, 5), "units": "m"}},
              units={"a": "kg"})
    ds = run(s, store=tmp_path / "s.zarr", scheduler="synchronous")
    assert set(ds.dims) == {"realization", "x"}
    assert ds.realization.dtype == np.int64 and list(ds.realization.values) == list(range(40))
    roles = {k: ds[k].attrs["role"] for k in ds.data_vars}
    assert roles == {"a": "input", "b": "input", "y": "qoi", "curve": "series", "status": "meta", "error": "meta", "warning": "meta",
                     "wall_time": "meta", "worker": "meta", "environment": "meta", "attempts": "meta", "replicate": "meta",
                     "sample_block": "meta", "finished_at": "meta"}
    assert ds.status.dtype == np.int8 and ds.status.attrs["flag_meanings"] == "pending ok failed"
    assert ds.attempts.dtype == np.int16 and ds.replicate.dtype == np.int32
    assert ds.curve.dims == ("realization", "x") and ds.curve.attrs["units"] == "m" and ds.a.attrs["units"] == "kg"
    np.testing.assert_allclose(ds.curve.values, ds.a.values[:, None] * np.linspace(0, 1, 5)[None, :])
    a = ds.attrs
    assert a["uqdrill_study_hash"] == s.hash and a["seed"] == 11 and a["sampling_rule"] == "random"
    assert a["n_replicates"] == 0 and json.loads(a["input_names"]) == ["a", "b"]
    assert json.loads(a["qoi_names"]) == ["y"] and json.loads(a["series_names"]) == ["curve"]
    assert json.loads(a["uqdrill_study"])["name"] == "t" and a["uqdrill_version"]
    # zarr v3, chunked along realization, no consolidated metadata
    g = zarr.open_group(tmp_path / "s.zarr", mode="r")
    assert g.metadata.zarr_format == 3 and not (tmp_path / "s.zarr" / ".zmetadata").exists()
    assert g["y"].chunks[0] == a["chunk_size"]


def test_unwritten_results_read_as_nan_and_pending(tmp_path):
    from uqdrill.store import Store

    s = study().validate()
    Store.create(tmp_path / "p.zarr", s.store_layout(), generate(s, 0, 40), version="test")
    ds = xr.open_zarr(tmp_path / "p.zarr", consolidated=False)
    assert (ds.status == 0).all() and np.isnan(ds.y).all() and (ds.error == "").all() and (ds.attempts == 0).all()
    np.testing.assert_array_equal(ds.a.values, generate(s, 0, 40).values[:, 0])


def test_real_local_cluster_gives_the_known_answers(tmp_path, client2):
    ds = run(study(n_samples=200), store=tmp_path / "c.zarr", scheduler=client2)
    assert (ds.status == 1).all()
    np.testing.assert_allclose(ds.y.values, ds.a.values ** 2 + ds.b.values, rtol=1e-15)
    np.testing.assert_array_equal(ds.z.values, 2 * ds.a.values)
    assert set(ds.worker.values) <= set(client2.nthreads())
    assert (ds.attempts == 1).all() and np.isfinite(ds.wall_time).all()


def test_one_and_two_workers_give_identical_quantities(tmp_path, client2):
    s = study(model=m.with_rng, qois=["y", "u"], n_samples=120)
    with make_client(1) as c1:
        one = run(s, store=tmp_path / "one.zarr", scheduler=c1, batch_size=7)
    two = run(s, store=tmp_path / "two.zarr", scheduler=client2)
    sync = run(s, store=tmp_path / "sync.zarr", scheduler="synchronous", batch_size=1)
    same_quantities(one, two, ("a", "b", "y", "u"))
    same_quantities(one, sync, ("a", "b", "y", "u"))
    # each realisation has its own stream, SeedSequence(seed, spawn_key=(i,))
    assert two.u.values[5] == realisation_rng(11, 5).random()
    assert len(set(two.worker.values)) == 2


def test_model_exceptions_are_recorded_as_failed_and_the_study_goes_on(tmp_path, client2):
    s = study(model=m.flaky, qois=["y"], n_samples=100)
    with pytest.warns(RuntimeWarning, match=r"of 100 realisations failed"):
        ds = run(s, store=tmp_path / "f.zarr", scheduler=client2)
    a = ds.a.values
    bad = a > 1.1
    assert bad.any() and (~bad).any()
    np.testing.assert_array_equal(ds.status.values, np.where(bad, 2, 1))
    assert all(e.startswith("RuntimeError: a = ") and "too large" in e for e in ds.error.values[bad])
    assert (ds.error.values[~bad] == "").all()
    assert np.isnan(ds.y.values[bad]).all()
    np.testing.assert_allclose(ds.y.values[~bad], 3 * a[~bad])
    st = status(tmp_path / "f.zarr")
    assert st["counts"] == {"pending": 0, "ok": int((~bad).sum()), "failed": int(bad.sum())}
    assert sum(st["errors"].values()) == int(bad.sum())


def test_bad_model_outputs_fail_with_a_clear_message(tmp_path):
    grid = {"curve": {"dim": "x", "grid": np.linspace(0, 1, 5)}}
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        # every row fails: the run stops early (fail fast), naming the cause; the finished rows are failed
        with pytest.raises(FailureStop, match="must be 1-d of length 5"):
            run(study(model=m.bad_curve, qois=["y"], series=grid), store=tmp_path / "a.zarr", scheduler="synchronous")
        ds = xr.open_zarr(tmp_path / "a.zarr", consolidated=False)
        done = ds.status.values != 0
        assert done.any() and (ds.status.values[done] == 2).all()
        assert "must be 1-d of length 5" in str(ds.error.values[0])
        ds = run(study(model=m.missing_qoi, qois=["y"]), store=tmp_path / "b.zarr", scheduler="synchronous",
                 max_failure_rate=1.0)  # 1: never stop, every row runs
        assert (ds.status == 2).all() and "has no quantity 'y'" in str(ds.error.values[0])


def test_model_class_is_built_once_per_worker_and_gets_base_values(tmp_path, client2):
    logs = tmp_path / "builds"
    logs.mkdir()
    s = Study(name="cls", model=m.Counting, base={"offset": 10.0}, random={"a": chaospy.Uniform(0, 1)},
              simulation={"log_dir": str(logs)}, n_samples=150, seed=1)
    ds = run(s, store=tmp_path / "cls.zarr", scheduler=client2, batch_size=3)
    assert (ds.status == 1).all() and ds.y.attrs["units"] == "m"
    np.testing.assert_allclose(ds.y.values, ds.a.values + 10.0)
    builds = list(logs.iterdir())
    assert 1 <= len(builds) <= 2  # 50 tasks on 2 workers: one build per worker process
    assert len({p.name.split("-")[1] for p in builds}) == len(builds)


def test_model_that_cannot_be_built_stops_the_run_and_leaves_realisations_pending(tmp_path):
    s = Study(name="broken", model=m.BrokenBuild, random={"a": chaospy.Uniform(0, 1)}, n_samples=10)
    with pytest.raises(ValueError, match="model build failed.*cannot assemble the model"):
        run(s, store=tmp_path / "b.zarr", scheduler="synchronous")
    ds = xr.open_zarr(tmp_path / "b.zarr", consolidated=False)
    assert (ds.status == 0).all()


def test_resume_runs_only_pending_realisations(tmp_path):
    calls = tmp_path / "calls"
    calls.mkdir()
    path = tmp_path / "r.zarr"
    s = study(model=m.quadratic, qois=["y"], n_samples=30)
    full = run(s, store=path, scheduler="synchronous").load()
    g = zarr.open_group(path, mode="r+")
    st = g["status"][:]
    st[[3, 17, 29]] = 0
    g["status"][:] = st
    y = g["y"][:]
    y[[3, 17, 29]] = np.nan
    g["y"][:] = y
    ds = run(s, store=path, scheduler="synchronous", resume=True)
    same_quantities(ds, full, ("a", "b", "y"))
    att = ds.attempts.values
    assert att[3] == 2 and att[17] == 2 and att[0] == 1
    runs = json.loads(ds.attrs["runs"])
    assert [r["outcome"] for r in runs] == ["complete", "complete"]


def test_existing_store_is_refused_without_resume(tmp_path):
    path = tmp_path / "e.zarr"
    run(study(), store=path, scheduler="synchronous")
    with pytest.raises(FileExistsError, match="already exists.*--resume"):
        run(study(), store=path, scheduler="synchronous")


def test_store_of_another_study_is_refused_before_any_work(tmp_path):
    path = tmp_path / "o.zarr"
    run(study(), store=path, scheduler="synchronous")
    before = zarr.open_group(path, mode="r")["finished_at"][:]
    other = study(random={"a": chaospy.Normal(1, 0.2), "b": chaospy.Uniform(0, 1)})
    with pytest.raises(ValueError, match=r"made by another study.*differ in: random"):
        run(other, store=path, scheduler="synchronous", resume=True)
    np.testing.assert_array_equal(zarr.open_group(path, mode="r")["finished_at"][:], before)


@pytest.mark.parametrize("rule,kw", [("random", {}), ("sobol", {"n_replicates": 4}),
                                     ("halton", {"n_replicates": 4}), ("latin_hypercube", {})])
def test_extension_with_n_samples_is_consistent_with_the_rule(tmp_path, rule, kw):
    s = study(rule=rule, n_samples=16, **kw)
    run(s, store=tmp_path / "ext.zarr", scheduler="synchronous", chunk_size=16)
    ext = run(s, store=tmp_path / "ext.zarr", scheduler="synchronous", n_samples=40)
    assert ext.sizes["realization"] == 40 and (ext.status == 1).all()
    np.testing.assert_allclose(ext.y.values, ext.a.values ** 2 + ext.b.values)
    if rule == "latin_hypercube":
        assert list(np.unique(ext.sample_block.values)) == [0, 1]
        u = chaospy.Uniform(0, 1).fwd(ext.b.values[16:])  # the new block is its own LHS
        assert sorted(np.floor(u * 24).astype(int)) == list(range(24))
    else:
        direct = run(s, store=tmp_path / "direct.zarr", scheduler="synchronous", n_samples=40)
        np.testing.assert_array_equal(ext.a.values, direct.a.values)
        np.testing.assert_array_equal(ext.y.values, direct.y.values)
        np.testing.assert_array_equal(ext.replicate.values, direct.replicate.values)
    with pytest.raises(ValueError, match="can only extend"):
        run(s, store=tmp_path / "ext.zarr", scheduler="synchronous", n_samples=20)


def test_stopping_rule_runs_batches_until_the_target_is_met(tmp_path):
    s = study(model=m.declared, random={"a": chaospy.Normal(10, 1)}, qois=["y"], n_samples=50)
    ds = run(s, store=tmp_path / "stop.zarr", scheduler="synchronous", target_rel_error=0.01, qoi="y",
             max_samples=5000)
    checks = json.loads(ds.attrs["stopping"])
    assert len(checks) >= 2 and checks[-1]["met"] and not checks[0]["met"]
    assert [c["n"] for c in checks] == sorted(c["n"] for c in checks)
    n = ds.sizes["realization"]
    # need about (1.96 * 1 / (0.01 * 10))^2 = 384 realisations
    assert 300 <= n <= 1000
    y = ds.y.values
    hw = 1.96 * y.std(ddof=1) / np.sqrt(n)
    assert hw <= 0.0101 * abs(y.mean())


def test_stopping_rule_on_qmc_uses_replicate_means_and_respects_max_samples(tmp_path):
    s = study(model=m.declared, random={"a": chaospy.Normal(10, 1)}, qois=["y"], rule="sobol", n_samples=16,
              n_replicates=8)
    ds = run(s, store=tmp_path / "q.zarr", scheduler="synchronous", target_rel_error=1e-9, qoi="y",
             max_samples=64)
    checks = json.loads(ds.attrs["stopping"])
    assert [c["n"] for c in checks] == [16, 32, 64]
    assert all(c["method"] == "replicate-t" and c["dof"] == 7 for c in checks)
    assert not checks[-1]["met"] and ds.sizes["realization"] == 64
    means = [ds.y.values[ds.replicate.values == r].mean() for r in range(8)]
    assert checks[-1]["mean"] == pytest.approx(np.mean(means))


def _store_with_a_missing_chunk(tmp_path):
    """(study, store path, chunk file): a store of 32 realisations whose second chunk of y was deleted."""
    s = study(n_samples=32)
    path = tmp_path / "r.zarr"
    run(s, store=path, scheduler="synchronous", chunk_size=16)
    g = zarr.open_group(path, mode="r")
    chunk = path / "y" / g["y"].metadata.encode_chunk_key((1,))
    chunk.unlink()
    return s, path, chunk


def test_a_flag_refused_against_an_existing_store_leaves_it_untouched(tmp_path):
    # max_samples below the first batch, --n-samples below the store: refused under the store's lock, before
    # its damaged chunk is repaired (the chunk stays missing, no line of the verify or the repair)
    s, path, chunk = _store_with_a_missing_chunk(tmp_path)
    said: list[str] = []
    with pytest.raises(ValueError, match="max_samples = 20 is below the 32 realisations of the first batch"):
        run(s, store=path, scheduler="synchronous", resume=True, target_rel_error=0.1, qoi="y", max_samples=20,
            echo=said.append)
    with pytest.raises(ValueError, match="can only extend"):
        run(s, store=path, scheduler="synchronous", n_samples=20, echo=said.append)
    assert said == [] and not chunk.exists()
    ds = run(s, store=path, scheduler="synchronous", resume=True, echo=said.append)  # repaired now
    assert any("damaged chunk" in line for line in said) and (ds.status == 1).all()


def test_a_bad_cluster_profile_is_refused_before_an_existing_store_is_touched(tmp_path):
    # a keyword LocalCluster does not know, an ssh profile without hosts: refused when the profile is read,
    # before the store plan takes the lock and repairs the damaged chunk (it used to be at the cluster's start)
    s, path, chunk = _store_with_a_missing_chunk(tmp_path)
    bad = tmp_path / "bad.yaml"
    said: list[str] = []
    for text, error in (("type: local\ncluster:\n  threads_per_workr: 1\n", "is not a keyword of distributed.LocalCluster"),
                        ("type: ssh\ncluster: {}\n", "an ssh profile needs cluster.hosts")):
        bad.write_text(text)
        with pytest.raises(ValueError, match=error):
            run(s, store=path, cluster=str(bad), resume=True, echo=said.append)
    assert said == [] and not chunk.exists()


def test_status_reports_counts_rate_and_runs(tmp_path, client2):
    path = tmp_path / "st.zarr"
    run(study(n_samples=64), store=path, scheduler=client2)
    st = status(path)
    assert st["counts"] == {"pending": 0, "ok": 64, "failed": 0}
    assert st["rate"] and st["rate"] > 0 and not st["running"] and st["eta_seconds"] is None
    assert st["last_run"]["outcome"] == "complete" and st["last_run"]["workers"] == 2


def test_local_cluster_profile_from_environments(tmp_path):
    from uqdrill.study.cluster import find_profile, load_profile

    prof = load_profile(find_profile("local"))
    assert prof["type"] == "local" and prof["cluster"]["threads_per_worker"] == 1
    ds = run(study(n_samples=20), store=tmp_path / "p.zarr", cluster="local", workers=1)
    assert (ds.status == 1).all() and len(set(ds.worker.values)) == 1
    assert "environments/local.yaml" in json.loads(ds.attrs["runs"])[0]["scheduler"]


def test_realisation_that_kills_its_worker_is_retried_bounded_then_recorded_failed(tmp_path):
    import dask
    import distributed  # noqa: F401  (its config defaults must exist before dask.config.set)

    s = Study(name="crash", model=m.crash_worker, random={"a": chaospy.Uniform(0, 1)}, qois=["y"], n_samples=24,
              seed=3)
    a = generate(s, 0, 24).values[:, 0]
    bad = a > 0.85
    assert 1 <= bad.sum() <= 4
    with dask.config.set({"distributed.scheduler.allowed-failures": 0}):
        with make_client(2) as c:
            with pytest.warns(RuntimeWarning, match="failed"):
                ds = run(s, store=tmp_path / "crash.zarr", scheduler=c, batch_size=1, max_attempts=2)
    st, err = ds.status.values, ds.error.values
    assert (st[bad] == 2).all() and all("worker lost: KilledWorker" in e for e in err[bad])
    # two strikes each (running alone when its worker died, max_attempts = 2); under load one may also
    # have been lost once beside another crashing realisation, which runs it again without a strike
    assert all("running alone on its worker when the worker died, 2 time(s) (max_attempts = 2)" in e
               for e in err[bad]), repr(err[bad].tolist())
    assert (ds.attempts.values[bad] >= 2).all()
    # a realisation queued on a worker that a crashing one takes down is lost with it (and
    # retried); with allowed-failures 0 an unlucky one can be lost twice: then it says so
    ok = st == 1
    np.testing.assert_array_equal(ds.y.values[ok], 2 * a[ok])
    assert all("worker lost: KilledWorker" in e for e in err[~bad & ~ok]), repr(list(zip(st.tolist(), err.tolist())))
    assert ok[~bad].mean() >= 0.75


def test_retry_failed_on_resume_runs_failed_realisations_again(tmp_path):
    s = study(model=m.flaky, qois=["y"], n_samples=30)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        first = run(s, store=tmp_path / "rf.zarr", scheduler="synchronous").load()
        # the retried rows all fail again (a deterministic model): max_failure_rate=1 lets them all run
        again = run(s, store=tmp_path / "rf.zarr", scheduler="synchronous", resume=True, retry_failed=True,
                    max_failure_rate=1.0)
    failed = first.status.values == 2
    assert failed.any()
    np.testing.assert_array_equal(again.attempts.values, np.where(failed, 2, 1))
    np.testing.assert_array_equal(again.status.values, first.status.values)  # deterministic model


@pytest.mark.parametrize("progress", [True, "log"])
def test_progress_bar_and_log_lines_show_the_failure_count(tmp_path, capsys, progress):
    lines = []
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        run(study(model=m.flaky, qois=["y"], n_samples=30), store=tmp_path / "p.zarr", scheduler="synchronous",
            progress=progress, echo=lines.append)
    err = capsys.readouterr().err
    if progress is True:
        assert "failed=" in err and "30/30" in err
    else:
        assert any(s.startswith("30/30 run: ok ") and ", failed " in s for s in lines)
    assert any("running 't'" in s for s in lines)


def test_unreachable_scheduler_is_a_clear_error_and_writes_no_store(tmp_path, monkeypatch):
    import uqdrill.study.cluster as cluster
    from study_helpers import free_port

    monkeypatch.setattr(cluster, "CONNECT_TIMEOUT", "1s")
    with pytest.raises(ValueError, match="cannot connect to the Dask scheduler"):
        run(study(), store=tmp_path / "none.zarr", scheduler=f"tcp://127.0.0.1:{free_port()}")
    assert not (tmp_path / "none.zarr").exists()


def test_time_limit_fails_a_hung_realisation_restarts_its_worker_and_the_study_goes_on(tmp_path):
    s = Study(name="hang", model=m.hang, random={"a": chaospy.Uniform(0, 1)}, qois=["y"], n_samples=20, seed=2)
    a = generate(s, 0, 20).values[:, 0]
    bad = a > 0.8
    assert bad.sum() == 2
    with make_client(2) as c:
        with pytest.warns(RuntimeWarning, match="failed"):
            ds = run(s, store=tmp_path / "hang.zarr", scheduler=c, time_limit=1.0)
        wait_for(lambda: len(c.nthreads()) == 2, timeout=60, what="the restarted workers")
    np.testing.assert_array_equal(ds.status.values, np.where(bad, 2, 1))
    assert all(e.startswith("TimeoutError: the realisation ran longer than the time limit of 1 s")
               for e in ds.error.values[bad])
    np.testing.assert_array_equal(ds.y.values[~bad], 2 * a[~bad])
