"""The intrinsic / parametric split of the variance of each quantity of a store with replicate trajectories.

A store of ``Study(replicates=R)`` (R >= 2) holds R trajectories per input sample (rows sample-major,
meta variables ``trajectory`` and ``input_sample``: docs/store-format.md). Per quantity, the (N, R)
table of its ok values goes to :func:`uqdrill.stats.intrinsic.variance_split`: Var[Q] = E[Var(Q|X)]
(intrinsic: the trajectory noise no input explains) + Var(E[Q|X]) (parametric), with bootstrap
intervals over input samples. The report states one line per quantity; summary.json carries the split.
"""

from __future__ import annotations

from typing import Any, Iterable

__all__ = ["intrinsic_summary", "intrinsic_line", "intrinsic_lines"]


def _pct(x: float) -> str:
    return "nan" if x != x else f"{100 * x:.3g}"


def intrinsic_line(name: str, split: dict[str, Any]) -> str:
    """``rop: 12 % of its variance is intrinsic (no input explains it) [8, 17] % at 95 % (N = 40 input
    samples x R = 4 trajectories)``."""
    e, lo, hi = split["intrinsic_share"]
    r0, r1 = split["replicates"]
    r = f"{r0}" if r0 == r1 else f"{r0}-{r1}"
    return (f"{name}: {_pct(e)} % of its variance is intrinsic (no input explains it) [{_pct(lo)}, {_pct(hi)}] % "
            f"at {100 * split['level']:g} % (N = {split['n_inputs']} input samples x R = {r} trajectories)")


def intrinsic_summary(ds, names: Iterable[str], *, level: float = 0.95, n_resamples: int = 999,
                      seed: int = 0) -> dict[str, Any] | None:
    """The split of every quantity of ``names`` of a replicate store (None for any other store):
    ``replicates``, ``perturbation`` (how the trajectories of a sample differ), ``quantities``: {name:
    VarianceSplit.to_dict() plus ``line``, or ``{"note": why not}``}."""
    from uqdrill.stats.intrinsic import variance_split
    from uqdrill.store import reader

    info = reader.replicate_info(ds)
    if info is None:
        return None
    out: dict[str, Any] = {"replicates": info["replicates"], "perturbation": info["perturbation"],
                           "estimator": "uqdrill.stats.intrinsic.variance_split: one-way random-effects moments, "
                                        "bootstrap percentile intervals over input samples",
                           "quantities": {}}
    for n in names:
        Y = reader.replicate_table(ds, n, info)
        try:
            split = variance_split(Y, level=level, n_resamples=n_resamples, seed=seed).to_dict()
        except ValueError as exc:
            out["quantities"][n] = {"note": f"{n}: no intrinsic / parametric split ({exc})"}
            continue
        split["line"] = intrinsic_line(n, split)
        out["quantities"][n] = split
    return out


def intrinsic_lines(s: dict[str, Any] | None) -> list[str]:
    """The one-line statements of a summary's split (the line, or the note of a quantity without one)."""
    if not s:
        return []
    return [d.get("line") or d.get("note", "") for d in (s.get("quantities") or {}).values()]
