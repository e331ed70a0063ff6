"""Fixtures of the study-runner tests: a shared 2-worker LocalCluster (the helpers: `study_helpers`).

Every process a test starts binds 127.0.0.1 only and is killed at teardown.
"""

from __future__ import annotations

import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).parent))
import study_models  # noqa: E402
from study_helpers import make_client  # noqa: E402

try:  # workers must unpickle the test models whatever their sys.path
    import cloudpickle

    cloudpickle.register_pickle_by_value(study_models)
except Exception:  # pragma: no cover
    pass


@pytest.fixture(scope="session")
def client2():
    """A real LocalCluster: 2 worker processes x 1 thread."""
    with make_client(2) as client:
        yield client
