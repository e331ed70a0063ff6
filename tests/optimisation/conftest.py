"""Fixtures of the optimisation tests: the analytic design model importable by workers and subprocesses."""

from __future__ import annotations

import sys
from pathlib import Path

HERE = Path(__file__).parent
sys.path.insert(0, str(HERE))
sys.path.insert(0, str(HERE.parent))  # tests/processes.py

import opt_models  # noqa: E402

try:  # workers must unpickle the test models whatever their sys.path
    import cloudpickle

    cloudpickle.register_pickle_by_value(opt_models)
except Exception:  # pragma: no cover
    pass

