"""A design store is resumable and extendable like any store: a SIGKILLed or interrupted driver then
--resume, and an extension with --n-samples (also one interrupted), give the store of an
uninterrupted run bit for bit; damaged design columns are regenerated."""

from __future__ import annotations

import signal
import sys
import textwrap
import time
from pathlib import Path

import numpy as np
import zarr
from processes import ok_count, wait_for

from uqdrill.cli import main

PYTHON = sys.executable
HERE = Path(__file__).parent

STUDY = textwrap.dedent("""
    import sys
    sys.path.insert(0, {here!r})
    import chaospy
    from opt_models import stop_after
    from uqdrill.study import Study

    study = Study(name="design", model=stop_after, random={{"a": chaospy.Normal(0, 1), "b": chaospy.Uniform(0, 1)}},
                  qois=["y", "z", "w"], design={{"x1": (0.0, 1.0), "x2": (0.0, 1.0)}}, design_grid={{"x1": 4, "x2": 3}},
                  objective={{"quantity": "y", "sense": "max"}},
                  constraints=[{{"quantity": "z", "statistic": "exceedance", "threshold": 1.0, "upper": 0.1}}],
                  rule=RULE, n_samples=NSAMPLES, seed=11)
""")

#: every array but those that depend on the run
_RUN_DEPENDENT = {"wall_time", "worker", "finished_at", "attempts"}


def _write(tmp_path, n, rule="'random'", name="design.py"):
    p = tmp_path / name
    p.write_text(STUDY.format(here=str(HERE)).replace("NSAMPLES", str(n)).replace("RULE", rule))
    return p


def _arrays(store):
    g = zarr.open_group(store, mode="r")
    return {k: g[k][:] for k in g.array_keys() if k not in _RUN_DEPENDENT}


def _assert_same(a, b):
    A, B = _arrays(a), _arrays(b)
    assert sorted(A) == sorted(B)
    for k in A:
        assert A[k].shape == B[k].shape, k
        if A[k].dtype.kind == "f":
            np.testing.assert_array_equal(A[k], B[k], err_msg=k)
        else:
            assert (A[k] == B[k]).all(), k
    ga, gb = zarr.open_group(a, mode="r"), zarr.open_group(b, mode="r")
    for key in ("design", "sample_blocks", "uqdrill_study_hash"):
        assert ga.attrs[key] == gb.attrs[key], key


def _run(args):
    return main(["run", *map(str, args), "--scheduler", "synchronous", "--no-progress"])


_ok = ok_count


def test_extension_with_n_samples_equals_the_store_created_at_that_size(tmp_path, monkeypatch):
    monkeypatch.setenv("UQDRILL_TEST_SLEEP", "0")
    f = _write(tmp_path, 12 * 10)
    assert _run([f, "--store", tmp_path / "ext.zarr"]) == 0
    assert _run([f, "--store", tmp_path / "ext.zarr", "--n-samples", 12 * 25]) == 0
    assert _run([f, "--store", tmp_path / "ext.zarr", "--n-samples", 12 * 40]) == 0
    f2 = _write(tmp_path, 12 * 40, name="ref.py")
    assert _run([f2, "--store", tmp_path / "ref.zarr"]) == 0
    A, B = _arrays(tmp_path / "ext.zarr"), _arrays(tmp_path / "ref.zarr")
    for k in A:  # the same rows; only the sampling blocks differ
        if k != "sample_block":
            np.testing.assert_array_equal(A[k], B[k], err_msg=k)
    np.testing.assert_array_equal(np.unique(A["sample_block"]), [0, 1, 2])
    # an extension that is not whole samples of the grid is refused naming the grid
    assert _run([f, "--store", tmp_path / "ext.zarr", "--n-samples", 12 * 40 + 5]) == 2


def test_sobol_design_store_extends_in_whole_rounds_of_samples_and_replicates(tmp_path, monkeypatch, capsys):
    monkeypatch.setenv("UQDRILL_TEST_SLEEP", "0")
    f = _write(tmp_path, 12 * 8, rule="'sobol', n_replicates=4")
    assert _run([f, "--store", tmp_path / "s.zarr"]) == 0
    assert _run([f, "--store", tmp_path / "s.zarr", "--n-samples", 12 * 16]) == 0
    f2 = _write(tmp_path, 12 * 16, rule="'sobol', n_replicates=4", name="ref.py")
    assert _run([f2, "--store", tmp_path / "ref.zarr"]) == 0
    A, B = _arrays(tmp_path / "s.zarr"), _arrays(tmp_path / "ref.zarr")
    for k in ("a", "b", "x1", "x2", "y", "replicate", "design_point", "design_sample"):
        np.testing.assert_array_equal(A[k], B[k], err_msg=k)
    capsys.readouterr()
    assert _run([f, "--store", tmp_path / "s.zarr", "--n-samples", 12 * 18]) == 2
    assert "must be a multiple of 48" in capsys.readouterr().err


