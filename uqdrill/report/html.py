"""Self-contained HTML page of a report (inline CSS, figures as base64 PNG data URIs)."""

from __future__ import annotations

import json
import math
from typing import Any, Mapping

from uqdrill.stats import catalogue
from uqdrill.store.rules import rule_info
from uqdrill.store.schema import Status

# DIAGNOSTICS was defined here
from . import markup
from .diagnostics import DIAGNOSTICS
from .markup import CSS as _CSS
from .markup import esc as _e
from .markup import figures as _figs
from .markup import fmt as _fmt
from .markup import pct as _pct
from .markup import table as _table
from .optimisation import optimisation_html
from .sensitivity import sensitivity_html, sensitivity_verdicts

__all__ = ["render_html", "SECTIONS", "rule_note"]

# (id, title), in this order; a section that does not apply to the store is left out (OPTIONAL)
SECTIONS = [
    ("answer", "The answer"),
    ("verdicts", "Precision of the estimates"),
    ("diagnostics", "Diagnostics of the solver"),
    ("study", "Study definition"),
    ("accounting", "Run accounting"),
    ("statistics", "Statistics"),
    ("method", "Intervals for this sampling rule"),
    ("convergence", "Convergence"),
    ("distributions", "Distributions"),
    ("optimisation", "Robust optimisation"),
    ("sobol", "Sensitivity indices"),
    ("sensitivity", "Quantities against random inputs"),
    ("series", "Kept time series"),
    ("glossary", "Glossary of the quantities"),
    ("reading", "How to read this report"),
]
OPTIONAL = ("diagnostics", "optimisation", "sobol", "sensitivity", "series", "glossary")


def sections_of(s: Mapping[str, Any]) -> list[tuple[str, str]]:
    """The sections that apply to this summary."""
    q = s.get("quantities") or {}
    applies = {
        "diagnostics": any(k in DIAGNOSTICS for k in q),
        "optimisation": bool(s.get("optimisation")),
        "sobol": bool((s.get("sensitivity") or {}).get("quantities")),
        "sensitivity": bool(s.get("inputs")),
        "series": bool(s.get("series")),
        "glossary": bool(q or s.get("series")),
    }
    return [(sid, t) for sid, t in SECTIONS if applies.get(sid, True)]


def rule_note(rule: str, n_replicates: int = 0, n_resamples: int = 999) -> str:
    """What the intervals mean for the store's sampling rule (plain text; declared with the rule)."""
    return rule_info(rule).report_note(n_replicates, n_resamples)


def _study_section(s: Mapping[str, Any]) -> str:
    study = s.get("study") or {}
    rows = []
    for key in ("name", "model", "rule", "sensitivity", "n_samples", "seed", "qois", "series", "random", "base",
                "simulation", "settings", "design", "design_grid", "objective", "constraints"):
        if key in study and study[key] not in (None, {}, []):
            val = study[key]
            if key == "series" and isinstance(val, dict):
                # a grid of hundreds of points belongs in the full block below, not in the table
                val = {k: ({**v, "grid": _grid_text(v.get("grid"))} if isinstance(v, dict) else v)
                       for k, v in val.items()}
            txt = json.dumps(val, default=str, ensure_ascii=False) if not isinstance(val, str) else val
            if len(txt) > 400:
                txt = txt[:400] + " …"
            rows.append([_e(key), f'<span style="font-family:monospace">{_e(txt)}</span>'])
    meta = [
        ["store", _e(s.get("store", ""))],
        ["sampling rule", _e(s["sampling"]["rule"])],
        ["replicates", _fmt(s["sampling"].get("n_replicates", 0))],
        ["seed (store attr)", _e(s.get("seed", ""))],
        ["created by uqdrill", _e(s.get("uqdrill_version_store", ""))],
        ["study hash", _e(s.get("study_hash", ""))],
    ]
    full = json.dumps(study, indent=2, default=str)
    return (
        _table(["field", "value"], meta + rows, left=2)
        + _model_uncertainty_table(s.get("model_uncertainty") or {})
        + f"<details><summary>full serialised study (attr uqdrill_study)</summary><pre>{_e(full)}</pre></details>"
    )


