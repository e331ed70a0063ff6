"""The statistic catalogue: every statistic reported for each scalar quantity, declared once.

One frozen :class:`Statistic` per reported statistic (its value with its interval) says

* how it is computed from the estimators (``compute``: the keys it adds to a
  :func:`~uqdrill.stats.describe` dict, hence to summary.json),
* its unit rule (:class:`Unit`: the quantity's unit, dimensionless or a percentage), which keys
  carry the quantity's unit (``scaled``, converted to the display unit of the report),
* its columns in summary.csv (``csv``, or ``csv_row`` for a family of columns),
* its cells in the HTML report (``html``: in the statistics table or the convergence table) or its
  own block (``block``, e.g. the quantile table).

:func:`~uqdrill.stats.describe` runs ``compute`` of every entry in catalogue order;
:func:`uqdrill.report.summary.summary_table` (summary.csv), the statistics section of
:mod:`uqdrill.report.html` and :func:`uqdrill.report.units.convert_description` (display units)
walk the catalogue. A new reported statistic is one entry appended to :data:`STATISTICS` (and, if
needed, its estimator in :mod:`uqdrill.stats.estimators`): it then is in summary.json, summary.csv
(after the columns of :data:`CSV_LAYOUT`) and, if it declares cells, at the end of its HTML table.

The layouts (:data:`CSV_LAYOUT`, :data:`HTML_LAYOUT`) keep the order of the reports written before the
catalogue (byte-identical reports); a statistic they do not name comes after the ones they name, in
catalogue order. The HTML cells are given the report's markup helpers (``h``: :mod:`uqdrill.report.markup`,
``h.fmt``, ``h.pct``, ``h.esc``) so that this module imports nothing of the report. The types
(:class:`Statistic`, :class:`Unit`, :class:`Cell`, :class:`Sample`) are in :mod:`uqdrill.stats.statistic`.
"""

from __future__ import annotations

import math
from typing import Any, Callable, Mapping

import numpy as np

from .statistic import TABLES, Cell, Sample, Statistic, Unit, _f, _scale

__all__ = ["Unit", "Cell", "Sample", "Statistic", "TABLES", "STATISTICS", "CSV_LAYOUT", "HTML_LAYOUT", "statistics",
           "by_name", "csv_columns", "html_cells", "scaled_keys"]


# ------------------------------------------------------------------------------------- the entries
def _round_sig(x: float, sig: int = 2) -> float:
    if not np.isfinite(x) or x == 0:
        return float(x)
    return float(round(x, -int(math.floor(math.log10(abs(x)))) + sig - 1))


def default_thresholds(x: np.ndarray, count: bool) -> list[float]:
    """Thresholds for P(Q > t) when none are given.

    Counts: t = 0 (probability of at least one event). Continuous: the 90 %
    and 99 % sample quantiles rounded to 2 significant digits (chosen from the
    data, so the interval is approximate; give ``thresholds`` for a design value).
    """
    if x.size == 0:
        return []
    if count:
        return [0.0]
    ts = sorted({_round_sig(float(np.quantile(x, p))) for p in (0.9, 0.99)})
    return ts


def _interval(lo: str, hi: str) -> Callable[[Mapping[str, Any], Any], str]:
    return lambda d, h: f"[{h.fmt(d.get(lo))}, {h.fmt(d.get(hi))}]"


def _cv(s: Sample, d):
    n, m = s.n, s.m
    return {"cv": _f(s.sd / abs(m)) if (n > 1 and m != 0) else None}


def _se_value(s: Sample) -> float:
    if s.qmc:
        return s.ci.extra.get("replicate_se", float("nan"))
    return s.sd / math.sqrt(s.n) if s.n else float("nan")


def _se(s: Sample, d):
    return {"se": _f(_se_value(s))}


def _cv_of_mean(s: Sample, d):
    n, m = s.n, s.m
    return {"cv_of_mean": _f(_se_value(s) / abs(m)) if (n > 1 and m != 0) else None}


