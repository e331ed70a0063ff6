"""A real full disk (a 2 MiB tmpfs, root only) during the creation of a store: the creation
directory (and the folders made for it) are removed, so that "nothing was written" is true. It
used to leave the creation directory behind (1.4 MB in the sweep): when one chunk write fails,
zarr raises at once but the other writes of its batch go on and make their folders again after
the directory was removed (issue 24, low case j)."""

from __future__ import annotations

import os
import subprocess
import textwrap

import pytest
from fault_helpers import PYTHON, write_file

STUDY = textwrap.dedent("""
    import chaospy
    from uqdrill.study import Study

    def model(v):
        return {"y": 2.0 * v["a"]}

    study = Study(name="full", model=model, random={"a": chaospy.Uniform(0, 1), "b": chaospy.Uniform(0, 1)},
                  qois=["y"], n_samples=10, seed=1)
""")




def _used(path) -> int:
    st = os.statvfs(path)
    return (st.f_blocks - st.f_bfree) * st.f_frsize


@pytest.mark.parametrize("store_name,free_kib", [("new.zarr", 1200), ("new.zarr", 1500), ("new.zarr", 300),
                                                 ("results/sub/new.zarr", 1200)])
def test_a_real_full_disk_during_creation_leaves_nothing_behind(small_disk, store_name, free_kib):
    study = write_file(small_disk / "full.py", STUDY)
    st = os.statvfs(small_disk)
    (small_disk / "filler").write_bytes(b"x" * max(0, st.f_bavail * st.f_frsize - free_kib * 1024))
    before = _used(small_disk)
    store = small_disk / store_name
    p = subprocess.run([PYTHON, "-m", "uqdrill", "run", str(study), "--store", str(store), "--n-samples", "100000",
                        "--scheduler", "synchronous", "--no-progress"], capture_output=True, text=True, timeout=120,
                       cwd=str(small_disk))
    lines = [ln for ln in p.stderr.splitlines() if ln.strip()]
    assert p.returncode == 2 and len(lines) == 1, p.stderr
    assert lines[0].startswith("uqdrill run: error: creating the store ") and "No space left on device" in lines[0]
    assert "nothing was written" in lines[0]
    assert sorted(p.name for p in small_disk.iterdir()) == ["filler", "full.py"]
    assert _used(small_disk) <= before, _used(small_disk) - before
