"""Robust optimisation on common-random-numbers Monte Carlo estimates over a design grid.

A design store (``Study(design={...})``, docs/optimisation.md) holds, for every sample i of the
random inputs, one row at every point d of a tensor grid over the design variables (rows
sample-major, ``row = i * D + d``; the random inputs and the per-realisation stream of the row are
sample i's). This module knows no physics: it reads the quantities of such a store as matrices
``Q[i, d]`` and

* estimates a *statistic* of a quantity at every design point (:data:`STATISTICS`: ``mean``,
  ``std``, ``mean_minus_k_std``, ``mean_plus_k_std``, ``quantile``, ``exceedance`` P(Q > t));
* solves ``max`` (or ``min``) objective(x) subject to ``lower <= constraint_j(x) <= upper``:
  first on the grid (the CRN estimates), then refined by :func:`scipy.optimize.minimize`
  (SLSQP, multi-start from the best grid points) on smooth surrogates of the estimates over the
  design space (:class:`scipy.interpolate.RBFInterpolator`, thin-plate spline by default, on
  coordinates scaled to [0, 1]);
* gives the Monte Carlo interval of the optimum by the bootstrap over *samples*: a resample draws
  sample indices with replacement and takes their rows at every design point (so the common random
  numbers are kept), every estimate, surrogate and optimum is recomputed from it; the percentile
  intervals of the optimum's location and value are reported, with the constraints that are active
  (binding at the surrogate optimum, or whose interval there contains the bound).

Failures: a row that failed (or is pending, or not finite) is missing at its design point only;
every estimate uses the samples available at its point (``n_ok`` per point is reported).

The problem is declared as plain dicts (what ``Study(objective=..., constraints=[...])`` takes),
checked and normalised by :class:`uqdrill.stats.problem.Problem`::

    objective = {"quantity": "rop", "statistic": "mean_minus_k_std", "k": 1.0, "sense": "max"}
    constraints = [{"quantity": "stick_slip_severity", "statistic": "exceedance", "threshold": 2.0,
                    "upper": 0.1},
                   {"quantity": "max_impact_speed", "statistic": "mean", "upper": 1.5}]
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Mapping, Sequence

import numpy as np

# the problem's declaration (problem.py) was defined here
from .problem import SENSES, STATISTICS, Constraint, Problem, Statistic  # noqa: F401
from .problem import problem_of as _problem_of

__all__ = ["STATISTICS", "Statistic", "Problem", "design_matrix", "design_estimates", "optimise",
           "OptimumResult", "optimum_convergence"]

_SURROGATE_KERNELS = ("thin_plate_spline", "cubic", "quintic", "linear", "gaussian", "multiquadric")


# ---------------------------------------------------------------------------------- reading a store
def design_matrix(ds, name: str) -> np.ndarray:
    """Quantity ``name`` of a design store as ``Q[i, d]`` (samples x design points): NaN where the
    row is not ok (failed, pending) or not finite. Samples are those of the store's rows."""
    from uqdrill.store import reader

    info = reader.design_info(ds)
    D = info["n_points"]
    v = reader.column(ds, name)
    ok = reader.ok_mask(ds) & np.isfinite(v)
    n = int(info["sample"].max()) + 1 if info["sample"].size else 0
    Q = np.full((n, D), np.nan)
    Q[info["sample"][ok], info["point"][ok]] = v[ok]
    return Q


def _scaled(points: np.ndarray, bounds: np.ndarray) -> np.ndarray:
    lo, hi = bounds[:, 0], bounds[:, 1]
    return (points - lo) / np.where(hi > lo, hi - lo, 1.0)


def _unscaled(z: np.ndarray, bounds: np.ndarray) -> np.ndarray:
    lo, hi = bounds[:, 0], bounds[:, 1]
    return lo + z * (hi - lo)


def _bootstrap_indices(n: int, n_boot: int, seed: int) -> np.ndarray:
    rng = np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(0x4F50_5400,)))  # "OPT"
    return rng.integers(0, n, size=(n_boot, n))