def _mean_ci(s: Sample, d):
    return {"ci_low": _f(s.ci.low), "ci_high": _f(s.ci.high), "ci_method": s.ci.method}


def _rel_half_width(s: Sample, d):
    n, m = s.n, s.m
    h = (s.ci.high - s.ci.low) / 2.0 if n else float("nan")
    with np.errstate(all="ignore"):
        rel = h / abs(m) if (n and m != 0) else float("nan")
    return {"rel_half_width": _f(rel)}


def _required_n(s: Sample, d):
    from .estimators import required_n

    n = s.n
    req = required_n(s.ds, s.name, target_rel_error=s.target_rel_error, level=s.level) if n > 1 else float("nan")
    r = int(req) if np.isfinite(req) else None
    return {"target_rel_error": s.target_rel_error, "required_n": r,
            "additional_n": (max(0, r - n) if r is not None else None)}


def _resampled(s: Sample, d):
    """QMC: the replicates (their means, the pooled mean and its invalid CLT interval, the t interval of the
    std over replicates); otherwise the bootstrap intervals of the mean and of the std (n >= 10)."""
    from .estimators import bootstrap_ci, replicate_ci

    v, level, n, ci = s.v, s.level, s.n, s.ci
    out: dict[str, Any] = {}
    if s.qmc:
        out["n_replicates"] = ci.extra.get("n_replicates", 0)
        out["replicate_means"] = ci.extra.get("replicate_values", [])
        out["pooled_mean"] = _f(np.mean(v)) if n else None
        out["clt_ci_low"], out["clt_ci_high"] = _f(s.clt.low), _f(s.clt.high)
        out["clt_note"] = "pooled CLT interval, NOT valid for quasi-Monte Carlo (shown for comparison only)"
        if s.rep is not None and out["n_replicates"] >= 2:
            sdi = replicate_ci(v, s.rep, statistic="std", level=level)
            out["std_ci_low"], out["std_ci_high"] = _f(sdi.low), _f(sdi.high)
            out["std_ci_method"] = sdi.method
    elif s.bootstrap and n >= 10:
        bm_, bs_ = bootstrap_ci(v, statistic=("mean", "std"), level=level, n_resamples=s.n_resamples, seed=s.seed)
        out["bootstrap_ci_low"], out["bootstrap_ci_high"] = _f(bm_.low), _f(bm_.high)
        out["std_ci_low"], out["std_ci_high"] = _f(bs_.low), _f(bs_.high)
        out["bootstrap_method"] = bm_.method
        out["std_ci_method"] = bs_.method
    return out


def _replicate_means_display(d: dict, f: float) -> None:
    d["replicate_means"] = [_scale(v, f) for v in d.get("replicate_means", [])]


def _bootstrap_cell(d, h) -> str:
    if "bootstrap_ci_low" in d:
        return f"[{h.fmt(d.get('bootstrap_ci_low'))}, {h.fmt(d.get('bootstrap_ci_high'))}]"
    if "clt_ci_low" in d:
        return (f"<span class='meta'>pooled CLT, not valid: [{h.fmt(d.get('clt_ci_low'))}, "
                f"{h.fmt(d.get('clt_ci_high'))}]</span>")
    return "–"


def _quantiles(s: Sample, d):
    from .estimators import quantile_ci, quantile_failure_bounds, replicate_ci

    v, n, level = s.v, s.n, s.level
    qs = []
    for p in s.quantiles:
        if n == 0:
            break
        if s.replicated(d):
            qi = replicate_ci(v, s.rep, statistic=lambda x, p=p: np.quantile(x, p), level=level)
            est, lo, hi, meth = float(np.quantile(v, p)), qi.low, qi.high, "t over replicate quantiles"
        else:
            qi = quantile_ci(v, p=p, level=level)
            est, lo, hi, meth = qi.estimate, qi.low, qi.high, qi.method
        bl, bh = quantile_failure_bounds(v, p=p, n_missing=s.acc["n_missing"])
        qs.append({"p": p, "value": _f(est), "ci_low": _f(lo), "ci_high": _f(hi), "method": meth,
                   "bound_low_missing": _f(bl), "bound_high_missing": _f(bh)})
    return {"quantiles": qs}