def test_sigkill_during_a_run_then_resume_gives_the_uninterrupted_store(tmp_path, procs, monkeypatch):
    f = _write(tmp_path, 12 * 30)
    store = tmp_path / "k.zarr"
    cmd = [PYTHON, "-m", "uqdrill", "run", str(f), "--store", str(store), "--scheduler", "synchronous",
           "--no-progress", "--batch-size", "3"]
    p = procs.start(cmd, cwd=str(tmp_path), env={"UQDRILL_TEST_SLEEP": "0.01"})
    wait_for(lambda: _ok(store) >= 60, timeout=120, what="60 finished rows")
    procs.kill(p, signal.SIGKILL)
    p.wait(timeout=10)
    time.sleep(0.2)
    n_ok = _ok(store)
    assert 60 <= n_ok < 360, n_ok
    r = procs.start(cmd + ["--resume"], cwd=str(tmp_path), env={"UQDRILL_TEST_SLEEP": "0"})
    assert r.wait(timeout=120) == 0, r.stderr.read().decode()
    monkeypatch.setenv("UQDRILL_TEST_SLEEP", "0")
    assert _run([f, "--store", tmp_path / "ref.zarr"]) == 0
    _assert_same(store, tmp_path / "ref.zarr")


def test_sigkill_during_an_extension_then_the_same_command_gives_the_uninterrupted_store(tmp_path, procs, monkeypatch):
    """Killed inside the extension transaction (after the design columns were written, before the commit):
    the next run rolls it back and extends again."""
    monkeypatch.setenv("UQDRILL_TEST_SLEEP", "0")
    f = _write(tmp_path, 12 * 5)
    store = tmp_path / "e.zarr"
    assert _run([f, "--store", store]) == 0
    hook = tmp_path / "hook.py"
    hook.write_text(textwrap.dedent(f"""
        import os, signal, sys
        from uqdrill.store import faults
        def kill(name, detail):
            if name == "extend.written" and detail == "x2":
                os.kill(os.getpid(), signal.SIGKILL)
        faults.set_hook(kill)
        from uqdrill.cli import main
        sys.exit(main(["run", {str(f)!r}, "--store", {str(store)!r}, "--n-samples", "{12 * 9}",
                       "--scheduler", "synchronous", "--no-progress"]))
    """))
    p = procs.start([PYTHON, str(hook)], cwd=str(tmp_path))
    assert p.wait(timeout=120) == -signal.SIGKILL
    assert "uqdrill_transaction" in zarr.open_group(store, mode="r").attrs
    assert _run([f, "--store", store, "--n-samples", 12 * 9]) == 0
    f2 = _write(tmp_path, 12 * 9, name="ref.py")
    assert _run([f2, "--store", tmp_path / "ref.zarr"]) == 0
    A, B = _arrays(store), _arrays(tmp_path / "ref.zarr")
    for k in A:
        if k != "sample_block":
            np.testing.assert_array_equal(A[k], B[k], err_msg=k)


def test_damaged_design_columns_are_regenerated_on_resume(tmp_path, monkeypatch, capsys):
    monkeypatch.setenv("UQDRILL_TEST_SLEEP", "0")
    f = _write(tmp_path, 12 * 10)
    store = tmp_path / "d.zarr"
    from uqdrill.study import load_study, run

    run(load_study(f), store=store, scheduler="synchronous", chunk_size=32)
    ref = _arrays(store)
    for name in ("x1", "design_point", "design_sample"):
        chunk = store / name / "c" / "1"
        data = bytearray(chunk.read_bytes())
        data[len(data) // 2] ^= 0xFF
        chunk.write_bytes(bytes(data))
    assert main(["status", "--verify", str(store)]) == 1
    capsys.readouterr()
    assert _run([f, "--store", store, "--resume"]) == 0
    assert "pending again" in capsys.readouterr().err
    after = _arrays(store)
    for k in ref:
        np.testing.assert_array_equal(after[k], ref[k], err_msg=k)


def test_ctrl_c_then_resume_gives_the_uninterrupted_store(tmp_path, procs, monkeypatch):
    f = _write(tmp_path, 12 * 30)
    store = tmp_path / "c.zarr"
    cmd = [PYTHON, "-m", "uqdrill", "run", str(f), "--store", str(store), "--scheduler", "synchronous",
           "--no-progress", "--batch-size", "3"]
    # SIGINT at its default (KeyboardInterrupt): a suite started in the background by a non-interactive
    # shell inherits SIGINT ignored, and so would the driver; 0.05 s per row so that Ctrl-C lands mid-run
    p = procs.start(cmd, cwd=str(tmp_path), env={"UQDRILL_TEST_SLEEP": "0.05"},
                    preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    wait_for(lambda: _ok(store) >= 30, timeout=120, what="30 finished rows")
    procs.kill(p, signal.SIGINT, group=False)  # Ctrl-C to the driver
    assert p.wait(timeout=60) == 130
    assert 30 <= _ok(store) < 360
    r = procs.start(cmd + ["--resume"], cwd=str(tmp_path), env={"UQDRILL_TEST_SLEEP": "0"})
    assert r.wait(timeout=120) == 0, r.stderr.read().decode()
    monkeypatch.setenv("UQDRILL_TEST_SLEEP", "0")
    assert _run([f, "--store", tmp_path / "ref.zarr"]) == 0
    _assert_same(store, tmp_path / "ref.zarr")
