"""Chaospy distributions as data: the declarative record a store holds, and its closed grammar.

A store is data someone may send you: nothing read back from it is evaluated. Each random
input of a study is stored (``uqdrill_study`` -> ``random[i]``) as chaospy's repr text
(``"Uniform(lower=0.1, upper=0.2)"``, for people) and, since this module, as a declarative
**record** (``"chaospy"``, for programs)::

    {"type": "Trunc", "args": [{"type": "Normal", "args": [], "kwargs": {"mu": 0, "sigma": 1}}],
     "kwargs": {"lower": -1, "upper": 2}}

``type`` is a chaospy distribution class from :data:`ALLOWED` (no other name is looked up),
``args`` / ``kwargs`` hold numbers, lists of numbers (``MvNormal``'s mean and covariance),
``{"number": "inf" | "-inf" | "nan"}`` and nested records (operators and wrappers such as
``Trunc``, ``J``, ``Iid``, ``Add``, copulas). A distribution as a *keyword* parameter (``Normal(mu=
Uniform())``, a dependent input) is not rebuilt: it would not be the same random variable.

Stores written before the record hold only the repr text; :func:`parse_repr` reads it by the
same closed grammar (``ast.parse`` of one expression whose every node is a call of an allowed
name, a number, a unary sign, a list or tuple, or ``inf`` / ``nan``: no attribute, subscript,
operator, string or any other name), never ``eval``. Either way the distribution is then
built by calling the allowed class with plain numbers, and accepted only when its repr is the
stored text.
"""

from __future__ import annotations

import ast
import math
from typing import Any

__all__ = ["ALLOWED", "RecordError", "record_of", "from_record", "parse_repr", "from_entry"]

#: chaospy distribution classes a record may name (distributions, operators, copulas)
ALLOWED = frozenset("""
    Alpha Anglit ArcSinus Beta Binomial Bradford Burr Cauchy Chi ChiSquared DiscreteUniform DoubleGamma
    DoubleWeibull Exponential ExponentialPower ExponentialWeibull F FatigueLife Fisk FoldedCauchy FoldedNormal
    Frechet Gamma GeneralizedExponential GeneralizedExtreme GeneralizedGamma GeneralizedHalfLogistic Gilbrat
    Gompertz HyperbolicSecant InverseGamma Kumaraswamy Laplace Levy LogGamma LogLaplace LogNormal LogUniform
    LogWeibull Logistic Maxwell Mielke MvLogNormal MvNormal MvStudentT Nakagami Normal PERT Pareto1 Pareto2
    PowerLaw PowerLogNormal PowerNormal Rayleigh Reciprocal StudentT Triangle TruncExponential TruncNormal
    TukeyLambda Uniform Wald Weibull Wigner WrappedCauchy
    Add Multiply Power Negative Log Log10 Logn Trunc J Iid
    Clayton Gumbel Joe Nataf TCopula
""".split())
#: longest repr text and deepest nesting read (a crafted text cannot exhaust the parser)
MAX_TEXT = 20_000
MAX_DEPTH = 16
_SPECIAL = {"inf": math.inf, "nan": math.nan}


class RecordError(ValueError):
    """A stored distribution that is not a record of the closed grammar."""


# ------------------------------------------------------------------ repr text -> record
def parse_repr(text: Any) -> dict[str, Any]:
    """The record of chaospy repr ``text`` by the closed grammar (nothing is evaluated)."""
    if not isinstance(text, str) or not text.strip():
        raise RecordError(f"not a distribution text: {str(text)[:80]!r}")
    if len(text) > MAX_TEXT:
        raise RecordError(f"a distribution text of {len(text)} characters (at most {MAX_TEXT})")
    try:
        tree = ast.parse(text.strip(), mode="eval")
    except (SyntaxError, ValueError, RecursionError, MemoryError) as exc:
        raise RecordError(f"{_short(text)} is not a chaospy distribution ({type(exc).__name__})") from None
    return _call(tree.body, text, 0)