def _grid_text(grid) -> str:
    if not isinstance(grid, list) or not grid:
        return "from the model"
    return f"{len(grid)} points {grid[0]:g} … {grid[-1]:g}"


def _model_uncertainty_table(mu: Mapping[str, Any]) -> str:
    """The dispersions of the random reduced matrices (attr model_uncertainty), or ""."""
    if not mu:
        return ""
    sizes = mu.get("matrix_size") or {}
    bounds = mu.get("admissible_dispersion") or {}
    cov = mu.get("frequency_cov_first_order") or {}
    rows = []
    for k in ("stiffness", "mass"):
        v = mu.get(k)
        if isinstance(v, Mapping):
            disp = f"random variable {_e(v.get('random_variable', ''))}"
        elif v:
            disp = _fmt(v)
        else:
            disp = "0 (nominal matrix)"
        rows.append([_e(k), disp, _fmt(sizes.get(k)), _fmt(bounds.get(k)), _pct(cov[k]) if k in cov else "—"])
    return (
        "<p><b>Model uncertainty</b>: random reduced matrices, nonparametric approach (Soize), germs of the "
        f"ensemble SG+ drawn per realisation; axial correction {_e(mu.get('axial_correction', ''))} "
        "(docs/model-uncertainty.md).</p>"
        + _table(["matrix", "dispersion δ", "size n", "admissible δ <", "frequency CoV ≈ δ/√(2(n+1))"], rows)
    )


def _accounting_section(s: Mapping[str, Any]) -> str:
    a = s["accounting"]
    rows = [[
        _fmt(a["n_total"]), _fmt(a["n_ok"]), _fmt(a["n_failed"]), _fmt(a["n_pending"]), _pct(a["failure_rate"]),
    ]]
    out = _table(["realisations", "ok", "failed", "pending", "failure rate (failed / run)"], rows, left=0)
    out += (
        f'<p class="meta">Statistics use ok realisations only (status {int(Status.OK)} with a finite value). '
        "Failed ones are "
        "excluded and counted; their possible effect is bounded in the statistics table (mean if they lie "
        "in the observed range, exceedance probability between m/(n+f) and (m+f)/(n+f), quantiles between "
        "order statistics). Pending realisations have not run and are not part of any estimate.</p>"
    )
    nonfin = {k: d["n_nonfinite"] for k, d in s.get("quantities", {}).items() if d.get("n_nonfinite")}
    if nonfin:
        out += "<p class='warn'>ok realisations with a non-finite value (treated as missing): " + ", ".join(
            f"{_e(k)}: {v}" for k, v in nonfin.items()) + "</p>"
    runs = s.get("runs") or []
    if runs:
        out += "<p>Runs of the study driver (store attribute <code>runs</code>):</p>" + _table(
            ["started", "scheduler", "workers", "outcome", "seconds"],
            [[_e(r.get("started", "")), _e(r.get("scheduler", "")), _fmt(r.get("workers")), _e(r.get("outcome", "")),
              _fmt(r.get("seconds"))] for r in runs], left=2)
    for cc in s.get("code_changes") or []:
        out += (f"<p class='warn'>The run of {_e(cc['started'])} continued this store with changed code "
                f"(<code>--accept-code-change</code>): {_e(cc['text'])}. Rows before and after it come from two "
                "versions of the model.</p>")
    mach = s.get("machines") or {}
    if mach.get("mixed"):
        out += f"<p class='warn'>{_e(mach['mixed'])}:</p><ul>" + "".join(
            f"<li><code>{_e(line)}</code></li>" for line in mach.get("lines", [])) + "</ul>"
    elif mach.get("lines"):
        out += f"<p class='meta'>Computed on one kind of machine and library set: <code>{_e(mach['lines'][0])}</code>" \
               " (rows are reproducible bit for bit there; on another kind, statistically).</p>"
    stops = s.get("stopping") or []
    if stops:
        out += ("<p>Sequential stopping checks (store attribute <code>stopping</code>). Stopping when an "
                "interval is small enough makes its actual coverage somewhat below the nominal level "
                "(optional stopping); the checks are listed so that their number can be judged:</p>") + _table(
            ["batch", "n", "quantity", "mean", "half-width", "rel.", "target", "met", "method"],
            [[_fmt(c.get("batch")), _fmt(c.get("n")), _e(c.get("qoi", "")), _fmt(c.get("mean")),
              _fmt(c.get("half_width")), _pct(c.get("rel_half_width")), _pct(c.get("target")),
              _fmt(c.get("met")), _e(c.get("method", ""))] for c in stops], left=0)
    warn = s.get("warnings") or {}
    if warn.get("n_flagged"):
        out += (f"<p class='warn'>{_fmt(warn['n_flagged'])} ok realisation(s) carry a warning (store variable "
                "<code>warning</code>); they are kept in the statistics, but look at them before trusting "
                "the tails:</p>") + _table(
            ["count", "warning", "example"],
            [[_fmt(w["count"]), _e(w["name"]), f'<span style="font-family:monospace">{_e(w["example"])}</span>']
             for w in warn["by_name"]], left=1)
    errs = s.get("errors") or []
    if errs:
        out += ("<p>Most frequent error messages of failed realisations (grouped when they differ only by "
                "numbers; one example shown):</p>") + _table(
            ["count", "message"], [[_fmt(e["count"]), f'<span style="font-family:monospace">{_e(e["message"])}</span>']
                                   for e in errs], left=0)
    return out