def _quantiles_display(d: dict, f: float) -> None:
    for q in d.get("quantiles", []):
        for k in ("value", "ci_low", "ci_high", "bound_low_missing", "bound_high_missing"):
            q[k] = _scale(q.get(k), f)


def _quantile_tag(p: float) -> str:
    return f"q{100 * p:g}".replace(".", "_")


def _quantiles_csv(d):
    out = {}
    for q in d.get("quantiles", []):
        tag = _quantile_tag(q["p"])
        out[tag] = q["value"]
        out[f"{tag}_ci_low"] = q["ci_low"]
        out[f"{tag}_ci_high"] = q["ci_high"]
    return out


def _quantiles_block(qs, s, h) -> str:
    lvl = f"{100 * s['level']:g} %"
    rows = []
    for name, d in qs.items():
        for q in d.get("quantiles", []):
            rows.append([h.esc(name), f"{q['p']:g}", h.fmt(q["value"]), f"[{h.fmt(q['ci_low'])}, {h.fmt(q['ci_high'])}]",
                         f"[{h.fmt(q['bound_low_missing'])}, {h.fmt(q['bound_high_missing'])}]", h.esc(q["method"])])
    if not rows:
        return ""
    return f"<h3>Quantiles ({lvl} intervals)</h3>" + h.table(
        ["quantity", "p", "quantile", "CI", "range incl. missing", "method"], rows)


def _exceedance(s: Sample, d):
    from .estimators import exceedance, replicate_ci

    v, level = s.v, s.level
    ths = list(s.thresholds) if s.thresholds is not None else default_thresholds(v, s.count)
    ex = []
    for t in ths:
        e = exceedance(v, threshold=float(t), level=level, n_missing=s.acc["n_missing"])
        item = {"threshold": float(t), "p": _f(e.estimate), "ci_low": _f(e.low), "ci_high": _f(e.high),
                "method": e.method, "count": int(e.extra["count"]),
                "bound_low_missing": _f(e.extra["bound_low"]), "bound_high_missing": _f(e.extra["bound_high"])}
        if s.replicated(d):
            ri = replicate_ci(v, s.rep, statistic=lambda x, t=t: np.mean(x > t), level=level)
            item.update(ci_low=_f(max(0.0, ri.low)), ci_high=_f(min(1.0, ri.high)),
                        method="t over replicate exceedance fractions")
        ex.append(item)
    return {"exceedance": ex, "thresholds_chosen_from_data": s.thresholds is None}


def _exceedance_display(d: dict, f: float) -> None:
    for e in d.get("exceedance", []):
        e["threshold"] = _scale(e.get("threshold"), f)


def _exceedance_csv(d):
    out = {}
    for i, e in enumerate(d.get("exceedance", [])):
        out[f"exceed{i}_threshold"] = e["threshold"]
        out[f"exceed{i}_p"] = e["p"]
        out[f"exceed{i}_ci_low"] = e["ci_low"]
        out[f"exceed{i}_ci_high"] = e["ci_high"]
        out[f"exceed{i}_bound_low_missing"] = e["bound_low_missing"]
        out[f"exceed{i}_bound_high_missing"] = e["bound_high_missing"]
    return out


def _exceedance_block(qs, s, h) -> str:
    lvl = f"{100 * s['level']:g} %"
    rows = []
    for name, d in qs.items():
        for e in d.get("exceedance", []):
            rows.append([h.esc(name), f"&gt; {h.fmt(e['threshold'])}", f"{h.fmt(e['count'])} / {h.fmt(d['n'])}",
                         h.fmt(e["p"]), f"[{h.fmt(e['ci_low'])}, {h.fmt(e['ci_high'])}]",
                         f"[{h.fmt(e['bound_low_missing'])}, {h.fmt(e['bound_high_missing'])}]", h.esc(e["method"])])
    if not rows:
        return ""
    out = f"<h3>Exceedance probabilities P(Q &gt; t) ({lvl} intervals)</h3>" + h.table(
        ["quantity", "threshold", "count", "probability", "CI", "m/(n+f) … (m+f)/(n+f)", "method"], rows)
    if any(d.get("thresholds_chosen_from_data") for d in qs.values()):
        out += ('<p class="meta">Thresholds not given with --threshold are chosen from the data: t = 0 for '
                "counts, the rounded 90 % and 99 % sample quantiles otherwise.</p>")
    return out