def design_estimates(ds, problem: Problem | Mapping[str, Any] | None = None, *, level: float = 0.95,
                     n_bootstrap: int = 200, seed: int = 0, n_samples: int | None = None):
    """The objective and constraint statistics at every design point, with CRN-bootstrap intervals.

    Returns an xarray Dataset with dimension ``design`` (D points; the design variables are its
    coordinates) holding, per statistic ``objective`` and ``constraint_<j>``: the estimate, its
    bootstrap standard error ``<name>_se`` and interval half-width ``<name>_half_width``
    (percentile interval, level ``level``), and ``n_ok`` (usable samples of the objective's
    quantity) and ``n_failed`` per point. ``n_samples``: use the first samples only (convergence)."""
    import xarray as xr

    from uqdrill.store import reader

    prob = _problem_of(ds, problem)
    info = reader.design_info(ds)
    mats = _matrices(ds, prob, n_samples)
    stats = _statistics(prob)
    n = next(iter(mats.values())).shape[0]
    idx = _bootstrap_indices(n, n_bootstrap, seed)
    coords = {"design": np.arange(info["n_points"])}
    for j, k in enumerate(info["names"]):
        coords[k] = ("design", info["points"][:, j])
    out = xr.Dataset(coords=coords)
    a = (1 - level) / 2
    for key, st in stats.items():
        Q = mats[st.quantity]
        est = st.columns(Q)
        boot = st.columns(Q[idx])
        lo, hi = np.nanquantile(boot, [a, 1 - a], axis=0)
        out[key] = ("design", est, {"long_name": st.label()})
        out[f"{key}_se"] = ("design", np.nanstd(boot, axis=0, ddof=1))
        out[f"{key}_half_width"] = ("design", (hi - lo) / 2)
    Qo = mats[prob.objective.quantity]
    out["n_ok"] = ("design", np.isfinite(Qo).sum(axis=0))
    status = reader.status_codes(ds)
    from uqdrill.store.schema import Status

    failed = np.zeros(info["n_points"], dtype=np.int64)
    np.add.at(failed, info["point"][status == Status.FAILED], 1)
    out["n_failed"] = ("design", failed)
    out.attrs.update(level=level, n_bootstrap=n_bootstrap, n_samples=n, variables=list(info["names"]),
                     shape=list(info["shape"]))
    return out


def _statistics(prob: Problem) -> dict[str, Statistic]:
    return {"objective": prob.objective, **{f"constraint_{j}": c.statistic for j, c in enumerate(prob.constraints)}}


def _matrices(ds, prob: Problem, n_samples: int | None) -> dict[str, np.ndarray]:
    mats = {q: design_matrix(ds, q) for q in prob.quantities()}
    if n_samples is not None:
        mats = {q: m[:n_samples] for q, m in mats.items()}
    return mats


