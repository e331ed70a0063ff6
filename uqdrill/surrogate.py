"""Polynomial chaos surrogates of a study's quantities, fitted on any finished store.

    from uqdrill import surrogate
    pce = surrogate.fit("results/sensitivity.zarr", "rop", degree=3)     # or degree="auto"
    pce.q2                      # leave-one-out Q^2 (validation="loo") or K-fold Q^2
    pce.indices()               # {"first": {input: S_i}, "total": {input: ST_i}}
    pce.predict({"mu_fs": [5e-4], ...})  or  pce.predict(X)  (n, d) in input order
    pce.save("rop_pce.json"); surrogate.load("rop_pce.json")

The expansion is the orthonormal polynomial basis of the study's own joint input
distribution (``chaospy.generate_expansion(degree, joint, normed=True)``: three-term
recurrences of each marginal, so Legendre for uniforms, Hermite for normals and the
numerically constructed families of gamma or lognormal inputs), truncated at total degree
``degree``, and the coefficients are the ordinary least-squares fit (QR of the design
matrix, :func:`numpy.linalg.qr`) to every usable realisation of the store (status ok, finite
value; any sampling rule, including every row A, B, AB_i of a saltelli design).

Validation: ``"loo"`` (default), the leave-one-out error of the least-squares fit in closed
form, e_i / (1 - h_ii) with h the diagonal of the hat matrix, and Q^2 = 1 - mean(e_loo^2) /
var(y); or ``"kfold"`` (``k`` folds in a seeded random order). ``degree="auto"`` takes the
degree of best validation Q^2 among those with at most n / :data:`MIN_OVERSAMPLING` terms.

Sobol' indices from the coefficients (Sudret 2008): with an orthonormal basis of independent
inputs, Var = sum of c_a^2 over the multi-indices a != 0, S_i = sum over a with only a_i > 0,
ST_i = sum over a with a_i > 0, each divided by Var. The inputs must be independent (a joint
whose components depend on each other is refused).

The joint distribution is the study's: pass ``study=`` (a :class:`uqdrill.study.Study`) or
``joint=`` (a chaospy distribution with the inputs in store order); otherwise it is rebuilt
from the store's serialised study: each distribution's declarative record (an allowed chaospy
class and numbers, :mod:`uqdrill.distributions`), or for older stores its chaospy repr read by
the same closed grammar; nothing stored is evaluated, and the result is accepted only when it
reproduces the stored repr.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any, Mapping, Sequence

import numpy as np

__all__ = ["PCE", "fit", "load", "joint_from_store", "check_independent", "MIN_OVERSAMPLING", "MAX_AUTO_DEGREE", "VALIDATIONS"]

#: ``degree="auto"`` keeps the number of terms at most n / MIN_OVERSAMPLING
MIN_OVERSAMPLING = 2.0
MAX_AUTO_DEGREE = 12
VALIDATIONS = ("loo", "kfold")
_FORMAT = "uqdrill-pce-1"


def _n_terms(d: int, degree: int) -> int:
    return math.comb(d + degree, degree)


def joint_from_store(ds) -> Any:
    """The chaospy joint distribution of a store's random inputs, rebuilt from the serialised study."""
    import chaospy

    from uqdrill.distributions import RecordError, from_entry
    from uqdrill.store import reader

    study = reader.study_definition(ds)
    names = reader.input_names(ds)
    entries = study.get("random") or []
    if not names:
        raise ValueError("the store has no random input: a surrogate needs at least one")
    dists, got = [], []
    for e in entries:
        text = e.get("distribution", "") if isinstance(e, Mapping) else ""
        keys = list(e.get("names", [])) if isinstance(e, Mapping) else []
        try:
            dist = from_entry(e)
        except RecordError as exc:
            raise ValueError(f"cannot rebuild the distribution of {keys} from the store: {exc}; pass study= "
                             "(uqdrill surrogate --study STUDY.py) or joint=") from None
        if len(dist) != len(keys):
            raise ValueError(f"the stored description {text!r} of {keys} does not rebuild the same distribution; "
                             "pass study= (uqdrill surrogate --study STUDY.py) or joint=")
        dists.append(dist)
        got += keys
    if got != names:
        raise ValueError(f"the store's serialised study declares inputs {got}, the store has {names}")
    if any(len(d) > 1 for d in dists):
        raise ValueError("the store has a multivariate input distribution: pass study= or joint= (independent inputs)")
    return dists[0] if len(dists) == 1 else chaospy.J(*dists)


