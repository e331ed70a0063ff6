"""Random inputs of a study: chaospy distributions grouped for evaluation, their transforms,
supports and numerical fingerprint.

:class:`RandomInputs` is built from ``Study(random=..., names=...)``: a dict
``{name or (names...): distribution}`` or one joint distribution with ``names``. The
inputs are evaluated in *groups*: one chaospy joint when every entry is univariate (so an
entry may depend on another one), one group per entry otherwise (chaospy cannot join
multivariate distributions with others). Samples are made by mapping uniforms through the
inverse Rosenblatt transform (:meth:`RandomInputs.inv`, see :mod:`uqdrill.study.sampling`).

Errors are ValueErrors with the message only; the study adds its name.
"""

from __future__ import annotations

import difflib
import itertools
import math
from typing import Any, Mapping, Sequence

import numpy as np

from uqdrill.store.schema import META_VARIABLES, VARIABLE_NAME

__all__ = ["RandomInputs", "format_number", "format_interval", "suggest"]

# Fixed probabilities at which the joint inverse CDF is evaluated to fingerprint the
# distribution in the study hash (a repr alone can hide parameters).
_FINGERPRINT_U = (0.05, 0.21, 0.37, 0.5, 0.63, 0.79, 0.95)


def suggest(name: str, known: Sequence[str]) -> str:
    """`` (did you mean ...?)`` for a misspelt name, or ""."""
    close = difflib.get_close_matches(name, list(known), n=3)
    return f" (did you mean {', '.join(map(repr, close))}?)" if close else ""


def format_number(x: float) -> str:
    if math.isinf(x):
        return "inf" if x > 0 else "-inf"
    return f"{x:.6g}"


def format_interval(lo: float, lo_inc: bool, hi: float, hi_inc: bool) -> str:
    left = "[" if lo_inc and math.isfinite(lo) else "("
    right = "]" if hi_inc and math.isfinite(hi) else ")"
    return f"{left}{format_number(lo)}, {format_number(hi)}{right}"


def _components(random: Any, names: Sequence[str] | None) -> list[tuple[tuple[str, ...], Any]]:
    """The declared entries as (names, distribution)."""
    import chaospy

    if random is None:
        if names:
            raise ValueError("names= given but random= is empty")
        return []
    if isinstance(random, chaospy.Distribution):
        if names is None:
            raise ValueError("random= is a single chaospy distribution: give names=[...] for its components")
        names = tuple(names)
        if len(names) != len(random):
            raise ValueError(f"names has {len(names)} entries but the distribution has {len(random)} components")
        return [(names, random)]
    if not isinstance(random, Mapping):
        raise ValueError(f"random must be a dict name -> chaospy distribution or a chaospy joint "
                         f"with names=[...], got {type(random).__name__}")
    if names is not None:
        raise ValueError("names= is only used when random= is a single joint distribution")
    comps = []
    for key, dist in random.items():
        keys = (key,) if isinstance(key, str) else tuple(key) if isinstance(key, tuple) else None
        if keys is None or not all(isinstance(k, str) for k in keys):
            raise ValueError(f"random variable key {key!r} must be a name or a tuple of names")
        if not isinstance(dist, chaospy.Distribution):
            raise ValueError(f"random variable {key!r}: {dist!r} is not a chaospy distribution")
        if len(dist) != len(keys):
            raise ValueError(f"random variable {key!r}: the distribution has {len(dist)} "
                             f"components but {len(keys)} name(s) were given")
        comps.append((keys, dist))
    return comps


def _check_names(names: tuple[str, ...]) -> None:
    for k in names:
        if not VARIABLE_NAME.match(k):
            raise ValueError(f"random variable name {k!r} is not a valid identifier")
        if k in META_VARIABLES:
            raise ValueError(f"random variable name {k!r} is reserved for the store")
    dup = [k for k in set(names) if names.count(k) > 1]
    if dup:
        raise ValueError(f"random variable(s) {', '.join(map(repr, sorted(dup)))} declared twice")


