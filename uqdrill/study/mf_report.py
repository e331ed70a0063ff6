"""The report of a multifidelity study (``report.md`` in its folder): per quantity, the pilot's
correlations and costs per model, the allocation, the predicted and realised variance, the estimate and
its interval, and the cost against plain Monte Carlo for the same variance (docs/multifidelity.md)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

__all__ = ["write_report", "format_report"]


def _g(x: Any, digits: int = 4) -> str:
    try:
        return f"{float(x):.{digits}g}"
    except (TypeError, ValueError):
        return str(x)


def format_report(mf, result: dict[str, Any]) -> str:
    rec, est = result["allocation"], result["estimates"]
    models = rec["models"]
    lines = [f"# Multifidelity study {mf.name}", "",
             f"High-fidelity model: `{models[0]}`; cheaper models: " + ", ".join(f"`{m}`" for m in models[1:]) + ".",
             f"Pilot: {rec['pilot']} samples on every model, measured cost {_g(rec['pilot_cost'])} s.", "",
             "## Cost per sample (pilot)", "",
             "| model | cost the allocation used | measured wall time [s] |", "|---|---|---|"]
    measured = rec.get("measured_costs", rec["costs"])
    lines += [f"| {m} | {_g(c)} | {_g(w)} |" for m, c, w in zip(models, rec["costs"], measured)]
    lines += ["", f"## Allocation (quantity `{rec['quantity']}`, target {rec['target']})", "",
              "| estimator | models | samples | predicted variance | reduction vs plain MC | total cost [s] | fell back |",
              "|---|---|---|---|---|---|---|"]
    for name, a in rec["allocations"].items():
        mark = " (chosen)" if name == rec["chosen"] else ""
        lines.append(f"| {name}{mark} | {', '.join(models[c] for c in a['models'])} | "
                     f"{', '.join(str(n) for n in a['samples'])} | {_g(a['variance'])} | x{_g(a['variance_reduction'], 3)} | "
                     f"{_g(a['total_cost'])} | {a['reason'] if a['fell_back'] else 'no'} |")
    if "measured_cost" in result:
        mc = result["measured_cost"]
        lines += ["", "Measured wall time of all the runs (pilot included): " + ", ".join(
            f"{m} {_g(v)} s" for m, v in mc.items() if m != "total") + f"; total {_g(mc['total'])} s."]
    lines += ["", "## Estimates", "",
              "| quantity | estimate | 95 % interval | predicted variance | realised variance | pilot correlations with "
              f"{models[0]} | cost [s] | plain MC cost for the same variance [s] |", "|---|---|---|---|---|---|---|---|"]
    for q, e in est.items():
        iv = e["interval"]
        rho = ", ".join(f"{models[j]} {_g(r, 3)}" for j, r in enumerate(e["rho"]) if j)
        lines.append(f"| {q} | {_g(e['estimate'], 6)} | [{_g(iv.get('low'), 6)}, {_g(iv.get('high'), 6)}] | "
                     f"{_g(e['predicted_variance'])} | {_g(e['realised_variance'])} | {rho} | {_g(e['total_cost'])} | "
                     f"{_g(e['mc_cost_same_variance'])} |")
    lines += ["", "The interval is a bootstrap over the input samples of the realised estimator; the predicted variance "
              "is the pilot's. A quantity whose cheaper models do not correlate with the high-fidelity one gains "
              "nothing; the allocation then falls back to plain Monte Carlo (the `fell back` column)."]
    exc = {k: e for k, e in est.items() if "threshold" in e}
    if exc:
        lines += ["", "P(q > t) is the mean of the indicator 1{q > t}, with the same samples; each cheaper model's "
                  "indicator at its own threshold, its pilot quantile at the high-fidelity pilot's fraction below t "
                  "(chosen on the pilot, so the estimate stays unbiased). Thresholds: " + "; ".join(
                      f"{k}: " + ", ".join(f"{m} {_g(t, 6)}" for m, t in zip(models, e["thresholds"]))
                      for k, e in exc.items())
                  + ". Where the pilot's high-fidelity indicator does not vary (no exceedance in the pilot, or only "
                  "exceedances), the probability is the proportion of the high-fidelity estimation samples, "
                  "with its exact binomial interval."]
    lines.append("")
    return "\n".join(lines)


def write_report(mf, d: Path, result: dict[str, Any]) -> Path:
    path = Path(d) / "report.md"
    path.write_text(format_report(mf, result))
    return path