def _display_quantities(s: Mapping[str, Any]) -> tuple[dict[str, Any], list[str]]:
    """The quantities in their display units (summary["display_units"]) and notes giving the stored units."""
    from .units import convert_description

    table = s.get("display_units") or {}
    out, notes = {}, []
    for name, d in (s.get("quantities") or {}).items():
        t = table.get(name) or {}
        u, f, stored = t.get("units", d.get("units", "")), float(t.get("factor", 1.0)), t.get("stored", "")
        if f == 1.0 and u == d.get("units", ""):
            out[name] = d
            continue
        out[name] = convert_description(d, u, f)
        notes.append(f"{_e(name)} shown in {_e(u)} (stored in {_e(stored)})")
    return out, notes


def _header(cell, s: Mapping[str, Any]) -> str:
    """A statistics table's column header: ``{lvl}`` the level, ``{target}`` the precision target (in %)."""
    return cell.header.format(lvl=f"{100 * s['level']:g} %", target=f"{100 * s['target_rel_error']:g}")


def _mul(x, f):
    return x * f if isinstance(x, (int, float)) and not isinstance(x, bool) else x


def _stats_section(s: Mapping[str, Any]) -> str:
    qs, unit_notes = _display_quantities(s)
    if not qs:
        return "<p>No scalar quantity in this report.</p>"
    cells = catalogue.html_cells("statistics")  # the statistics' columns (uqdrill/stats/catalogue.py)
    rows = [[_e(name) + (f" [{_e(d['units'])}]" if d.get("units") else ""), _e(d["kind"]), _fmt(d["n"])]
            + [c.render(d, markup) for c in cells] for name, d in qs.items()]
    out = _table(["quantity", "kind", "n"] + [_header(c, s) for c in cells], rows)
    if unit_notes:
        out += ('<p class="meta">Units: ' + "; ".join(unit_notes) + ". The store, summary.json and summary.csv "
                "keep the stored (SI) units. Values typed without a unit (--threshold, --set, Study base) are read "
                "in the stored unit; give the unit to use another (rop=3m/h).</p>")
    for note in s.get("threshold_notes") or []:
        out += f"<p class='warn'>{_e(note)}</p>"
    out += '<p class="meta">Interval method of the mean: ' + "; ".join(
        f"{_e(n)}: {_e(d['ci_method'])}" for n, d in qs.items()) + ". * bounds if the failed/missing "\
        "realisations lie within the observed range.</p>"
    for stat in catalogue.statistics():  # the statistics with a block of their own (quantiles, exceedance)
        if stat.block is not None:
            out += stat.block(qs, s, markup)
    # convergence checks
    cells = catalogue.html_cells("convergence")
    crows = [[_e(name)] + [c.render(d, markup) for c in cells] for name, d in qs.items()]
    out += "<h3>Convergence checks</h3>" + _table(["quantity"] + [_header(c, s) for c in cells], crows)
    out += ('<p class="meta">Batch means: 25 consecutive batches in index order; a ratio far from 1 (p &lt; 0.01) '
            "means drift or dependence along the index. KS: first against second half. Dispersion index: 1 for "
            "Poisson counts, &gt; 1 clustered.</p>")
    return out


