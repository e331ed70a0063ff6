"""Closed-form checks of uqdrill.stats.timeaverage and uqdrill.stats.intrinsic (docs/time-averages.md).

Prints, as one JSON document, the numbers quoted in docs/time-averages.md ("Verification"):

* AR(1), phi = 0.9 (tau_int = 19 samples), 4000 stationary paths of n = 5000 and 20000 samples:
  mean tau_int, mean se (tau_int and batch means, both batch rules) against the exact sd of the
  mean, and the coverage of the 95 % intervals; the same for the iid se;
* MSER-5 on 2000 paths started 100 stationary sd away: truncation quantiles against t* (the
  transient below the noise), the bias of the whole-run and the truncated means;
* the intrinsic split on 400 experiments (N = 200 inputs, R = 4, 10 % missing) of the
  heteroscedastic simulator of tests/stats/test_intrinsic.py: bootstrap coverage.

    python benchmarks/time_average_checks.py > checks.json   (about a minute on 2 cores)
"""

from __future__ import annotations

import json
import math
import time

import numpy as np
from scipy.signal import lfilter

from uqdrill.stats import intrinsic as I
from uqdrill.stats import timeaverage as T

PHI, SIGMA = 0.9, 1.0
TAU = (1 + PHI) / (1 - PHI)
GAMMA0 = SIGMA**2 / (1 - PHI**2)


def ar1(P, n, rng, start=None):
    e = rng.normal(0.0, SIGMA, size=(P, n))
    e[:, 0] = e[:, 0] / math.sqrt(1 - PHI**2) if start is None else start
    return lfilter([1.0], [1.0, -PHI], e, axis=1)


def exact_sd(n):
    return math.sqrt(GAMMA0 / n * (TAU - 2 * PHI * (1 - PHI**n) / (n * (1 - PHI) ** 2)))


def se_checks(rng):
    out = {}
    for n in (5000, 20000):
        x = ar1(4000 if n == 5000 else 1000, n, rng)
        sd = exact_sd(n)
        fx = [T.time_average(xi) for xi in x]
        sq = [T.time_average(xi, batch_rule="sqrt") for xi in x]
        naive = np.array([math.sqrt(r.variance / r.n) for r in fx])
        out[f"n={n}"] = {
            "paths": len(fx), "exact_sd_mean": sd, "empirical_sd_mean": float(np.std([r.mean for r in fx], ddof=1)),
            "tau_int_mean": float(np.mean([r.tau_int for r in fx])), "tau_int_sd": float(np.std([r.tau_int for r in fx])),
            "se_tau_over_sd": float(np.mean([r.se for r in fx]) / sd),
            "se_batch25_over_sd": float(np.mean([r.se_batch for r in fx]) / sd),
            "se_batch_sqrt_over_sd": float(np.mean([r.se_batch for r in sq]) / sd),
            "se_iid_over_sd": float(naive.mean() / sd),
            "coverage_tau": float(np.mean([r.low <= 0 <= r.high for r in fx])),
            "coverage_batch25": float(np.mean([r.low_batch <= 0 <= r.high_batch for r in fx])),
            "coverage_batch_sqrt": float(np.mean([r.low_batch <= 0 <= r.high_batch for r in sq])),
            "coverage_iid": float(np.mean(np.abs([r.mean for r in fx]) <= 1.959964 * naive)),
        }
    return out


def mser_checks(rng):
    A, n = 100.0, 20000
    x = ar1(2000, n, rng, start=A * math.sqrt(GAMMA0))
    cut = [T.mser(xi) for xi in x]
    d = np.array([c.index for c in cut])
    relax = -1 / math.log(PHI)
    t_star = math.log(A) / (-math.log(PHI))
    trunc = np.array([xi[c.index:].mean() for xi, c in zip(x, cut)])
    return {"paths": 2000, "t_star_samples": t_star, "relaxation_samples": relax,
            "truncation_quantiles": dict(zip(["5%", "50%", "95%", "99%"], np.quantile(d, [0.05, 0.5, 0.95, 0.99]).tolist())),
            "share_within_6_relaxation_times": float(np.mean(np.abs(d - t_star) <= 6 * relax)),
            "bias_whole_run_over_sd_of_a_path": float(x.mean(axis=1).mean() / np.std(trunc)),
            "bias_truncated_over_sd_of_a_path": float(trunc.mean() / np.std(trunc)),
            "settled_share": float(np.mean([c.settled for c in cut]))}


def intrinsic_checks(rng):
    a, b1, b2, s0 = 2.0, 1.0, 2.0, 0.3
    vp, vi = b1**2 / 12 + 4 * b2**2 / 45, 7 * s0**2 / 3
    hits = []
    for k in range(400):
        X = rng.uniform(size=(200, 2))
        g = a + b1 * X[:, 0] + b2 * X[:, 1] ** 2
        Y = g[:, None] + (s0 * (1 + X[:, 0]))[:, None] * rng.normal(size=(200, 4))
        Y[rng.uniform(size=Y.shape) < 0.1] = np.nan
        s = I.variance_split(Y, n_resamples=499, seed=k)
        hits.append([s.parametric[1] <= vp <= s.parametric[2], s.intrinsic[1] <= vi <= s.intrinsic[2],
                     s.intrinsic_share[1] <= vi / (vp + vi) <= s.intrinsic_share[2]])
    c = np.mean(hits, axis=0)
    return {"experiments": 400, "V_p": vp, "V_i": vi, "share": vi / (vp + vi),
            "coverage_parametric": float(c[0]), "coverage_intrinsic": float(c[1]), "coverage_share": float(c[2])}


def main():
    rng = np.random.default_rng(2024)
    t = time.time()
    out = {"se": se_checks(rng), "mser": mser_checks(rng), "intrinsic": intrinsic_checks(rng)}
    out["seconds"] = round(time.time() - t, 1)
    print(json.dumps(out, indent=1))


if __name__ == "__main__":
    main()
