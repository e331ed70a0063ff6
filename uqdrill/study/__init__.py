"""Monte Carlo studies: random inputs, sampling, Dask execution, resumable zarr store.

    from uqdrill.study import Study, run
    ds = run(Study(name="demo", model=f, random={"a": chaospy.Normal(1, 0.1)}, qois=["y"]),
             store="results/demo.zarr")

See docs/store-format.md for the store layout.
"""

from .spec import Study, load_study

__all__ = ["Study", "run", "load_study", "status"]


def __getattr__(name):
    # runner/store import dask, distributed, xarray and zarr: only when used
    if name == "run":
        from .runner import run

        return run
    if name == "status":
        from .store import status

        return status
    raise AttributeError(f"module 'uqdrill.study' has no attribute {name!r}")
