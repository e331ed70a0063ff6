"""Why the recorded rop_se and mean_weight_on_bit_se are larger than the spread of twins (issue 18, item 4).

rop is the mean of an exact derivative, v = V0 - d lag / dt: over a window of length T,
rop = V0 - (lag(t_end) - lag(t_0)) / T, so its trajectory noise is one end difference,
sd(lag(t_end) - lag(t_0)) / T, about sqrt(2) sd(lag) / T once the two ends are decorrelated. Batch means
count each batch's lag change as noise: for such a series they give sqrt(B) times that (B = 25 batches).
The weight on bit carries the same telescoping part through its dependence on the bit velocity: with
beta the least-squares slope of the weight on bit on the bit velocity, WOB = beta v + r, and
se^2 = se_batch(r)^2 + (beta sqrt(2) sd(lag) / T)^2.

The simulation records these (rop_se with the lag's linear trend removed: a drift is the window's
bias). This script measures, on a window past the spin-up (the window check's 6.5 s at 40 elements, the
nominal point of studies/quick.py), K twins that differ by mu_fs x (1 + 1e-9 u): the twins' sd of rop and
mean_weight_on_bit against the recorded se, the batch-means se it replaces, the integrated-autocorrelation
se and (rop) the end difference of the raw lag. Output: benchmarks/reference/rop_se_end_difference.json.

    python benchmarks/rop_se_end_difference.py      (K = 8 runs of 20 s at 40 elements: 2-4 min on 2 cores)
"""

from __future__ import annotations

import json
import math
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
K, T_END, TRANSIENT, N_ELEMENTS = 8, 20.0, 6.5, 40


def one(k: int) -> dict:
    from uqdrill import Parameters
    from uqdrill.physics.simulation import run_simulation
    from uqdrill.physics.window_stats import batch_se
    from uqdrill.stats.timeaverage import time_average

    p0 = Parameters.preset("enoc2014")
    u = 2.0 * np.random.default_rng(np.random.SeedSequence(2014, spawn_key=(18, 0, k))).random() - 1.0
    o = run_simulation(p0.replace(mu_fs=p0.mu_fs * (1 + 1e-9 * u)), t_end=T_END, n_elements=N_ELEMENTS,
                       transient=TRANSIENT, progress=False)
    t = o["time"]
    i0 = int(np.argmax(t >= TRANSIENT - 1e-12))
    dt = float(t[1] - t[0])
    lag = np.asarray(o["bit_lag"])[i0:]
    v = np.diff(np.asarray(o["bit_displacement"])[i0:]) / dt
    wob = np.asarray(o["weight_on_bit"])[i0:-1]
    T = float(t[-1] - t[i0])
    beta = float(np.polyfit(v, wob, 1)[0])
    return {"rop": o.qoi["rop"], "wob": o.qoi["mean_weight_on_bit"],
            "rop_se_recorded": o.qoi["rop_se"], "wob_se_recorded": o.qoi["mean_weight_on_bit_se"],
            "rop_se_batch": batch_se(v), "wob_se_batch": batch_se(wob),
            "rop_se_tau": time_average(v, dt).se, "wob_se_tau": time_average(wob, dt).se,
            "rop_se_end_raw_lag": math.sqrt(2.0) * float(np.std(lag)) / T, "beta": beta,
            "lag_drift": float(np.polyfit(t[i0:], lag, 1)[0] * T), "lag_sd": float(np.std(lag))}


def main() -> dict:
    t0 = time.perf_counter()
    with ProcessPoolExecutor(2) as ex:
        rows = list(ex.map(one, range(K)))
    out = {"setting": {"preset": "enoc2014", "n_elements": N_ELEMENTS, "window": [TRANSIENT, T_END], "twins": K,
                       "perturbation": "mu_fs x (1 + 1e-9 u), u from SeedSequence(2014, spawn_key=(18, 0, k))"},
           "wall_seconds": time.perf_counter() - t0}
    for q in ("rop", "wob"):
        sd = float(np.std([r[q] for r in rows], ddof=1))
        out[q] = {"mean": float(np.mean([r[q] for r in rows])), "twin_sd": sd,
                  **{f"{k}_over_twin_sd": float(np.mean([r[f"{q}_{k}"] for r in rows]) / sd)
                     for k in ("se_recorded", "se_batch", "se_tau", "se_end_raw_lag") if f"{q}_{k}" in rows[0]}}
    out["lag_drift_over_window_m"] = float(np.mean([r["lag_drift"] for r in rows]))
    out["lag_sd_m"] = float(np.mean([r["lag_sd"] for r in rows]))
    out["rows"] = rows
    (ROOT / "benchmarks" / "reference" / "rop_se_end_difference.json").write_text(json.dumps(out, indent=1))
    return out


if __name__ == "__main__":
    print(json.dumps({k: v for k, v in main().items() if k != "rows"}, indent=1))