# ---------------------------------------------------------------------------------- the solver
@dataclass
class OptimumResult:
    """The solution of a design problem (:func:`optimise`)."""

    problem: Problem
    names: list[str]
    x: np.ndarray  # the refined optimum (design variables, SI)
    value: float  # the objective's surrogate at x
    constraints: list[float]  # every constraint's surrogate at x
    feasible: bool
    grid_index: int  # the best feasible grid point (-1: none)
    grid_x: np.ndarray
    grid_value: float
    x_interval: np.ndarray  # (p, 2)
    value_interval: tuple[float, float]
    constraint_intervals: list[tuple[float, float]]
    active: list[bool]  # binding at x, or its interval at x contains the bound
    binding: list[bool]
    level: float
    n_bootstrap: int
    n_bootstrap_feasible: int
    n_samples: int
    boot_x: np.ndarray = field(repr=False, default_factory=lambda: np.zeros((0, 0)))
    boot_value: np.ndarray = field(repr=False, default_factory=lambda: np.zeros(0))
    estimates: Any = field(repr=False, default=None)
    surrogate: Mapping[str, Any] = field(default_factory=dict)
    bounds: np.ndarray = field(repr=False, default_factory=lambda: np.zeros((0, 2)))
    _surrogates: Any = field(repr=False, default=None)
    #: (fewest, most) samples finished ok at a design point, over the points and the problem's quantities
    n_ok_per_point: tuple[int, int] | None = None

    def surface(self, n: int = 61) -> dict[str, np.ndarray]:
        """The surrogates on a regular grid of ``n`` points per design variable (for maps): ``axes`` (list of
        1-d arrays, SI), ``objective`` and ``constraint_<j>`` (arrays of shape (n,) * p), ``feasible``
        (bool, every constraint satisfied by its surrogate), and the interval half-widths of the grid
        estimates interpolated the same way (``<name>_half_width``)."""
        from scipy.interpolate import RBFInterpolator

        p = len(self.names)
        axes01 = [np.linspace(0.0, 1.0, n)] * p
        mesh = np.stack([g.ravel() for g in np.meshgrid(*axes01, indexing="ij")], axis=1)
        Y = self._surrogates(mesh)
        shape = (n,) * p
        out: dict[str, Any] = {"axes": [_unscaled(np.column_stack([a] * p), self.bounds)[:, j]
                                        for j, a in enumerate(axes01)]}
        out["objective"] = Y[:, 0].reshape(shape)
        feas = np.ones(mesh.shape[0], dtype=bool)
        for j, c in enumerate(self.problem.constraints):
            out[f"constraint_{j}"] = Y[:, 1 + j].reshape(shape)
            feas &= np.asarray(c.slack(Y[:, 1 + j])) >= 0
        out["feasible"] = feas.reshape(shape)
        est = self.estimates
        if est is not None:
            z = _scaled(np.column_stack([est[k].values for k in self.names]), self.bounds)
            for key in ["objective", *(f"constraint_{j}" for j in range(len(self.problem.constraints)))]:
                hw = est[f"{key}_half_width"].values
                ok = np.isfinite(hw)
                if ok.sum() >= p + 1:
                    rbf = RBFInterpolator(z[ok], hw[ok], kernel="linear")
                    out[f"{key}_half_width"] = rbf(mesh).reshape(shape)
        return out

    def as_dict(self) -> dict[str, Any]:
        f = lambda v: float(v) if v is not None and np.isfinite(v) else None  # noqa: E731
        return {
            "problem": self.problem.to_dict(),
            "variables": list(self.names),
            "optimum": {k: f(v) for k, v in zip(self.names, self.x)},
            "optimum_interval": {k: [f(a), f(b)] for k, (a, b) in zip(self.names, self.x_interval)},
            "value": f(self.value),
            "value_interval": [f(self.value_interval[0]), f(self.value_interval[1])],
            "feasible": bool(self.feasible),
            "grid_optimum": {k: f(v) for k, v in zip(self.names, self.grid_x)} if self.grid_index >= 0 else None,
            "grid_index": int(self.grid_index),
            "grid_value": f(self.grid_value),
            "constraints": [{"label": c.label(), **c.to_dict(), "value": f(v), "interval": [f(a), f(b)],
                             "binding": bool(bd), "active": bool(ac)}
                            for c, v, (a, b), bd, ac in zip(self.problem.constraints, self.constraints,
                                                            self.constraint_intervals, self.binding, self.active)],
            "level": self.level, "n_bootstrap": self.n_bootstrap,
            "n_bootstrap_feasible": self.n_bootstrap_feasible, "n_samples": self.n_samples,
            "n_ok_per_point": list(self.n_ok_per_point) if self.n_ok_per_point is not None else None,
            "surrogate": dict(self.surrogate),
        }


