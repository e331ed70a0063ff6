"""The shipped study scripts and cluster profiles are valid (no simulation is run here)."""

from __future__ import annotations

import math

import pytest
from study_helpers import REPO

from uqdrill.study import load_study
from uqdrill.study.cluster import cluster_from_profile, find_profile, load_profile

STUDIES = ["quick", "bit_rock_uncertainty", "friction_stiffness"]


@pytest.mark.parametrize("name", STUDIES)
def test_shipped_study_validates_against_the_drillstring_model(name):
    s = load_study(REPO / "studies" / f"{name}.py")
    assert s.name == name and s.is_drillstring
    assert "rop" in s.qoi_names()
    for spec in s.series_specs().values():
        assert spec["dim"] == "time" and spec["grid"][0] == 0.0
    for lo, hi in s.supports():
        assert lo >= 0.0


def test_quick_study_is_small():
    s = load_study(REPO / "studies" / "quick.py")
    assert s.simulation["n_elements"] <= 50 and s.simulation["t_end"] <= 2.0 and s.n_samples <= 32


def test_bit_rock_study_is_the_maximum_entropy_gamma_with_mean_180():
    import chaospy

    s = load_study(REPO / "studies" / "bit_rock_uncertainty.py")
    assert s.input_names == ("alpha_br",)
    dist = s.joint
    assert float(chaospy.E(dist)) == pytest.approx(180.0)
    assert float(chaospy.Std(dist)) / 180.0 == pytest.approx(0.10)
    assert s.supports() == [(0.0, math.inf)]


def test_friction_stiffness_study_randomises_mu_fs_and_k_fs1():
    s = load_study(REPO / "studies" / "friction_stiffness.py")
    assert set(s.input_names) == {"mu_fs", "k_fs1"}


@pytest.mark.parametrize("name,cls", [("slurm", "SLURMCluster"), ("pbs", "PBSCluster")])
def test_jobqueue_profiles_build_their_cluster_and_job_script(name, cls, tmp_path):
    pytest.importorskip("dask_jobqueue")
    import psutil

    prof = load_profile(find_profile(name))
    assert prof["type"] == name and prof["watchdog"] >= 600  # queue waits are not hangs
    kwargs = dict(prof["cluster"])
    # what the profile exposes: the cluster's interface only, TLS, no dashboard
    assert kwargs["interface"] and kwargs["security"] is True
    assert kwargs["scheduler_options"]["dashboard"] is False
    assert kwargs["scheduler_options"]["dashboard_address"].startswith("127.0.0.1:")
    # here: bind the loopback instead of the compute nodes' interface, which this machine lacks
    kwargs["scheduler_options"] = {**kwargs["scheduler_options"], "host": "127.0.0.1"}
    kwargs["log_directory"] = None
    kwargs["local_directory"] = "/tmp"
    kwargs["shared_temp_directory"] = str(tmp_path)
    import dask_jobqueue

    cluster = getattr(dask_jobqueue, cls)(**kwargs)  # no job is submitted before scale/adapt
    try:
        script = cluster.job_script()
        assert "--lifetime 55m" in script and "source ~/venvs/uqdrill/bin/activate" in script
        assert "--nthreads 1" in script
        assert cluster.scheduler_address.startswith("tls://127.0.0.1:")
        assert f"--interface {prof['cluster']['interface']}" in script and "--tls-key" in script
        keys = [p for p in tmp_path.iterdir() if ".worker.key." in p.name]
        assert keys and all(p.stat().st_mode & 0o077 == 0 for p in keys)  # the key is readable by you only
        listening = {c.laddr.ip for c in psutil.Process().net_connections() if c.status == "LISTEN"}
        assert listening <= {"127.0.0.1"}, listening
    finally:
        cluster.close()


