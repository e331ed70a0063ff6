"""The recorded within-window standard errors against the spread of twin trajectories.

Prints, as one JSON document, the table "Calibration against twin trajectories" of
docs/time-averages.md: the nominal enoc2014 point, 12 elements, window [2, 8] s, K = 8 twins
that differ only by mu_fs x (1 + k 1e-9), k = 0..K-1; per time-average quantity the mean over
the twins, their sd (ddof 1), the mean recorded ``<name>_se`` and ``<name>_tau``, and the ratio
se / twin sd (about 1 when the se is calibrated; the twin sd of 8 values is itself uncertain by
about +-27 %).

    python benchmarks/window_outputs_twins.py > twins.json   (about 15 s on one core)
"""

from __future__ import annotations

import json
import time

import numpy as np

from uqdrill import Parameters
from uqdrill.physics.simulation import TIME_AVERAGE_QOIS, run_simulation

K, T_END, TRANSIENT, N_ELEMENTS = 8, 8.0, 2.0, 12


def main() -> dict:
    p0 = Parameters.preset("enoc2014")
    t0 = time.perf_counter()
    rows = [run_simulation(p0.replace(mu_fs=p0.mu_fs * (1 + k * 1e-9)), t_end=T_END, n_elements=N_ELEMENTS,
                           transient=TRANSIENT, progress=False).qoi for k in range(K)]
    out = {"setting": {"preset": "enoc2014", "n_elements": N_ELEMENTS, "window": [TRANSIENT, T_END], "twins": K,
                       "perturbation": "mu_fs x (1 + k 1e-9)"}, "wall_seconds": time.perf_counter() - t0, "quantities": {}}
    for q in (*TIME_AVERAGE_QOIS, "mean_impact_speed"):
        v = np.array([r[q] for r in rows])
        se = np.array([r[f"{q}_se"] for r in rows])
        tau = [r[f"{q}_tau"] for r in rows if f"{q}_tau" in r]
        sd = float(v.std(ddof=1))
        out["quantities"][q] = {"mean": float(v.mean()), "twin_sd": sd, "mean_se": float(se.mean()),
                                "se_over_twin_sd": float(se.mean() / sd) if sd > 0 else None,
                                "mean_tau_s": float(np.mean(tau)) if tau else None}
    return out


if __name__ == "__main__":
    print(json.dumps(main(), indent=1))
