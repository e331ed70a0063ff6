"""Low cases of the second fault sweep (issue 24) around status, report, surrogate and the README:
each was seen failing on the code before its fix."""

from __future__ import annotations

import os
import re
import subprocess
import textwrap
from pathlib import Path

import numpy as np
import pytest
from fault_helpers import PYTHON, write_file

from uqdrill.cli import main

HALF_FAILING = textwrap.dedent("""
    import chaospy
    from uqdrill.study import Study

    def model(v):
        if v["a"] > 0.6:  # a worker-loss-like message whose numbers differ from row to row
            raise RuntimeError(f"worker lost: tcp://127.0.0.1:{40000 + int(1000 * v['a'])} died after {v['a']:.3f} s")
        return {"y": 2.0 * v["a"] + v["b"], "c": 1.0}

    study = Study(name="half", model=model, random={"a": chaospy.Uniform(0, 1), "b": chaospy.Uniform(0, 1)},
                  qois=["y"], n_samples=40, seed=3)
""")


def _run(study, store, *extra):
    return main(["run", str(study), "--store", str(store), "--scheduler", "synchronous", "--no-progress",
                 "--max-failure-rate", "1", *extra])


def test_status_groups_causes_that_differ_only_by_numbers(tmp_path, capsys):
    """It listed 'worker lost: tcp://127.0.0.1:40712 ...' once per realisation."""
    study = write_file(tmp_path / "half.py", HALF_FAILING)
    assert _run(study, tmp_path / "h.zarr") == 0
    capsys.readouterr()
    assert main(["status", str(tmp_path / "h.zarr")]) in (0, 1)
    out = capsys.readouterr().out
    lines = [ln for ln in out.splitlines() if "worker lost: tcp://" in ln]
    n_failed = int(re.search(r"failed\s+(\d+)", out).group(1))
    assert n_failed > 5 and len(lines) == 1, out
    assert re.match(rf"\s*{n_failed} x RuntimeError: worker lost", lines[0]), lines[0]


def test_the_readme_snippet_reads_a_store(tmp_path):
    """`ds.where(ds.status == 1, drop=True)` raised on the lazy store (a boolean dask indexer)."""
    readme = (Path(__file__).resolve().parents[2] / "README.md").read_text()
    snippet = re.search(r"```python\n(import numpy as np\nimport xarray as xr\n.*?)```", readme, re.S).group(1)
    study = write_file(tmp_path / "half.py", HALF_FAILING.replace('qois=["y"]', 'qois=["y", "c"]'))
    assert _run(study, tmp_path / "h.zarr") == 0
    code = (snippet.replace("results/quick.zarr", str(tmp_path / "h.zarr")).replace("ds.rop", "ds.y")
            .replace("ds.n_shocks", "ds.c"))
    r = subprocess.run([PYTHON, "-c", code], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    mean, median = map(float, r.stdout.split())
    import xarray as xr

    ds = xr.open_zarr(tmp_path / "h.zarr", consolidated=False)
    ok = ds.status.values == 1
    assert mean == pytest.approx(float(ds.y.values[ok].mean())) and median == 1.0


def test_an_accepted_code_change_is_shown_by_status_and_the_report(tmp_path, capsys):
    helper = write_file(tmp_path / "helper_mod.py", "K = 1.0\n")
    study = write_file(tmp_path / "cc.py", textwrap.dedent("""
        import chaospy
        import helper_mod
        from uqdrill.study import Study

        def model(v):
            return {"y": helper_mod.K * v["a"]}

        study = Study(name="cc", model=model, random={"a": chaospy.Uniform(0, 1)}, qois=["y"], n_samples=10, seed=1)
    """))
    store = tmp_path / "cc.zarr"
    assert _run(study, store) == 0
    helper.write_text("K = 2.0\n")
    assert _run(study, store, "--n-samples", "20") == 2  # refused without the flag
    assert _run(study, store, "--n-samples", "20", "--accept-code-change") == 0
    capsys.readouterr()
    main(["status", str(store)])
    out = capsys.readouterr().out
    assert "continued with changed code (--accept-code-change): helper_mod changed" in out, out
    assert main(["report", str(store), "--out", str(tmp_path / "rep"), "--no-bootstrap"]) == 0
    html = (tmp_path / "rep" / "report.html").read_text()
    assert "continued this store with changed code" in html and "helper_mod changed" in html


def test_surrogate_names_the_rows_it_leaves_out_and_refuses_to_mix_design_points(tmp_path, capsys):
    study = write_file(tmp_path / "half.py", HALF_FAILING)
    assert _run(study, tmp_path / "h.zarr", "--n-samples", "60") == 0
    capsys.readouterr()
    assert main(["surrogate", str(tmp_path / "h.zarr"), "--qoi", "y", "--degree", "1",
                 "--out", str(tmp_path / "p.json")]) == 0
    out = capsys.readouterr().out
    assert re.search(r"note: y: fitted to \d+ of 60 realisations \(\d+ failed left out", out), out
    design = write_file(tmp_path / "design.py", textwrap.dedent("""
        import chaospy
        from uqdrill.study import Study

        def model(v):
            return {"y": v["x"] * v["a"] + v["x"] ** 2}

        study = Study(name="des", model=model, random={"a": chaospy.Uniform(0, 1)}, qois=["y"],
                      design={"x": (0.0, 1.0)}, design_grid={"x": 3}, objective={"quantity": "y", "sense": "max"},
                      n_samples=60, seed=2)
    """))
    assert _run(design, tmp_path / "d.zarr") == 0
    capsys.readouterr()
    assert main(["surrogate", str(tmp_path / "d.zarr"), "--qoi", "y"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "3 design points over x" in err[0] and "--design-point K (0 .. 2)" in err[0], err
    assert main(["surrogate", str(tmp_path / "d.zarr"), "--qoi", "y", "--degree", "1", "--design-point", "2",
                 "--out", str(tmp_path / "d2.json")]) == 0
    out = capsys.readouterr().out
    q2 = float(re.search(r"Q\^2\s*=?\s*([-0-9.e]+)", out).group(1))
    assert q2 > 0.99, out  # y = x a + x^2 at x = 1: linear in a (over every point it was Q^2 0.22)




@pytest.mark.disk_size("160k")
def test_a_full_disk_during_the_report_leaves_no_truncated_page(tmp_path, small_disk, capsys):
    """report.html was left truncated; now every file is whole or not written (and an older one kept)."""
    study = write_file(tmp_path / "half.py", HALF_FAILING)
    assert _run(study, tmp_path / "h.zarr") == 0
    out = small_disk / "rep"
    out.mkdir()
    (out / "report.html").write_text("<html>previous report</html>")
    capsys.readouterr()
    assert main(["report", str(tmp_path / "h.zarr"), "--out", str(out), "--no-bootstrap"]) == 2
    err = [ln for ln in capsys.readouterr().err.splitlines() if ln.strip()]
    assert len(err) == 1 and "No space left on device" in err[0] and "nothing of the report was written" in err[0], err
    assert (out / "report.html").read_text() == "<html>previous report</html>"
    assert sorted(p.name for p in out.iterdir()) == ["report.html"]  # no temporary file left
    assert np.isfinite(os.statvfs(small_disk).f_bavail)