def _sensitivity_section(s: Mapping[str, Any], figs: Mapping[str, bytes | None]) -> str:
    qs = s.get("quantities", {})
    inputs = s.get("inputs", [])
    if not inputs:
        return "<p>The store has no random input variable.</p>"
    rows = []
    for name, d in qs.items():
        rc = d.get("rank_correlations") or {}
        rows.append([_e(name)] + [
            f"{_fmt(rc.get(i, {}).get('rho'), 3)} <span class='meta'>(p {_fmt(rc.get(i, {}).get('pvalue'), 2)})</span>"
            for i in inputs])
    out = "<p>Spearman rank correlations (p-value of no association):</p>" + _table(["quantity"] + inputs, rows)
    return out + _figs(figs, "scatter")


def answer_rows(s: Mapping[str, Any]) -> list[dict[str, Any]]:
    """Per reported quantity (diagnostics excluded): mean, its interval and the main quantiles in display
    units (also printed by `uqdrill report`)."""
    qs, _ = _display_quantities(s)
    rows = []
    for name, d in qs.items():
        if name in DIAGNOSTICS:
            continue
        qv = {q["p"]: q.get("value") for q in d.get("quantiles", [])}
        rows.append({"quantity": name, "units": d.get("units", ""), "n": d.get("n"), "mean": d.get("mean"),
                     "ci_low": d.get("ci_low"), "ci_high": d.get("ci_high"), "q05": qv.get(0.05),
                     "q50": qv.get(0.5), "q95": qv.get(0.95), "rel": d.get("rel_half_width")})
    return rows


def accounting_line(s: Mapping[str, Any]) -> str:
    a = s["accounting"]
    fr = a.get("failure_rate")
    return (f"{a['n_total']:,} realisations: {a['n_ok']:,} ok, {a['n_failed']:,} failed, {a['n_pending']:,} pending"
            + (f" (failure rate {100 * fr:.3g} %)" if isinstance(fr, float) and math.isfinite(fr) else ""))


