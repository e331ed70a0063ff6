"""Session-scoped stores for the statistics tests (see stats_helpers.py)."""

import sys
from pathlib import Path

import chaospy
import pytest

sys.path.insert(0, str(Path(__file__).parent))
import stats_models as models  # noqa: E402
from stats_helpers import KNOWN_RANDOM, RUNNER, make_study_store  # noqa: E402


@pytest.fixture(scope="session")
def known_store(tmp_path_factory):
    p = tmp_path_factory.mktemp("known") / "known.zarr"
    return make_study_store(p, name="known", model=models.known, random=KNOWN_RANDOM, n_samples=2000,
                            seed=2014, qois=["rop", "n_shocks", "y"],
                            series={"curve": {"dim": "x", "grid": models.GRID}})


@pytest.fixture(scope="session")
def flaky_store(tmp_path_factory):
    p = tmp_path_factory.mktemp("flaky") / "flaky.zarr"
    return make_study_store(p, name="flaky", model=models.flaky, random={"a": KNOWN_RANDOM["a"]},
                            n_samples=400, seed=7, qois=["rop", "n_shocks"])


@pytest.fixture(scope="session")
def qmc_store(tmp_path_factory):
    p = tmp_path_factory.mktemp("qmc") / "qmc.zarr"
    return make_study_store(p, name="qmc", model=models.smooth,
                            random={"x1": chaospy.Uniform(0, 1), "x2": chaospy.Uniform(0, 1)},
                            rule="sobol", n_samples=8 * 128, n_replicates=8, seed=11, qois=["y"])


@pytest.fixture(scope="session")
def lhs_store(tmp_path_factory):
    p = tmp_path_factory.mktemp("lhs") / "lhs.zarr"
    return make_study_store(p, name="lhs", model=models.smooth,
                            random={"x1": chaospy.Uniform(0, 1), "x2": chaospy.Uniform(0, 1)},
                            rule="latin_hypercube", n_samples=256, seed=5, qois=["y"])


def pytest_report_header(config):
    return "uqdrill stats tests: stores made by " + ("the study runner" if RUNNER else "the synthetic writer")
