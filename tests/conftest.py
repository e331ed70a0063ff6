import os
import sys
from pathlib import Path

import matplotlib
import pytest

matplotlib.use("Agg")
os.environ.setdefault("MPLBACKEND", "Agg")

sys.path.insert(0, str(Path(__file__).parent))
from processes import Procs  # noqa: E402


@pytest.fixture
def procs():
    """Processes started by a test, each in its own session, all killed at teardown."""
    pr = Procs()
    try:
        yield pr
    finally:
        pr.close()
