"""Analytic test functions with known Sobol' indices, and in-memory stores of a saltelli design.

``design_dataset`` builds the xarray Dataset a saltelli study store holds (inputs from the
study's own design, `uqdrill.study.sampling.generate`; attributes from its `store_layout`)
with a vectorised function as the model, without the study runner: the estimators and the
surrogate are checked on it at sizes a run would make slow.
"""

from __future__ import annotations

import numpy as np
import xarray as xr

from uqdrill.store.schema import META_BY_NAME, REALIZATION, Role, Status
from uqdrill.study.sampling import generate

# ---------------------------------------------------------------- Ishigami (a = 7, b = 0.1)
ISHIGAMI_A, ISHIGAMI_B = 7.0, 0.1


def ishigami(x1, x2, x3, a=ISHIGAMI_A, b=ISHIGAMI_B):
    return np.sin(x1) + a * np.sin(x2) ** 2 + b * x3**4 * np.sin(x1)


def ishigami_indices(a=ISHIGAMI_A, b=ISHIGAMI_B):
    """Analytic first, total and second-order indices (Ishigami & Homma 1990; Sobol' & Levitan 1999)."""
    pi = np.pi
    v1 = 0.5 * (1 + b * pi**4 / 5) ** 2
    v2 = a**2 / 8
    v13 = b**2 * pi**8 * (1 / 18 - 1 / 50)
    V = v1 + v2 + v13
    first = np.array([v1, v2, 0.0]) / V
    total = np.array([v1 + v13, v2, v13]) / V
    return first, total, {"x1:x3": v13 / V, "x1:x2": 0.0, "x2:x3": 0.0}


# ---------------------------------------------------------------- Sobol' g-function
G_A = np.array([0.0, 1.0, 4.5, 9.0, 99.0, 99.0, 99.0, 99.0])


def g_function(*x, a=G_A, **named):
    """Positional inputs, or named x1 .. x8."""
    x = x or tuple(named[f"x{i}"] for i in range(1, len(named) + 1))
    out = 1.0
    for xi, ai in zip(x, a):
        out = out * (np.abs(4 * xi - 2) + ai) / (1 + ai)
    return out


def g_indices(a=G_A):
    vi = 1.0 / (3.0 * (1.0 + a) ** 2)
    V = np.prod(1 + vi) - 1
    first = vi / V
    total = np.array([vi[i] * np.prod(np.delete(1 + vi, i)) for i in range(a.size)]) / V
    return first, total


# ---------------------------------------------------------------- stores without the runner
def design_dataset(study, fn, n: int | None = None, fail=None) -> xr.Dataset:
    """The dataset of ``study``'s store once every realisation ran: ``fn(**inputs) -> y`` vectorised.

    ``fail``: a boolean function of the inputs marking failed realisations (status failed,
    value NaN, as the runner leaves them).
    """
    n = study.n_samples if n is None else n
    sample = generate(study, 0, n)
    layout = study.store_layout()
    cols = {k: sample.values[:, j] for j, k in enumerate(study.input_names)}
    y = np.asarray(fn(**cols), dtype=float)
    st = np.full(n, Status.OK, dtype=np.int8)
    if fail is not None:
        bad = np.asarray(fail(**cols), dtype=bool)
        st[bad] = Status.FAILED
        y = np.where(bad, np.nan, y)
    r = (REALIZATION,)
    data = {k: xr.Variable(r, v, {"role": Role.INPUT.value}) for k, v in cols.items()}
    data[layout.qoi_names[0]] = xr.Variable(r, y, {"role": Role.QOI.value})
    fields = {"status": st, "replicate": sample.replicate, "sample_block": sample.block}
    if layout.saltelli is not None:
        fields.update(saltelli_matrix=sample.matrix, saltelli_point=sample.point)
    for k, v in fields.items():
        data[k] = xr.Variable(r, np.asarray(v, dtype=META_BY_NAME[k].dtype), dict(META_BY_NAME[k].attrs))
    ds = xr.Dataset(data, coords={REALIZATION: np.arange(n, dtype=np.int64)})
    ds.attrs = layout.attrs(chunk=512, version="test", created="")
    return ds