def check_independent(joint, names) -> None:
    """ValueError unless ``joint`` has one independent component per input of ``names``."""
    if len(joint) != len(names):
        raise ValueError(f"the joint distribution has {len(joint)} components for the {len(names)} inputs {names}")
    if len(names) > 1 and bool(getattr(joint, "stochastic_dependent", True)):
        raise ValueError(f"the inputs {names} are dependent in {joint!r}: Sobol' indices from polynomial chaos "
                         "coefficients need independent inputs (an orthonormal product basis)")


def _basis(joint, degree: int):
    import chaospy

    return chaospy.generate_expansion(int(degree), joint, normed=True)


def _multi_indices(polys: Sequence[Mapping[str, list]], d: int) -> np.ndarray:
    """(P, d): the degree of each input in each basis polynomial (its largest exponent)."""
    out = np.zeros((len(polys), d), dtype=np.int64)
    for k, p in enumerate(polys):
        out[k] = np.asarray(p["exponents"], dtype=np.int64).reshape(-1, d).max(axis=0)
    return out


def _polys(expansion, d: int) -> list[dict[str, list]]:
    """Each basis polynomial as monomial exponents and coefficients (what a saved surrogate evaluates)."""
    out = []
    for k in range(len(expansion)):
        p = expansion[k]
        out.append({"exponents": np.asarray(p.exponents, dtype=np.int64).reshape(-1, d).tolist(),
                    "coefficients": [float(c) for c in np.asarray(p.coefficients, dtype=float).ravel()]})
    return out


def _design_matrix(polys: Sequence[Mapping[str, list]], X: np.ndarray) -> np.ndarray:
    """(n, P): every basis polynomial at the points X (n, d); each distinct monomial is evaluated once."""
    X = np.asarray(X, dtype=float)
    n, d = X.shape
    monomials: dict[tuple, int] = {}
    for p in polys:
        for e in p["exponents"]:
            monomials.setdefault(tuple(int(v) for v in e), len(monomials))
    E = np.array(list(monomials), dtype=np.int64).reshape(-1, d)
    top = int(E.max()) if E.size else 0
    powers = np.ones((top + 1, n, d))
    for j in range(1, top + 1):
        powers[j] = powers[j - 1] * X
    cols = np.arange(d)
    M = np.empty((n, len(E)))
    for m, e in enumerate(E):
        M[:, m] = np.prod(powers[e, :, cols], axis=0)  # (d, n) -> n
    C = np.zeros((len(E), len(polys)))
    for k, p in enumerate(polys):
        for e, c in zip(p["exponents"], p["coefficients"]):
            C[monomials[tuple(int(v) for v in e)], k] += c
    return M @ C


