"""The window of a study as a measured setting: spin-up, trajectory noise and bias of a window.

The analysis half of ``uqdrill window`` (issue 18, item 1), NumPy/SciPy only, on arrays: it knows
nothing of the drillstring (:mod:`uqdrill.study.window` runs the trajectories and gives their series).

Input: for every pilot point p and twin trajectory k, series on one uniform grid of intervals
(sample i covers [t0 + i dt, t0 + (i + 1) dt)), ``series[name]`` of shape (P, K, n). A quantity is a
smooth function of time averages of them (:class:`WindowQuantity`):

* ``"mean"``: the time average of one series (rop: the bit velocity per interval);
* ``"ratio"``: mean(num) / mean(den) (axial_efficiency; mean_impact_speed = sum of entry speeds /
  number of episodes); an optional third series is the denominator "net of an exact derivative"
  used in the linearisation only (docs/time-averages.md: the stored energy);
* ``"cov"``: sd / mean of one series (bit_speed_cov).

Per quantity (docs/time-averages.md, "The window check", gives the rules and their defaults):

* **spin-up**: MSER-5 (:func:`uqdrill.stats.timeaverage.mser`) of each trajectory's linearised series
  (for a mean, the series itself); the spin-up of a point is the median over its twins, that of the
  quantity the largest over the points;
* **long window** [spin-up, end of the run]: the time average per trajectory with its within-trajectory
  standard error (Sokal tau_int and 25 batch means of the linearised series, :func:`time_average`);
* **required window**: :func:`required_window` of each trajectory for a target relative half-width
  ``target`` at ``level`` (se* = target |value| / z); median over the twins, largest over the points;
* **bias of a study window** [a, b] against the long window: the exact difference of the quantity on
  the two windows, per twin; per point its mean over the twins with a t(K - 1) interval from their
  spread (K = 1: the one-trajectory se of :func:`window_bias` on the linearised series); over the
  points, the mean of the points' relative biases with se sqrt(sum se_p^2) / P;
* **verdict**: a window *fails* for a quantity when its relative bias exceeds the tolerance and its
  interval excludes 0.

The recommended window starts at the largest spin-up of the quantities and lasts the largest required
window.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Mapping, Sequence

import numpy as np
from scipy import stats as _st

from .timeaverage import mser, required_window, running_average, time_average, window_bias, window_slice

__all__ = ["WindowQuantity", "WindowCheck", "analyse", "window_value", "influence", "KINDS",
           "DEFAULT_TOLERANCE", "TIGHT_TOLERANCE", "tolerance_of"]

KINDS = ("mean", "ratio", "cov")
#: default relative tolerance of a window (the bias a window may have, and the half-width of the
#: trajectory noise the required window aims at): 3 %, 1 % for the quantities of TIGHT_TOLERANCE
DEFAULT_TOLERANCE = 0.03
TIGHT_TOLERANCE = {"rop": 0.01, "mean_weight_on_bit": 0.01}


def tolerance_of(name: str, tolerance: float | Mapping[str, float] | None = None) -> float:
    """The relative tolerance of quantity ``name``: ``tolerance`` if a number, its entry if a mapping,
    else the default (1 % for rop and mean_weight_on_bit, 3 % otherwise)."""
    if isinstance(tolerance, Mapping) and name in tolerance:
        return float(tolerance[name])
    if isinstance(tolerance, (int, float)) and not isinstance(tolerance, bool):
        return float(tolerance)
    return TIGHT_TOLERANCE.get(name, DEFAULT_TOLERANCE)


@dataclass(frozen=True)
class WindowQuantity:
    """A quantity as a function of time averages of named series (``kind`` one of :data:`KINDS`)."""

    name: str
    kind: str
    series: tuple[str, ...]
    units: str = ""

    def __post_init__(self):
        need = {"mean": (1,), "ratio": (2, 3), "cov": (1,)}
        if self.kind not in need:
            raise ValueError(f"quantity {self.name!r}: kind {self.kind!r}; allowed: {', '.join(KINDS)}")
        if len(self.series) not in need[self.kind]:
            raise ValueError(f"quantity {self.name!r} of kind {self.kind!r} takes {need[self.kind]} series")


def window_value(q: WindowQuantity, series: Mapping[str, np.ndarray], sl: slice) -> np.ndarray:
    """The quantity on the samples ``sl`` (last axis) of every trajectory: shape of the leading axes."""
    x = np.asarray(series[q.series[0]])[..., sl]
    if q.kind == "mean":
        return x.mean(axis=-1)
    if q.kind == "ratio":
        return x.mean(axis=-1) / np.asarray(series[q.series[1]])[..., sl].mean(axis=-1)
    m = x.mean(axis=-1)
    s = np.sqrt(np.maximum((x * x).mean(axis=-1) - m * m, 0.0))
    return s / m


def influence(q: WindowQuantity, series: Mapping[str, np.ndarray], sl: slice) -> np.ndarray:
    """The linearised series of one trajectory (1-d arrays) on ``sl``: its mean is the quantity (a mean)
    or 0 (a function of means), and its batch means / tau_int give the delta-method standard error.
    The formulas are those of the simulation's recorded ``<q>_se`` (uqdrill.physics.simulation)."""
    from uqdrill.physics.simulation import _cov_influence, _ratio_influence

    x = np.asarray(series[q.series[0]], dtype=float)[sl]
    if q.kind == "mean":
        return x
    if q.kind == "ratio":
        den = np.asarray(series[q.series[1]], dtype=float)[sl]
        noise = np.asarray(series[q.series[2]], dtype=float)[sl] if len(q.series) > 2 else None
        return _ratio_influence(x, den, noise)
    return _cov_influence(x)


