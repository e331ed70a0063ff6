"""The report of a multifidelity study, ``report.md`` and ``report.html`` in its folder: per quantity, the
pilot's correlations and costs per model, the allocation, the predicted and realised variance, the estimate
and its interval, and the cost against plain Monte Carlo for the same variance (docs/multifidelity.md).

Both files are rendered from the same sections, which are built from the folder's ``estimates.json``
alone: ``uqdrill report FOLDER.mf`` writes them again without the study file.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from .mf_estimates import ALLOCATION_FILE, ESTIMATES_FILE, HIGH

__all__ = ["write_report", "format_report", "estimate_lines", "sections", "report_folder", "is_multifidelity_folder", "phase"]



def _g(x: Any, digits: int = 4) -> str:
    try:
        return f"{float(x):.{digits}g}"
    except (TypeError, ValueError):
        return str(x)


def sections(name: str, result: dict[str, Any]) -> list[tuple[str, Any]]:
    """The report as a list of (kind, content): ("h1" | "h2" | "p", text) or ("table", (headers, rows))."""
    rec, est = result["allocation"], result["estimates"]
    models = rec["models"]
    out: list[tuple[str, Any]] = [
        ("h1", f"Multifidelity study {name}"),
        ("p", f"High-fidelity model: `{models[0]}`; cheaper models: " + ", ".join(f"`{m}`" for m in models[1:]) + ". "
              f"Pilot: {rec['pilot']} samples on every model, measured cost {_g(rec['pilot_cost'])} s."),
        ("h2", "Cost per sample (pilot)")]
    measured = rec.get("measured_costs", rec["costs"])
    out.append(("table", (["model", "cost the allocation used", "measured wall time [s]"],
                          [[m, _g(c), _g(w)] for m, c, w in zip(models, rec["costs"], measured)])))
    out.append(("h2", f"Allocation (quantity `{rec['quantity']}`, target {rec['target']})"))
    rows = []
    for key, a in rec["allocations"].items():
        rows.append([key + (" (chosen)" if key == rec["chosen"] else ""), ", ".join(models[c] for c in a["models"]),
                     ", ".join(str(n) for n in a["samples"]), _g(a["variance"]), f"x{_g(a['variance_reduction'], 3)}",
                     _g(a["total_cost"]), a["reason"] if a["fell_back"] else "no"])
    out.append(("table", (["estimator", "models", "samples", "predicted variance", "reduction vs plain MC",
                           "total cost [s]", "fell back"], rows)))
    if "measured_cost" in result:
        mc = result["measured_cost"]
        out.append(("p", "Measured wall time of all the runs (pilot included): " + ", ".join(
            f"{m} {_g(v)} s" for m, v in mc.items() if m != "total") + f"; total {_g(mc['total'])} s."))
    out.append(("h2", "Estimates"))
    rows = []
    for q, e in est.items():
        iv = e["interval"]
        rho = ", ".join(f"{models[j]} {_g(r, 3)}" for j, r in enumerate(e["rho"]) if j)
        rows.append([q, _g(e["estimate"], 6), f"[{_g(iv.get('low'), 6)}, {_g(iv.get('high'), 6)}]",
                     _g(e["predicted_variance"]), _g(e["realised_variance"]), rho, _g(e["total_cost"]),
                     _g(e["mc_cost_same_variance"])])
    out.append(("table", (["quantity", "estimate", "95 % interval", "predicted variance", "realised variance",
                           f"pilot correlations with {models[0]}", "cost [s]",
                           "plain MC cost for the same variance [s]"], rows)))
    out.append(("p", "The interval is a bootstrap over the input samples of the realised estimator; the predicted "
                     "variance is the pilot's. A quantity whose cheaper models do not correlate with the high-fidelity "
                     "one gains nothing; the allocation then falls back to plain Monte Carlo (the `fell back` column)."))
    exc = {k: e for k, e in est.items() if "threshold" in e}
    if exc:
        out.append(("p", "P(q > t) is the mean of the indicator 1{q > t}, with the same samples; each cheaper model's "
                         "indicator at its own threshold, its pilot quantile at the high-fidelity pilot's fraction below "
                         "t (chosen on the pilot, so the estimate stays unbiased). Thresholds: " + "; ".join(
                             f"{k}: " + ", ".join(f"{m} {_g(t, 6)}" for m, t in zip(models, e["thresholds"]))
                             for k, e in exc.items())
                    + ". Where the pilot's high-fidelity indicator does not vary (no exceedance in the pilot, or only "
                      "exceedances), the probability is the proportion of the high-fidelity estimation samples, with "
                      "its exact binomial interval."))
    return out


def estimate_lines(result: dict[str, Any]) -> list[str]:
    """One line per estimate, as the commands print them: the estimate, its interval, its cost against plain
    Monte Carlo's for the same variance."""
    lines = []
    for q, e in result["estimates"].items():
        iv = e["interval"]
        lines.append(f"{q}: {e['estimate']:.6g} (95 % interval [{iv['low']:.6g}, {iv['high']:.6g}]), cost "
                     f"{e['total_cost']:.4g} s against {e['mc_cost_same_variance']:.4g} s for plain Monte Carlo")
    return lines


