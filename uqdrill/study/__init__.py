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

__all__ = ["Study", "MultifidelityStudy", "run", "run_multifidelity", "load_study", "status"]


def __getattr__(name):
    # each name imported when first used: the study's specification imports numpy, chaospy and the
    # physics' face (0.3 s), the runner dask, distributed, xarray and zarr; a light submodule
    # (`options`: the command line's defaults) costs only itself
    if name == "Study":
        from .spec import Study

        return Study
    if name == "load_study":
        from .loader import load_study

        return load_study
    if name in ("MultifidelityStudy", "run_multifidelity"):
        from . import multifidelity

        return getattr(multifidelity, name)
    if name == "run":
        from .runner import run

        return run
    if name == "status":
        from uqdrill.store.status import status

        return status
    raise AttributeError(f"module 'uqdrill.study' has no attribute {name!r}")
