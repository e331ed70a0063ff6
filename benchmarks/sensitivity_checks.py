"""Verification of the Sobol' index estimators and the PCE on analytic functions (docs/sensitivity.md).

Prints, as one JSON document, the numbers quoted in docs/sensitivity.md ("Verification"):

* Ishigami (a = 7, b = 0.1, U(-pi, pi)^3), N = 2^12 scrambled Sobol' base points, second
  order: every index with its 95 % bootstrap interval against the analytic value;
* Sobol' g-function, a = (0, 1, 4.5, 9, 99, 99, 99, 99), N = 2^13: indices and intervals,
  and the log-log slope of the interval widths on the prefixes 2^8 .. 2^13;
* coverage of the 95 % intervals over 1000 designs: bootstrap (BCa) with iid base points,
  bootstrap with scrambled Sobol' base points, Student t over 8 scrambled replicates;
* Ishigami PCE, degrees 4 .. 12 on the 2^12-point design: LOO Q^2, error at 10^4 fresh points,
  indices.

    python benchmarks/sensitivity_checks.py > checks.json   (about 5 minutes on 2 cores)
"""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path

import chaospy
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests" / "sensitivity"))
from sens_helpers import design_dataset, g_function, g_indices, ishigami, ishigami_indices  # noqa: E402

from uqdrill.provenance import machine  # noqa: E402
from uqdrill import surrogate  # noqa: E402
from uqdrill.stats.sensitivity import indices_ci, replicate_indices_ci, sobol_indices  # noqa: E402
from uqdrill.study import Study  # noqa: E402

PI = np.pi


def _study(name, random, n, **kw):
    return Study(name=name, model=lambda v: {"y": 0.0}, random=random, qois=["y"], n_samples=n, **kw)


def _table(r, exact_first, exact_total, names):
    return {k: {"first": [r["first"][k]["value"], r["first"][k]["low"], r["first"][k]["high"], exact_first[i]],
                "total": [r["total"][k]["value"], r["total"][k]["low"], r["total"][k]["high"], exact_total[i]]}
            for i, k in enumerate(names)}


def ishigami_check():
    s = _study("ishigami", {f"x{i}": chaospy.Uniform(-PI, PI) for i in (1, 2, 3)}, 2**12 * 8, rule="saltelli",
               sensitivity={"second_order": True}, seed=12)
    ds = design_dataset(s, ishigami)
    t = time.perf_counter()
    r = sobol_indices(ds, "y", convergence=False)
    first, total, second = ishigami_indices()
    out = {"n_base_points": 4096, "seconds": round(time.perf_counter() - t, 2), "method": r["ci_method"],
           "indices": _table(r, first, total, ["x1", "x2", "x3"]),
           "second": {k: [v["value"], v["low"], v["high"], second[k]] for k, v in r["second"].items()}}
    out["all_inside"] = all(v[1] <= v[3] <= v[2] for e in out["indices"].values() for v in e.values()) and all(
        v[1] <= v[3] <= v[2] for v in out["second"].values())
    return out, ds


def g_check():
    s = _study("gfun", {f"x{i}": chaospy.Uniform(0, 1) for i in range(1, 9)}, 2**13 * 10, rule="saltelli", seed=3)
    ds = design_dataset(s, g_function)
    r = sobol_indices(ds, "y")
    first, total = g_indices()
    names = [f"x{i}" for i in range(1, 9)]
    conv = r["convergence"]
    n = np.array(conv["n"])
    sel = n >= 2**8
    slopes = {}
    for key in ("first", "total"):
        w = np.array(conv[f"{key}_high"], dtype=float) - np.array(conv[f"{key}_low"], dtype=float)
        slopes[key] = {k: float(np.polyfit(np.log(n[sel]), np.log(w[sel, i]), 1)[0]) for i, k in enumerate(names)}
    tab = _table(r, first, total, names)
    return {"n_base_points": 8192, "method": r["ci_method"], "indices": tab,
            "all_inside": all(v[1] <= v[3] <= v[2] for e in tab.values() for v in e.values()),
            "width_slopes": slopes}


def _arrays(f, d, n, reps, rng, sobol):
    from scipy.stats import qmc

    if sobol:
        ab = np.stack([qmc.Sobol(2 * d, rng=np.random.default_rng(rng.integers(2**32))).random(n)
                       for _ in range(reps)])
    else:
        ab = rng.random((reps, n, 2 * d))
    x = -PI + 2 * PI * ab
    A, B = x[..., :d], x[..., d:]
    call = lambda X: f(*np.moveaxis(X, -1, 0))  # noqa: E731
    return call(A), call(B), np.stack([call(np.where(np.arange(d) == i, B, A)) for i in range(d)], axis=-2)


def coverage_check(reps=1000):
    first, total, _ = ishigami_indices()
    out = {}

    def cover(r):
        return {key: np.mean((r["low"][key] <= ex) & (ex <= r["high"][key]), axis=0).round(3).tolist()
                for key, ex in (("first", first), ("total", total))}

    for label, sobol in (("bootstrap BCa, iid base points, N = 256", False),
                         ("bootstrap BCa, scrambled Sobol' base points, N = 256", True)):
        fA, fB, fAB = _arrays(ishigami, 3, 256, reps, np.random.default_rng(1), sobol)
        out[label] = cover(indices_ci(fA, fB, fAB, seed=2))
    R, m = 8, 64
    fA, fB, fAB = _arrays(ishigami, 3, m, reps * R, np.random.default_rng(4), True)
    fA, fB = fA.reshape(reps, R * m), fB.reshape(reps, R * m)
    fAB = np.moveaxis(fAB.reshape(reps, R, 3, m), 1, 2).reshape(reps, 3, R * m)
    out["Student t over 8 scrambled Sobol' replicates of 64 base points"] = cover(
        replicate_indices_ci(fA, fB, fAB, np.repeat(np.arange(R), m)))
    return {"repetitions": reps, "nominal": 0.95, "coverage": out}


def pce_check(ds):
    first, total, _ = ishigami_indices()
    X = np.random.default_rng(9).uniform(-PI, PI, (10_000, 3))
    y = ishigami(*X.T)
    out = {}
    for p in (4, 6, 8, 10, 12):
        t = time.perf_counter()
        pce = surrogate.fit(ds, "y", degree=p)
        ind = pce.indices()
        out[p] = {"q2_loo": pce.q2, "q2_fresh": float(1 - np.mean((pce.predict(X) - y) ** 2) / np.var(y)),
                  "n_terms": pce.n_terms, "seconds": round(time.perf_counter() - t, 2),
                  "max_index_error": float(max(max(abs(ind["first"][k] - first[i]), abs(ind["total"][k] - total[i]))
                                               for i, k in enumerate(("x1", "x2", "x3")))),
                  "first": ind["first"], "total": ind["total"]}
    return {"n_train": int(ds.sizes["realization"]), "degrees": out}


def main():
    t0 = time.time()
    ish, ds = ishigami_check()
    res = {"date": time.strftime("%Y-%m-%d"), "machine": machine(), "ishigami": ish, "g_function": g_check(),
           "coverage": coverage_check(), "pce_ishigami": pce_check(ds)}
    res["seconds"] = round(time.time() - t0, 1)
    print(json.dumps(res, indent=1))


if __name__ == "__main__":
    main()
