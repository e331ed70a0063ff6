"""The report's sensitivity section: Sobol' indices by sampling (saltelli stores) and from a PCE.

Self-contained: :func:`sensitivity_summary` computes what summary.json holds under
``"sensitivity"``, :func:`sensitivity_figures` draws the bar chart and the convergence of
the indices against N, :func:`sensitivity_html` renders the section. The report calls the
three and nothing else of this module.
"""

from __future__ import annotations

import math
from typing import Any, Iterable, Mapping

import numpy as np

from .markup import esc as _e
from .markup import img as _img
from .markup import table as _table

__all__ = ["sensitivity_summary", "sensitivity_figures", "sensitivity_html", "sensitivity_verdicts",
           "PCE_MAX_DEGREE"]

#: highest degree tried by the report's automatic PCE (the CLI `uqdrill surrogate` goes further)
PCE_MAX_DEGREE = 6


def _num(x: Any, nd: int = 3) -> str:
    if x is None or (isinstance(x, float) and not math.isfinite(x)):
        return "–"
    return f"{x:.{nd}f}" if isinstance(x, float) else _e(x)


def sensitivity_summary(ds, names: Iterable[str], *, level: float = 0.95, n_resamples: int = 999,
                        surrogate: bool | None = None, incomplete: str = "drop_tuple") -> dict[str, Any]:
    """{"sampling": bool, "pce": bool, "note", "quantities": {name: {"sampling": ..., "pce": ...}}}.

    ``surrogate``: fit a PCE per quantity (None: only for saltelli stores, where it is shown
    beside the sampling indices).
    """
    from uqdrill import surrogate as SG
    from uqdrill.stats.sensitivity import sobol_indices
    from uqdrill.store import reader

    names = list(names)
    sampling = reader.saltelli_info(ds) is not None
    pce = sampling if surrogate is None else bool(surrogate)
    out: dict[str, Any] = {"sampling": sampling, "pce": pce, "quantities": {}}
    if not reader.input_names(ds):
        out["note"] = "no random input"
        return out
    if not sampling and not pce:
        out["note"] = (f"no Sobol' indices: the store's rule is {reader.sampling_info(ds)['rule']!r}. A pick-freeze "
                       "design (Study(rule='saltelli') or sensitivity=True) gives them by sampling; "
                       "`uqdrill report --surrogate` or `uqdrill surrogate STORE --qoi NAME` from a polynomial chaos fit")
        return out
    for n in names:
        q: dict[str, Any] = {}
        if sampling:
            q["sampling"] = sobol_indices(ds, n, level=level, n_resamples=n_resamples, incomplete=incomplete)
        if pce:
            try:
                p = SG.fit(ds, n, degree="auto", max_degree=PCE_MAX_DEGREE)
                q["pce"] = {"degree": p.degree, "n_terms": p.n_terms, "n_train": p.n_train, "q2": p.q2,
                            "validation": p.validation["method"], "mean": p.mean, "std": math.sqrt(p.variance),
                            **p.indices()}
            except ValueError as exc:
                q["pce"] = {"error": str(exc)}
        out["quantities"][n] = q
    return out


def sensitivity_verdicts(sens: Mapping[str, Any]) -> list[str]:
    """The one-line verdict of every quantity with sampling indices (PCE Q^2 appended)."""
    lines = []
    for name, q in (sens.get("quantities") or {}).items():
        s, p = q.get("sampling"), q.get("pce") or {}
        if s:
            line = s["verdict"]
            if p.get("q2") is not None:
                line += f"; PCE degree {p['degree']}: Q² = {p['q2']:.3f}"
            lines.append(line)
        elif p.get("q2") is not None:
            top = max(p["total"], key=lambda k: p["total"][k])
            lines.append(f"{name} variance (PCE degree {p['degree']}, Q² = {p['q2']:.3f}): "
                         f"{100 * max(p['first'][top], 0):.0f} % from {top} alone (total {p['total'][top]:.2f})")
    return lines


