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

* **spin-up**: MSER (:func:`uqdrill.stats.timeaverage.mser`, batches of 50 ms) of the twin mean of the
  trajectories' linearised series (for a mean, the series itself), per point: the transient is shared by
  the twins, their noise is not; the spin-up of the quantity is the largest over the points;
* **long window** [S, end of the run], S the largest spin-up of the quantities (the state settles
  once): the time average per trajectory with its within-trajectory standard error (Sokal tau_int and
  25 batch means of the linearised series, :func:`time_average`), and the spread over the twins;
* **required window**: :func:`required_window` for a target relative half-width ``target`` at
  ``level`` (se* = target |value| / z), from sigma^2_inf = n_long var(twins' long values) per point
  (``noise="twins"``) or from each trajectory's var tau_int (``"within"``, median over the twins);
  the largest over the points;
* **twins separated**: at a point whose twins' linearised series still correlate (mean correlation
  with twin 0 >= 0.5 over the long window) the twins are not independent: there the needed window and
  the bias use the within-trajectory estimates;
* **bias of a study window** [a, b] against the long window: the exact difference of the quantity on
  the two windows, per twin; per point its mean over the twins with a t(K - 1) interval from their
  spread (one twin, or twins not separated: the one-trajectory se of :func:`window_bias` on the
  linearised series); over the points, the mean of the points' relative biases with se
  sqrt(sum se_p^2) / P;
* **verdict**: a window *fails* for a quantity when its relative bias exceeds the tolerance and its
  interval excludes 0.

The recommended window starts at S and lasts the largest required window.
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
#: [s] MSER's batch (MSER-b with b = round(MSER_BATCH_SECONDS / dt) samples, at least MSER_MIN_BATCH)
MSER_BATCH_SECONDS = 0.05
MSER_MIN_BATCH = 5
#: the noise the needed window is computed from: "twins" (their spread; default with 3 or more twins)
#: or "within" (the within-trajectory sigma^2_inf = var tau_int of each trajectory)
NOISE_SOURCES = ("twins", "within")
MIN_TWINS_FOR_SPREAD = 3
#: twins count as separated (independent) when their linearised series correlate less than this
SEPARATION_CORRELATION = 0.5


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
    with np.errstate(divide="ignore", invalid="ignore"):  # NaN: a window without episodes (mean_impact_speed)
        if q.kind == "ratio":
            return x.mean(axis=-1) / np.asarray(series[q.series[1]])[..., sl].mean(axis=-1)
        m = x.mean(axis=-1)
        return np.sqrt(np.maximum((x * x).mean(axis=-1) - m * m, 0.0)) / m


def influence(q: WindowQuantity, series: Mapping[str, np.ndarray], sl: slice) -> np.ndarray:
    """The linearised series of one trajectory (1-d arrays) on ``sl``: its mean is the quantity (a mean)
    or 0 (a function of means), and its batch means / tau_int give the delta-method standard error.
    The formulas are those of the simulation's recorded ``<q>_se`` (uqdrill.physics.simulation)."""
    from uqdrill.physics.simulation import cov_influence as _cov_influence, ratio_influence as _ratio_influence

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
    #: the (P, K, n) series analysed (kept by ``uqdrill.study.window.check_window(keep_series=True)``; not written)
    series: dict[str, np.ndarray] | None = None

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


def _spin_up(q, series, P, K, n, dt, t0, batch_seconds) -> tuple[float, list[float], bool]:
    """(spin-up of the quantity, MSER cut of each point, every cut before the search cap)."""
    b = max(MSER_MIN_BATCH, int(round(batch_seconds / dt)))
    cuts, settled = [], True
    for p in range(P):
        z = np.mean([influence(q, _one(series, p, k), slice(0, n)) for k in range(K)], axis=0)
        m = mser(z, dt, t0=t0, batch=b)
        cuts.append(m.time)
        settled &= m.settled
    return float(max(cuts)), cuts, bool(settled)


def _separated(q, series, P, K, long: slice) -> np.ndarray:
    """Per point: have the twins separated? The mean correlation of twin k's linearised series with twin
    0's over the long window (k >= 1) is below SEPARATION_CORRELATION (False without twins)."""
    out = np.zeros(P, dtype=bool)
    if K < 2:
        return out
    for p in range(P):
        z0 = influence(q, _one(series, p, 0), long)
        c = []
        for k in range(1, K):
            zk = influence(q, _one(series, p, k), long)
            sd = float(np.std(z0) * np.std(zk))
            c.append(float(np.mean((z0 - z0.mean()) * (zk - zk.mean()))) / sd if sd > 0 else 1.0)
        out[p] = float(np.mean(c)) < SEPARATION_CORRELATION
    return out