def _short(text: str) -> str:
    return repr(text if len(text) <= 120 else text[:117] + "...")


def _call(node: ast.AST, text: str, depth: int) -> dict[str, Any]:
    if depth > MAX_DEPTH:
        raise RecordError(f"{_short(text)}: nested deeper than {MAX_DEPTH}")
    if not (isinstance(node, ast.Call) and isinstance(node.func, ast.Name)):
        raise RecordError(f"{_short(text)}: {_what(node)} where a chaospy distribution call is expected")
    name = node.func.id
    if name not in ALLOWED:
        raise RecordError(f"{_short(text)}: {name!r} is not an allowed chaospy distribution")
    args = []
    for a in node.args:
        if isinstance(a, ast.Starred):
            raise RecordError(f"{_short(text)}: a starred argument")
        args.append(_value(a, text, depth + 1, positional=True))
    kwargs = {}
    for k in node.keywords:
        if k.arg is None:
            raise RecordError(f"{_short(text)}: a ** argument")
        kwargs[k.arg] = _value(k.value, text, depth + 1, positional=False)
    return {"type": name, "args": args, "kwargs": kwargs}


def _what(node: ast.AST) -> str:
    if isinstance(node, ast.Call) and not isinstance(node.func, ast.Name):
        return "a call of an expression"
    return f"a {type(node).__name__}"


def _value(node: ast.AST, text: str, depth: int, positional: bool) -> Any:
    if depth > MAX_DEPTH:
        raise RecordError(f"{_short(text)}: nested deeper than {MAX_DEPTH}")
    if isinstance(node, ast.Constant) and type(node.value) in (int, float):
        return _number(node.value)
    if isinstance(node, ast.UnaryOp) and isinstance(node.op, (ast.USub, ast.UAdd)):
        v = _number_of(_value(node.operand, text, depth + 1, positional))
        if isinstance(v, (list, dict)) or v is None:
            raise RecordError(f"{_short(text)}: a sign applied to something other than a number")
        return _number(-v if isinstance(node.op, ast.USub) else v)
    if isinstance(node, ast.Name) and node.id in _SPECIAL:
        return _number(_SPECIAL[node.id])
    if isinstance(node, (ast.List, ast.Tuple)):
        return [_value(e, text, depth + 1, positional) for e in node.elts]
    if isinstance(node, ast.Call):
        return _call(node, text, depth + 1)
    raise RecordError(f"{_short(text)}: {_what(node)} where a number or a distribution is expected")


def _number(v: float | int) -> Any:
    """A JSON-safe number: finite ones as they are, the others as ``{"number": "inf"}``."""
    if isinstance(v, float) and not math.isfinite(v):
        return {"number": "nan" if math.isnan(v) else ("inf" if v > 0 else "-inf")}
    return v


def _number_of(v: Any) -> Any:
    if isinstance(v, dict) and set(v) == {"number"}:
        return {"inf": math.inf, "-inf": -math.inf, "nan": math.nan}[v["number"]]
    if isinstance(v, (int, float)) and not isinstance(v, bool):
        return v
    return None