def answer_html(s: Mapping[str, Any]) -> str:
    """The first screen: the accounting, the optimum (design stores), the means with intervals and quantiles."""
    a = s["accounting"]
    warn = " warn" if a.get("n_failed") else ""
    out = [f"<p class='accounting{warn}' id='accounting-line'><b>{_e(accounting_line(s))}</b>"
           + (" — statistics use the ok ones; see Run accounting for the causes" if a.get("n_failed") else "")
           + "</p>"]
    opt = s.get("optimisation") or {}
    if opt.get("verdict"):
        out.append(f"<p class='verdict optimum'>{_e(opt['verdict'])}</p>")
    lvl = f"{100 * s.get('level', 0.95):g} %"
    rows = answer_rows(s)
    if rows:
        out.append("<table class='answer'><tr><th class='l'>quantity</th><th>mean</th>"
                   f"<th>{lvl} interval of the mean</th><th>5 %</th><th>median</th><th>95 %</th>"
                   "<th class='l'>unit</th></tr>" + "".join(
                       f"<tr><td class='l'>{_e(r['quantity'])}</td><td class='mean'>{_fmt(r['mean'])}</td>"
                       f"<td>[{_fmt(r['ci_low'])}, {_fmt(r['ci_high'])}]</td><td>{_fmt(r['q05'])}</td>"
                       f"<td>{_fmt(r['q50'])}</td><td>{_fmt(r['q95'])}</td><td class='l'>{_e(r['units'])}</td></tr>"
                       for r in rows) + "</table>")
        if opt.get("verdict"):
            out.append("<p class='meta'>Means and quantiles at the design point nearest to the optimum.</p>")
    return "".join(out)


def _diagnostics_html(s: Mapping[str, Any]) -> str:
    qs, _ = _display_quantities(s)
    rows = [[_e(k), _fmt(d.get("mean")), _fmt(d.get("max")), _e(d.get("units", "")), _e(DIAGNOSTICS[k])]
            for k, d in qs.items() if k in DIAGNOSTICS]
    if not rows:
        return ""
    return ("<p class='meta'>Quantities that judge the computation, not the drilling; each against its own bound, "
            "not the precision target.</p>" + _table(["diagnostic", "mean", "max", "unit", "bound / meaning"], rows))


