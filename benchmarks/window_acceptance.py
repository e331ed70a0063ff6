"""Acceptance of the window check on the drillstring (issue 18, item 1): does the recommended window
give the time averages of a 40 s run taken after its spin-up?

studies/quick.py's distribution at 100 elements: the median point and one random point of the pilot
("sample 1": alpha_BR 158 s/m, mu_FS 2.53e-4, 1.2 sd and 0.99 half-ranges from the median) x 8 twins,
[0, 40] s. ``check_window`` gives the recommended window [spin-up, spin-up + needed window]; that window
is then judged against each quantity's long window [its spin-up, 40] s with the same estimator as any
study window (twin-mean relative difference, t(7) interval per point). Accepted when the difference is
within 1 % (rop, mean_weight_on_bit) and 3 % (axial_efficiency, shock_rate, mean_impact_speed,
bit_speed_cov) at both points. Also judged: the windows [0.5, 2] s and [1.5, 3] s at 100 elements.

Writes the section "Measured: acceptance on the drillstring" of docs/time-averages.md, the figure
docs/figures/window_acceptance.png and benchmarks/reference/window_acceptance.json. About 16 runs of
40 s at 100 elements (20 s each on one core): 3-6 minutes on 2 cores.

    MPLBACKEND=Agg python benchmarks/window_acceptance.py [--workers 2]
    python benchmarks/window_acceptance.py --from-json    # the docs section again from the stored output
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
T_END, TWINS, SAMPLES, N_ELEMENTS = 40.0, 8, 1, 100
QUANTITIES = ["rop", "mean_weight_on_bit", "axial_efficiency", "shock_rate", "mean_impact_speed", "bit_speed_cov"]
EXTRA = [(1.5, 3.0)]
OUT = ROOT / "benchmarks" / "reference" / "window_acceptance.json"


def run(workers: int) -> dict:
    """Run the pilot and judge the recommended window; the output document (also written as JSON)."""
    from uqdrill.report.summary import clean_json
    from uqdrill.stats.windowcheck import analyse
    from uqdrill.study import load_study
    from uqdrill.study.window import QUANTITIES as Q
    from uqdrill.study.window import check_window, figure, format_table

    study = load_study(str(ROOT / "studies" / "quick.py"))
    res = check_window(study, t_end=T_END, twins=TWINS, samples=SAMPLES, qois=QUANTITIES, n_elements=N_ELEMENTS,
                       windows=EXTRA, workers=workers, keep_series=True)
    print(format_table(res))
    rec = res.recommended
    win = (rec["start"], min(rec["end"], T_END))
    acc = analyse(res.series, res.settings["dt"], [Q[q] for q in QUANTITIES], [win])
    rows = []
    for q in QUANTITIES:
        r, w = acc.row(q), acc.row(q)["windows"][0]
        tol = w["tolerance"]
        by = [(rel, se) for rel, se in zip(w["rel_bias_by_point"], w["rel_se_by_point"])]
        rows.append({"quantity": q, "tolerance": tol, "long_window": r["long_window"], "by_point": by,
                     "accepted": bool(all(abs(rel) <= tol for rel, _ in by)),
                     "long_mean_by_point": r["long_mean_by_point"], "window_mean": w["short_mean"]})
    out = {"settings": clean_json(res.settings), "points": res.points, "recommended": rec, "judged_window": list(win),
           "acceptance": rows, "check": clean_json(res.to_dict())}
    OUT.write_text(json.dumps(clean_json(out), indent=1))
    figure(res, ROOT / "docs" / "figures" / "window_acceptance.png")
    return out


def write_docs(out: dict) -> None:
    """The section "Measured: acceptance on the drillstring" of docs/time-averages.md from the output."""
    from uqdrill.provenance import update_markdown_section
    from uqdrill.stats.windowcheck import WindowCheck
    from uqdrill.study.window import format_table

    c = out["check"]
    res = WindowCheck(c["quantities"], c["recommended"], c["settings"], c["points"])
    s, rec, rows = out["settings"], out["recommended"], out["acceptance"]
    labels = [p["label"] for p in out["points"]]
    vals = "; ".join(f"{p['label']}: " + ", ".join(f"{k} = {v:.4g}" for k, v in p["values"].items()) for p in out["points"])
    lines = [
        f"Run of `benchmarks/window_acceptance.py` on {s['date'][:10]} ({s['machine']}; shared with other jobs): "
        f"studies/quick.py's distribution at {s['n_elements']} elements, points {vals}; {s['twins']} twins each, "
        f"[0, {s['t_end']:g}] s; {s['wall_seconds'] / 60:.1f} min wall, {s['cpu_seconds_per_run']:.1f} s per run. "
        "Output: `benchmarks/reference/window_acceptance.json`.",
        "",
        f"Recommended window: [{rec['start']:.2f}, {rec['end']:.2f}] s (spin-up {rec['start']:.2f} s, the largest "
        f"of the quantities'; needed length {rec['length']:.3g} s, the largest)"
        + ("" if rec["within_run"] else f", cut to {T_END:g} s") + ". Its averages against the long window "
        f"[{rec['start']:.2f}, {T_END:g}] s (the 40 s run after its spin-up), relative difference of the twin "
        "means ± its standard error from the twins, at each point:",
        "",
        "| quantity | tolerance | long window [s] | " + " | ".join(labels) + " | accepted |",
        "|---|---|---|" + "---|" * len(labels) + "---|",
    ]
    for r in rows:
        lines.append(f"| {r['quantity']} | {100 * r['tolerance']:g} % | [{r['long_window'][0]:.2f}, {r['long_window'][1]:g}] | "
                     + " | ".join(f"{100 * rel:+.3f} % ± {100 * se:.3f}" for rel, se in r["by_point"])
                     + f" | {'yes' if r['accepted'] else '**no**'} |")
    lines += ["", "The recommended window overlaps the long one (it is its first "
              f"{(rec['end'] - rec['start']) / (T_END - rec['start']):.0%}), so the differences are smaller than "
              "those of two independent windows; the check is that the recommended window carries no bias left by "
              "the spin-up and no trajectory noise beyond the tolerance.", "",
              "The same pilot, the check of item 1 (spin-up, long-window mean, within-trajectory se and twin sd "
              "relative to the mean, needed window, bias of the study windows):", "", "```", format_table(res), "```"]
    for r in res.rows:
        lines.append(f"* {r['quantity']}: bias of " + ", ".join(
            f"[{w['window'][0]:g}, {w['window'][1]:g}] s {100 * w['rel_bias']:+.2f} % ± {100 * w['rel_se']:.2f}"
            for w in r["windows"]) + f" against [{r['long_window'][0]:.2f}, {r['long_window'][1]:g}] s")
    lines += ["", "![window check at 100 elements](figures/window_acceptance.png)"]
    update_markdown_section(ROOT / "docs" / "time-averages.md", "Measured: acceptance on the drillstring", "\n".join(lines))


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--from-json", action="store_true", help=f"rewrite the docs section from {OUT.name} (no run)")
    a = ap.parse_args(argv)
    out = json.loads(OUT.read_text()) if a.from_json else run(a.workers)
    write_docs(out)
    print(json.dumps(out["acceptance"], indent=1))
    return out


if __name__ == "__main__":
    main()
