"""The allocation: estimator, model subset and samples per model for a budget or a target."""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from scipy import optimize as _opt
from scipy import stats as _st

from .checks import METHODS, _as_costs, _as_cov, _as_pilot, _correlations, mfmc_closed_form
from .sets import SampleStructure, _acv_var, _structure_variance, optimal_weights, structure

__all__ = ["Allocation", "allocate"]

_R_MAX = 1e7  # largest sample ratio N_k / N the optimiser considers


@dataclass(frozen=True)
class Allocation:
    """The estimator chosen by :func:`allocate`: what to run, the weights, the predicted variance.

    ``models`` are pilot columns in the estimator's order (model 0 first); ``samples`` the number of
    evaluations of each; ``weights`` alpha_k of the low-fidelity models (Peherstorfer's sign: they
    multiply mean(larger set) - mean(smaller set)); ``variance`` the predicted variance of the rounded
    allocation; ``variance_mc`` that of plain Monte Carlo spending the same total (pilot included) on
    the high-fidelity model, ``variance_reduction`` = variance_mc / variance (> 1: a gain, the pilot
    counted), ``mc_cost`` the total cost plain Monte Carlo needs for ``variance``; ``candidates`` every
    estimator and model subset considered (method, models, admissible, variance, cost).
    """

    method: str
    requested: str
    fell_back: bool
    reason: str
    models: tuple
    samples: tuple
    ratios: tuple
    weights: tuple
    structure: SampleStructure
    variance: float
    variance_continuous: float
    cost: float
    pilot_cost: float
    total_cost: float
    budget: float | None
    target_variance: float | None
    variance_mc: float
    variance_reduction: float
    mc_cost: float
    cov: np.ndarray
    costs: np.ndarray
    rho: np.ndarray
    candidates: tuple = field(default_factory=tuple)

    @property
    def n_hf(self) -> int:
        return int(self.samples[0])

    @property
    def cost_ratio(self) -> float:
        """Total cost (pilot included) over the cost of plain Monte Carlo for the same variance."""
        return self.total_cost / self.mc_cost

    def to_dict(self) -> dict[str, Any]:
        return {"method": self.method, "requested": self.requested, "fell_back": self.fell_back,
                "reason": self.reason, "models": list(self.models), "samples": list(self.samples),
                "ratios": list(self.ratios), "weights": list(self.weights), "variance": self.variance,
                "variance_continuous": self.variance_continuous, "cost": self.cost,
                "pilot_cost": self.pilot_cost, "total_cost": self.total_cost, "budget": self.budget,
                "target_variance": self.target_variance, "variance_mc": self.variance_mc,
                "variance_reduction": self.variance_reduction, "mc_cost": self.mc_cost,
                "cost_ratio": self.cost_ratio, "rho": self.rho.tolist(), "costs": self.costs.tolist(),
                "candidates": [dict(c) for c in self.candidates]}


def _optimise_ratios(kind: str, c: np.ndarray, w: np.ndarray, r_max: np.ndarray, spend: float | None,
                     starts: list[np.ndarray]) -> tuple[np.ndarray, float]:
    """Continuous relaxation: minimise V_1(r) * (w_0 + sum_k w_k r_k) (the variance x the budget spent)
    over 1 <= r_k <= r_max_k, with w_0 + sum_k w_k r_k <= spend (N >= 1) when a budget is given; SLSQP on
    log r from several starts, the best kept."""
    k = c.shape[0] - 1
    ub = np.log(np.maximum(r_max, 1.0))

    def ratios(y):
        r = np.exp(np.clip(y, 0.0, ub))
        return np.maximum.accumulate(r) if kind == "mfmc" else r

    def obj(y):
        r = ratios(y)
        v, _ = _acv_var(kind, c, r)
        return math.log(max(v * (w[0] + float(w[1:] @ r)), 1e-300))

    cons = ()
    if spend is not None:
        cons = ({"type": "ineq", "fun": lambda y: (spend - w[0] - float(w[1:] @ np.exp(y))) / spend},)
    best_y, best_f = np.zeros(k), obj(np.zeros(k))
    for s in starts:
        y0 = np.clip(np.log(np.maximum(s, 1.0)), 0.0, ub)
        with np.errstate(all="ignore"):
            res = _opt.minimize(obj, y0, method="SLSQP", bounds=list(zip(np.zeros(k), ub)), constraints=cons,
                                options={"maxiter": 300, "ftol": 1e-12})
        y = np.clip(res.x, 0.0, ub)
        if spend is not None and w[0] + float(w[1:] @ ratios(y)) > spend * (1 + 1e-9):
            continue  # infeasible end point
        f = obj(y)
        if f < best_f:
            best_y, best_f = y, f
    return ratios(best_y), math.exp(best_f)