def _batch_means(s: Sample, d):
    from .convergence import batch_means

    if s.qmc:
        return {"batch_means": None,
                "batch_means_note": "index batches of a QMC sequence are not independent; see the replicate means"}
    bmd = batch_means(s.v, level=s.level)
    return {"batch_means": {k: (_f(bmd[k]) if isinstance(bmd[k], float) else bmd[k])
                            for k in ("n_batches", "batch_size", "se_batch", "se_iid", "ratio", "low", "high",
                                      "pvalue", "consistent") if k in bmd}}


def _bm(d) -> Mapping[str, Any]:
    return d.get("batch_means") or {}


def _ks_split_half(s: Sample, d):
    from .convergence import split_half_ks

    ks = split_half_ks(s.ds, s.name)
    return {"ks_split_half": {k: (_f(x) if isinstance(x, float) else x) for k, x in ks.items()}}


def _ks(d) -> Mapping[str, Any]:
    return d.get("ks_split_half") or {}


def _conv_final(s: Sample, d):
    from .convergence import conv

    return {"conv_final": _f(conv(s.v)["plateau"]) if s.n else None}


def _failure_bounds(s: Sample, d):
    from .estimators import failure_bounds_mean

    fb = failure_bounds_mean(s.v, n_missing=s.acc["n_missing"])
    return {"failure_bounds_mean": {k: (_f(x) if isinstance(x, float) else x) for k, x in fb.items()}}


def _failure_bounds_display(d: dict, f: float) -> None:
    fb = d.get("failure_bounds_mean")
    if isinstance(fb, dict):
        for k in ("low", "high"):
            fb[k] = _scale(fb.get(k), f)


def _fb(d) -> Mapping[str, Any]:
    return d.get("failure_bounds_mean") or {}


def _dispersion(s: Sample, d):
    from .density import dispersion_index, pmf

    if not s.count:
        return {}
    pm = pmf(s.v, level=s.level)
    di = dispersion_index(s.v)
    return {"pmf": {"values": pm["values"].astype(int).tolist(), "prob": pm["prob"].tolist(),
                    "low": pm["low"].tolist(), "high": pm["high"].tolist()},
            "dispersion_index": _f(di["index"]), "dispersion_pvalue_poisson": _f(di["pvalue"])}


def _warn_span(cls: bool, text: str) -> str:
    return f"<span class='{'warn' if cls else ''}'>{text}</span>"


S, D, P = Unit.SAME, Unit.DIMENSIONLESS, Unit.PERCENT

