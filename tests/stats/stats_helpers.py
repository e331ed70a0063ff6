"""Stores for the statistics tests (imported by conftest.py and the tests).

`make_study_store` runs a cheap model (tests/stats/stats_models.py) through the real
study runner (`uqdrill.study.run`). If the runner cannot be imported, or with
UQDRILL_TEST_SYNTHETIC=1, it builds the same store with the synthetic writer
(`uqdrill.store.synthetic.write_store`, docs/store-format.md): inputs sampled
from the root seed, the model applied row by row, exceptions recorded as failed.
"""

from __future__ import annotations

import os
import sys
import warnings
from pathlib import Path

import chaospy
import numpy as np
from scipy.stats import qmc

sys.path.insert(0, str(Path(__file__).parent))
import stats_models as models  # noqa: E402  (tests/stats has no __init__.py)

from uqdrill.store.synthetic import write_store  # noqa: E402

try:  # the Dask workers must be able to unpickle the test models
    import cloudpickle

    cloudpickle.register_pickle_by_value(models)
except Exception:  # pragma: no cover
    pass


def _runner():
    if os.environ.get("UQDRILL_TEST_SYNTHETIC"):
        return None
    try:
        import uqdrill.study.runner  # noqa: F401
        from uqdrill.study import Study, run
    except Exception:
        return None
    return Study, run


RUNNER = _runner()


def make_study_store(path, *, name, model, random, n_samples, rule="random", seed=12345, qois,
                     series=None, n_replicates=None):
    """Run `model` over `random` (dict name -> chaospy distribution) into a store at `path`."""
    path = Path(path)
    if RUNNER is not None:
        Study, run = RUNNER
        kw = {"n_replicates": n_replicates} if n_replicates else {}
        study = Study(name=name, model=model, random=random, rule=rule, n_samples=n_samples, seed=seed,
                      qois=qois, series=series, **kw)
        with warnings.catch_warnings():  # expected for the flaky model
            warnings.filterwarnings("ignore", message=r".*realisations failed", category=RuntimeWarning)
            run(study, store=str(path), scheduler="synchronous")  # statistics, not execution, are tested
        return path
    names = list(random)
    d = len(names)
    rep = np.full(n_samples, -1, dtype=np.int32)
    root = np.random.SeedSequence(seed)
    if rule == "random":
        U = np.random.default_rng(root).random((n_samples, d))
    elif rule == "latin_hypercube":
        U = qmc.LatinHypercube(d, seed=np.random.default_rng(root)).random(n_samples)
    else:
        R = n_replicates or 8
        m = n_samples // R
        eng = qmc.Sobol if rule == "sobol" else qmc.Halton
        U = np.vstack([eng(d, scramble=True, seed=np.random.default_rng(c)).random(m) for c in root.spawn(R)])
        rep = np.repeat(np.arange(R, dtype=np.int32), m)
    X = {k: np.asarray(random[k].inv(U[:, j]), dtype=float) for j, k in enumerate(names)}
    status = np.ones(n_samples, dtype=np.int8)
    errors = np.array([""] * n_samples, dtype=object)
    out: dict[str, list] = {q: [np.nan] * n_samples for q in qois}
    sers = {s: [None] * n_samples for s in (series or {})}
    for i in range(n_samples):
        try:
            r = model({k: X[k][i] for k in names})
        except Exception as exc:
            status[i], errors[i] = 2, f"{type(exc).__name__}: {exc}"
            continue
        for q in qois:
            out[q][i] = float(r[q])
        for s in sers:
            sers[s][i] = np.asarray(r[s], dtype=float)
    ser_arg = {}
    for s, spec in (series or {}).items():
        g = np.asarray(spec["grid"], dtype=float)
        ser_arg[s] = (spec["dim"], g, np.stack([v if v is not None else np.full(g.size, np.nan) for v in sers[s]]))
    write_store(path, inputs=X, qois={q: np.asarray(v) for q, v in out.items()}, series=ser_arg,
                status=status, errors=errors, rule=rule, replicate=rep, seed=seed,
                study={"name": name, "rule": rule, "n_samples": n_samples, "seed": seed},
                chunk=max(1, n_samples // 7))
    return path


# known distributions: a ~ Gamma(k=4, theta=0.5): mean 2, var 1; u ~ U(0,1); b ~ N(0, 0.5)
A_SHAPE, A_SCALE = 4.0, 0.5
KNOWN_RANDOM = {
    "a": chaospy.Gamma(A_SHAPE, scale=A_SCALE),
    "u": chaospy.Uniform(0.0, 1.0),
    "b": chaospy.Normal(0.0, 0.5),
}