def _one(series: Mapping[str, np.ndarray], p: int, k: int) -> dict[str, np.ndarray]:
    return {name: np.asarray(a)[p, k] for name, a in series.items()}


@dataclass
class WindowCheck:
    """Result of :func:`analyse`: ``rows`` (one dict per quantity), ``recommended`` (the window),
    ``settings`` and ``points`` (what was run), ``running`` (curves for :func:`uqdrill.study.window.figure`)."""

    rows: list[dict[str, Any]]
    recommended: dict[str, Any]
    settings: dict[str, Any]
    points: list[dict[str, Any]] = field(default_factory=list)
    running: dict[str, Any] = field(default_factory=dict)

    def row(self, name: str) -> dict[str, Any]:
        for r in self.rows:
            if r["quantity"] == name:
                return r
        raise KeyError(f"no quantity {name!r} in the check; quantities: {', '.join(r['quantity'] for r in self.rows)}")

    def failures(self, window_index: int = 0) -> list[dict[str, Any]]:
        """The quantities whose study window ``window_index`` fails, with their bias entries."""
        return [{"quantity": r["quantity"], **r["windows"][window_index]} for r in self.rows
                if r["windows"][window_index]["fails"]]

    def to_dict(self) -> dict[str, Any]:
        return {"settings": self.settings, "points": self.points, "recommended": self.recommended,
                "quantities": self.rows}


def _spin_up(q, series, P, K, n, dt, t0) -> tuple[float, np.ndarray, float]:
    """(spin-up of the quantity, (P, K) MSER cut times, share of cuts not at the search cap)."""
    cuts = np.zeros((P, K))
    settled = 0
    for p in range(P):
        for k in range(K):
            m = mser(influence(q, _one(series, p, k), slice(0, n)), dt, t0=t0)
            cuts[p, k] = m.time
            settled += int(m.settled)
    return float(np.max(np.median(cuts, axis=1))), cuts, settled / (P * K)


def _bias(q, series, P, K, n, dt, t0, short: slice, long: slice, level: float) -> dict[str, Any]:
    """Relative bias of the ``short`` window against the ``long`` one (module docstring)."""
    vs = window_value(q, series, short)  # (P, K)
    vl = window_value(q, series, long)
    diff = vs - vl
    scale = np.abs(vl.mean(axis=1))
    rel = diff.mean(axis=1) / scale
    if K >= 2:
        se = diff.std(axis=1, ddof=1) / math.sqrt(K) / scale
        dof = K - 1
    else:
        se = np.empty(P)
        for p in range(P):
            one = _one(series, p, 0)
            z = influence(q, one, slice(0, n))  # linearised at the whole run: its short-minus-long mean
            wb = window_bias(z, dt, (t0 + short.start * dt, t0 + short.stop * dt),
                             (t0 + long.start * dt, t0 + long.stop * dt), t0=t0)
            se[p] = wb["se"] / scale[p]
        dof = None
    rel_all = float(rel.mean())
    se_all = float(np.sqrt(np.sum(se**2)) / P)
    qz = float(_st.t.ppf(0.5 + level / 2, dof * P)) if dof else float(_st.norm.ppf(0.5 + level / 2))
    noise = (vs.std(axis=1, ddof=1) / np.abs(vs.mean(axis=1))).mean() if K >= 2 else float("nan")
    return {"rel_bias": rel_all, "rel_se": se_all, "rel_low": rel_all - qz * se_all, "rel_high": rel_all + qz * se_all,
            "rel_bias_by_point": rel.tolist(), "rel_se_by_point": se.tolist(), "short_mean": float(vs.mean()),
            "long_mean": float(vl.mean()), "short_noise_rel": float(noise)}


