"""Reading a study store (docs/store-format.md) for statistics and reports.

Everything here is lazy: :func:`open_store` returns an xarray Dataset backed by
dask arrays, and only the 1-d columns that a statistic needs (``status``, one
scalar quantity, one input, ``replicate``) are ever loaded into memory. Kept
series are reduced with dask (see :mod:`uqdrill.stats.series`).

``status`` is the truth (:class:`~uqdrill.store.schema.Status`): a value is used
only when its realisation is ok and the value is finite. Ok realisations whose
value is not finite are counted as ``n_nonfinite`` and treated like failures
when effects of missing values are bounded.

Opening a store is :mod:`uqdrill.store.opening`, the grouping of failure messages by cause
:mod:`uqdrill.store.messages`; both are importable from here.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import xarray as xr

from .schema import REALIZATION, Attr, Role, Rule, Status, is_qmc, json_attr

# open_store, message_key and group_messages were defined here before they had their own modules; they
# stay importable from this one
from .messages import group_messages, message_key  # noqa: F401
from .opening import open_store  # noqa: F401

__all__ = [
    "open_store",
    "load_columns",
    "accounting",
    "status_codes",
    "ok_mask",
    "column",
    "ok_values",
    "quantity_names",
    "input_names",
    "series_names",
    "check_quantities",
    "study_definition",
    "model_uncertainty",
    "sampling_info",
    "provenance",
    "run_records",
    "group_messages",
    "message_key",
    "machines",
    "stopping_checks",
    "failure_messages",
    "warning_messages",
    "saltelli_info",
    "base_rows",
    "design_info",
    "design_names",
    "replicate_info",
    "replicate_table",
]


def load_columns(ds: xr.Dataset, names: list[str] | None = None) -> xr.Dataset:
    """Shallow copy of ``ds`` with 1-d realisation columns in memory; series stay lazy.

    Default columns: ``status``, ``replicate``, every random input and every
    scalar quantity (numeric, O(N) each: 0.8 MB per column at N = 1e5).
    Statistics call the columns many times; loading them once avoids
    re-reading the chunks from the store each time. The input ``ds`` is not
    modified.
    """
    if names is None:
        names = ["status", "replicate"] + input_names(ds) + quantity_names(ds)
    names = [n for n in dict.fromkeys(names)
             if n in ds.variables and ds[n].dims == (REALIZATION,) and ds[n].dtype.kind in "biuf"]
    lazy = [n for n in names if not isinstance(ds[n].variable._data, np.ndarray)]
    if not lazy:
        return ds
    out = ds.copy(deep=False)
    loaded = ds[lazy].compute()
    for n in lazy:
        out[n] = loaded[n]
    return out


# ---------------------------------------------------------------- names
def _names(ds: xr.Dataset, key: str, role: Role) -> list[str]:
    """Names listed in attribute ``key`` (declaration order), or by ``attrs["role"]``."""
    listed = json_attr(ds.attrs, key)
    if listed is None:
        listed = [k for k, v in ds.data_vars.items() if v.attrs.get("role") == role]
    return [str(n) for n in listed if str(n) in ds.data_vars]


def quantity_names(ds: xr.Dataset) -> list[str]:
    """Scalar quantities of interest, in declaration order."""
    return [n for n in _names(ds, Attr.QOI_NAMES, Role.QOI) if ds[n].dims == (REALIZATION,)]


def series_names(ds: xr.Dataset) -> list[str]:
    """Kept series (2-d: realization x grid), in declaration order."""
    names = _names(ds, Attr.SERIES_NAMES, Role.SERIES)
    # a custom model's 1-d outputs may be declared as qois; they are series here
    names += [n for n in _names(ds, Attr.QOI_NAMES, Role.QOI) if ds[n].ndim == 2 and n not in names]
    return [n for n in names if ds[n].ndim == 2 and REALIZATION in ds[n].dims]


def input_names(ds: xr.Dataset) -> list[str]:
    """Random inputs, in declaration order."""
    return [n for n in _names(ds, Attr.INPUT_NAMES, Role.INPUT) if ds[n].dims == (REALIZATION,)]


def check_quantities(ds: xr.Dataset, names: list[str] | None) -> tuple[list[str], list[str]]:
    """Split requested names into (scalar qois, series); all if ``names`` is None.

    Raises ValueError naming the available quantities for an unknown name.
    """
    qois, series = quantity_names(ds), series_names(ds)
    if not names:
        return qois, series
    unknown = [n for n in names if n not in qois and n not in series]
    if unknown:
        avail = ", ".join(qois) or "(none)"
        avail_s = ", ".join(series) or "(none)"
        raise ValueError(
            f"unknown quantity {', '.join(repr(u) for u in unknown)}; available quantities: "
            f"{avail}; kept series: {avail_s}"
        )
    return [n for n in names if n in qois], [n for n in names if n in series]


# ---------------------------------------------------------------- status and values
def status_codes(ds: xr.Dataset) -> np.ndarray:
    """The ``status`` column as an int64 numpy array (compare with :class:`Status`)."""
    return np.asarray(ds["status"].values).astype(np.int64)


def ok_mask(ds: xr.Dataset) -> np.ndarray:
    """Boolean numpy mask of realisations with status ok (loads ``status`` only)."""
    return status_codes(ds) == Status.OK


def accounting(ds: xr.Dataset, name: str | None = None) -> dict[str, Any]:
    """Run accounting: counts by status and failure rate.

    ``failure_rate`` = failed / (ok + failed) (pending realisations have not
    run). With ``name``, also ``n_nonfinite`` (ok but value NaN/inf), ``n``
    (usable values) and ``n_missing`` = failed + non-finite.
    """
    st = status_codes(ds)
    n_ok = int(np.sum(st == Status.OK))
    n_failed = int(np.sum(st == Status.FAILED))
    n_pending = int(np.sum(st == Status.PENDING))
    n_other = int(st.size - n_ok - n_failed - n_pending)
    done = n_ok + n_failed
    out: dict[str, Any] = {
        "n_total": int(st.size),
        "n_ok": n_ok,
        "n_failed": n_failed,
        "n_pending": n_pending,
        "failure_rate": (n_failed / done) if done else float("nan"),
    }
    if n_other:
        out["n_unknown_status"] = n_other
    if name is not None:
        v = column(ds, name)
        fin = np.isfinite(v[st == Status.OK])
        out["n"] = int(fin.sum())
        out["n_nonfinite"] = int(fin.size - fin.sum())
        out["n_missing"] = n_failed + out["n_nonfinite"]
    return out


def column(ds: xr.Dataset, name: str) -> np.ndarray:
    """Every value of the scalar column ``name`` (float, all statuses)."""
    if name not in ds.variables:
        raise ValueError(f"unknown variable {name!r} in store")
    da = ds[name]
    if da.dims != (REALIZATION,):
        raise ValueError(f"{name!r} is not a scalar column (dims {da.dims}); use the series functions")
    return np.asarray(da.values, dtype=float)


def ok_values(ds: xr.Dataset, name: str, *, return_index: bool = False):
    """Finite values of ``name`` for ok realisations, in realisation index order.

    Loads only the ``status`` and ``name`` columns. With ``return_index`` also
    the realisation indices (positions) of the returned values.
    """
    v = column(ds, name)
    keep = ok_mask(ds) & np.isfinite(v)
    if return_index:
        return v[keep], np.flatnonzero(keep)
    return v[keep]


def failure_messages(ds: xr.Dataset) -> list[str]:
    """The ``error`` text of every failed realisation (index order)."""
    if "error" not in ds.variables:
        return []
    failed = status_codes(ds) == Status.FAILED
    if not failed.any():
        return []
    return [str(m) for m in np.asarray(ds["error"].values, dtype=object)[failed]]


def warning_messages(ds: xr.Dataset) -> list[str]:
    """The ``warning`` text of every ok realisation that has one (index order); [] for stores without it."""
    if "warning" not in ds.variables:
        return []
    ok = status_codes(ds) == Status.OK
    w = np.asarray(ds["warning"].values, dtype=object)
    return [str(m) for m, k in zip(w, ok) if k and isinstance(m, str) and m.strip()]


# ---------------------------------------------------------------- attributes
def study_definition(ds: xr.Dataset) -> dict[str, Any]:
    """The serialised Study (attr ``uqdrill_study``), parsed; {} if absent."""
    raw = ds.attrs.get(Attr.STUDY)
    if raw is None:
        return {}
    val = json_attr(ds.attrs, Attr.STUDY, {"raw": str(raw)})
    return val if isinstance(val, dict) else {"value": val}


def model_uncertainty(ds: xr.Dataset) -> dict[str, Any]:
    """The model uncertainty of the study (attr ``model_uncertainty``: dispersions of the random
    reduced matrices, matrix sizes), parsed; {} when the study declared none."""
    val = json_attr(ds.attrs, Attr.MODEL_UNCERTAINTY, {})
    return val if isinstance(val, dict) else {}


def sampling_info(ds: xr.Dataset) -> dict[str, Any]:
    """Sampling rule and replicate structure.

    Returns ``rule`` (attr ``sampling_rule``, or the study's ``rule``),
    ``qmc`` (sobol/halton), ``n_replicates`` and ``replicate`` (numpy int array
    or None).
    """
    rule = ds.attrs.get(Attr.RULE) or study_definition(ds).get("rule") or Rule.RANDOM
    rule = str(rule).lower()
    qmc = is_qmc(rule)
    rep = None
    if "replicate" in ds.variables and ds["replicate"].dims == (REALIZATION,):
        rep = np.asarray(ds["replicate"].values).astype(np.int64)
    n_rep = ds.attrs.get(Attr.N_REPLICATES)
    if n_rep is None:
        n_rep = int(len(np.unique(rep[rep >= 0]))) if (rep is not None and qmc) else 0
    return {"rule": rule, "qmc": qmc, "n_replicates": int(n_rep), "replicate": rep}


def provenance(ds: xr.Dataset) -> dict[str, Any]:
    """Who made the store: package version, study hash, root seed."""
    return {"version": ds.attrs.get(Attr.VERSION, ""), "study_hash": ds.attrs.get(Attr.STUDY_HASH, ""),
            "seed": ds.attrs.get(Attr.SEED)}


def machines(ds: xr.Dataset) -> dict[str, Any]:
    """Which kinds of machine and library set computed the ok rows (`uqdrill.store.provenance`):
    ``counts`` {kind: ok rows}, ``lines`` (one description per kind) and ``mixed`` (the warning
    when more than one kind computed rows, else None). Stores older than the record: empty."""
    from . import provenance as prov

    if "environment" not in ds.variables:
        return {"counts": {}, "lines": [], "mixed": None}
    counts = prov.count_kinds(np.asarray(ds["environment"].values)[np.asarray(ds["status"].values) == Status.OK])
    described = json_attr(ds.attrs, Attr.ENVIRONMENTS, {}) or {}
    described = described if isinstance(described, dict) else {}
    return {"counts": counts, "lines": prov.describe_kinds({a: described[a] for a in counts if a in described}),
            "mixed": prov.mixed_message(counts)}


def _json_list(ds: xr.Dataset, key: str) -> list:
    val = json_attr(ds.attrs, key, [])
    return list(val) if isinstance(val, (list, tuple)) else []


def run_records(ds: xr.Dataset) -> list[dict[str, Any]]:
    """One record per ``uqdrill run`` on the store (attribute ``runs``)."""
    return _json_list(ds, Attr.RUNS)


def stopping_checks(ds: xr.Dataset) -> list[dict[str, Any]]:
    """The stopping-rule checks (attribute ``stopping``), in order."""
    return _json_list(ds, Attr.STOPPING)


# ---------------------------------------------------------------- pick-freeze (saltelli) stores
def saltelli_info(ds: xr.Dataset) -> dict[str, Any] | None:
    """The pick-freeze structure of a ``saltelli`` store, or None for any other store.

    ``base`` ("sobol" or "random"), ``second_order``, ``tuple_size`` k, ``matrices`` (label of
    each ``saltelli_matrix`` value: A, B, AB_<input> ..., BA_<input> ...), ``n_replicates``,
    and the columns ``matrix`` (int64: 0 A, 1 B, 2+i AB_i, 2+d+i BA_i), ``point`` (int64: the
    base point, i.e. the tuple, of each row) and ``replicate`` (int64, -1 for random base points).
    """
    rule = str(ds.attrs.get(Attr.RULE) or study_definition(ds).get("rule") or "").lower()
    if rule != Rule.SALTELLI:
        return None
    meta = json_attr(ds.attrs, Attr.SALTELLI, None)
    if not isinstance(meta, dict) or "saltelli_matrix" not in ds.variables or "saltelli_point" not in ds.variables:
        raise ValueError("the store says sampling_rule 'saltelli' but lacks its pick-freeze layout (attribute "
                         f"{Attr.SALTELLI!r}, variables 'saltelli_matrix' and 'saltelli_point'); see "
                         "docs/store-format.md")
    rep = (np.asarray(ds["replicate"].values).astype(np.int64) if "replicate" in ds.variables
           else np.full(ds.sizes[REALIZATION], -1, dtype=np.int64))
    return {
        "base": str(meta.get("base", Rule.SOBOL)),
        "second_order": bool(meta.get("second_order", False)),
        "tuple_size": int(meta["tuple_size"]),
        "matrices": list(meta.get("matrices", [])),
        "n_replicates": int(ds.attrs.get(Attr.N_REPLICATES) or 0),
        "matrix": np.asarray(ds["saltelli_matrix"].values).astype(np.int64),
        "point": np.asarray(ds["saltelli_point"].values).astype(np.int64),
        "replicate": rep,
    }


# ---------------------------------------------------------------- design (optimisation) stores
def design_names(ds: xr.Dataset) -> list[str]:
    """The design variables of an optimisation store ([] for any other store)."""
    meta = json_attr(ds.attrs, Attr.DESIGN, None)
    return [str(k) for k in meta.get("variables", [])] if isinstance(meta, dict) else []


def design_info(ds: xr.Dataset) -> dict[str, Any] | None:
    """The design grid of an optimisation store, or None for any other store.

    ``names`` (design variables), ``bounds`` (p, 2), ``shape`` (grid points per variable),
    ``n_points`` D, ``points`` (D, p), the declared ``objective`` and ``constraints``, and the
    columns ``point`` (int64: the design-grid point of each row) and ``sample`` (int64: its
    common-random-numbers sample). Rows are sample-major: row = sample * D + point."""
    meta = json_attr(ds.attrs, Attr.DESIGN, None)
    if meta is None:
        return None
    if not isinstance(meta, dict) or "design_point" not in ds.variables or "design_sample" not in ds.variables:
        raise ValueError(f"the store has an attribute {Attr.DESIGN!r} but lacks its layout (variables "
                         "'design_point' and 'design_sample'); see docs/store-format.md")
    return {
        "names": [str(k) for k in meta["variables"]],
        "bounds": np.asarray(meta["bounds"], dtype=float).reshape(-1, 2),
        "shape": [int(k) for k in meta["shape"]],
        "n_points": int(meta["n_points"]),
        "points": np.asarray(meta["points"], dtype=float).reshape(int(meta["n_points"]), -1),
        "objective": meta.get("objective"),
        "constraints": meta.get("constraints") or [],
        "point": np.asarray(ds["design_point"].values).astype(np.int64),
        "sample": np.asarray(ds["design_sample"].values).astype(np.int64),
    }


# ---------------------------------------------------------------- stores with replicate trajectories
def replicate_info(ds: xr.Dataset) -> dict[str, Any] | None:
    """The replicate trajectories of a store (``Study(replicates=R)``, R >= 2), or None for any other store.

    ``replicates`` R, the declared ``perturbation``, and the columns ``trajectory`` (int64: r) and
    ``input_sample`` (int64: i) of each row. Rows are sample-major: row = i * R + r."""
    meta = json_attr(ds.attrs, Attr.REPLICATES, None)
    if meta is None:
        return None
    if not isinstance(meta, dict) or "trajectory" not in ds.variables or "input_sample" not in ds.variables:
        raise ValueError(f"the store has an attribute {Attr.REPLICATES!r} but lacks its layout (variables "
                         "'trajectory' and 'input_sample'); see docs/store-format.md")
    return {"replicates": int(meta["replicates"]), "perturbation": meta.get("perturbation") or {},
            "trajectory": np.asarray(ds["trajectory"].values).astype(np.int64),
            "input_sample": np.asarray(ds["input_sample"].values).astype(np.int64)}


def replicate_table(ds: xr.Dataset, name: str, info: dict[str, Any] | None = None) -> np.ndarray:
    """The (N input samples, R trajectories) table of the scalar ``name`` of a replicate store: NaN where
    the row is not ok or its value is not finite (what :func:`uqdrill.stats.intrinsic.variance_split` reads)."""
    info = info if info is not None else replicate_info(ds)
    if info is None:
        raise ValueError("not a store with replicate trajectories (no attribute 'replicates')")
    v = column(ds, name)
    v = np.where(ok_mask(ds) & np.isfinite(v), v, np.nan)
    n_samples = int(info["input_sample"].max()) + 1 if v.size else 0
    out = np.full((n_samples, info["replicates"]), np.nan)
    out[info["input_sample"], info["trajectory"]] = v
    return out


def base_rows(ds: xr.Dataset) -> xr.Dataset:
    """The rows whose inputs are an ordinary sample of the inputs, for moments and distributions.

    Any store but a saltelli one: ``ds`` itself. A saltelli store: its A and B rows (matrices 0
    and 1), 2 N rows for N base points; the AB_i / BA_i rows repeat the columns of A and B and
    are left to the sensitivity estimators.
    """
    info = saltelli_info(ds)
    if info is None:
        return ds
    keep = np.flatnonzero(info["matrix"] <= 1)
    return ds.isel({REALIZATION: keep})
