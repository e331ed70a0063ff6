"""The packaged reference window check of the shipped drillstring model (issue 18).

Runs ``uqdrill window studies/quick.py`` with the settings below and writes

* ``uqdrill/report/data/window_reference.json``: the check without its running curves, packaged with
  uqdrill, so that ``uqdrill report`` states the window warning of a study that has no check of its own
  (uqdrill.report.window gives the match rule);
* ``docs/figures/window_quick.png`` and ``benchmarks/reference/window_quick.csv``: its figure and table;
* the section "Measured: the quick and sensitivity windows" of docs/time-averages.md.

Settings: the quick study as shipped (enoc2014, 40 elements, its alpha_BR / mu_FS distribution), the
median point and 2 random points, 4 twins each, [0, 30] s; judged windows [0.5, 2] s (quick),
[1.5, 3] s (sensitivity, robust_rop, model_uncertainty) and [1, 5] s (bit_rock_uncertainty,
friction_stiffness). About 12 runs of 30 s at 40 elements: a few minutes on 2 cores.

    MPLBACKEND=Agg python benchmarks/window_reference.py [--workers 2]
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
REFERENCE = ROOT / "uqdrill" / "report" / "data" / "window_reference.json"
T_END, TWINS, SAMPLES = 30.0, 4, 2
WINDOWS = [(1.5, 3.0), (1.0, 5.0)]


def doc_table(res, title_windows) -> list[str]:
    """Markdown rows: per quantity the spin-up, long mean, noise, needed window and the bias of each window."""
    head = ("| quantity | spin-up [s] | long-window mean | within se | twin sd | needed window [s] | "
            + " | ".join(f"bias of [{a:g}, {b:g}] s" for a, b in title_windows) + " |")
    lines = [head, "|" + "---|" * (6 + len(title_windows))]
    for r in res["quantities"]:
        bias = " | ".join(f"{100 * w['rel_bias']:+.2f} % ± {100 * w['rel_se']:.2f}{' **fails**' if w['fails'] else ''}"
                          for w in r["windows"])
        lines.append(f"| {r['quantity']} | {r['spin_up']:.2f} | {r['long_mean']:.4g} {r['units']} | "
                     f"{100 * r['long_rel_se']:.2f} % | {100 * r['long_twin_rel_sd']:.2f} % | "
                     f"{r['required_window']:.3g} | {bias} |")
    return lines


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--workers", type=int, default=2)
    a = ap.parse_args(argv)
    from uqdrill.provenance import update_markdown_section
    from uqdrill.report.summary import clean_json
    from uqdrill.study import load_study
    from uqdrill.study.window import check_window, figure, format_table

    study = load_study(str(ROOT / "studies" / "quick.py"))
    res = check_window(study, t_end=T_END, twins=TWINS, samples=SAMPLES, windows=WINDOWS, workers=a.workers)
    print(format_table(res))
    doc = clean_json(res.to_dict())
    doc["settings"]["script"] = "benchmarks/window_reference.py"
    REFERENCE.parent.mkdir(parents=True, exist_ok=True)
    REFERENCE.write_text(json.dumps(doc, indent=1))
    figure(res, ROOT / "docs" / "figures" / "window_quick.png")
    import pandas as pd

    pd.DataFrame([{"quantity": r["quantity"], "spin_up_s": r["spin_up"], "long_mean": r["long_mean"],
                   "long_rel_se": r["long_rel_se"], "long_twin_rel_sd": r["long_twin_rel_sd"],
                   "required_window_s": r["required_window"],
                   **{f"rel_bias_{w['window'][0]:g}_{w['window'][1]:g}": w["rel_bias"] for w in r["windows"]},
                   **{f"rel_se_{w['window'][0]:g}_{w['window'][1]:g}": w["rel_se"] for w in r["windows"]}}
                  for r in doc["quantities"]]).to_csv(ROOT / "benchmarks" / "reference" / "window_quick.csv", index=False)
    s, rec = doc["settings"], doc["recommended"]
    body = [
        f"Run of `benchmarks/window_reference.py` on {s['date'][:10]} ({s['machine']}; the machine shared with other "
        f"jobs): studies/quick.py as shipped ({s['n_elements']} elements, enoc2014), pilot = the median point and "
        f"{s['samples']} random points of its distribution x {s['twins']} twins, [0, {s['t_end']:g}] s; "
        f"{s['wall_seconds'] / 60:.1f} min wall, {s['cpu_seconds_per_run']:.1f} s per run. Its JSON is packaged as "
        "`uqdrill/report/data/window_reference.json` (the reference the report uses, below); table also in "
        "`benchmarks/reference/window_quick.csv`.",
        "",
        "Points: " + "; ".join(f"{p['label']}: " + ", ".join(f"{k} = {v:.4g}" for k, v in p["values"].items())
                               for p in doc["points"]) + ".",
        "",
        *doc_table(doc, s["windows"]),
        "",
        f"Bias: relative to the long-window mean of each quantity (from the largest spin-up to {s['t_end']:g} s), mean "
        "over the points ± its standard error from the twins; **fails**: beyond the tolerance (1 % rop and "
        "mean_weight_on_bit, 3 % otherwise) with an interval that excludes 0. Recommended window: "
        f"[{rec['start']:.2f}, {rec['end']:.2f}] s" + ("" if rec["within_run"] else " (beyond the pilot's run: not verified)")
        + ".",
        "",
        "![window check of studies/quick.py](figures/window_quick.png)",
    ]
    update_markdown_section(ROOT / "docs" / "time-averages.md", "Measured: the quick and sensitivity windows",
                            "\n".join(body))
    return doc


if __name__ == "__main__":
    main()
