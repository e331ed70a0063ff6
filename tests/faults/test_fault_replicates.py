"""Replicate stores (``Study(replicates=4)``, issue 18 item 3) under SIGKILL of the driver: created,
run, extended and flushed at moments spread over each phase, the same command run again gives the
uninterrupted store bit for bit, and ``uqdrill status --verify`` passes on it (the sweep of
tests/faults/test_fault_kills.py, with trajectories: the row's noise comes from its own stream
SeedSequence(seed, spawn_key=(i, r)), so a resumed or extended store has the same trajectories).
"""

from __future__ import annotations

import json
import shutil
import textwrap
from collections import Counter
from pathlib import Path

import pytest
import zarr
from fault_helpers import assert_same_store, write_file

REPLICATE_STUDY = textwrap.dedent('''
    import chaospy

    from uqdrill.store import faults
    from uqdrill.study import Study


    def model(v, rng):
        faults.point("model.call")
        eps = rng.standard_normal()
        if v["a"] > 0.9 and eps > 1.0:
            raise ValueError(f"a = {v['a']:.4f}, eps = {eps:.3f}: an unlucky trajectory")
        return {"y": v["a"] ** 2 + 0.2 * eps, "eps": eps}


    study = Study(name="reps", model=model, random={"a": chaospy.Uniform(0, 1)}, qois=["y", "eps"],
                  n_samples=40, seed=9, replicates=4)
''')
SIZES = (40, 72)
MOMENTS = [(0, "create", 0.5), (0, "run", 0.3), (0, "run", 0.9), (0, "flush", 0.5),
           (1, "extend", 0.3), (1, "extend", 0.9), (1, "run", 0.5), (1, "flush", 0.7)]


def command(study: Path, store: Path, n: int) -> list:
    return ["run", study, "--store", store, "--n-samples", str(n), "--scheduler", "synchronous", "--no-progress"]


@pytest.fixture(scope="module")
def sweep(forkserver, tmp_path_factory):
    d = tmp_path_factory.mktemp("reps")
    study = write_file(d / "reps_study.py", REPLICATE_STUDY)
    ref = d / "ref.zarr"
    counts, refs = [], []
    for i, n in enumerate(SIZES):
        rec = d / f"ref{i}.events"
        rc, _, err = forkserver.run(command(study, ref, n), record=rec)
        assert rc == 0, err
        counts.append(Counter(json.loads(line)[0] for line in rec.read_text().splitlines()))
        refs.append(d / f"ref-after-{i}.zarr")
        shutil.copytree(ref, refs[-1])
    return d, study, refs, counts


def test_the_reference_is_a_replicate_store(sweep):
    import numpy as np

    _, _, refs, counts = sweep
    g = zarr.open_group(refs[-1], mode="r")
    np.testing.assert_array_equal(g["input_sample"][...], np.repeat(np.arange(18), 4))
    np.testing.assert_array_equal(g["trajectory"][...], np.tile(np.arange(4), 18))
    assert json.loads(g.attrs["replicates"])["replicates"] == 4
    assert 0 < (g["status"][...] == 2).sum() < 10  # a few unlucky trajectories fail
    assert counts[1]["run"] == SIZES[1] - SIZES[0] and counts[1]["extend"] >= 5


def test_the_report_of_a_replicate_store_with_failed_trajectories(sweep, forkserver):
    d, _, refs, _ = sweep
    rc, out, err = forkserver.run(["report", refs[-1], "--n-resamples", "99", "--out", d / "rep"])
    assert rc == 0, err
    summary = json.loads((d / "rep" / "summary.json").read_text())
    y = summary["intrinsic"]["quantities"]["y"]
    assert y["n_inputs"] == 18 and y["replicates"][0] < 4 == y["replicates"][1]  # failed rows are missing values
    assert y["n_values"] == summary["accounting"]["n_ok"] and y["line"] in out


@pytest.mark.parametrize("cmd,phase,frac", MOMENTS, ids=[f"cmd{c}-{p}-{f:g}" for c, p, f in MOMENTS])
def test_sigkill_then_the_same_command_gives_the_uninterrupted_replicate_store(sweep, forkserver, cmd, phase, frac):
    d, study, refs, counts = sweep
    store = d / f"kill-{cmd}-{phase}-{frac:g}.zarr"
    if cmd:
        shutil.copytree(refs[cmd - 1], store)
    n = min(counts[cmd][phase], max(1, round(frac * counts[cmd][phase])))
    marker = d / f"kill-{cmd}-{phase}-{frac:g}.json"
    rc, _, err = forkserver.run(command(study, store, SIZES[cmd]), kill={"phase": phase, "n": n, "marker": str(marker)})
    assert rc == -9, f"not killed ({rc}): {err}"
    rc, _, err = forkserver.run(command(study, store, SIZES[cmd]))
    assert rc == 0, err
    assert_same_store(store, refs[cmd])
    rc, out, _ = forkserver.run(["status", store, "--verify"])
    assert rc == 0 and "no damage" in out, out
