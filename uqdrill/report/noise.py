"""The trajectory-noise share of a drillstring study's spread, from its window check.

A realisation's time average carries the noise of its chaotic trajectory: two trajectories with the
same inputs (the check's twins, ``uqdrill window``) differ by it. The window check measures that
noise as the relative standard deviation of the twins' averages over its long window
(``long_twin_rel_sd``). Over the study's own window of length ``L`` it is scaled to
``sd_noise = long_twin_rel_sd * |long_mean| * sqrt(L_long / L)`` (the variance of a time average
falls as one over its length once the window is longer than the correlation time), and compared
with the variance of the quantity across the study's realisations:

    share = sd_noise**2 / Var[Q]   (capped at 1)

is the part of the spread that no input explains: the inputs explain at most ``1 - share`` of it,
so a sensitivity index or a polynomial-chaos Q^2 above ``1 - share`` is not expected. It is an
estimate from a pilot of a few points (the twins' spread at those points stands for every point),
not an interval; ``Study(replicates=R)`` measures the intrinsic share at every sample.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import numpy as np

from .window import default_check_path


def check_noise_rel_sd(row: dict[str, Any], length: float) -> float:
    """The trajectory noise of one realisation at the check's points, relative to the check's long
    mean, scaled from its long window to a window of ``length`` seconds (one quantity's row)."""
    a, b = row["long_window"]
    return float(row["long_twin_rel_sd"]) * math.sqrt((b - a) / length)


def noise_shares(ds, store: str | Path, check: dict[str, Any] | None = None,
                 group: str | None = None) -> dict[str, dict[str, float]]:
    """Per quantity of the store judged by its window check: the study's mean and relative spread
    (``cov``: sd / |mean| over the ok realisations), the trajectory noise of one realisation
    (``noise_rel_sd``, relative to the mean, scaled to the study's window) and ``share`` (above).

    ``check`` is the check's JSON (default: the one next to ``store``); {} when there is none.
    ``group`` names a variable of the store (e.g. ``"design_point"`` of a design study) whose
    values split the realisations: each group gets its own entry, keyed ``(quantity, value)``, the
    noise of the check standing for every group."""
    if check is None:
        path = default_check_path(store)
        if not path.is_file():
            return {}
        check = json.loads(path.read_text())
    if group is not None:
        keys = np.asarray(ds[group].values)
        out = {}
        for g in np.unique(keys):
            sub = noise_shares(ds.isel(realization=np.flatnonzero(keys == g)), store, check)
            out.update({(q, g.item() if hasattr(g, "item") else g): r for q, r in sub.items()})
        return out
    study = json.loads(ds.attrs["uqdrill_study"])
    sim = study.get("simulation") or {}
    length = float(sim["t_end"]) - float(sim["transient"])
    if not length > 0:
        raise ValueError(f"simulation window: t_end - transient must be > 0, got {length}")
    ok = np.asarray(ds.status.values) == 1
    out: dict[str, dict[str, float]] = {}
    for r in check["quantities"]:
        q = r["quantity"]
        if q not in ds.data_vars or r.get("long_twin_rel_sd") is None:
            continue
        y = np.asarray(ds[q].values, dtype=float)[ok]
        y = y[np.isfinite(y)]
        if y.size < 2:
            continue
        noise = check_noise_rel_sd(r, length) * abs(float(r["long_mean"]))
        mean, var = float(y.mean()), float(y.var(ddof=1))
        out[q] = {"mean": mean, "cov": math.sqrt(var) / abs(mean) if mean else math.nan,
                  "noise_rel_sd": noise / abs(mean) if mean else math.nan,
                  "share": min(1.0, noise**2 / var) if var > 0 else 1.0, "n": int(y.size)}
    return out
