"""Write a store that follows docs/store-format.md from arrays (tests, benchmarks, demos).

This is not the study runner (``uqdrill.study`` is the only production
writer); it builds the same layout directly with ``xarray.to_zarr`` so the
statistics and the report can be exercised on stores of any size and with
any status pattern (failures, pending, QMC replicates).
"""

from __future__ import annotations

import hashlib
import json
from pathlib import Path
from typing import Any, Mapping

import numpy as np
import xarray as xr

__all__ = ["write_store"]


def write_store(
    path: str | Path,
    *,
    inputs: Mapping[str, np.ndarray],
    qois: Mapping[str, np.ndarray],
    series: Mapping[str, tuple[str, np.ndarray, np.ndarray]] | None = None,
    status: np.ndarray | None = None,
    errors: np.ndarray | None = None,
    rule: str = "random",
    replicate: np.ndarray | None = None,
    seed: int = 12345,
    study: Mapping[str, Any] | None = None,
    units: Mapping[str, str] | None = None,
    chunk: int = 1000,
    mask_non_ok: bool = True,
) -> Path:
    """Write a store; returns its path.

    ``series`` maps a name to (grid dim, grid coordinate, values of shape
    (n, len(grid))). ``status`` defaults to all ok; values of non-ok
    realisations are replaced by the fill value NaN, as the runner leaves them
    (``mask_non_ok=False`` keeps them, e.g. zeros that look like real values,
    to check that ``status`` is the truth).
    """
    path = Path(path)
    n = len(next(iter(inputs.values())))
    units = dict(units or {})
    st = np.ones(n, dtype=np.int8) if status is None else np.asarray(status, dtype=np.int8)
    ok = st == 1
    if replicate is None:
        replicate = np.full(n, -1, dtype=np.int32)
    err = np.array(["" for _ in range(n)], dtype=object)
    if errors is not None:
        err = np.asarray(errors, dtype=object)
    else:
        err[st == 2] = "RuntimeError: synthetic failure"
    data: dict[str, Any] = {}
    for k, v in inputs.items():
        data[k] = xr.Variable(("realization",), np.asarray(v, dtype=float), {"role": "input", "units": units.get(k, "")})
    for k, v in qois.items():
        vv = np.where(ok | (not mask_non_ok), np.asarray(v, dtype=float), np.nan)
        data[k] = xr.Variable(("realization",), vv, {"role": "qoi", "units": units.get(k, "")})
    coords: dict[str, Any] = {"realization": np.arange(n, dtype=np.int64)}
    for k, (dim, grid, v) in (series or {}).items():
        coords[dim] = xr.Variable((dim,), np.asarray(grid, dtype=float), {"units": "s" if dim == "time" else ""})
        vv = np.where(ok[:, None] | (not mask_non_ok), np.asarray(v, dtype=float), np.nan)
        data[k] = xr.Variable(("realization", dim), vv, {"role": "series", "units": units.get(k, "")})
    data["status"] = xr.Variable(
        ("realization",), st,
        {"role": "meta", "flag_values": [0, 1, 2], "flag_meanings": "pending ok failed"},
    )
    data["error"] = xr.Variable(("realization",), err, {"role": "meta"})
    data["wall_time"] = xr.Variable(("realization",), np.where(st > 0, 1e-3, np.nan), {"role": "meta", "units": "s"})
    data["worker"] = xr.Variable(("realization",), np.array(["synthetic"] * n, dtype=object), {"role": "meta"})
    data["attempts"] = xr.Variable(("realization",), (st > 0).astype(np.int16), {"role": "meta"})
    data["replicate"] = xr.Variable(("realization",), np.asarray(replicate, dtype=np.int32), {"role": "meta"})
    n_rep = int(len(np.unique(replicate[replicate >= 0]))) if rule in ("sobol", "halton") else 0
    study = dict(study or {})
    study.setdefault("name", path.stem)
    study.setdefault("rule", rule)
    study.setdefault("n_samples", n)
    study.setdefault("seed", seed)
    study.setdefault("random", {k: "synthetic" for k in inputs})
    study.setdefault("qois", list(qois))
    study.setdefault("series", {k: {"dim": d} for k, (d, _, _) in (series or {}).items()})
    sj = json.dumps(study, sort_keys=True, default=str)
    ds = xr.Dataset(data, coords=coords)
    ds.attrs = {
        "uqdrill_study": sj,
        "uqdrill_study_hash": hashlib.sha256(sj.encode()).hexdigest()[:16],
        "uqdrill_version": "synthetic",
        "seed": int(seed),
        "sampling_rule": rule,
        "n_replicates": n_rep,
        "input_names": json.dumps(list(inputs)),
        "qoi_names": json.dumps(list(qois)),
        "series_names": json.dumps(list(series or {})),
    }
    enc = {k: {"chunks": (min(chunk, n),) + tuple(ds[k].shape[1:])} for k in ds.data_vars}
    ds.to_zarr(path, mode="w", consolidated=False, zarr_format=3, encoding=enc)
    return path
