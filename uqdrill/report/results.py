"""The results of a study store for Python and notebooks: ``uqdrill.open_results(path)``.

A :class:`Results` is the report's content (:func:`uqdrill.report.summarize`, computed once, on first use)
seen as pandas DataFrames in display units, with the answer-first table as its notebook display::

    import uqdrill
    res = uqdrill.open_results("results/quick.zarr")
    res                   # in a notebook: accounting, means with 95 % intervals, quantiles (display units)
    res.statistics()      # one row per quantity: mean, interval, quantiles, n, unit
    res.indices()         # Sobol' indices with their intervals (sensitivity stores)
    res.optimum()         # optimum, its interval, the objective and the constraints (design stores)
    res.glossary()        # what each quantity means, in which unit it is shown

The store is read through :mod:`uqdrill.store.reader`; nothing is written.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, Iterable

import pandas as pd

__all__ = ["Results", "open_results"]

#: the answer table's classes (uqdrill.report.html.answer_html), scoped to the results' own block
_NOTEBOOK_CSS = (".uqdrill-results{overflow-x:auto}.uqdrill-results table{font-size:0.95em}"
                 ".uqdrill-results td,.uqdrill-results th{text-align:right;padding:1px 4px}"
                 ".uqdrill-results td{white-space:nowrap}"
                 ".uqdrill-results td.mean{font-weight:bold}.uqdrill-results .warn{color:#a40000}"
                 ".uqdrill-results .meta{color:#666;font-size:0.9em}.uqdrill-results td.l,.uqdrill-results th.l"
                 "{text-align:left;white-space:nowrap}.uqdrill-results .verdict{font-family:monospace}")


def open_results(path: str | Path, qois: Iterable[str] | None = None, *, level: float = 0.95,
                 bootstrap: bool = False, n_resamples: int = 999, surrogate: bool | None = None) -> "Results":
    """The results of the study store at ``path`` (FileNotFoundError if there is none). ``bootstrap``: also
    the bootstrap intervals of the means (slower); the other arguments are those of `uqdrill report`."""
    return Results(path, qois, level=level, bootstrap=bootstrap, n_resamples=n_resamples, surrogate=surrogate)


class Results:
    """Statistics of a study store in display units (the store stays SI): see :func:`open_results`."""

    def __init__(self, path: str | Path, qois: Iterable[str] | None = None, *, level: float = 0.95,
                 bootstrap: bool = False, n_resamples: int = 999, surrogate: bool | None = None):
        from uqdrill.store import reader

        self.path = Path(path)
        self.dataset = reader.open_store(self.path)  # lazy: the arrays are read when used
        self._args = dict(qois=list(qois) if qois else None, level=level, bootstrap=bootstrap,
                          n_resamples=n_resamples, surrogate=surrogate)
        self._summary: dict[str, Any] | None = None

    # ---------------------------------------------------------------- the report's content
    @property
    def summary(self) -> dict[str, Any]:
        """What summary.json of `uqdrill report` holds (stored units), computed on first use."""
        if self._summary is None:
            from uqdrill.store import reader

            from . import summarize

            a = self._args
            self._summary = summarize(reader.load_columns(self.dataset), a["qois"], store=self.path, level=a["level"],
                                      bootstrap=a["bootstrap"], n_resamples=a["n_resamples"],
                                      surrogate=a["surrogate"])
        return self._summary

    @property
    def name(self) -> str:
        return str((self.summary.get("study") or {}).get("name", "") or self.path.name)

    def accounting(self) -> dict[str, Any]:
        """Realisations in the store: n_total, n_ok, n_failed, n_pending, failure_rate."""
        return dict(self.summary["accounting"])

    def statistics(self, diagnostics: bool = True) -> pd.DataFrame:
        """One row per quantity, in display units: mean, std, the interval of the mean (ci_low, ci_high), the
        quantiles (q5, q50, q95, ...), n, the relative half-width, the unit; ``diagnostics=False`` leaves
        the solver's diagnostics (energy_error, ...) out."""
        from .html import DIAGNOSTICS, _display_quantities

        qs, _ = _display_quantities(self.summary)
        rows = []
        for name, d in qs.items():
            if not diagnostics and name in DIAGNOSTICS:
                continue
            row = {"quantity": name, "mean": d.get("mean"), "ci_low": d.get("ci_low"), "ci_high": d.get("ci_high"),
                   "std": d.get("std")}
            row.update({f"q{100 * q['p']:g}": q.get("value") for q in d.get("quantiles", [])})
            row.update(n=d.get("n"), n_missing=d.get("n_missing"), rel_half_width=d.get("rel_half_width"),
                       units=d.get("units", ""), ci_method=d.get("ci_method"))
            rows.append(row)
        df = pd.DataFrame(rows)
        df.attrs["level"] = self.summary["level"]
        return df.set_index("quantity") if not df.empty else df

    def indices(self) -> pd.DataFrame:
        """Sobol' indices of a sensitivity (saltelli) store, as SALib's ``to_df``: one row per (quantity,
        input), first-order S1 and total ST with their intervals (S1_low, S1_high, ST_low, ST_high) and
        standard errors. Empty for other stores (or from a PCE fit, ``surrogate=True``: method "pce")."""
        rows = []
        for qname, q in ((self.summary.get("sensitivity") or {}).get("quantities") or {}).items():
            s = q.get("sampling")
            if s:
                for i in s["inputs"]:
                    f, t = s["first"][i], s["total"][i]
                    rows.append({"quantity": qname, "input": i, "S1": f["value"], "S1_low": f["low"],
                                 "S1_high": f["high"], "S1_se": f.get("se"), "ST": t["value"], "ST_low": t["low"],
                                 "ST_high": t["high"], "ST_se": t.get("se"), "method": "sampling"})
            p = q.get("pce") or {}
            if not s and p.get("first"):
                rows += [{"quantity": qname, "input": i, "S1": p["first"][i], "ST": p["total"][i], "method": "pce"}
                         for i in p["first"]]
        df = pd.DataFrame(rows)
        return df.set_index(["quantity", "input"]) if not df.empty else df

    def optimum(self) -> pd.DataFrame | None:
        """A design store's robust optimum in display units: a row per design variable (the optimum and its
        interval), the objective's value and interval, and each constraint (value, interval, active);
        None for a store without design variables."""
        opt = self.summary.get("optimisation") or {}
        if not opt.get("result"):
            return None
        from .optimisation import shown

        r = shown(opt)
        rows = [{"name": k, "kind": "design variable", "value": r["optimum"][k], "ci_low": r["optimum_interval"][k][0],
                 "ci_high": r["optimum_interval"][k][1], "units": r["units"][k]} for k in opt["variables"]]
        rows.append({"name": r["labels"].get("objective", "objective"), "kind": "objective", "value": r["value"],
                     "ci_low": r["value_interval"][0], "ci_high": r["value_interval"][1],
                     "units": r["units"]["objective"]})
        rows += [{"name": c["label"], "kind": "constraint", "value": c["value"], "ci_low": c["interval"][0],
                  "ci_high": c["interval"][1], "units": "", "active": c["active"]} for c in r["constraints"]]
        df = pd.DataFrame(rows).set_index("name")
        df.attrs.update(feasible=r["feasible"], level=r["level"], verdict=opt.get("verdict"))
        return df

    def glossary(self) -> pd.DataFrame:
        """Each quantity and kept series: its kind, the unit it is shown in, its stored unit, its meaning."""
        from .glossary import glossary

        return pd.DataFrame(glossary(self.summary)).set_index("name")

    # ---------------------------------------------------------------- display
    def _repr_html_(self) -> str:
        from .html import _e, answer_html

        return (f"<div class='uqdrill-results'><style>{_NOTEBOOK_CSS}</style>"
                f"<b>uqdrill results: {_e(self.name)}</b> <span class='meta'>({_e(self.path)})</span>"
                f"{answer_html(self.summary)}</div>")

    def __repr__(self) -> str:
        from .html import accounting_line, answer_rows

        s = self.summary
        lines = [f"uqdrill results {self.name!r} ({self.path})", accounting_line(s)]
        opt = s.get("optimisation") or {}
        if opt.get("verdict"):
            lines.append(opt["verdict"])
        rows = answer_rows(s)
        if rows:
            lvl = f"{100 * s['level']:g} %"
            df = pd.DataFrame([{"quantity": r["quantity"], "mean": r["mean"],
                                f"{lvl} interval": f"[{_g(r['ci_low'])}, {_g(r['ci_high'])}]", "5 %": r["q05"],
                                "median": r["q50"], "95 %": r["q95"], "unit": r["units"]} for r in rows])
            lines.append(df.to_string(index=False, float_format=_g, na_rep="-"))
        return "\n".join(lines)


def _g(x) -> str:
    return "-" if x is None else f"{x:.4g}"