def _round_budget(kind, models, r, w, budget, max_samples):
    """Integer allocation within ``budget``: with the continuous N_c = B / (w_0 + sum w_k r_k), N = floor(N_c)
    and N_k = max(N, floor(r_k N_c)) (each count rounded down, so the cost stays within B), N_k at most
    max(N, max_samples)."""
    unit = w[0] + float(w[1:] @ r)
    n_c = budget / unit * (1 + 1e-12)
    n = int(math.floor(n_c))
    if n < 1:
        return None
    n_lf = [max(n, min(max_samples, int(math.floor(rk * n_c)))) for rk in r]
    if kind == "mfmc":
        n_lf = list(np.maximum.accumulate([n] + n_lf)[1:])
    while n * w[0] + float(w[1:] @ np.array(n_lf, dtype=float)) > budget * (1 + 1e-9):  # pragma: no cover
        n_lf = [max(n, v - 1) for v in n_lf]
    return structure(kind, models, n, n_lf)


def _round_target(kind, models, r, v1, target, c_sub, weights_fn, max_samples):
    """Integer allocation reaching ``target``: N = ceil(V_1 / target), N_k = ceil(r_k N), N grown until the
    predicted variance of the integer allocation (optimal weights) is below the target."""
    n = max(1, int(math.ceil(v1 / target * (1 - 1e-12))))
    for _ in range(200):
        n_lf = [max(n, min(max_samples, int(math.ceil(rk * n)))) for rk in r]
        if kind == "mfmc":
            n_lf = list(np.maximum.accumulate([n] + n_lf)[1:])
        st = structure(kind, models, n, n_lf)
        a = weights_fn(st)
        v = _structure_variance(st, c_sub, a)
        if v <= target * (1 + 1e-12):
            return st, a, v
        n = n + max(1, int(math.ceil(0.01 * n)))
    raise RuntimeError("target variance not reached while growing N")  # pragma: no cover


def _mc_candidate(c, w, spend, target):
    s2 = float(c[0, 0])
    if target is None:
        n = int(math.floor(spend / w[0] * (1 + 1e-12)))
        if n < 1:
            return None
    else:
        n = max(1, int(math.ceil(s2 / target * (1 - 1e-12))))
    st = structure("mc", (0,), n)
    return {"method": "mc", "models": (0,), "admissible": True, "reason": "plain Monte Carlo",
            "structure": st, "weights": np.zeros(0), "ratios": np.zeros(0), "variance": s2 / n,
            "variance_continuous": s2 * w[0] / spend if target is None else target, "cost": n * float(w[0])}