#: the reported statistics, in the order of a describe dict (summary.json)
STATISTICS: tuple[Statistic, ...] = (
    Statistic("mean", "sample mean (for QMC: the average of the replicate means)", S, lambda s, d: {"mean": _f(s.m)},
              scaled=("mean",), csv=("mean",), html=(("statistics", Cell("mean", lambda d, h: h.fmt(d["mean"]))),)),
    Statistic("std", "sample standard deviation (ddof = 1)", S, lambda s, d: {"std": _f(s.sd)}, scaled=("std",),
              csv=("std",), html=(("statistics", Cell("std", lambda d, h: h.fmt(d["std"]))),)),
    Statistic("cv", "coefficient of variation std / |mean| of the quantity", D, _cv, csv=("cv",),
              html=(("statistics", Cell("CV", lambda d, h: h.fmt(d["cv"], 3))),)),
    Statistic("se", "standard error of the mean (over the replicates for QMC)", S, _se, scaled=("se",), csv=("se",),
              html=(("statistics", Cell("std. error", lambda d, h: h.fmt(d["se"], 3))),)),
    Statistic("cv_of_mean", "coefficient of variation of the mean se / |mean|", D, _cv_of_mean, csv=("cv_of_mean",)),
    Statistic("mean_ci", "interval of the mean valid for the sampling rule", S, _mean_ci, scaled=("ci_low", "ci_high"),
              csv=("ci_low", "ci_high", "ci_method"),
              html=(("statistics", Cell("{lvl} CI of mean", _interval("ci_low", "ci_high"))),)),
    Statistic("rel_half_width", "half-width of the interval of the mean relative to |mean|", P, _rel_half_width,
              csv=("rel_half_width",), html=(("statistics", Cell("± rel.", lambda d, h: h.pct(d["rel_half_width"]))),)),
    Statistic("min", "smallest value", S, lambda s, d: {"min": _f(s.v.min()) if s.n else None}, scaled=("min",),
              csv=("min",)),
    Statistic("max", "largest value", S, lambda s, d: {"max": _f(s.v.max()) if s.n else None}, scaled=("max",),
              csv=("max",)),
    Statistic("required_n", "realisations needed for the precision target, and how many more", D, _required_n,
              csv=("required_n", "additional_n", "target_rel_error"),
              html=(("convergence", Cell("n for ±{target} %", lambda d, h: h.fmt(d.get("required_n")))),
                    ("convergence", Cell("more needed", lambda d, h: h.fmt(d.get("additional_n")))))),
    Statistic("resampled", "bootstrap intervals of the mean and the std (QMC: the replicates, the t interval of the "
              "std over them and the pooled CLT interval, not valid)", S, _resampled,
              scaled=("bootstrap_ci_low", "bootstrap_ci_high", "clt_ci_low", "clt_ci_high", "std_ci_low",
                      "std_ci_high", "pooled_mean"),
              to_display=_replicate_means_display,
              csv=("bootstrap_ci_low", "bootstrap_ci_high", "std_ci_low", "std_ci_high", "n_replicates"),
              html=(("statistics", Cell("{lvl} bootstrap CI of mean", _bootstrap_cell)),
                    ("statistics", Cell("{lvl} CI of std", _interval("std_ci_low", "std_ci_high"))))),
    Statistic("quantiles", "quantiles with their intervals and their range if the missing values were known", S,
              _quantiles, to_display=_quantiles_display, csv_row=_quantiles_csv, block=_quantiles_block),
    Statistic("exceedance", "exceedance probabilities P(Q > t) with their intervals and bounds", D, _exceedance,
              to_display=_exceedance_display, csv_row=_exceedance_csv, block=_exceedance_block),
    Statistic("batch_means", "batch means in index order against iid (not for QMC)", D, _batch_means,
              csv_row=lambda d: {"batch_se_ratio": _bm(d).get("ratio"), "batch_pvalue": _bm(d).get("pvalue")},
              html=(("convergence", Cell("batches", lambda d, h: (f"{h.fmt(_bm(d).get('n_batches'))} × "
                                                                  f"{h.fmt(_bm(d).get('batch_size'))}"
                                                                  if _bm(d) else "replicates"))),
                    ("convergence", Cell("se ratio batch/iid", lambda d, h: h.fmt(_bm(d).get("ratio"), 3)
                                         if _bm(d) else "–")),
                    ("convergence", Cell("batch p", lambda d, h: _warn_span(_bm(d).get("consistent") is False,
                                                                            h.fmt(_bm(d).get("pvalue"), 3))
                                         if _bm(d) else "–")))),
    Statistic("ks_split_half", "two-sample KS test of the first against the second half", D, _ks_split_half,
              csv_row=lambda d: {"ks_statistic": _ks(d).get("statistic"), "ks_pvalue": _ks(d).get("pvalue")},
              html=(("convergence", Cell("KS split-half D", lambda d, h: h.fmt(_ks(d).get("statistic"), 3))),
                    ("convergence", Cell("KS p", lambda d, h: _warn_span((_ks(d).get("pvalue") or 1) < 0.01,
                                                                         h.fmt(_ks(d).get("pvalue"), 3)))))),
    Statistic("conv_final", "conv(n) = sqrt(mean of Q²) at the last n (a stabilisation check)", S, _conv_final,
              scaled=("conv_final",), csv=("conv_final",),
              html=(("convergence", Cell("conv(n)", lambda d, h: h.fmt(d.get("conv_final")))),)),
    Statistic("failure_bounds_mean", "bounds on the mean if the failed/missing values lie in the observed range", S,
              _failure_bounds, to_display=_failure_bounds_display,
              csv_row=lambda d: {"mean_low_with_missing": _fb(d).get("low"), "mean_high_with_missing": _fb(d).get("high")},
              html=(("statistics", Cell("mean incl. missing*", lambda d, h: (
                  f"[{h.fmt(_fb(d).get('low'))}, {h.fmt(_fb(d).get('high'))}]" if d.get("n_missing") else "–"))),)),
    Statistic("dispersion", "counts: probability mass function and dispersion index var/mean", D, _dispersion,
              csv=("dispersion_index",),
              html=(("convergence", Cell("dispersion var/mean", lambda d, h: h.fmt(d.get("dispersion_index"), 3)
                                         if d["kind"] == "count" else "–")),)),
)
del S, D, P