def render_html(summary: Mapping[str, Any], figures: Mapping[str, Mapping[str, bytes | None]]) -> str:
    """The full page. ``figures`` maps a section ("convergence", "distributions", "sensitivity",
    "series") to {quantity: PNG bytes}."""
    s = summary
    title = f"uqdrill report — {(s.get('study') or {}).get('name', '') or s.get('store', '')}"
    sec: dict[str, str] = {}
    from .window import window_html

    sec["answer"] = answer_html(s) + window_html(s.get("window"))  # the window warning (issue 18)
    vlines = [d["verdict"] for k, d in s.get("quantities", {}).items() if k not in DIAGNOSTICS]
    sec["verdicts"] = "".join(
        f"<p class='verdict{' warn' if 'warning' in v or 'needed' in v or 'no valid' in v else ''}'>{_e(v)}</p>"
        for v in vlines) or "<p>No scalar quantity.</p>"
    sec["diagnostics"] = _diagnostics_html(s)
    from .intrinsic import intrinsic_lines, intrinsic_pce_lines

    sec["verdicts"] += "".join(f"<p class='verdict intrinsic'>{_e(v)}</p>" for v in intrinsic_lines(s.get("intrinsic")))
    sec["verdicts"] += "".join(f"<p class='meta intrinsic'>{_e(v)}</p>" for v in intrinsic_pce_lines(s.get("intrinsic")))
    sens_lines = sensitivity_verdicts(s.get("sensitivity") or {})
    sec["verdicts"] += "".join(f"<p class='verdict'>{_e(v)}</p>" for v in sens_lines)
    sec["verdicts"] += (f"<p class='meta'>Target: ±{100 * s['target_rel_error']:g} % relative half-width of the "
                        f"{100 * s['level']:g} % interval of the mean (change with --target-rel-error).</p>")
    sec["study"] = _study_section(s)
    sec["accounting"] = _accounting_section(s)
    sec["statistics"] = _stats_section(s)
    sec["method"] = f"<p class='note'>{_e(s['sampling']['note'])}</p>"
    sec["convergence"] = (
        "<p class='meta'>Running mean with its 95 % band (CLT; replicate band for QMC), conv(N) (it plateaus at "
        "√E[Q²]: a stabilisation check, not an error bar), the standard error against N on log axes with an "
        "N<sup>−1/2</sup> reference line, and batch (or replicate) means.</p>"
        + _figs(figures.get("convergence", {}), "convergence"))
    sec["distributions"] = (
        "<p class='meta'>Kernel density (scipy gaussian_kde, Scott bandwidth) over a histogram for continuous "
        "quantities; probability mass function with Wilson intervals and the Poisson PMF of the same mean for "
        "integer counts.</p>" + _figs(figures.get("distributions", {}), "distribution"))
    sec["sensitivity"] = _sensitivity_section(s, figures.get("sensitivity", {}))
    sec["optimisation"] = optimisation_html(s.get("optimisation"), figures.get("optimisation", {}))
    sec["sobol"] = sensitivity_html(s.get("sensitivity") or {"note": "not computed"}, figures.get("sobol", {}),
                                    level=s.get("level", 0.95))
    if s.get("series"):
        rows = [[_e(n), _fmt(d["n"]), _e(d["grid_dim"]), _fmt(d["n_grid"]),
                 f"[{_fmt(d['grid_min'])}, {_fmt(d['grid_max'])}]", _fmt(d["conv_final"]),
                 ("all" if d.get("quantiles_exact") else f"{_fmt(d.get('n_quantile_sample'))} (random subsample)")]
                for n, d in s["series"].items()]
        sec["series"] = _table(["series", "n", "grid", "points", "range", "conv(n)", "quantiles from"], rows) + (
            "<p class='meta'>Envelopes: pointwise mean (exact, reduced chunk by chunk with dask) and 5–95 % "
            "pointwise quantiles over ok realisations (from all of them when they fit in a 64 MB budget, "
            "otherwise from a seeded random subsample); conv(N) with the trapezoidal time integral of Q².</p>"
        ) + _figs(figures.get("series", {}), "envelope")
    else:
        sec["series"] = "<p>No kept time series in this store (or none selected).</p>"
    from .glossary import glossary_html

    sec["glossary"] = glossary_html(s)
    sec["reading"] = (
        "<ul><li><b>Verdict</b>: half-width of the interval of the mean relative to the mean; if above the "
        "target, the additional realisations needed, from n* = (z s / (e |mean|))²." 
        "</li><li><b>CI</b> of the mean: Student t (random), conservative iid formula (LHS), t over replicates "
        "(QMC). The bootstrap interval is a cross-check; large disagreement means a skewed or heavy-tailed "
        "quantity with too few realisations.</li><li><b>Running mean</b> must settle inside its band; the "
        "<b>standard error</b> must follow the N<sup>−1/2</sup> line (faster for QMC); <b>conv(N)</b> must be "
        "flat.</li><li><b>Batch means / KS</b>: a small p-value means the realisations are not exchangeable "
        "along the index (drift, a bug, or a changed model).</li><li><b>Failures</b> are excluded; if the "
        "failure rate is not small, read the bounds “incl. missing” rather than the point estimates.</li>"
        "</ul><p>See docs/report.md.</p>"
    )
    shown = sections_of(s)
    if not (s.get("sensitivity") or {}).get("quantities"):
        note = (s.get("sensitivity") or {}).get("note")
        if note:
            sec["reading"] += f"<p class='meta'>Sensitivity indices: {_e(note)}.</p>"
    body = "".join(f'<section id="{sid}"><h2>{_e(t)}</h2>{sec[sid]}</section>' for sid, t in shown)
    meta = (f"<p class='meta'>store {_e(s.get('store', ''))} · generated {_e(s.get('generated', ''))} · "
            f"report by uqdrill {_e(s.get('uqdrill_version_report', ''))} · {s['accounting']['n_total']:,} "
            f"realisations</p>")
    nav = " · ".join(f'<a href="#{sid}">{_e(t)}</a>' for sid, t in shown)
    return (f"<!DOCTYPE html><html lang='en'><head><meta charset='utf-8'><title>{_e(title)}</title>"
            f"<style>{_CSS}</style></head><body><h1>{_e(title)}</h1>{meta}{body}<p class='meta'>{nav}</p></body></html>\n")