def _candidate(kind, c, w, models, spend, target, max_samples):
    """Best allocation of estimator ``kind`` on the model subset ``models`` (model 0 first)."""
    sub = list(models)
    if kind == "mfmc":
        cf = mfmc_closed_form(c, w, sub)
        order = cf["order"]
        base = {"method": kind, "models": tuple(order), "admissible": cf["admissible"], "reason": cf["reason"]}
        if not cf["admissible"]:
            return base
        r = np.maximum.accumulate(np.maximum(cf["ratios"][1:], 1.0))
        alpha = cf["weights"]
        c_sub = c[np.ix_(order, order)]
        w_sub = w[order]
        factor = cf["variance_factor"]
        weights_fn = lambda st: alpha  # noqa: E731  (the closed-form weights are optimal for any N_k)
    else:
        order = sorted(sub)
        base = {"method": kind, "models": tuple(order), "admissible": True, "reason": "optimised"}
        c_sub = c[np.ix_(order, order)]
        w_sub = w[order]
        k = len(order) - 1
        if target is None:
            r_max = np.minimum(_R_MAX, np.maximum(1.0, (spend - w_sub[0]) / w_sub[1:]))
        else:
            r_max = np.full(k, _R_MAX)
        rho = _correlations(c_sub)[1:]
        with np.errstate(divide="ignore", invalid="ignore"):
            cv_r = 1.0 + np.sqrt(w_sub[0] * rho**2 / (w_sub[1:] * np.maximum(1 - rho**2, 1e-12)))
        starts = [np.full(k, 2.0), np.minimum(cv_r, r_max), np.minimum(np.sqrt(cv_r * r_max), r_max)]
        cf = mfmc_closed_form(c_sub, w_sub)
        if cf["admissible"]:
            inv = np.argsort(cf["order"][1:])  # closed-form ratios back to the sorted order
            starts.append(np.minimum(np.maximum(cf["ratios"][1:][inv], 1.0), r_max))
        r, factor = _optimise_ratios(kind, c_sub, w_sub, r_max, spend, starts)
        weights_fn = lambda st: optimal_weights(st, c)[0]  # noqa: E731
    if target is None:
        st = _round_budget(kind, base["models"], r, w_sub, spend, max_samples)
        if st is None:
            return {**base, "admissible": False, "reason": "budget too small for one sample of every model"}
        a = weights_fn(st)
        v = _structure_variance(st, c_sub, a)
        vc = factor / spend
    else:
        v1 = factor / (w_sub[0] + float(w_sub[1:] @ r))
        st, a, v = _round_target(kind, base["models"], r, v1, target, c_sub, weights_fn, max_samples)
        vc = target
    cost = float(np.dot(w[list(st.models)], st.samples))
    return {**base, "structure": st, "weights": np.asarray(a, dtype=float), "ratios": np.asarray(r),
            "variance": v, "variance_continuous": vc, "cost": cost}