class _Surrogates:
    """RBF surrogates of the objective (as a value to minimise) and the constraint slacks over [0, 1]^p."""

    def __init__(self, z: np.ndarray, values: dict[str, np.ndarray], prob: Problem, kernel: str, smoothing: float,
                 degree: int | None):
        from scipy.interpolate import RBFInterpolator

        self.prob = prob
        keys = ["objective", *(f"constraint_{j}" for j in range(len(prob.constraints)))]
        Y = np.column_stack([values[k] for k in keys])
        keep = np.all(np.isfinite(Y), axis=1)
        if keep.sum() < z.shape[1] + 2:
            raise ValueError(f"only {int(keep.sum())} design points have estimates of every statistic; the "
                             "surrogate needs at least p + 2")
        kw = {"kernel": kernel, "smoothing": smoothing}
        p = z.shape[1]
        if degree == "auto":  # quadratic tail (quadratics reproduced exactly) when the points allow it
            degree = 2 if keep.sum() >= (p + 1) * (p + 2) // 2 + 1 else None
        if degree is not None:
            kw["degree"] = int(degree)
        self.degree = kw.get("degree")
        self.rbf = RBFInterpolator(z[keep], Y[keep], **kw)
        self.sign = -1.0 if prob.sense == "max" else 1.0

    def __call__(self, z: np.ndarray) -> np.ndarray:
        return self.rbf(np.atleast_2d(z))

    def solve(self, starts: Sequence[np.ndarray]) -> tuple[np.ndarray, np.ndarray, bool]:
        """The best SLSQP optimum over the starts: (z, surrogate values at z, feasible)."""
        from scipy.optimize import minimize

        p = len(starts[0])
        cons = [{"type": "ineq", "fun": (lambda z, j=j, c=c: float(np.atleast_1d(c.slack(self(z)[0, 1 + j]))[0]))}
                for j, c in enumerate(self.prob.constraints)]
        best = None
        for z0 in starts:
            res = minimize(lambda z: self.sign * float(self(z)[0, 0]), np.asarray(z0, float), method="SLSQP",
                           bounds=[(0.0, 1.0)] * p, constraints=cons, options={"maxiter": 200, "ftol": 1e-10})
            zc = np.clip(res.x, 0.0, 1.0)
            v = self(zc)[0]
            slack = min([float(np.atleast_1d(c.slack(v[1 + j]))[0]) for j, c in enumerate(self.prob.constraints)]
                        or [np.inf])
            feas = slack >= -1e-6
            key = (not feas, self.sign * v[0] if feas else -slack)
            if best is None or key < best[0]:
                best = (key, zc, v, feas)
        return best[1], best[2], best[3]


def _grid_best(values: dict[str, np.ndarray], prob: Problem, k: int = 3) -> tuple[np.ndarray, np.ndarray]:
    """Indices of the k best feasible grid points (by the objective), and of the least infeasible ones."""
    obj = values["objective"]
    sign = -1.0 if prob.sense == "max" else 1.0
    slack = np.full(obj.shape, np.inf)
    for j, c in enumerate(prob.constraints):
        slack = np.minimum(slack, c.slack(values[f"constraint_{j}"]))
    fin = np.isfinite(obj) & ~np.isnan(slack)
    feas = np.flatnonzero(fin & (slack >= 0))
    feas = feas[np.argsort(sign * obj[feas], kind="stable")][:k]
    infeas = np.flatnonzero(fin & (slack < 0))
    infeas = infeas[np.argsort(-slack[infeas], kind="stable")][:k]
    return feas, infeas