def analyse(series: Mapping[str, np.ndarray], dt: float, quantities: Sequence[WindowQuantity],
            windows: Sequence[Sequence[float]], *, t0: float = 0.0, target: float | Mapping[str, float] | None = None,
            tolerance: float | Mapping[str, float] | None = None, level: float = 0.95, n_running: int = 120,
            settings: Mapping[str, Any] | None = None, points: Sequence[Mapping[str, Any]] | None = None) -> WindowCheck:
    """Check the study windows ``windows`` (the first is the study's own) against the long run.

    ``series``: {name: (P, K, n)} interval series; ``dt`` the grid step [s]; ``target``: the relative
    half-width (at ``level``) of the trajectory noise the required window aims at (default: the
    tolerance); ``tolerance``: the relative bias a window may have (:func:`tolerance_of`). Returns a
    :class:`WindowCheck`. The module docstring gives the estimators.
    """
    arrs = {k: np.asarray(v, dtype=float) for k, v in series.items()}
    shapes = {a.shape for a in arrs.values()}
    if len(shapes) != 1 or len(next(iter(shapes))) != 3:
        raise ValueError(f"series must share one shape (points, twins, samples); got {sorted(shapes)}")
    P, K, n = next(iter(shapes))
    t_run = t0 + n * dt
    zq = float(_st.norm.ppf(0.5 + level / 2))
    for a, b in windows:
        if not (t0 <= a < b <= t_run + 1e-9):
            raise ValueError(f"study window [{a:g}, {b:g}] s is not inside the run [{t0:g}, {t_run:g}] s")
    rows, running = [], {}
    for q in quantities:
        missing = [s for s in q.series if s not in arrs]
        if missing:
            raise ValueError(f"quantity {q.name!r} needs the series {missing}")
        spin, cuts, share = _spin_up(q, arrs, P, K, n, dt, t0)
        long = window_slice(n, dt, (spin, t_run + dt), t0)
        t_long = t0 + long.start * dt
        vals = window_value(q, arrs, long)
        tol = tolerance_of(q.name, tolerance)
        tgt = tolerance_of(q.name, target) if target is not None else tol
        ses, taus, req, rel_se = (np.zeros((P, K)) for _ in range(4))
        curves = []
        for p in range(P):
            mean_curve = None
            for k in range(K):
                one = _one(arrs, p, k)
                z = influence(q, one, long)
                ta = time_average(z, dt)
                ses[p, k], taus[p, k] = ta.se_batch, ta.tau_int_seconds
                rel_se[p, k] = ta.se / abs(vals[p, k])
                req[p, k] = required_window(ta, target_se=tgt * abs(vals[p, k]) / zq)["seconds"]
                ra = running_average(z, dt, t0=t_long, n_points=n_running)
                idx = ra["n"]
                g = np.array([window_value(q, one, slice(long.start, long.start + int(m))) for m in idx])
                mean_curve = g if mean_curve is None else mean_curve + g
                se_curve = ra["se"]
            curves.append({"time": (t_long + idx * dt).tolist(), "mean": (mean_curve / K).tolist(),
                           "se": (se_curve / math.sqrt(K)).tolist()})
        running[q.name] = {"start": t_long, "points": curves}
        required = float(np.max(np.median(req, axis=1)))
        wins = []
        for a, b in windows:
            short = window_slice(n, dt, (a, b), t0)
            bias = _bias(q, arrs, P, K, n, dt, t0, short, long, level)
            excl = bias["rel_low"] > 0 or bias["rel_high"] < 0
            wins.append({"window": [float(a), float(b)], **bias, "tolerance": tol,
                         "fails": bool(abs(bias["rel_bias"]) > tol and excl)})
        twin_sd = float(np.mean(vals.std(axis=1, ddof=1) / np.abs(vals.mean(axis=1)))) if K >= 2 else float("nan")
        rows.append({
            "quantity": q.name, "kind": q.kind, "units": q.units, "series": list(q.series),
            "spin_up": spin, "spin_up_by_point": np.median(cuts, axis=1).tolist(), "mser_cuts": cuts.tolist(),
            "mser_settled_share": share, "long_window": [t_long, t_run], "long_mean": float(vals.mean()),
            "long_mean_by_point": vals.mean(axis=1).tolist(), "long_rel_se": float(np.mean(rel_se)),
            "long_se_batch": float(np.mean(ses)), "long_twin_rel_sd": twin_sd, "tau_int": float(np.mean(taus)),
            "target": tgt, "required_window": required, "windows": wins,
        })
    start = max(r["spin_up"] for r in rows)
    length = max(r["required_window"] for r in rows)
    rec = {"start": start, "length": length, "end": start + length, "within_run": bool(start + length <= t_run),
           "by_quantity": {r["quantity"]: {"spin_up": r["spin_up"], "required_window": r["required_window"]}
                           for r in rows}}
    st = {"dt": float(dt), "t0": float(t0), "t_run": float(t_run), "points": int(P), "twins": int(K),
          "level": float(level), "windows": [[float(a), float(b)] for a, b in windows], **dict(settings or {})}
    return WindowCheck(rows, rec, st, [dict(p) for p in (points or [])], running)
