"""Repair of a damaged store from its study: the realisations of damaged chunks made pending again.

:func:`repair_store` takes the damage found by :func:`uqdrill.store.verify.verify` (on
``--resume``, :func:`uqdrill.study.store_plan.plan_store`): coordinates are rewritten from the
study's grids, and the input-side arrays of damaged chunks (inputs, sampling block, replicate,
design and pick-freeze columns) are generated again from the study's sampling, after checking
that this installation generates the inputs that are stored. Outputs are not repaired: those
realisations run again.
"""

from __future__ import annotations

from typing import Callable

import numpy as np

from uqdrill.store import Store
from uqdrill.store.errors import StoreDamaged
from uqdrill.store.schema import REALIZATION

from .sampling import draw
from .spec import Study

__all__ = ["repair_store", "repair_damage"]


def _regenerate(study: Study, store: Store, sl: slice, cache: dict) -> dict[str, np.ndarray]:
    """The input-side values of rows ``sl`` (inputs, replicate, sample_block, realization), drawn
    again from the study's sampling (:func:`~uqdrill.study.sampling.draw`: checked when first written)."""
    try:
        blocks = store.blocks()
    except Exception:
        raise StoreDamaged(f"store {str(store.path)!r}: cannot regenerate the inputs of realisations "
                           f"{sl.start}-{sl.stop - 1}: the sampling blocks are unknown (damaged sample_block); "
                           "start a new store") from None
    k = sl.stop - sl.start
    out = {name: np.full(k, np.nan) for name in study.input_names}
    out["replicate"] = np.full(k, -1, dtype=np.int32)
    out["sample_block"] = np.full(k, -1, dtype=np.int32)
    lay = study.design_layout()
    if lay is not None:
        for name in lay.names:
            out[name] = np.full(k, np.nan)
        out["design_point"] = np.full(k, -1, dtype=np.int32)
        out["design_sample"] = np.full(k, -1, dtype=np.int64)
    if study.replicates > 1:
        out["trajectory"] = np.full(k, -1, dtype=np.int32)
        out["input_sample"] = np.full(k, -1, dtype=np.int64)
    if study.is_saltelli:
        out["saltelli_matrix"] = np.full(k, -1, dtype=np.int16)
        out["saltelli_point"] = np.full(k, -1, dtype=np.int64)
    for b, (a, e) in enumerate(blocks):
        lo, hi = max(a, sl.start), min(e, sl.stop)
        if lo >= hi:
            continue
        smp = cache.get(b)
        if smp is None:
            smp = cache[b] = draw(study, a, e, block=b)
        rows = slice(lo - a, hi - a)
        dst = slice(lo - sl.start, hi - sl.start)
        for j, name in enumerate(study.input_names):
            out[name][dst] = smp.values[rows, j]
        out["replicate"][dst] = smp.replicate[rows]
        out["sample_block"][dst] = smp.block[rows]
        if lay is not None:
            for j, name in enumerate(lay.names):
                out[name][dst] = smp.design[rows, j]
            out["design_point"][dst] = smp.design_point[rows]
            out["design_sample"][dst] = smp.design_sample[rows]
        if study.replicates > 1:
            out["trajectory"][dst] = smp.trajectory[rows]
            out["input_sample"][dst] = smp.input_sample[rows]
        if study.is_saltelli:
            out["saltelli_matrix"][dst] = smp.matrix[rows]
            out["saltelli_point"][dst] = smp.point[rows]
    if (out["sample_block"] < 0).any():
        raise StoreDamaged(f"store {str(store.path)!r}: realisations {sl.start}-{sl.stop - 1} are in no sampling "
                           "block; cannot regenerate their inputs")
    out[REALIZATION] = np.arange(sl.start, sl.stop, dtype=np.int64)
    return out


def repair_store(study: Study, store: Store, report, echo: Callable[[str], None]) -> int:
    """Make the realisations of the damaged chunks of ``report`` (:func:`uqdrill.store.verify.verify`)
    pending again, their damaged inputs regenerated from the study; returns their number."""
    return repair_damage(study, store, report, echo, study.series_specs())


def repair_damage(study: Study, store: Store, report, echo: Callable[[str], None], series: dict) -> int:
    """:func:`repair_store` with the study's resolved series specs (``series``) at hand."""
    echo(f"{report.summary()}:")
    for d in report.damage[:20]:
        echo(f"  {d.line()}")
    if len(report.damage) > 20:
        echo(f"  ... and {len(report.damage) - 20} more")
    input_side = {*study.input_names, "replicate", "sample_block", REALIZATION}
    if study.is_design:
        input_side |= {*study.design_layout().names, "design_point", "design_sample"}
    if study.is_saltelli:
        input_side |= {"saltelli_matrix", "saltelli_point"}
    if study.replicates > 1:
        input_side |= {"trajectory", "input_sample"}
    grids = {v["dim"]: np.asarray(v["grid"], dtype=float) for v in series.values()}
    cache: dict = {}
    for d in report.damage:
        if d.rows is None:
            if d.name not in grids:
                raise StoreDamaged(f"store {str(store.path)!r}: {d.line()}; uqdrill cannot rebuild this array")
            store.rewrite_coordinate(d.name, grids[d.name])
    rows = 0
    for c in report.row_chunks():
        sl = store.chunk_rows(c)
        damaged = {d.name for d in report.damage if d.rows is not None and d.chunk[0] == c}
        rewrite = {}
        if damaged & input_side:
            values = _regenerate(study, store, sl, cache)
            for name in study.input_names:
                if name in damaged:
                    continue
                if not np.allclose(store.read(name, sl), values[name], rtol=1e-12, atol=0.0):
                    raise StoreDamaged(
                        f"store {str(store.path)!r}: the inputs this installation generates for realisations "
                        f"{sl.start}-{sl.stop - 1} differ from the stored ones; cannot rebuild the damaged ones")
            rewrite = {k: v for k, v in values.items() if k in damaged}
        store.reset_rows(c, rewrite)
        rows += sl.stop - sl.start
    echo(f"the {rows} realisation(s) of the damaged chunk(s) are pending again and will be run again")
    return rows
