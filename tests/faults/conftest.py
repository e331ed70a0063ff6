"""Fixtures of the fault suite: processes killed at teardown, the fork server, cheap models."""

import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).parent))
import fault_models  # noqa: E402
from fault_helpers import ForkServer, Procs  # noqa: E402

try:  # workers must unpickle the test models whatever their sys.path
    import cloudpickle

    cloudpickle.register_pickle_by_value(fault_models)
except Exception:  # pragma: no cover
    pass


@pytest.fixture(scope="module")
def forkserver(tmp_path_factory):
    pr = Procs()
    try:
        yield ForkServer(pr, tmp_path_factory.mktemp("forkserver"))
    finally:
        pr.close()


def mount_small_disk(mnt: Path, size: str):
    """Mount a tmpfs of ``size`` at ``mnt`` (a real full disk); skip without root or tmpfs."""
    import os
    import subprocess

    mnt.mkdir(exist_ok=True)
    if os.geteuid() != 0 or subprocess.run(["mount", "-t", "tmpfs", "-o", f"size={size}", "tmpfs", str(mnt)],
                                           capture_output=True).returncode != 0:
        pytest.skip("needs root and tmpfs mounts (a real full disk)")


def unmount(mnt: Path) -> None:
    import subprocess

    subprocess.run(["umount", "-l", str(mnt)], capture_output=True)


@pytest.fixture
def small_disk(tmp_path, request):
    """A 2 MiB tmpfs (root only; the test is skipped elsewhere): ``@pytest.mark.disk_size("160k")``
    asks for another size."""
    marker = request.node.get_closest_marker("disk_size")
    mnt = tmp_path / "mnt"
    mount_small_disk(mnt, marker.args[0] if marker else "2m")
    try:
        yield mnt
    finally:
        unmount(mnt)
