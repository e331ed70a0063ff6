"""`uqdrill run` / `uqdrill status`: bad study files fail before any work; SIGKILL and Ctrl-C of
the driver, then --resume, give the store of an uninterrupted run."""

from __future__ import annotations

import json
import signal
import textwrap
import time

import numpy as np
import pytest
import xarray as xr
import zarr
from study_helpers import PYTHON, REPO, wait_for, write_study
from processes import ok_count

from uqdrill.cli import main
from uqdrill.study import load_study, run

HEADER = "import chaospy\nimport numpy as np\nfrom uqdrill.study import Study\n"

CUSTOM = HEADER + textwrap.dedent("""
    def model(v):
        return {"y": 2.0 * v["a"]}

    study = Study(name="cli", model=model, random={"a": chaospy.Uniform(0, 1)}, qois=["y"],
                  n_samples=NSAMPLES, seed=5)
""")

BAD_FILES = {
    "syntax error": (HEADER + "study = Study(name='x',\n    n_samples=)\n", r"bad\.py:5: syntax error"),
    "unknown parameter name": (HEADER + "study = Study(name='x', random={'mu_fss': chaospy.Uniform(0, 1e-3)})\n",
                               r"'mu_fss' is not a drillstring parameter \(did you mean 'mu_fs'"),
    "support leaves the valid range": (
        HEADER + "study = Study(name='x', random={'k_fs1': chaospy.Normal(1e10, 2e9)})\n",
        r"'k_fs1'.*support.*\(-inf.*allowed range of 'k_fs1': \(0, inf\)"),
    "n_samples <= 0": (HEADER + "study = Study(name='x', random={'mu_fs': chaospy.Uniform(0, 1e-3)}, n_samples=0)\n",
                       r"bad\.py:4: error in study file: ValueError: study 'x': n_samples = 0 must be a positive"),
    "unknown rule": (HEADER + "study = Study(name='x', rule='montecarlo')\n", r"unknown sampling rule 'montecarlo'"),
    "unknown qoi": (HEADER + "def f(v):\n    return {'y': 1.0}\nf.qoi_names = ('y',)\n"
                    "study = Study(name='x', model=f, random={'a': chaospy.Uniform(0, 1)}, qois=['yy'])\n",
                    r"unknown quantity of interest 'yy' \(did you mean 'y'\?\)"),
    "no study": ("x = 1\n", r"must define a module-level `study = Study"),
    "unknown simulation setting": (HEADER + "study = Study(name='x', simulation={'t_ned': 1.0})\n",
                                   r"simulation settings: unknown simulation setting\(s\) \['t_ned'\]"),
}


@pytest.mark.parametrize("case", list(BAD_FILES))
def test_bad_study_file_gives_a_clear_error_before_any_work(tmp_path, capsys, monkeypatch, case):
    body, pattern = BAD_FILES[case]
    p = write_study(tmp_path, body, "bad.py")
    monkeypatch.chdir(tmp_path)
    started = []
    import uqdrill.study.cluster as cl

    monkeypatch.setattr(cl, "local_cluster", lambda *a, **k: started.append(1))
    rc = main(["run", str(p), "--store", str(tmp_path / "out.zarr")])
    err = capsys.readouterr().err
    assert rc == 2
    assert err.startswith("uqdrill run: error: ")
    import re

    assert re.search(pattern, err, re.S), err
    assert not (tmp_path / "out.zarr").exists() and not (tmp_path / "results").exists()
    assert not started