def optimise(ds, problem: Problem | Mapping[str, Any] | None = None, *, level: float = 0.95, n_bootstrap: int = 200,
             seed: int = 0, kernel: str = "thin_plate_spline", smoothing: float = 0.0,
             degree: int | str | None = "auto",
             n_samples: int | None = None, n_starts: int = 3) -> OptimumResult:
    """Solve the design problem of a design store (or ``problem``): grid map, surrogate refinement,
    CRN-bootstrap interval of the optimum and its active constraints (module docstring).

    ``kernel``, ``smoothing``, ``degree``: of :class:`scipy.interpolate.RBFInterpolator` (over the design
    coordinates scaled to [0, 1]; ``degree="auto"``: a quadratic polynomial tail when there are enough
    grid points, so that a quadratic response is reproduced exactly and its optimum located without
    interpolation bias); ``n_bootstrap`` resamples of the samples (0: no interval);
    ``n_samples``: the first samples only (convergence of the optimum with N)."""
    from uqdrill.store import reader

    if kernel not in _SURROGATE_KERNELS:
        raise ValueError(f"kernel = {kernel!r}: allowed {', '.join(_SURROGATE_KERNELS)}")
    if not 0.0 < level < 1.0:
        raise ValueError(f"level = {level!r} must be in (0, 1)")
    prob = _problem_of(ds, problem)
    info = reader.design_info(ds)
    bounds = np.asarray(info["bounds"], dtype=float)
    points = np.asarray(info["points"], dtype=float)
    z = _scaled(points, bounds)
    mats = _matrices(ds, prob, n_samples)
    stats = _statistics(prob)
    n = next(iter(mats.values())).shape[0]
    if n < 2:
        raise ValueError(f"the design store has {n} sample(s) of the random inputs; the optimum needs at least 2")

    def solve(mats_b, starts_hint=None):
        values = {k: st.columns(mats_b[st.quantity]) for k, st in stats.items()}
        feas, infeas = _grid_best(values, prob, n_starts)
        starts = [z[i] for i in (feas if feas.size else infeas)]
        if starts_hint is not None:
            starts = [starts_hint] + starts
        sur = _Surrogates(z, values, prob, kernel, smoothing, degree)
        zs, v, ok = sur.solve(starts)
        return values, feas, zs, v, ok, sur

    per_point = np.min([np.isfinite(m).sum(axis=0) for m in mats.values()], axis=0)
    done = (int(per_point.min()), int(per_point.max()))
    values, feas, zs, v, ok, sur0 = solve(mats)
    gi = int(feas[0]) if feas.size else -1
    x = _unscaled(zs, bounds)
    est = design_estimates(ds, prob, level=level, n_bootstrap=max(n_bootstrap, 2), seed=seed, n_samples=n_samples)
    boot_x, boot_v, boot_c, n_feas = [], [], [], 0
    if n_bootstrap:
        idx = _bootstrap_indices(n, n_bootstrap, seed + 1)
        for b in range(n_bootstrap):
            mb = {q: m[idx[b]] for q, m in mats.items()}
            try:
                _, _, zb, vb, okb, sur_b = solve(mb, zs)
            except ValueError:
                continue
            n_feas += bool(okb)
            boot_x.append(_unscaled(zb, bounds))
            boot_v.append(vb[0])
            boot_c.append(sur_b(zs)[0, 1:])  # the constraints' statistics at the estimated optimum, resampled
    a = (1 - level) / 2
    p = points.shape[1]
    if boot_x:
        bx, bv = np.array(boot_x), np.array(boot_v)
        x_int = np.quantile(bx, [a, 1 - a], axis=0).T
        v_int = tuple(np.quantile(bv, [a, 1 - a]))
        bc = np.array(boot_c).reshape(len(boot_c), -1)
        c_int = [tuple(np.quantile(bc[:, j], [a, 1 - a])) for j in range(bc.shape[1])]
    else:
        bx, bv = np.zeros((0, p)), np.zeros(0)
        x_int = np.full((p, 2), np.nan)
        v_int = (math.nan, math.nan)
        c_int = [(math.nan, math.nan)] * len(prob.constraints)
    ref = {"objective": (v_int[1] - v_int[0]) / 2,
           **{f"constraint_{j}": (hi_ - lo_) / 2 for j, (lo_, hi_) in enumerate(c_int)}}
    loo = _leave_one_out(z, values, ref, prob, kernel, smoothing, degree)
    binding, active = [], []
    for j, c in enumerate(prob.constraints):
        val = v[1 + j]
        spread = float(np.nanmax(values[f"constraint_{j}"]) - np.nanmin(values[f"constraint_{j}"]))
        scale = max(abs(c.upper or 0.0), abs(c.lower or 0.0), spread if np.isfinite(spread) else 0.0, 1e-12)
        bnd = bool(abs(float(np.atleast_1d(c.slack(val))[0])) <= 1e-4 * scale)
        lo, hi = c_int[j]
        inside = any(b is not None and np.isfinite(lo) and lo <= b <= hi for b in (c.lower, c.upper))
        binding.append(bnd)
        active.append(bnd or inside)
    return OptimumResult(
        problem=prob, names=list(info["names"]), x=x, value=float(v[0]), constraints=[float(c) for c in v[1:]],
        feasible=bool(ok), grid_index=gi, grid_x=points[gi] if gi >= 0 else np.full(p, np.nan),
        grid_value=float(values["objective"][gi]) if gi >= 0 else math.nan, x_interval=x_int,
        value_interval=(float(v_int[0]), float(v_int[1])),
        constraint_intervals=[(float(a_), float(b_)) for a_, b_ in c_int],
        active=active, binding=binding, level=level, n_bootstrap=len(boot_x), n_bootstrap_feasible=n_feas,
        n_samples=n, boot_x=bx, boot_value=bv, estimates=est, bounds=bounds, _surrogates=sur0,
        n_ok_per_point=done,
        surrogate={"method": "scipy.interpolate.RBFInterpolator", "kernel": kernel, "smoothing": smoothing,
                   "degree": degree, "coordinates": "design variables scaled to [0, 1]",
                   "refinement": "scipy.optimize.minimize SLSQP, multi-start from the best grid points",
                   "leave_one_out": loo})


