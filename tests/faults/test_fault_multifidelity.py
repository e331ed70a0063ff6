"""Multifidelity studies under SIGKILL of the driver: killed at moments spread over the pilot, the
allocation and the estimation samples of every model's store (creation, runs, flushes, extensions, the
write of allocation.json), the same `uqdrill run` gives the uninterrupted stores and estimates bit for bit,
and every store passes `uqdrill status --verify`. The costs are declared, so that the allocation is a
function of the pilot's outputs alone (with measured costs it depends on the machine's timing: two
uninterrupted runs may allocate differently; once recorded, a resumed run keeps it).
"""

from __future__ import annotations

import json
import shutil
import textwrap
from collections import Counter
from pathlib import Path

import pytest
from fault_helpers import assert_same_store, write_file

MF_STUDY = textwrap.dedent('''
    import math

    import chaospy

    from uqdrill.store import faults
    from uqdrill.study import MultifidelityStudy, Study


    def high(v, rng):
        faults.point("model.call")
        return {"y": math.sin(v["a"]) + 7.0 * math.sin(v["b"]) ** 2 + 0.01 * rng.standard_normal()}


    def low(v, rng):
        faults.point("model.call")
        return {"y": math.sin(v["a"]) + 6.0 * math.sin(v["b"]) ** 2 + 0.01 * rng.standard_normal()}


    base = Study(name="mfk", model=high, random={"a": chaospy.Uniform(-3, 3), "b": chaospy.Uniform(-3, 3)},
                 qois=["y"], n_samples=1, seed=21)
    study = MultifidelityStudy(base, fidelities={"cheap": {"model": low}}, quantities=["y"], pilot=12,
                               budget=60.0, costs={"high": 1.0, "cheap": 0.05})
''')
MOMENTS = [("create", 0.6), ("run", 0.1), ("run", 0.6), ("flush", 0.5), ("extend", 0.5), ("idle", 0.95)]


def command(study: Path, folder: Path) -> list:
    return ["run", study, "--store", folder, "--scheduler", "synchronous", "--no-progress"]


@pytest.fixture(scope="module")
def reference(forkserver, tmp_path_factory):
    d = tmp_path_factory.mktemp("mfk")
    study = write_file(d / "mfk_study.py", MF_STUDY)
    ref = d / "ref"
    rec = d / "ref.events"
    rc, _, err = forkserver.run(command(study, ref), record=rec)
    assert rc == 0, err
    events = [json.loads(line) for line in rec.read_text().splitlines()]
    return d, study, ref, Counter(e[0] for e in events), events


def test_the_reference_ran_pilot_allocation_and_estimates(reference):
    _, _, ref, counts, events = reference
    rec = json.loads((ref / "allocation.json").read_text())
    a = rec["allocations"][rec["chosen"]]
    assert a["models"] == [0, 1] and a["samples"][1] > a["samples"][0] > 0
    assert {"high.zarr", "cheap.zarr", "estimates.json", "report.md"} <= {p.name for p in ref.iterdir()}
    assert counts["run"] == 2 * 12 + sum(a["samples"]) and counts["extend"] > 0
    assert any(e[2] == "mf.allocated" for e in events)


@pytest.mark.parametrize("phase,frac", MOMENTS, ids=[f"{p}-{f:g}" for p, f in MOMENTS])
def test_sigkill_then_the_same_command_gives_the_uninterrupted_results(reference, forkserver, phase, frac):
    d, study, ref, counts, _ = reference
    folder = d / f"kill-{phase}-{frac:g}"
    n = min(counts[phase], max(1, round(frac * counts[phase])))
    marker = d / f"kill-{phase}-{frac:g}.json"
    rc, _, err = forkserver.run(command(study, folder), kill={"phase": phase, "n": n, "marker": str(marker)})
    assert rc == -9, f"not killed ({rc}): {err}"
    rc, _, err = forkserver.run(command(study, folder))
    assert rc == 0, err
    for m in ("high", "cheap"):
        assert_same_store(folder / f"{m}.zarr", ref / f"{m}.zarr")
        rc, out, _ = forkserver.run(["status", folder / f"{m}.zarr", "--verify"])
        assert rc == 0 and "no damage" in out, out
    a, b = (json.loads((p / "estimates.json").read_text()) for p in (folder, ref))
    assert a["estimates"] == b["estimates"]
    timing = ("measured_costs",)  # the wall times of the runs: not a result
    assert {k: v for k, v in a["allocation"].items() if k not in timing} == \
        {k: v for k, v in b["allocation"].items() if k not in timing}
    shutil.rmtree(folder)