def _lstsq(Phi: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(coefficients, residuals, hat diagonal) of the least-squares fit (QR)."""
    Q, R = np.linalg.qr(Phi, mode="reduced")
    diag = np.abs(np.diag(R))
    if diag.size and diag.min() <= 1e-12 * diag.max():
        raise np.linalg.LinAlgError("the design matrix is rank deficient (too few distinct points for the degree)")
    c = np.linalg.solve(R, Q.T @ y)
    return c, y - Phi @ c, np.sum(Q**2, axis=1)


def _validate(Phi, y, how: str, k: int, seed: int) -> dict[str, Any]:
    var = float(np.var(y))
    if how == "loo":
        c, res, h = _lstsq(Phi, y)
        with np.errstate(all="ignore"):
            e = res / (1.0 - h)
        mse = float(np.mean(e**2))
        method = "leave-one-out (closed form e_i / (1 - h_ii))"
    else:
        n = y.size
        order = np.random.default_rng(seed).permutation(n)
        sq = np.empty(n)
        for f in range(k):
            test = order[f::k]
            train = np.setdiff1d(order, test, assume_unique=True)
            c, _, _ = _lstsq(Phi[train], y[train])
            sq[test] = (y[test] - Phi[test] @ c) ** 2
        mse = float(np.mean(sq))
        method = f"{k}-fold cross-validation (seeded random folds)"
        c = None
    q2 = 1.0 - mse / var if var > 0 else float("nan")
    return {"q2": q2, "rmse": math.sqrt(mse), "method": method, "_c": c}


class PCE:
    """A fitted polynomial chaos expansion: evaluate it, read its Sobol' indices, save it."""

    def __init__(self, *, input_names, qoi, degree, multi_indices, coefficients, polys, validation, n_train,
                 distribution, y_mean, y_var, store="", units=""):
        self.input_names = list(input_names)
        self.qoi = qoi
        self.degree = int(degree)
        self.multi_indices = np.asarray(multi_indices, dtype=np.int64)
        self.coefficients = np.asarray(coefficients, dtype=float)
        self.polys = polys
        self.validation = dict(validation)
        self.n_train = int(n_train)
        self.distribution = distribution
        self.y_mean, self.y_var = float(y_mean), float(y_var)
        self.store = str(store)
        self.units = units

    @property
    def q2(self) -> float:
        """Validation Q^2 (1: perfect; 0: no better than the mean)."""
        return float(self.validation["q2"])

    @property
    def n_terms(self) -> int:
        return int(self.coefficients.size)

    @property
    def mean(self) -> float:
        """E[Y] of the surrogate: the coefficient of the constant polynomial."""
        const = np.flatnonzero(self.multi_indices.sum(axis=1) == 0)
        return float(self.coefficients[const].sum())

    @property
    def variance(self) -> float:
        """Var[Y] of the surrogate: the sum of the squared non-constant coefficients."""
        return float(np.sum(self.coefficients[self.multi_indices.sum(axis=1) > 0] ** 2))

    def predict(self, x) -> np.ndarray:
        """Values at points ``x``: a dict {input: values} or an array (n, d) in input order."""
        if isinstance(x, Mapping):
            missing = [k for k in self.input_names if k not in x]
            if missing:
                raise ValueError(f"predict: missing input(s) {missing}; the surrogate takes {self.input_names}")
            X = np.column_stack([np.atleast_1d(np.asarray(x[k], dtype=float)) for k in self.input_names])
        else:
            X = np.asarray(x, dtype=float)
            if X.ndim == 1:
                X = X[None, :]
            if X.shape[1] != len(self.input_names):
                raise ValueError(f"predict: points have {X.shape[1]} columns, the surrogate takes "
                                 f"{len(self.input_names)} inputs {self.input_names}")
        return _design_matrix(self.polys, X) @ self.coefficients

    def indices(self) -> dict[str, dict[str, float]]:
        """First and total Sobol' indices from the coefficients (orthonormal basis, independent inputs)."""
        a, c2 = self.multi_indices, self.coefficients**2
        nonconst = a.sum(axis=1) > 0
        V = float(c2[nonconst].sum())
        first, total = {}, {}
        for i, k in enumerate(self.input_names):
            others = np.delete(a, i, axis=1).sum(axis=1) if a.shape[1] > 1 else np.zeros(len(a), dtype=np.int64)
            only = (a[:, i] > 0) & (others == 0)
            first[k] = float(c2[only].sum() / V) if V > 0 else float("nan")
            total[k] = float(c2[a[:, i] > 0].sum() / V) if V > 0 else float("nan")
        return {"first": first, "total": total}

    def to_dict(self) -> dict[str, Any]:
        return {
            "format": _FORMAT, "qoi": self.qoi, "units": self.units, "store": self.store,
            "input_names": self.input_names, "distribution": self.distribution, "degree": self.degree,
            "n_terms": self.n_terms, "n_train": self.n_train, "validation": self.validation,
            "y_mean": self.y_mean, "y_var": self.y_var, "mean": self.mean, "variance": self.variance,
            "indices": self.indices(), "multi_indices": self.multi_indices.tolist(),
            "coefficients": self.coefficients.tolist(), "basis": self.polys,
        }

    def save(self, path: str | Path) -> Path:
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(json.dumps(self.to_dict()) + "\n", encoding="utf-8")
        return path

    def summary(self) -> str:
        ind = self.indices()
        lines = [f"PCE of {self.qoi}: degree {self.degree}, {self.n_terms} terms, {self.n_train} training points, "
                 f"Q^2 = {self.q2:.4f} ({self.validation['method']})",
                 f"  mean {self.mean:.6g}, variance {self.variance:.6g} (data: {self.y_mean:.6g}, {self.y_var:.6g})",
                 f"  {'input':<16} {'first':>8} {'total':>8}"]
        for k in self.input_names:
            lines.append(f"  {k:<16} {ind['first'][k]:8.4f} {ind['total'][k]:8.4f}")
        return "\n".join(lines)

    def __repr__(self) -> str:
        return f"PCE(qoi={self.qoi!r}, degree={self.degree}, n_terms={self.n_terms}, q2={self.q2:.4g})"


def load(path: str | Path) -> PCE:
    """A surrogate saved by :meth:`PCE.save`."""
    d = json.loads(Path(path).read_text(encoding="utf-8"))
    if d.get("format") != _FORMAT:
        raise ValueError(f"{path}: not a uqdrill PCE file (format {d.get('format')!r}, expected {_FORMAT!r})")
    return PCE(input_names=d["input_names"], qoi=d["qoi"], degree=d["degree"], multi_indices=d["multi_indices"],
               coefficients=d["coefficients"], polys=d["basis"], validation=d["validation"], n_train=d["n_train"],
               distribution=d["distribution"], y_mean=d["y_mean"], y_var=d["y_var"], store=d.get("store", ""),
               units=d.get("units", ""))


def check_fittable(ds, qoi: str) -> None:
    """Refuse ``qoi`` unless it is a scalar quantity of the store ``ds`` (an unknown name, a series)."""
    from uqdrill.store import reader

    if qoi not in reader.quantity_names(ds):
        reader.check_quantities(ds, [qoi])
        raise ValueError(f"{qoi!r} is a series; a surrogate is fitted to a scalar quantity")


def _training_data(ds, qoi: str) -> tuple[np.ndarray, np.ndarray]:
    from uqdrill.store import reader

    check_fittable(ds, qoi)
    names = reader.input_names(ds)
    ds = reader.load_columns(ds, ["status", qoi] + names)
    y = reader.column(ds, qoi)
    keep = reader.ok_mask(ds) & np.isfinite(y)
    X = np.column_stack([reader.column(ds, k) for k in names])[keep] if names else np.zeros((int(keep.sum()), 0))
    return X, y[keep]


def fit(store, qoi: str, degree: int | str = "auto", *, study=None, joint=None, validation: str = "loo",
        k: int = 10, max_degree: int = MAX_AUTO_DEGREE, seed: int = 0) -> PCE:
    """Fit a PCE of quantity ``qoi`` to a store (path or dataset of :func:`uqdrill.store.reader.open_store`).

    ``degree``: total degree (int >= 1) or ``"auto"`` (best validation Q^2 up to
    ``max_degree``, with at most n / MIN_OVERSAMPLING terms). ``validation``: ``"loo"`` or
    ``"kfold"`` (``k`` folds). Raises ValueError for an unknown quantity, a bad option,
    dependent inputs, or too few usable realisations for the degree.
    """
    from threadpoolctl import threadpool_limits

    # one BLAS thread: the QR factorisations are small, and several threads only contend
    with threadpool_limits(1):
        return _fit(store, qoi, degree, study=study, joint=joint, validation=validation, k=k,
                    max_degree=max_degree, seed=seed)


def _fit(store, qoi, degree, *, study, joint, validation, k, max_degree, seed) -> PCE:
    from uqdrill.store import reader

    ds = reader.open_store(store) if isinstance(store, (str, Path)) else store
    if validation not in VALIDATIONS:
        raise ValueError(f"validation = {validation!r}: choose one of {', '.join(map(repr, VALIDATIONS))}")
    if validation == "kfold" and (isinstance(k, bool) or not isinstance(k, int) or k < 2):
        raise ValueError(f"k = {k!r} folds: an integer >= 2")
    auto = degree == "auto"
    if not auto and (isinstance(degree, bool) or not isinstance(degree, (int, np.integer)) or degree < 1):
        raise ValueError(f"degree = {degree!r}: a total degree >= 1, or 'auto'")
    names = reader.input_names(ds)
    X, y = _training_data(ds, qoi)
    n, d = X.shape
    if d == 0:
        raise ValueError("the store has no random input: a surrogate needs at least one")
    if joint is None:
        joint = study.joint if study is not None else joint_from_store(ds)
        if joint is None:
            raise ValueError("the study's inputs have no single chaospy joint distribution (several multivariate "
                             "entries): a PCE needs independent inputs")
    check_independent(joint, names)
    candidates = list(range(1, int(max_degree) + 1)) if auto else [int(degree)]
    if auto:
        candidates = [p for p in candidates if _n_terms(d, p) <= n / MIN_OVERSAMPLING]
        if not candidates:
            raise ValueError(f"{qoi!r}: {n} usable realisations are too few for a degree-1 PCE of {d} inputs "
                             f"({_n_terms(d, 1)} terms, at least {MIN_OVERSAMPLING:g} points per term)")
    elif _n_terms(d, int(degree)) >= n:
        raise ValueError(f"{qoi!r}: a degree-{degree} PCE of {d} inputs has {_n_terms(d, int(degree))} terms, "
                         f"more than the {n} usable realisations; lower --degree or run more realisations")
    if np.var(y) <= 0:
        raise ValueError(f"{qoi!r} is constant over the usable realisations: nothing to fit")
    best = None
    for p in candidates:
        expansion = _basis(joint, p)
        polys = _polys(expansion, d)
        Phi = _design_matrix(polys, X)
        try:
            val = _validate(Phi, y, validation, k, seed)
        except np.linalg.LinAlgError:
            if not auto:
                raise ValueError(f"{qoi!r}: the degree-{p} design matrix is rank deficient "
                                 f"({n} points); lower the degree") from None
            break
        val["degree"] = p
        if best is None or val["q2"] > best[0]["q2"]:
            best = (val, expansion, polys, Phi)
        elif auto and val["q2"] < best[0]["q2"] - 0.05:
            break  # clearly over-fitting: higher degrees only get worse
    val, expansion, polys, Phi = best
    c = val.pop("_c")
    if c is None:
        c, _, _ = _lstsq(Phi, y)
    history = None
    if auto:
        history = "degree chosen by validation Q^2 among 1.." + str(candidates[-1])
    validation_out = {**val, "how": validation, **({"selection": history} if history else {})}
    return PCE(input_names=names, qoi=qoi, degree=val["degree"], multi_indices=_multi_indices(polys, d),
               coefficients=c, polys=polys, validation=validation_out, n_train=n, distribution=repr(joint),
               y_mean=float(np.mean(y)), y_var=float(np.var(y)),
               store=str(store) if isinstance(store, (str, Path)) else "", units=ds[qoi].attrs.get("units", ""))
