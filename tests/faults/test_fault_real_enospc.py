"""A real full disk (a 2 MiB tmpfs, root only) during an extension: the extension is rolled back
at once, its chunks deleted, the disk left as it was found; the store keeps its realisations and
verifies clean (it used to keep the extension's chunks, filling the disk, with the roll-back
itself failing for want of space) (issue 24)."""

from __future__ import annotations

import os
import textwrap

import zarr
from fault_helpers import write_file

from uqdrill.cli import main

STUDY = textwrap.dedent("""
    import chaospy
    from uqdrill.study import Study

    def model(v):
        return {"y": 2.0 * v["a"]}

    study = Study(name="full", model=model, random={"a": chaospy.Uniform(0, 1)}, qois=["y"], n_samples=10, seed=1)
""")




def _used(path) -> int:
    st = os.statvfs(path)
    return (st.f_blocks - st.f_bfree) * st.f_frsize


def test_a_real_full_disk_during_an_extension_rolls_back_and_leaves_the_disk_as_found(small_disk, capsys):
    study = write_file(small_disk / "full.py", STUDY)
    store = small_disk / "f.zarr"
    base = ["run", str(study), "--store", str(store), "--scheduler", "synchronous", "--no-progress"]
    assert main(base) == 0
    st = os.statvfs(small_disk)
    (small_disk / "filler").write_bytes(b"x" * (st.f_bavail * st.f_frsize - 96 * 1024))
    capsys.readouterr()
    before = _used(small_disk)
    assert main([*base, "--resume", "--n-samples", "200000"]) == 2
    err = capsys.readouterr().err
    line = [ln for ln in err.splitlines() if ln.startswith("uqdrill run: error: ")]
    assert len(line) == 1 and "No space left on device" in line[0] and "rolled back at once" in line[0], err
    assert _used(small_disk) <= before  # the extension's chunks are gone
    g = zarr.open_group(store, mode="r")
    assert g["status"].shape == (10,) and "uqdrill_transaction" not in g.attrs
    assert not (store / "uqdrill_lock").exists()
    assert sorted(p.name for p in small_disk.iterdir()) == ["f.zarr", "filler", "full.py"]
    assert main(["status", str(store), "--verify"]) == 0
    assert "no damage" in capsys.readouterr().out
    (small_disk / "filler").unlink()  # space freed: the same command completes
    assert main([*base, "--resume", "--n-samples", "2000"]) == 0
    assert (zarr.open_group(store, mode="r")["status"][:] == 1).all()