def allocate(pilot=None, costs=None, *, cov=None, budget: float | None = None,
             target_variance: float | None = None, half_width: float | None = None, level: float = 0.95,
             method: str = "acvmf", select_models: bool = True, pilot_cost: float | None = None,
             max_samples: int = 10**7) -> Allocation:
    """The multifidelity allocation for a budget or a target.

    pilot: ``(n_pilot, M)`` outputs of the M models at the same n_pilot inputs (column 0 high fidelity;
    n_pilot >= M + 1), or ``cov=`` a known ``(M, M)`` covariance instead. costs: the cost of one sample of
    each model (> 0). Exactly one of ``budget`` (total, the pilot's cost included), ``target_variance``
    (of the estimate) or ``half_width`` (of the normal interval at ``level``: target variance
    (half_width / z)^2). pilot_cost: default n_pilot * sum(costs) with a pilot, 0 with ``cov``; pass the
    measured one when the models share work. method: "mfmc", "acvmf", "acvis" or "best" (all three).
    select_models: search every model subset containing model 0 and keep the best admissible one;
    False: all models (MFMC falls back to plain Monte Carlo if that ordering is not admissible).
    max_samples: the most evaluations of one low-fidelity model (the counts are clipped there and the
    weights and variance are those of the clipped allocation).
    Plain Monte Carlo is always a candidate: when it wins, the allocation is plain Monte Carlo,
    ``fell_back`` is True and ``reason`` says why.
    """
    if (pilot is None) == (cov is None):
        raise ValueError("give either pilot= (n_pilot, M) outputs or cov= an (M, M) covariance, not both/neither")
    if pilot is not None:
        y = _as_pilot(pilot)
        c = np.atleast_2d(np.cov(y, rowvar=False, ddof=1))
        if not c[0, 0] > 0:
            raise ValueError("pilot: column 0 (the high-fidelity model) is constant; its variance must be > 0")
        n_pilot = y.shape[0]
    else:
        c = _as_cov(cov)
        n_pilot = 0
    m = c.shape[0]
    w = _as_costs(costs, m)
    if method not in METHODS + ("best",):
        raise ValueError(f"method = {method!r}: one of {', '.join(map(repr, METHODS + ('best',)))}")
    if not (isinstance(level, (float, int)) and 0 < level < 1):
        raise ValueError(f"level = {level!r}: must be in (0, 1)")
    if pilot_cost is None:
        p_cost = float(n_pilot * np.sum(w))
    else:
        p_cost = float(pilot_cost)
        if not (math.isfinite(p_cost) and p_cost >= 0):
            raise ValueError(f"pilot_cost = {pilot_cost!r}: must be finite and >= 0")
    given = [k for k, v in (("budget", budget), ("target_variance", target_variance), ("half_width", half_width))
             if v is not None]
    if len(given) != 1:
        raise ValueError(f"give exactly one of budget, target_variance, half_width; got {given or 'none'}")
    target = None
    if budget is not None:
        b = float(budget)
        if not math.isfinite(b) or b < p_cost + w[0]:
            raise ValueError(f"budget = {budget!r}: must be >= pilot cost + one high-fidelity sample = "
                             f"{p_cost:g} + {w[0]:g} = {p_cost + w[0]:g}")
        spend = b - p_cost
    else:
        if half_width is not None:
            h = float(half_width)
            if not (math.isfinite(h) and h > 0):
                raise ValueError(f"half_width = {half_width!r}: must be finite and > 0")
            target = (h / _st.norm.ppf(0.5 + level / 2)) ** 2
        else:
            target = float(target_variance)
            if not (math.isfinite(target) and target > 0):
                raise ValueError(f"target_variance = {target_variance!r}: must be finite and > 0")
        spend = None
    if not (isinstance(max_samples, (int, np.integer)) and max_samples >= 1):
        raise ValueError(f"max_samples = {max_samples!r}: an integer >= 1")
    rho = _correlations(c)

    kinds = list(METHODS) if method == "best" else [method]
    lf = [k for k in range(1, m) if rho[k] != 0.0]
    if select_models:
        subsets = [(0,) + s for n in range(1, len(lf) + 1) for s in itertools.combinations(lf, n)]
    else:
        subsets = [tuple(range(m))] if m > 1 else []
    cands = [_mc_candidate(c, w, spend, target)]
    for kind in kinds:
        for s in subsets:
            cands.append(_candidate(kind, c, w, s, spend, target, max_samples))
    usable = [cd for cd in cands if cd is not None and cd.get("structure") is not None]
    key = (lambda cd: cd["variance"]) if target is None else (lambda cd: cd["cost"])
    best = min(usable, key=lambda cd: (key(cd), cd["method"] != "mc"))  # ties: plain MC
    fell_back = best["method"] == "mc" and m > 1
    if fell_back:
        reason = ("no model subset reduces the variance below plain Monte Carlo's at the same budget"
                  if target is None else "no model subset reaches the target for less than plain Monte Carlo")
        if not subsets:
            reason = "no low-fidelity model is correlated with the high-fidelity one"
        elif not any(cd.get("structure") is not None for cd in cands[1:]):
            reason = "no admissible model subset (" + "; ".join(sorted({cd["reason"] for cd in cands[1:]})) + ")"
    else:
        reason = "plain Monte Carlo (one model)" if best["method"] == "mc" else (
            f"{best['method']} on models {list(best['models'])}")
    st = best["structure"]
    total = p_cost + best["cost"]
    s2w = float(c[0, 0] * w[0])
    var = float(best["variance"])
    summary = tuple({"method": cd["method"], "models": list(cd["models"]), "admissible": bool(cd["admissible"]),
                     "reason": cd["reason"], "variance": cd.get("variance"), "cost": cd.get("cost")}
                    for cd in cands if cd is not None)
    return Allocation(
        method=best["method"], requested=method, fell_back=fell_back, reason=reason, models=tuple(st.models),
        samples=st.samples, ratios=tuple(float(x) for x in best["ratios"]),
        weights=tuple(float(x) for x in best["weights"]), structure=st, variance=var,
        variance_continuous=float(best["variance_continuous"]), cost=float(best["cost"]), pilot_cost=p_cost,
        total_cost=total, budget=None if budget is None else float(budget), target_variance=target,
        variance_mc=s2w / total, variance_reduction=(s2w / total) / var if var > 0 else math.inf,
        mc_cost=s2w / var if var > 0 else 0.0, cov=c, costs=w, rho=rho, candidates=summary)