#: the columns of summary.csv in their order: the accounting of the quantity and the statistics' columns
#: (a statistic's column not named here comes after them); a series row fills the columns that apply
CSV_LAYOUT: tuple[str, ...] = (
    "quantity", "kind", "units", "sampling_rule", "n", "n_ok", "n_failed", "n_pending", "n_nonfinite",
    "failure_rate", "mean", "std", "cv", "se", "cv_of_mean", "level", "ci_low", "ci_high", "ci_method",
    "rel_half_width", "bootstrap_ci_low", "bootstrap_ci_high", "std_ci_low", "std_ci_high",
    "mean_low_with_missing", "mean_high_with_missing", "min", "max", "required_n", "additional_n",
    "target_rel_error", "n_replicates", "batch_se_ratio", "batch_pvalue", "ks_statistic", "ks_pvalue",
    "conv_final", "dispersion_index", "verdict",
)

#: the order of the statistics in the HTML tables (after the quantity, its kind and n in the statistics
#: table, after the quantity in the convergence table); a statistic not named comes after the named ones
HTML_LAYOUT: dict[str, tuple[str, ...]] = {
    "statistics": ("mean", "std", "cv", "se", "mean_ci", "resampled", "rel_half_width", "failure_bounds_mean"),
    "convergence": ("batch_means", "ks_split_half", "conv_final", "required_n", "dispersion"),
}


# ------------------------------------------------------------------------------------- views
def statistics() -> tuple[Statistic, ...]:
    """The catalogue as it is now (read at each call, so that an entry added at run time is reported)."""
    return STATISTICS


def by_name(name: str) -> Statistic:
    for s in statistics():
        if s.name == name:
            return s
    raise KeyError(f"no statistic {name!r} in the catalogue ({', '.join(s.name for s in statistics())})")


def csv_columns() -> list[str]:
    """The fixed columns of summary.csv: :data:`CSV_LAYOUT`, then the named columns of statistics it does
    not list (families of columns, ``csv_row``, follow per row)."""
    cols = list(CSV_LAYOUT)
    for s in statistics():
        cols += [c for c in s.csv if c not in cols]
    return cols


def html_cells(table: str) -> list[Cell]:
    """The cells of an HTML table of the statistics section (``table`` in :data:`TABLES`), in layout order."""
    if table not in TABLES:
        raise ValueError(f"unknown statistics table {table!r} ({', '.join(TABLES)})")
    order = HTML_LAYOUT.get(table, ())
    stats = [s for s in statistics() if any(t == table for t, _ in s.html)]
    stats.sort(key=lambda s: order.index(s.name) if s.name in order else len(order))  # stable: catalogue order
    return [c for s in stats for t, c in s.html if t == table]


def scaled_keys() -> tuple[str, ...]:
    """The top-level describe keys in the quantity's unit."""
    return tuple(k for s in statistics() for k in s.scaled)
