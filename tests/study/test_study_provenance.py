"""Provenance: each realisation records the kind of machine and library set that computed it,
the store describes every kind, and status and report flag a store filled by more than one."""

from __future__ import annotations

import json

import chaospy
import numpy as np
import study_models as m
from study_helpers import make_client

from uqdrill.report import summarize
from uqdrill.store import provenance
from uqdrill.store.schema import Attr
from uqdrill.store.status import format_status, status
from uqdrill.study import Study, run


def _study(n=24):
    return Study(name="prov", model=m.quadratic, random={"a": chaospy.Normal(1, 0.1), "b": chaospy.Uniform(0, 1)},
                 qois=["y", "z"], n_samples=n, seed=3)


def test_environment_names_the_cpu_blas_and_library_versions_and_its_kind_ignores_the_host():
    env = provenance.environment()
    assert env["cpu"]["model"] and env["cpu"]["machine"]
    assert set(env["versions"]) >= {"python", "uqdrill", "numpy", "scipy", "numba", "llvmlite"}
    assert any(b["library"] in ("openblas", "mkl", "blis", "accelerate", "flexiblas") for b in env["blas"]), env["blas"]
    k = provenance.kind(env)
    assert len(k) == 12 and k == provenance.kind()
    assert provenance.kind({**env, "host": "elsewhere"}) == k  # where, not what
    assert provenance.kind({**env, "blas": [{**env["blas"][0], "kernel": "SkylakeX"}]}) != k


def test_rows_record_their_kind_on_a_real_cluster_and_one_kind_is_not_flagged(tmp_path):
    with make_client(2) as client:
        ds = run(_study(), store=tmp_path / "s.zarr", scheduler=client)
    me = provenance.kind()
    assert (ds.environment.values == me).all()  # the workers are this machine
    envs = json.loads(ds.attrs[Attr.ENVIRONMENTS])
    assert list(envs) == [me] and envs[me]["hosts"] == [provenance.environment()["host"]]
    assert envs[me]["cpu"] == provenance.environment()["cpu"] and "host" not in envs[me]
    rec = json.loads(ds.attrs[Attr.RUNS])[-1]
    assert rec["environments"] == {me: 24} and rec["driver_environment"] == me
    st = status(tmp_path / "s.zarr")
    assert st["environments"] == {me: 24} and st["mixed_machines"] is None
    text = format_status(st)
    assert f"machine  {me}: " in text and "mixed machines" not in text
    assert summarize(ds, bootstrap=False)["machines"]["mixed"] is None


def test_a_store_extended_on_another_kind_of_machine_is_flagged_in_status_and_report(tmp_path, monkeypatch):
    path = tmp_path / "s.zarr"
    run(_study(16), store=path, scheduler="synchronous")
    me = provenance.kind()
    other = {**provenance.environment(), "cpu": {"model": "Other CPU", "machine": "x86_64", "compile_target": "other"}}
    monkeypatch.setattr(provenance, "environment", lambda: dict(other))
    monkeypatch.setattr(provenance, "kind", lambda env=None: "0123456789ab")
    ds = run(_study(24), store=path, scheduler="synchronous", n_samples=24)
    assert list(ds.environment.values[:16]) == [me] * 16 and list(ds.environment.values[16:]) == ["0123456789ab"] * 8
    st = status(path)
    assert st["environments"] == {me: 16, "0123456789ab": 8}
    text = format_status(st)
    assert "warning  mixed machines: the realisations were computed on 2 kinds" in text
    assert "0123456789ab: Other CPU (other)" in text
    mach = summarize(ds, bootstrap=False)["machines"]
    assert mach["mixed"].startswith("mixed machines") and "16 on " + me in mach["mixed"]


def test_a_store_written_before_the_record_reads_without_it(tmp_path):
    import xarray as xr

    from uqdrill.store.synthetic import write_store

    write_store(tmp_path / "old.zarr", inputs={"a": np.arange(8.0)}, qois={"y": np.arange(8.0)})
    from uqdrill.store.reader import machines

    ds = xr.open_zarr(tmp_path / "old.zarr", consolidated=False)
    assert "environment" not in ds.variables
    assert machines(ds) == {"counts": {}, "lines": [], "mixed": None}