def _groups(comps, names) -> tuple[list[tuple[tuple[int, ...], Any]], np.ndarray, np.ndarray]:
    """Evaluation groups (input indices, distribution) and chaospy's numerical bounds."""
    import chaospy

    groups: list[tuple[tuple[int, ...], Any]] = []
    if not comps:
        return groups, np.zeros(0), np.zeros(0)
    try:
        if all(len(k) == 1 for k, _ in comps):
            joint = comps[0][1] if len(comps) == 1 else chaospy.J(*[d for _, d in comps])
            groups.append((tuple(range(len(names))), joint))
        else:
            i = 0
            for keys, dist in comps:
                groups.append((tuple(range(i, i + len(keys))), dist))
                i += len(keys)
        lower = np.zeros(len(names))
        upper = np.zeros(len(names))
        for idx, dist in groups:
            if len(dist) != len(idx):
                raise ValueError(f"the joint has {len(dist)} components for {len(idx)} names")
            lower[list(idx)] = np.asarray(dist.lower, dtype=float).ravel()
            upper[list(idx)] = np.asarray(dist.upper, dtype=float).ravel()
            # every group must be evaluable on its own (no hidden dependencies)
            np.asarray(dist.inv(np.full((len(idx), 1), 0.5)), dtype=float)
    except Exception as exc:  # chaospy raises assorted errors for bad joints
        raise ValueError(f"random variables {list(names)}: chaospy cannot build or evaluate the "
                         f"joint distribution ({type(exc).__name__}: {exc}); every distribution a "
                         "variable depends on must itself be declared (dependent variables: "
                         "univariate entries, or one joint/copula with names=[...])") from None
    return groups, lower, upper


def _pointwise(f, shape, k: int) -> np.ndarray:
    """``f(j)`` for j < k into an array of ``shape`` (last axis k), NaN where f raises."""
    out = np.full(shape, np.nan)
    for j in range(k):
        try:
            out[..., j] = f(j)
        except Exception:
            pass
    return out


