"""Monte Carlo studies: random inputs, sampling, Dask execution into a resumable zarr store.

    from uqdrill.study import Study, run
    ds = run(Study(name="demo", model=f, random={"a": chaospy.Normal(1, 0.1)}, qois=["y"]),
             store="results/demo.zarr")

Where code runs: :mod:`~uqdrill.study.spec`, :mod:`~uqdrill.study.inputs`,
:mod:`~uqdrill.study.outputs`, :mod:`~uqdrill.study.adapters`, :mod:`~uqdrill.study.loader`
and :mod:`~uqdrill.study.sampling` describe and check a study (anywhere);
:mod:`~uqdrill.study.worker` runs on a Dask worker; :mod:`~uqdrill.study.driver`,
:mod:`~uqdrill.study.cluster`, :mod:`~uqdrill.study.stopping` and
:mod:`~uqdrill.study.runner` run in the driver, the only writer of the store
(:mod:`uqdrill.store`, layout in docs/store-format.md). See docs/architecture.md.
"""

from .loader import load_study
from .multifidelity import MultifidelityStudy, run_multifidelity
from .spec import Study

__all__ = ["Study", "MultifidelityStudy", "run", "run_multifidelity", "load_study", "status"]


def __getattr__(name):
    # the runner imports dask, distributed, xarray and zarr: only when used
    if name == "run":
        from .runner import run

        return run
    if name == "status":
        from uqdrill.store.status import status

        return status
    raise AttributeError(f"module 'uqdrill.study' has no attribute {name!r}")