def sensitivity_figures(sens: Mapping[str, Any], *, dpi: int = 80) -> dict[str, bytes]:
    """{quantity: PNG}: bar chart of first and total indices (sampling with intervals, PCE beside),
    and for sampling indices their convergence against the number of base points."""
    import matplotlib.pyplot as plt

    from .figures import to_png

    figs = {}
    for name, q in (sens.get("quantities") or {}).items():
        s, p = q.get("sampling"), q.get("pce") or {}
        if not s and p.get("q2") is None:
            continue
        if s and s.get("variance") is not None and s["variance"] <= 0:
            continue  # a constant quantity: no index to draw (its verdict says so)
        inputs = s["inputs"] if s else list(p["first"])
        x = np.arange(len(inputs))
        ncols = 3 if s and s.get("convergence") else 1
        fig, axes = plt.subplots(1, ncols, figsize=(5.2 * ncols, 3.8), squeeze=False)
        a = axes[0, 0]
        w = 0.2 if p.get("q2") is not None and s else 0.35
        offs = 0.0
        for key, color, lab in (("first", "C0", "first order"), ("total", "C3", "total")):
            if s:
                v = np.array([s[key][k]["value"] if s[key][k]["value"] is not None else np.nan for k in inputs])
                lo = np.array([s[key][k]["low"] if s[key][k]["low"] is not None else np.nan for k in inputs])
                hi = np.array([s[key][k]["high"] if s[key][k]["high"] is not None else np.nan for k in inputs])
                a.bar(x + offs - 0.3, v, width=w, color=color, alpha=0.8, label=f"{lab} (sampling)")
                a.errorbar(x + offs - 0.3, v, yerr=np.clip(np.vstack([v - lo, hi - v]), 0, None), fmt="none",
                           ecolor="k", lw=0.8, capsize=2)
                offs += w
            if p.get("q2") is not None:
                a.bar(x + offs - 0.3, [p[key][k] for k in inputs], width=w, color=color, alpha=0.35, hatch="//",
                      label=f"{lab} (PCE)")
                offs += w
        a.set_xticks(x)
        a.set_xticklabels(inputs, rotation=30, ha="right", fontsize=8)
        a.axhline(0, color="k", lw=0.5)
        a.set_ylabel("Sobol' index")
        title = f"{name}"
        if p.get("q2") is not None:
            title += f" (PCE Q² = {p['q2']:.3f})"
        a.set_title(title, fontsize=10)
        a.legend(fontsize=7)
        if ncols == 3:
            c = s["convergence"]
            n = np.array(c["n"], dtype=float)
            for ax, key in ((axes[0, 1], "first"), (axes[0, 2], "total")):
                val = np.array(c[f"{key}_value"], dtype=float)
                lo = np.array(c[f"{key}_low"], dtype=float)
                hi = np.array(c[f"{key}_high"], dtype=float)
                if val.ndim != 2 or not val.shape[0]:  # too few complete base points for any step of N
                    ax.text(0.5, 0.5, "too few complete base points\nfor a convergence curve", ha="center",
                            va="center", transform=ax.transAxes, fontsize=9)
                    ax.set_title(f"{key}-order indices against N" if key == "first" else "total indices against N",
                                 fontsize=10)
                    continue
                for i, k in enumerate(inputs):
                    ax.plot(n, val[:, i], marker=".", color=f"C{i % 10}", label=k)
                    ax.fill_between(n, lo[:, i], hi[:, i], color=f"C{i % 10}", alpha=0.12, lw=0)
                if np.any(n > 0) and np.any(np.isfinite(val)):
                    ax.set_xscale("log", base=2)
                ax.set_xlabel("base points N")
                ax.set_title(f"{key}-order indices against N" if key == "first" else "total indices against N",
                             fontsize=10)
                ax.axhline(0, color="k", lw=0.5)
            axes[0, 2].legend(fontsize=7, ncol=2)
        fig.tight_layout()
        figs[name] = to_png(fig, dpi)
    return figs