class RandomInputs:
    """The random inputs: names, components, evaluation groups, transforms and supports."""

    def __init__(self, random: Any = None, names: Sequence[str] | None = None):
        self.components = tuple(_components(random, names))
        self.names: tuple[str, ...] = tuple(itertools.chain.from_iterable(k for k, _ in self.components))
        _check_names(self.names)
        groups, lower, upper = _groups(self.components, self.names)
        self.groups = tuple(groups)
        #: chaospy's numerical bounds (finite even for unbounded tails)
        self.bounds = (lower, upper)

    def __len__(self) -> int:
        return len(self.names)

    @property
    def joint(self):
        """The chaospy joint distribution of all inputs, or None (no inputs, or several
        multivariate components that chaospy cannot join: use `inv`)."""
        return self.groups[0][1] if len(self.groups) == 1 else None

    # ------------------------------------------------------------ transforms
    def inv(self, u: np.ndarray) -> np.ndarray:
        """Map uniforms ``u`` of shape (n, d) to input values (n, d) through the inverse
        Rosenblatt transform of the joint distribution (chaospy ``dist.inv``)."""
        u = np.asarray(u, dtype=float)
        n, d = u.shape
        out = np.empty((n, d))
        for idx, dist in self.groups:
            x = np.asarray(dist.inv(u[:, list(idx)].T), dtype=float).reshape(len(idx), n)
            out[:, list(idx)] = x.T
        return out

    def _inv_safe(self, u: np.ndarray) -> np.ndarray:
        """`inv`, row by row where chaospy fails on a batch (NaN rows where it fails)."""
        with np.errstate(all="ignore"):
            try:
                return self.inv(u)
            except Exception:
                return _pointwise(lambda r: self.inv(u[r:r + 1])[0], u.shape[::-1], u.shape[0]).T

    def _pdf(self, x: np.ndarray, i: int) -> np.ndarray:
        """Density of the group holding input i at points x (d, k); NaN where chaospy fails."""
        k = x.shape[1]
        for idx, dist in self.groups:
            if i in idx:
                xi = x[list(idx)]
                with np.errstate(all="ignore"):
                    try:
                        return np.asarray(dist.pdf(xi), dtype=float).reshape(k)
                    except Exception:
                        return _pointwise(lambda j: float(np.asarray(dist.pdf(xi[:, j:j + 1])).ravel()[0]), (k,), k)
        return np.full(k, np.nan)

    def _fwd(self, x: np.ndarray) -> np.ndarray:
        """Rosenblatt transform of points x (d, k) -> (d, k); NaN where chaospy fails."""
        d, k = x.shape
        out = np.full((d, k), np.nan)
        for idx, dist in self.groups:
            xi = x[list(idx)]
            with np.errstate(all="ignore"):
                try:
                    out[list(idx)] = np.asarray(dist.fwd(xi), dtype=float).reshape(len(idx), k)
                except Exception:
                    out[list(idx)] = _pointwise(
                        lambda j: np.asarray(dist.fwd(xi[:, j:j + 1]), dtype=float).ravel(), (len(idx), k), k)
        return out

    # ------------------------------------------------------------ supports
    def supports(self) -> list[tuple[float, float]]:
        """Support (lower, upper) of each input, -inf/inf where a tail is unbounded.

        chaospy reports finite numerical bounds even for unbounded distributions (about
        +-8.2 standard deviations for a normal). A side is taken as unbounded when the
        (conditional) CDF at chaospy's bound is not 0 (lower) or 1 (upper), checked with
        the other inputs at several quantiles including their bounds, so that dependent
        variables (whose extremes occur at the extremes of what they depend on) are covered.
        """
        return [self._support(i) for i in range(len(self.names))] if self.groups else []

    def _probe_points(self, i: int) -> np.ndarray:
        """Points in probability space: the other inputs at a few levels (bounds included,
        where a dependent variable reaches its extremes), input i at 0.5 (set by the caller)."""
        d = len(self.names)
        lv = np.array([0.0, 1e-6, 0.5, 1.0 - 1e-6, 1.0])
        others = [j for j in range(d) if j != i]
        if len(others) <= 3:
            combos = np.array(list(itertools.product(range(lv.size), repeat=len(others))), dtype=int)
        else:
            rows = [np.full(len(others), 2)] + [np.full(len(others), k) for k in (0, 1, 3, 4)]
            for j in range(len(others)):
                for k in (0, 1, 3, 4):
                    r = np.full(len(others), 2)
                    r[j] = k
                    rows.append(r)
            combos = np.array(rows)
        U = np.full((combos.shape[0], d), 0.5)
        if others:
            U[:, others] = lv[combos]
        return U

    def _support(self, i: int) -> tuple[float, float]:
        # Mapped through inv and back through fwd, so conditional bounds are those chaospy uses.
        U = self._probe_points(i)
        res = []
        for q in (0.0, 0.5, 1.0):
            Uq = U.copy()
            Uq[:, i] = q
            X = self._inv_safe(Uq).T  # (d, k)
            res.append((X, self._fwd(X)[i], self._pdf(X, i)))
        (x_lo, f_lo, p_lo), (_, _, p_mid), (x_hi, f_hi, p_hi) = res
        lo = float(np.nanmin(x_lo[i])) if np.isfinite(x_lo[i]).any() else float(self.bounds[0][i])
        hi = float(np.nanmax(x_hi[i])) if np.isfinite(x_hi[i]).any() else float(self.bounds[1][i])
        # At a bounded end the CDF is 0 (lower) or 1 (upper) up to rounding (~1e-16);
        # chaospy's finite bound of an unbounded tail leaves a tail mass there (~1e-16
        # for a normal at 8.2 sigma, more for heavier tails) with a density that has
        # fallen to ~0 but is positive. A tail is seen when the tail mass is clearly
        # positive, or positive with such a vanishing density. CDF values of exactly 0
        # or 1 (degenerate conditionings) are ignored.
        for tail, dens, side in ((f_lo, p_lo, "lo"), (1.0 - f_hi, p_hi, "hi")):
            inside = (tail > 0.0) & (tail < 1.0)
            seen = np.any(inside & (tail > 1e-15)) or np.any(inside & (dens > 0) & (dens < 1e-10 * p_mid))
            if seen and side == "lo":
                lo = -math.inf
            elif seen:
                hi = math.inf
        return lo, hi

    # ------------------------------------------------------------ description
    def describe(self, var: str) -> str:
        """The distribution of one input, for messages."""
        for keys, dist in self.components:
            if var in keys:
                return repr(dist) if len(keys) == 1 else f"component {var!r} of {dist!r}"
        return "?"

    def to_list(self) -> list[dict[str, Any]]:
        """JSON-ready entries: names, chaospy repr, support, declarative record (``chaospy``)."""
        from uqdrill.distributions import record_of

        supports = self.supports()
        out = []
        i = 0
        for keys, dist in self.components:
            record = record_of(dist)
            out.append({
                "names": list(keys),
                "distribution": repr(dist),
                "support": [[format_number(a), format_number(b)] for a, b in supports[i:i + len(keys)]],
                # the declarative record a reader rebuilds it from (uqdrill.distributions); absent
                # when chaospy's repr does not describe it faithfully
                **({"chaospy": record} if record is not None else {}),
            })
            i += len(keys)
        return out

    def fingerprint(self) -> list[str]:
        """The inverse CDF at fixed probabilities (a repr alone can hide parameters)."""
        if not self.groups:
            return []
        d = len(self.names)
        # k x d grid: rotate the fixed probabilities so the components differ
        u = np.array([[_FINGERPRINT_U[(j + 3 * i) % len(_FINGERPRINT_U)] for i in range(d)]
                      for j in range(len(_FINGERPRINT_U))])
        return [f"{v:.10g}" for v in self.inv(u).ravel()]