def test_ssh_profile_is_parsed_and_checks_host_keys(tmp_path):
    prof = load_profile(find_profile("ssh"))
    assert prof["type"] == "ssh" and prof["cluster"]["hosts"][0]
    assert prof["cluster"]["worker_options"]["nthreads"] == 1
    assert "known_hosts" not in (prof["cluster"].get("connect_options") or {})  # asyncssh checks ~/.ssh/known_hosts
    assert prof["cluster"]["scheduler_options"]["dashboard"] is False


def test_a_profile_with_an_unknown_local_cluster_keyword_is_refused_before_any_work(tmp_path):
    p = tmp_path / "bad.yaml"
    p.write_text("type: local\ncluster:\n  n_workers: 1\n  threads_per_workr: 1\n")
    with pytest.raises(ValueError, match=r"'threads_per_workr' is not a keyword of distributed.LocalCluster "
                                         r"\(nor of its workers\) \(did you mean 'threads_per_worker'"):
        cluster_from_profile(load_profile(p))
    p.write_text("type: local\nwatchdog: -1\n")
    with pytest.raises(ValueError, match="watchdog = -1 must be a number of seconds"):
        load_profile(p)


def test_bad_profiles_are_rejected(tmp_path):
    p = tmp_path / "x.yaml"
    p.write_text("type: kubernetes\n")
    with pytest.raises(ValueError, match="type 'kubernetes' is not one of"):
        load_profile(p)
    p.write_text("type: ssh\ncluster: {}\n")
    with pytest.raises(ValueError, match="needs cluster.hosts"):
        cluster_from_profile(load_profile(p))
    with pytest.raises(FileNotFoundError, match="cluster profile 'nope' not found"):
        find_profile("nope")


def test_model_uncertainty_study_declares_random_reduced_matrices():
    s = load_study(REPO / "studies" / "model_uncertainty.py")
    assert s.simulation["transient"] >= 13.0 and s.simulation["t_end"] - s.simulation["transient"] >= 20.0
    assert s.simulation["n_elements"] >= 100
    assert s.is_drillstring and s.input_names == ()
    assert s.model_uncertainty_spec == {"stiffness": 0.1, "mass": 0.0, "axial_correction": "nominal", "gravity": "nominal"}
    assert {"rop", "n_shocks", "stick_slip_severity"} <= set(s.qoi_names())
    rec = s.model_uncertainty_record()
    assert rec["matrix_size"]["stiffness"] == rec["matrix_size"]["mass"] == 57  # 100 elements (56 at 40)


def test_quick_multifidelity_study_loads_with_its_models():
    from uqdrill.study import MultifidelityStudy

    s = load_study(REPO / "studies" / "quick_mf.py")
    assert isinstance(s, MultifidelityStudy) and s.models == ("high", "short", "lumped")
    assert s.high_study(16).simulation["prefixes"] == [20.0]
    assert "mean_weight_on_bit__to_20s" in s.high_study(16).qoi_names()
    assert s.fidelity_study("lumped", 0, 4).simulation["t_end"] == 33.85
    assert s.fidelity_study("short", 20, 4).first_sample == 20


def test_a_missing_cluster_package_is_refused_when_the_profile_is_read(tmp_path, monkeypatch):
    """A job-queue or ssh profile without its optional package: one line naming the extra, when the profile
    is read (before the store plan), not when the cluster starts."""
    import sys

    for name in ("dask_jobqueue", "asyncssh"):
        monkeypatch.setitem(sys.modules, name, None)  # an import of it raises ImportError
    for kind, cluster, module in (("slurm", "{}", "dask_jobqueue"), ("pbs", "{}", "dask_jobqueue"),
                                  ("ssh", "{hosts: [a, b]}", "asyncssh")):
        p = tmp_path / f"{kind}.yaml"
        p.write_text(f"type: {kind}\ncluster: {cluster}\n")
        with pytest.raises(ValueError, match=rf"the {kind} cluster profile needs the package '{module}'.*"
                                             r"pip install 'uqdrill\[cluster\]'"):
            load_profile(p)