def test_store_made_by_another_study_is_refused_before_any_work(tmp_path, capsys):
    a = write_study(tmp_path, CUSTOM.replace("NSAMPLES", "8"), "a.py")
    b = write_study(tmp_path, CUSTOM.replace("NSAMPLES", "8").replace("Uniform(0, 1)", "Uniform(0, 2)"), "b.py")
    store = tmp_path / "s.zarr"
    assert main(["run", str(a), "--store", str(store), "--scheduler", "synchronous", "--no-progress"]) == 0
    mtime = (store / "zarr.json").stat().st_mtime_ns
    rc = main(["run", str(b), "--store", str(store), "--resume", "--scheduler", "synchronous"])
    err = capsys.readouterr().err
    assert rc == 2 and "was made by another study" in err and "differ in: random" in err
    assert (store / "zarr.json").stat().st_mtime_ns == mtime


def test_existing_store_needs_resume_and_n_samples_extends_it(tmp_path, capsys):
    p = write_study(tmp_path, CUSTOM.replace("NSAMPLES", "12"), "c.py")
    store = str(tmp_path / "c.zarr")
    args = ["run", str(p), "--store", store, "--scheduler", "synchronous", "--no-progress"]
    assert main(args) == 0
    assert main(args) == 2
    assert "already exists (12 realisations); use --resume" in capsys.readouterr().err
    assert main(args + ["--n-samples", "20"]) == 0
    assert "extended" in capsys.readouterr().err
    assert main(["status", store]) == 0
    out = capsys.readouterr().out
    assert "total    20" in out and "ok             20" in out
    assert main(["status", store, "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["counts"] == {"pending": 0, "ok": 20, "failed": 0}


def test_stopping_rule_flags_are_checked(tmp_path, capsys):
    p = write_study(tmp_path, CUSTOM.replace("NSAMPLES", "12"), "d.py")
    assert main(["run", str(p), "--target-rel-error", "0.1"]) == 2
    assert "--target-rel-error needs --qoi" in capsys.readouterr().err
    assert main(["run", str(p), "--qoi", "y"]) == 2
    assert main(["run", str(p), "--target-rel-error", "0.1", "--qoi", "nope", "--store", str(tmp_path / "x.zarr")]) == 2
    assert "not a kept quantity" in capsys.readouterr().err


SLOW = HEADER + textwrap.dedent("""
    import os
    import time

    def model(v, rng):
        time.sleep(float(os.environ.get("UQDRILL_TEST_SLEEP", "0.03")))
        return {"y": 2.0 * v["a"], "u": rng.random()}

    study = Study(name="slow", model=model, random={"a": chaospy.Uniform(0, 1)}, qois=["y", "u"],
                  n_samples=160, seed=9)
""")


_ok_count = ok_count


def _assert_same_as_uninterrupted(store, study_file, tmp_path, monkeypatch):
    monkeypatch.setenv("UQDRILL_TEST_SLEEP", "0")  # same model, no waiting
    ref = run(load_study(study_file), store=tmp_path / "ref.zarr", scheduler="synchronous")
    ds = xr.open_zarr(store, consolidated=False)
    assert ds.sizes == ref.sizes
    for k in ("a", "y", "u", "status", "replicate", "sample_block", "realization"):
        np.testing.assert_array_equal(ds[k].values, ref[k].values, err_msg=k)


def test_sigkill_of_the_driver_then_resume_gives_the_uninterrupted_store(tmp_path, procs, monkeypatch, capsys):
    study_file = write_study(tmp_path, SLOW, "slow.py")
    store = tmp_path / "slow.zarr"
    cmd = [PYTHON, "-m", "uqdrill", "run", str(study_file), "--store", str(store), "--workers", "2", "--batch-size", "2"]
    p = procs.start(cmd, cwd=str(tmp_path))
    wait_for(lambda: _ok_count(store) >= 30, timeout=60, what="30 finished realisations")
    procs.kill(p, signal.SIGKILL)  # the driver and its local cluster, without warning
    p.wait(timeout=10)
    time.sleep(0.2)
    g = zarr.open_group(store, mode="r")
    st, y, a = g["status"][:], g["y"][:], g["a"][:]
    assert 30 <= (st == 1).sum() < 160  # killed mid-run, what was flushed is there
    np.testing.assert_array_equal(y[st == 1], 2 * a[st == 1])  # and consistent
    assert np.isnan(y[st == 0]).all()
    done_before = (st == 1).copy()
    fin_before = g["finished_at"][:]
    assert main(["status", str(store)]) == 0  # the lock of the killed driver tells it is gone
    out = capsys.readouterr().out
    assert "its driver is gone (killed?)" in out and "not running on this host" in out, out
    assert f"ok       {int((st == 1).sum()):>8}" in out and "ETA" not in out
    r = procs.start(cmd + ["--resume"], cwd=str(tmp_path))
    assert r.wait(timeout=120) == 0, r.stderr.read().decode()
    err = r.stderr.read().decode()
    assert f"{int(done_before.sum())} realisations already finished" in err
    assert "took over the lock" in err and "its driver is gone" in err
    _assert_same_as_uninterrupted(store, study_file, tmp_path, monkeypatch)
    # finished realisations were not recomputed
    fin_after = zarr.open_group(store, mode="r")["finished_at"][:]
    np.testing.assert_array_equal(fin_after[done_before], fin_before[done_before])
    runs = json.loads(zarr.open_group(store, mode="r").attrs["runs"])
    assert [r["outcome"] for r in runs] == [None, "complete"]  # the killed run never recorded an end


def test_ctrl_c_stops_cleanly_keeping_finished_realisations(tmp_path, procs, monkeypatch):
    study_file = write_study(tmp_path, SLOW, "slow.py")
    store = tmp_path / "int.zarr"
    cmd = [PYTHON, "-m", "uqdrill", "run", str(study_file), "--store", str(store), "--workers", "1"]
    # 0.1 s per realisation (16 s in all): on a loaded machine the first results become visible
    # late, and Ctrl-C must still land in the middle of the run
    # SIGINT at its default (Python's KeyboardInterrupt): a suite started in the background by a
    # non-interactive shell inherits SIGINT ignored, and so would the driver
    p = procs.start(cmd, cwd=str(tmp_path), env={"UQDRILL_TEST_SLEEP": "0.1"},
                    preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    wait_for(lambda: _ok_count(store) >= 10, timeout=60, what="10 finished realisations")
    procs.kill(p, signal.SIGINT, group=False)  # Ctrl-C to the driver
    assert p.wait(timeout=60) == 130
    err = p.stderr.read().decode()
    assert "interrupted:" in err and "--resume" in err
    g = zarr.open_group(store, mode="r")
    st = g["status"][:]
    assert 10 <= (st == 1).sum() < 160
    assert json.loads(g.attrs["runs"])[-1]["outcome"] == "interrupted"
    r = procs.start(cmd + ["--resume", "--no-progress"], cwd=str(tmp_path))
    assert r.wait(timeout=120) == 0, r.stderr.read().decode()
    _assert_same_as_uninterrupted(store, study_file, tmp_path, monkeypatch)


def test_python_m_uqdrill_help_lists_run_and_status():
    import subprocess

    out = subprocess.run([PYTHON, "-m", "uqdrill", "--help"], capture_output=True, text=True, cwd=str(REPO), timeout=60)
    assert out.returncode == 0 and "run" in out.stdout and "status" in out.stdout


def test_the_command_line_starts_without_the_statistics_or_xarray():
    """Every command pays for what the parser imports: building it (all commands' options and their
    defaults) imports neither the statistics, the report, xarray, pandas, dask nor the kernel."""
    import subprocess
    import sys

    heavy = ("uqdrill.stats", "uqdrill.report", "uqdrill.physics.integrate", "xarray", "pandas", "dask", "numba")
    code = ("import sys; from uqdrill.cli import build_parser; build_parser(); "
            f"print(sorted(m for m in sys.modules if m.split('.')[0] in {heavy!r} or m.startswith({heavy!r})))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120, check=True)
    assert out.stdout.strip() == "[]", out.stdout