def _bias(q, series, P, K, n, dt, t0, short: slice, long: slice, level: float, separated: np.ndarray) -> dict[str, Any]:
    """Relative bias of the ``short`` window against the ``long`` one (module docstring)."""
    vs = window_value(q, series, short)  # (P, K)
    vl = window_value(q, series, long)
    diff = vs - vl
    scale = np.abs(vl.mean(axis=1))
    rel = diff.mean(axis=1) / scale
    se = np.empty(P)
    for p in range(P):
        if separated[p]:  # the twins' spread
            se[p] = diff[p].std(ddof=1) / math.sqrt(K) / scale[p]
            continue
        z = influence(q, _one(series, p, 0), slice(0, n))  # linearised at the whole run: short-minus-long mean
        wb = window_bias(z, dt, (t0 + short.start * dt, t0 + short.stop * dt),
                         (t0 + long.start * dt, t0 + long.stop * dt), t0=t0)
        se[p] = wb["se"] / scale[p]
    rel_all = float(rel.mean())
    se_all = float(np.sqrt(np.sum(se**2)) / P)
    dof = (K - 1) * P if separated.all() else None
    qz = float(_st.t.ppf(0.5 + level / 2, dof)) if dof else float(_st.norm.ppf(0.5 + level / 2))
    noise = (vs.std(axis=1, ddof=1) / np.abs(vs.mean(axis=1))).mean() if K >= 2 else float("nan")
    return {"rel_bias": rel_all, "rel_se": se_all, "rel_low": rel_all - qz * se_all, "rel_high": rel_all + qz * se_all,
            "rel_bias_by_point": rel.tolist(), "rel_se_by_point": se.tolist(), "short_mean": float(vs.mean()),
            "long_mean": float(vl.mean()), "short_noise_rel": float(noise),
            "se_from": "twins" if separated.all() else "within" if not separated.any() else "twins / within"}


def analyse(series: Mapping[str, np.ndarray], dt: float, quantities: Sequence[WindowQuantity],
            windows: Sequence[Sequence[float]], *, t0: float = 0.0, target: float | Mapping[str, float] | None = None,
            tolerance: float | Mapping[str, float] | None = None, level: float = 0.95, n_running: int = 120,
            noise: str | None = None, mser_batch_seconds: float = MSER_BATCH_SECONDS,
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
    if noise is None:
        noise = "twins" if K >= MIN_TWINS_FOR_SPREAD else "within"
    if noise not in NOISE_SOURCES or (noise == "twins" and K < 2):
        raise ValueError(f"noise = {noise!r}: one of {', '.join(NOISE_SOURCES)} ('twins' needs 2 or more twins)")
    for q in quantities:
        missing = [s for s in q.series if s not in arrs]
        if missing:
            raise ValueError(f"quantity {q.name!r} needs the series {missing}")
    spins = {q.name: _spin_up(q, arrs, P, K, n, dt, t0, mser_batch_seconds) for q in quantities}
    start = max(v[0] for v in spins.values())  # one long window for all: the state settles once
    long = window_slice(n, dt, (start, t_run + dt), t0)
    t_long = t0 + long.start * dt
    rows, running = [], {}
    for q in quantities:
        spin, cuts, settled = spins[q.name]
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
        n_long = long.stop - long.start
        within = float(np.max(np.median(req, axis=1)))
        sep = _separated(q, arrs, P, K, long)
        if sep.all():  # sigma^2_inf from the twins' spread: var(long value) x n_long, per point
            s2 = vals.var(axis=1, ddof=1) * n_long
            twins_req = float(np.max([required_window(sigma2_inf=v, mean=m, dt=dt, target_se=tgt * abs(m) / zq)["seconds"]
                                      for v, m in zip(s2, vals.mean(axis=1))]))
        else:
            twins_req = float("nan")
        wins = []
        for a, b in windows:
            short = window_slice(n, dt, (a, b), t0)
            bias = _bias(q, arrs, P, K, n, dt, t0, short, long, level, sep)
            excl = bias["rel_low"] > 0 or bias["rel_high"] < 0
            wins.append({"window": [float(a), float(b)], **bias, "tolerance": tol,
                         "fails": bool(abs(bias["rel_bias"]) > tol and excl)})
        twin_sd = float(np.mean(vals.std(axis=1, ddof=1) / np.abs(vals.mean(axis=1)))) if K >= 2 else float("nan")
        rows.append({
            "quantity": q.name, "kind": q.kind, "units": q.units, "series": list(q.series),
            "spin_up": spin, "spin_up_by_point": cuts, "mser_settled": settled,
            "long_window": [t_long, t_run], "long_mean": float(vals.mean()),
            "long_mean_by_point": vals.mean(axis=1).tolist(), "long_rel_se": float(np.mean(rel_se)),
            "long_se_batch": float(np.mean(ses)), "long_twin_rel_sd": twin_sd, "tau_int": float(np.mean(taus)),
            "twins_separated": sep.tolist(),
            "target": tgt, "noise": noise if sep.all() else "within",
            "required_window": twins_req if noise == "twins" and sep.all() else within,
            "required_window_within": within, "required_window_twins": twins_req, "windows": wins,
        })
    length = max(r["required_window"] for r in rows)
    rec = {"start": start, "length": length, "end": start + length, "within_run": bool(start + length <= t_run),
           "by_quantity": {r["quantity"]: {"spin_up": r["spin_up"], "required_window": r["required_window"]}
                           for r in rows}}
    st = {"dt": float(dt), "t0": float(t0), "t_run": float(t_run), "points": int(P), "twins": int(K),
          "level": float(level), "noise": noise, "mser_batch_seconds": float(mser_batch_seconds), "windows": [[float(a), float(b)] for a, b in windows], **dict(settings or {})}
    return WindowCheck(rows, rec, st, [dict(p) for p in (points or [])], running)
