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
