"""uqdrill: uncertainty quantification for the nonlinear dynamics of horizontal drillstrings.

Physics: Cunha Jr, Soize & Sampaio, ENOC 2014 (rotating Timoshenko beam in a borehole,
Hunt-Crossley wall shocks, torsional friction, bit-rock interaction, reduced-order model,
Newmark). Stochastic layer: chaospy random variables, Dask execution, xarray/zarr stores.
"""

from . import _moved
from .physics.params import Parameters
from .version import __version__

_moved.install()  # the physics' old import paths (uqdrill.params, uqdrill.integrate, ...) for one release

__all__ = ["Parameters", "__version__", "open_results", "Results"]


def __getattr__(name):
    # Lazy imports keep `import uqdrill` cheap (no numba compile, no dask start-up).
    if name in ("simulate", "run_simulation"):
        from .physics import simulation as _s

        return getattr(_s, name)
    if name in ("Study",):
        from .study import Study

        return Study
    if name in ("open_results", "Results"):
        from .report import results as _r

        return getattr(_r, name)
    if name == "stats":
        import importlib

        return importlib.import_module(".stats", __name__)
    if name == "DrillstringModel":
        from .physics import model as _m

        return getattr(_m, name)
    raise AttributeError(f"module 'uqdrill' has no attribute {name!r}")
