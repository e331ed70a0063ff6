"""The machine-readable report: summary.json (nested) and summary.csv (one row per quantity)."""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any, Mapping

import numpy as np
import pandas as pd

from uqdrill.stats import catalogue
from uqdrill.stats.catalogue import CSV_LAYOUT

__all__ = ["clean_json", "write_json", "write_files", "json_text", "summary_table", "CSV_COLUMNS"]

#: the fixed columns of summary.csv, in their order (the statistic catalogue's layout,
#: :data:`uqdrill.stats.catalogue.CSV_LAYOUT`; a new statistic's columns follow them)
CSV_COLUMNS = list(CSV_LAYOUT)


def clean_json(obj: Any) -> Any:
    """Replace NaN and +-inf by None and numpy scalars/arrays by Python values (strict JSON)."""
    if isinstance(obj, Mapping):
        return {str(k): clean_json(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [clean_json(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return clean_json(obj.tolist())
    if isinstance(obj, np.generic):
        obj = obj.item()
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    return obj


def write_files(files) -> list[Path]:
    """Write report files all whole or none at all: each ``(path, write)`` fills a temporary file
    beside its path (``write(tmp)``), and only when every one is written are they renamed onto
    their paths. On a full disk (any OSError) the temporary files are removed, the previous
    files, if any, are left as they were, and the OSError says so."""
    import os

    done: list[tuple[Path, Path]] = []
    try:
        for path, write in files:
            path = Path(path)
            tmp = path.with_name(f".{path.name}.tmp-{os.getpid()}")
            done.append((tmp, path))
            write(tmp)
            with open(tmp, "rb") as f:
                os.fsync(f.fileno())
    except OSError as exc:
        for tmp, _ in done:
            try:
                tmp.unlink()
            except OSError:
                pass
        raise OSError(exc.errno, f"{exc.strerror or exc} while writing {done[-1][1]} (nothing of the report was "
                                 "written; a previous report in that folder is unchanged)") from exc
    for tmp, path in done:
        os.replace(tmp, path)
    return [p for _, p in done]


def json_text(summary: Mapping[str, Any]) -> str:
    opt = summary.get("optimisation")
    if isinstance(opt, Mapping) and "_result" in opt:  # the solver's object, kept for the figures only
        summary = {**summary, "optimisation": {k: v for k, v in opt.items() if k != "_result"}}
    return json.dumps(clean_json(summary), indent=2, allow_nan=False) + "\n"


def write_json(summary: Mapping[str, Any], path: str | Path) -> Path:
    text = json_text(summary)
    return write_files([(path, lambda tmp: tmp.write_text(text, encoding="utf-8"))])[0]


def _window_cols(window: Mapping[str, Any] | None, name: str) -> dict[str, Any]:
    """The window check's verdict on one quantity (drillstring stores): the study's window, the
    relative bias against the check's long window with its interval, the tolerance and whether the
    window fails; empty for a quantity the check did not judge (or no check applies)."""
    if not window:
        return {}
    v = (window.get("verdicts") or {}).get(name)
    out = {"window_start": window["window"][0], "window_end": window["window"][1]}
    if v is None:
        return {**out, "window_checked": False}
    return {**out, "window_checked": True, "window_rel_bias": v["rel_bias"], "window_rel_bias_low": v["rel_low"],
            "window_rel_bias_high": v["rel_high"], "window_tolerance": v["tolerance"], "window_fails": v["fails"],
            "window_long_start": v["long_window"][0], "window_long_end": v["long_window"][1]}


def summary_table(summary: Mapping[str, Any]) -> pd.DataFrame:
    """One row per scalar quantity (and per kept series, with the fields that apply)."""
    rows = []
    columns = catalogue.csv_columns()
    for name, d in summary.get("quantities", {}).items():
        row = {k: d.get(k) for k in columns}
        row.update(quantity=name)
        for stat in catalogue.statistics():  # each statistic's columns (uqdrill/stats/catalogue.py)
            row.update(stat.row(d))
        split = ((summary.get("intrinsic") or {}).get("quantities") or {}).get(name) or {}
        if split.get("intrinsic_share"):  # replicate stores: the intrinsic share and its interval
            row.update(intrinsic_share=split["intrinsic_share"][0], intrinsic_share_low=split["intrinsic_share"][1],
                       intrinsic_share_high=split["intrinsic_share"][2])
        row.update(_window_cols(summary.get("window"), name))
        rows.append(row)
    for name, d in summary.get("series", {}).items():
        row = {k: d.get(k) for k in columns}
        row.update(quantity=name, kind="series")
        rows.append(row)
    df = pd.DataFrame(rows)
    if df.empty:
        return pd.DataFrame(columns=columns)
    extra = [c for c in df.columns if c not in columns]
    return df[columns + extra]