def format_report(name: str, result: dict[str, Any]) -> str:
    """The report as Markdown."""
    lines: list[str] = []
    for kind, content in sections(name, result):
        if kind == "h1":
            lines += [f"# {content}", ""]
        elif kind == "h2":
            lines += [f"## {content}", ""]
        elif kind == "p":
            lines += [content, ""]
        else:
            headers, rows = content
            lines += ["| " + " | ".join(headers) + " |", "|" + "---|" * len(headers)]
            lines += ["| " + " | ".join(r) + " |" for r in rows]
            lines.append("")
    return "\n".join(lines)


def format_html(name: str, result: dict[str, Any]) -> str:
    """The report as one self-contained HTML page (the study report's stylesheet and tables)."""
    from uqdrill.report.markup import CSS, esc, table

    body = []
    for kind, content in sections(name, result):
        if kind in ("h1", "h2"):
            body.append(f"<{kind}>{esc(content)}</{kind}>")
        elif kind == "p":
            body.append(f"<p>{esc(content)}</p>")
        else:
            headers, rows = content
            body.append(table(headers, [[esc(c) for c in r] for r in rows]))
    return (f"<!DOCTYPE html><html lang=\"en\"><head><meta charset=\"utf-8\"><title>{esc(name)}</title>"
            f"<style>{CSS}</style></head><body>{''.join(body)}</body></html>\n")


def write_report(mf, d: Path, result: dict[str, Any]) -> Path:
    """report.md and report.html in the folder ``d``; returns the Markdown's path."""
    path = Path(d) / "report.md"
    path.write_text(format_report(mf.name, result))
    (Path(d) / "report.html").write_text(format_html(mf.name, result))
    return path


# ----------------------------------------------------------------- a folder read without its study
def is_multifidelity_folder(path: str | Path) -> bool:
    """A folder written by a multifidelity study (``results/<name>.mf``): its stores and its JSON files."""
    p = Path(path)
    return p.is_dir() and (p / f"{HIGH}.zarr").is_dir() and not (p / "zarr.json").exists() and not (p / ".zgroup").exists()


def phase(path: str | Path) -> str:
    """``pilot`` (no allocation yet), ``allocation`` (allocated, estimates not written) or ``estimated``."""
    p = Path(path)
    if not (p / ALLOCATION_FILE).exists():
        return "pilot"
    return "estimated" if (p / ESTIMATES_FILE).exists() else "allocation"


def report_folder(path: str | Path, out: str | Path | None = None) -> dict[str, Any]:
    """Write report.md and report.html of the multifidelity folder ``path`` (into ``out``, default the folder)
    from its estimates.json; returns {"markdown": path, "html": path, "result": the estimates}."""
    p = Path(path)
    if phase(p) != "estimated":
        raise ValueError(f"{p}: the multifidelity study has no estimates yet (its {phase(p)} phase is not finished): "
                         f"run `uqdrill run STUDY.py` again to finish it")
    name = p.name[: -len(".mf")] if p.name.endswith(".mf") else p.name
    try:
        result = json.loads((p / ESTIMATES_FILE).read_text())
        md_text, html_text = format_report(name, result), format_html(name, result)
    except (ValueError, KeyError, TypeError, IndexError, AttributeError) as exc:
        raise ValueError(f"{p / ESTIMATES_FILE}: not the estimates of a multifidelity study ({type(exc).__name__}: "
                         f"{exc}); run `uqdrill run STUDY.py` again to write them") from None
    o = Path(out) if out is not None else p
    o.mkdir(parents=True, exist_ok=True)
    md, page = o / "report.md", o / "report.html"
    md.write_text(md_text)
    page.write_text(html_text)
    return {"markdown": md, "html": page, "result": result}