def _leave_one_out(z, values, ref: Mapping[str, float], prob: Problem, kernel, smoothing, degree
                   ) -> dict[str, dict[str, float]]:
    """The surrogates' leave-one-out error at the grid points, against the Monte Carlo half-width at the optimum.

    Each grid point is left out in turn, the surrogate refitted on the others and evaluated there: the
    rms of these errors measures the interpolation error between grid points plus the noise of the
    left-out estimate (pessimistic at the boundary, where leaving a point out means extrapolating).
    ``ratio`` = rms / the half-width of the statistic's interval at the optimum (``ref``): well below 1 (the
    report warns above 0.5), the interval of the optimum is not spoiled by the surrogate; otherwise refine
    the grid (or add samples when the estimates are noisy)."""
    from scipy.interpolate import RBFInterpolator

    out = {}
    for key in ["objective", *(f"constraint_{j}" for j in range(len(prob.constraints)))]:
        y = values[key]
        ok = np.flatnonzero(np.isfinite(y))
        errs = []
        p = z.shape[1]
        for i in ok:
            rest = ok[ok != i]
            kw = {"kernel": kernel, "smoothing": smoothing}
            deg = degree
            if deg == "auto":
                deg = 2 if rest.size >= (p + 1) * (p + 2) // 2 + 1 else None
            if deg is not None:
                kw["degree"] = int(deg)
            try:
                errs.append(float(RBFInterpolator(z[rest], y[rest], **kw)(z[i:i + 1])[0] - y[i]))
            except Exception:  # too few points left for the polynomial tail
                continue
        hw = float(ref.get(key, float("nan")))
        rms = float(np.sqrt(np.mean(np.square(errs)))) if errs else float("nan")
        out[key] = {"rms_error": rms, "max_abs_error": float(np.max(np.abs(errs))) if errs else float("nan"),
                    "half_width_at_optimum": hw,
                    "ratio": rms / hw if np.isfinite(hw) and hw > 0 else float("nan")}
    return out


def optimum_convergence(ds, problem: Problem | Mapping[str, Any] | None = None, *, n_steps: int = 4,
                        n_bootstrap: int = 100, level: float = 0.95, seed: int = 0, **kw) -> list[dict[str, Any]]:
    """The optimum and its interval for the first N samples, N = n / 2^(n_steps-1) ... n (at least 4)."""
    from uqdrill.store import reader

    info = reader.design_info(ds)
    n = int(info["sample"].max()) + 1 if info["sample"].size else 0
    sizes = sorted({max(4, n >> k) for k in range(n_steps)} & set(range(4, n + 1)) | ({n} if n >= 2 else set()))
    out = []
    for m in sizes:
        try:
            r = optimise(ds, problem, level=level, n_bootstrap=n_bootstrap, seed=seed, n_samples=m, **kw)
        except ValueError as exc:
            out.append({"n_samples": m, "error": str(exc)})
            continue
        d = r.as_dict()
        out.append({"n_samples": m, "optimum": d["optimum"], "optimum_interval": d["optimum_interval"],
                    "value": d["value"], "value_interval": d["value_interval"], "feasible": d["feasible"]})
    return out