def sensitivity_html(sens: Mapping[str, Any], figs: Mapping[str, bytes | None], level: float = 0.95) -> str:
    """The section's HTML."""
    if sens.get("note"):
        return f"<p>{_e(sens['note'])}.</p>"
    lvl = f"{100 * level:g} %"
    out = []
    for name, q in (sens.get("quantities") or {}).items():
        s, p = q.get("sampling"), q.get("pce") or {}
        out.append(f"<h3>{_e(name)}</h3>")
        if s:
            out.append(f"<p class='verdict'>{_e(s['verdict'])}</p>")
        inputs = s["inputs"] if s else list(p.get("first") or [])
        rows = []
        for k in inputs:
            row = [_e(k)]
            if s:
                for key in ("first", "total"):
                    e = s[key][k]
                    row.append(f"{_num(e['value'])} <span class='meta'>[{_num(e['low'])}, {_num(e['high'])}]</span>")
            if p.get("q2") is not None:
                row += [_num(p["first"][k]), _num(p["total"][k])]
            rows.append(row)
        headers = ["input"]
        if s:
            headers += [f"first order S_i ({lvl} interval)", f"total ST_i ({lvl} interval)"]
        if p.get("q2") is not None:
            headers += ["PCE S_i", "PCE ST_i"]
        out.append(_table(headers, rows))
        if s:
            acc = s["accounting"]
            out.append(
                f"<p class='meta'>{s['n_base_points']:,} base points × {acc['tuple_size']} realisations; "
                f"interval: {_e(s['ci_method'])}; sum of first-order indices {_num(s.get('sum_first'))}. "
                f"Tuples: {acc['n_complete']:,} complete, {acc['n_incomplete']:,} incomplete "
                f"({acc['n_rows_failed']:,} failed, {acc['n_rows_pending']:,} pending, {acc['n_rows_nonfinite']:,} "
                f"non-finite realisations). Treatment: {_e(s['treatment'])}.</p>")
            if acc["n_incomplete"]:
                by = ", ".join(f"{_e(m)}: {c}" for m, c in acc["missing_by_matrix"].items())
                out.append(f"<p class='warn'>{acc['n_incomplete']:,} of {acc['n_tuples']:,} pick-freeze tuples are "
                           f"incomplete (missing rows by matrix: {by}). The indices are those of the model where it "
                           "succeeds; if failures depend on the inputs, weigh them with the failure rate.</p>")
            if s.get("second"):
                out.append("<p>Second-order indices S_ij:</p>" + _table(
                    ["pair", f"S_ij ({lvl} interval)"],
                    [[_e(k), f"{_num(v['value'])} [{_num(v['low'])}, {_num(v['high'])}]"] for k, v in s["second"].items()]))
        if p.get("error"):
            out.append(f"<p class='meta'>PCE: not fitted ({_e(p['error'])})</p>")
        elif p.get("q2") is not None:
            warn = " warn" if p["q2"] < 0.9 else ""
            out.append(f"<p class='meta{warn}'>PCE: degree {p['degree']} (chosen by validation Q² up to "
                       f"{PCE_MAX_DEGREE}), {p['n_terms']} terms, {p['n_train']:,} training realisations, "
                       f"Q² = {p['q2']:.4f} ({_e(p['validation'])})"
                       + ("; Q² below 0.9: its indices are indicative only" if warn else "") + ".</p>")
        out.append(_img(figs.get(name), f"Sobol' indices of {name}"))
    out.append(
        "<p class='meta'>Sampling indices: first order after Saltelli et al. (2010), total effect after Jansen "
        "(1999), from the pick-freeze tuples (A, B, AB_i) of the design; intervals by bootstrap over base points "
        "(near nominal to conservative for Sobol' base points) or, with several scrambled replicates, Student t over them. "
        "Convergence: the same estimators on the first N base points with percentile bootstrap bands. PCE "
        "indices: from the coefficients of an orthonormal polynomial chaos expansion of the study's input "
        "distribution (Sudret 2008). Indices are relative to the input distributions of the study; an unimportant "
        "input may show a slightly negative estimate. See docs/sensitivity.md.</p>")
    return "".join(out)