# ------------------------------------------------------------------ record -> distribution
def from_record(record: Any, _depth: int = 0):
    """The chaospy distribution of a record (raises :class:`RecordError` for anything else)."""
    import chaospy

    if _depth > MAX_DEPTH:
        raise RecordError(f"a distribution record nested deeper than {MAX_DEPTH}")
    if not isinstance(record, dict) or set(record) - {"type", "args", "kwargs"}:
        raise RecordError(f"not a distribution record: {str(record)[:80]}")
    name = record.get("type")
    if not isinstance(name, str) or name not in ALLOWED:
        raise RecordError(f"{str(name)[:60]!r} is not an allowed chaospy distribution")
    cls = getattr(chaospy, name, None)
    if not (isinstance(cls, type) and issubclass(cls, chaospy.Distribution)):
        raise RecordError(f"chaospy {chaospy.__version__} has no distribution {name!r}")
    args, kwargs = record.get("args", []), record.get("kwargs", {})
    if not isinstance(args, list) or not isinstance(kwargs, dict):
        raise RecordError(f"{name}: args must be a list and kwargs a mapping")
    a = [_arg(v, name, _depth, positional=True) for v in args]
    kw = {}
    for k, v in kwargs.items():
        if not (isinstance(k, str) and k.isidentifier() and not k.startswith("_")):
            raise RecordError(f"{name}: {str(k)[:40]!r} is not a parameter name")
        kw[k] = _arg(v, name, _depth, positional=False)
    try:
        return cls(*a, **kw)
    except Exception as exc:  # chaospy's own checks (asserts, TypeError of a wrong parameter)
        raise RecordError(f"chaospy cannot build {name} from the stored parameters "
                          f"({type(exc).__name__}: {str(exc)[:120]})") from None


def _arg(v: Any, owner: str, depth: int, positional: bool) -> Any:
    import numpy as np

    n = _number_of(v)
    if n is not None:
        return float(n) if isinstance(n, float) else int(n)
    if isinstance(v, list):
        if len(v) > 10_000:
            raise RecordError(f"{owner}: a parameter list of {len(v)} entries")
        items = [_arg(e, owner, depth + 1, positional) for e in v]
        if positional and items and all(_is_dist(e) for e in items):
            return items
        if any(_is_dist(e) for e in items):
            raise RecordError(f"{owner}: a list mixing distributions and numbers")
        try:
            np.asarray(items, dtype=float)  # numbers, rectangular
        except (TypeError, ValueError):
            raise RecordError(f"{owner}: a ragged parameter list") from None
        return items
    if isinstance(v, dict) and "type" in v:
        if not positional:
            raise RecordError(f"{owner}: a distribution as a keyword parameter (a dependent input) is not "
                              "rebuilt from a store")
        return from_record(v, depth + 1)
    raise RecordError(f"{owner}: {type(v).__name__} {str(v)[:40]!r} where a number, a list of numbers or a "
                      "distribution record is expected")


def _is_dist(v: Any) -> bool:
    import chaospy

    return isinstance(v, chaospy.Distribution)


# ------------------------------------------------------------------ writer and reader
def record_of(dist) -> dict[str, Any] | None:
    """The record of ``dist`` for the store, or None when its repr is not a faithful record
    (a user-defined distribution class, a dependent input, a repr chaospy abbreviates)."""
    try:
        rec = parse_repr(repr(dist))
        again = from_record(rec)
    except RecordError:
        return None
    if repr(again) != repr(dist) or len(again) != len(dist):
        return None
    if len(dist) == 1:  # the same random variable, not only the same text
        import numpy as np

        u = np.array([0.01, 0.2, 0.5, 0.8, 0.99])
        try:
            if not np.allclose(np.asarray(again.inv(u), dtype=float), np.asarray(dist.inv(u), dtype=float),
                               rtol=1e-12, atol=0.0, equal_nan=True):
                return None
        except Exception:  # noqa: BLE001 - a distribution chaospy cannot invert: no record
            return None
    return rec


def from_entry(entry: Any):
    """The distribution of a stored ``random`` entry: its record when it has one, else its repr
    text by the closed grammar; the result must reproduce the stored text."""
    if not isinstance(entry, dict):
        raise RecordError("a random-input entry that is not a mapping")
    text = entry.get("distribution")
    rec = entry.get("chaospy")
    dist = from_record(rec) if rec is not None else from_record(parse_repr(text))
    if isinstance(text, str) and repr(dist) != text:
        raise RecordError(f"the stored record rebuilds {_short(repr(dist))}, not the stored text {_short(text)}")
    return dist
