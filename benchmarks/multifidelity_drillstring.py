"""Multifidelity estimates of the drillstring's means at the settled window, against plain Monte Carlo.

The inputs of studies/quick.py (alpha_BR, mu_FS) or of studies/sensitivity.py (seven inputs), rule
"random"; the high-fidelity model is the drillstring at 100 elements over [13.45, 33.85] s (the settled
window of the window check, docs/time-averages.md); the cheaper models are the nested window
[13.45, 20] s of the same run (free on the high-fidelity samples) and the lumped axial-torsional model
over the same window (docs/model.md); with the sensitivity inputs also the reduced basis with a
bending band of 5 Hz (10 Hz in the high-fidelity model). A pilot of 16 samples, then the allocation for a 95 % half-width
of 0.8 x 0.25 % of the mean of mean_weight_on_bit (--primary bit_speed_cov: 0.8 x 1 % of the
window-independent stick-slip measure; MFMC and ACV-MF both allocated, the lower predicted variance
run), then every quantity estimated from all the samples the stores hold, with its own weights.

For each quantity: the estimate, its bootstrap 95 % interval and half-width relative to the estimate,
the CPU spent (pilot included), and what plain Monte Carlo of the high-fidelity model needs for the same
interval (the variance of all the high-fidelity samples of the quantity, the measured cost of one high-fidelity sample); for
bit_speed_cov (the window-independent stick-slip measure, docs/time-averages.md) also the plain Monte
Carlo cost of a 1 % half-width.

    nice -n 10 python benchmarks/multifidelity_drillstring.py --inputs quick
    nice -n 10 python benchmarks/multifidelity_drillstring.py --inputs sensitivity
    nice -n 10 python benchmarks/multifidelity_drillstring.py --inputs sensitivity --primary bit_speed_cov
    nice -n 10 python benchmarks/multifidelity_drillstring.py --inputs sensitivity --primary bit_speed_cov --alone

With --alone the study has its own folder, results/mf_<inputs>_<primary>.mf/, and its own pilot: the
allocation for that quantity's target alone, not grown from another's stores.

Results: results/mf_<inputs>.mf/ (stores, allocation.json, estimates.json, report.md; resumable: the
same command continues a killed run) and the section "Drillstring: multifidelity against plain Monte
Carlo (<inputs> inputs)" of docs/multifidelity.md.
"""

from __future__ import annotations

import argparse
import datetime
import math
import runpy
import subprocess
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
SIMULATION = {"n_elements": 100, "t_end": 33.85, "transient": 13.45}
QUANTITIES = ["mean_weight_on_bit", "bit_speed_cov", "mean_torque_on_bit", "stick_slip_severity", "rop"]
TARGETS = {"mean_weight_on_bit": 0.0025, "bit_speed_cov": 0.01}
#: the allocation aims at this fraction of the target half-width, so that the realised interval stays within
#: the target although the variances come from a 16-sample pilot
ALLOCATION_MARGIN = 0.8
_SHORT_LUMPED = {"short": {"stop": 20.0}, "lumped": {"model": "lumped"}}
#: the cheaper models; with the sensitivity inputs also the reduced basis with a bending band of 5 Hz
#: (the high-fidelity model keeps 10 Hz), to measure its correlation and cost
FIDELITIES = {"quick": _SHORT_LUMPED,
              "sensitivity": {**_SHORT_LUMPED, "band5": {"simulation": {"bands": {"bending_hz": 5.0}}}}}


def make(inputs: str, primary: str = "mean_weight_on_bit", alone: bool = False):
    from uqdrill.study import MultifidelityStudy

    src = runpy.run_path(str(ROOT / "studies" / f"{inputs}.py"))["study"]
    name = f"mf_{inputs}_{primary}" if alone else f"mf_{inputs}"
    high = src.replace(name=name, rule="random", sensitivity=None, n_replicates=None, series=None,
                       qois=QUANTITIES, simulation=SIMULATION, n_samples=1,
                       description=f"multifidelity benchmark, the inputs of studies/{inputs}.py")
    quantities = [primary, *(q for q in QUANTITIES if q != primary)]
    return MultifidelityStudy(high, fidelities=FIDELITIES[inputs], quantities=quantities, pilot=16,
                              half_width=ALLOCATION_MARGIN * TARGETS[primary], method="best")


def table(mf, res) -> str:
    from uqdrill.provenance import machine

    rec, est = res["allocation"], res["estimates"]
    models = rec["models"]
    commit = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=ROOT, capture_output=True, text=True).stdout.strip()
    w0 = rec["measured_costs"][0]
    a = rec["allocations"][rec["chosen"]]
    lines = [f"Output of `benchmarks/multifidelity_drillstring.py` (uqdrill at commit {commit}), "
             f"{datetime.date.today().isoformat()}, {machine()}, load {_load()}. High fidelity: 100 elements, "
             f"window [13.45, 33.85] s; cheaper models: `short` (the nested window [13.45, 20] s), `lumped`"
             + (", `band5` (the reduced basis of bending modes up to 5 Hz instead of 10 Hz)" if "band5" in models else "")
             + ". "
             f"Measured cost per sample: " + ", ".join(f"{m} {c:.3g} s" for m, c in zip(models, rec["measured_costs"]))
             + f"; pilot {rec['pilot']} samples, {rec['pilot_cost']:.0f} s.", "",
             "| estimator | models | samples | predicted variance reduction (pilot counted) | fell back |",
             "|---|---|---|---|---|"]
    for name, b in rec["allocations"].items():
        lines.append(f"| {name}{' (run)' if name == rec['chosen'] else ''} | {', '.join(models[c] for c in b['models'])} | "
                     f"{', '.join(map(str, b['samples']))} | x{b['variance_reduction']:.3g} | "
                     f"{b['reason'] if b['fell_back'] else 'no'} |")
    spent = res["measured_cost"]["total"]
    counts, medians = held_samples(mf)
    equiv = sum(n * c for n, c in zip(counts, medians))
    mc_unit = medians[0] / w0  # plain Monte Carlo's cost at the median high-fidelity sample, not the pilot's
    lines += ["", f"Measured CPU of all the runs, pilot included: {spent:.0f} s ("
              + ", ".join(f"{m} {v:.0f} s" for m, v in res["measured_cost"].items() if m != "total") + "). "
              "At the median cost per sample of all the runs (" + ", ".join(
                  f"{m} {c:.3g} s" for m, c in zip(models, medians) if not mf.nested(m)) + f"): {equiv:.0f} s for "
              + ", ".join(f"{m} {n}" for m, n in zip(models, counts)) + " samples (a nested window's only those "
              "of its own store)."]
    lines += ["", f"| quantity | estimate | 95 % interval | half-width / estimate | pilot r with {', '.join(models[1:])} | CPU spent [s] "
              "| plain MC CPU for the same interval [s] | ratio | ratio at the median costs | target | "
              "plain MC CPU for the target [s] |",
              "|---|---|---|---|---|---|---|---|---|---|---|"]
    for q, e in est.items():
        iv = e["interval"]
        hw = (iv["high"] - iv["low"]) / 2.0 / abs(e["estimate"])
        mc = e["mc_cost_same_variance"]
        t = TARGETS.get(q)
        mc_t = (e["variance_high"] * (1.959964 / (t * abs(e["estimate"]))) ** 2 * w0) if t else math.nan
        lines.append(f"| {q} | {e['estimate']:.6g} | [{iv['low']:.6g}, {iv['high']:.6g}] | {100 * hw:.3g} % | "
                     f"{', '.join(f'{r:.3f}' for r in e['rho'][1:])} | {spent:.0f} | {mc:.0f} | "
                     f"{spent / mc:.3g} | {equiv / (mc * mc_unit):.3g} | {'' if t is None else f'{100 * t:g} %'} | "
                     f"{'' if t is None else f'{mc_t:.0f}'} |")
    lines += ["", "Predicted from the same pilot, an allocation made for each target quantity alone (`allocate` with its "
              "own pilot covariance, the measured costs as the run's, the pilot counted; not run):", "",
              "| quantity | target | estimator | samples | predicted CPU [s] | plain MC CPU for the target [s] | ratio |",
              "|---|---|---|---|---|---|---|"]
    for q, t in TARGETS.items():
        p = predicted(mf, q, t)
        lines.append(f"| {q} | {100 * t:g} % | {p['method']}{' (fell back)' if p['fell_back'] else ''} | "
                     f"{', '.join(f'{models[c]} {n}' for c, n in zip(p['models'], p['samples']))} | "
                     f"{p['total_cost']:.0f} | {p['mc_cost']:.0f} | {p['total_cost'] / p['mc_cost']:.3g} |")
    lines += ["", "The measured CPU is the wall time each realisation recorded (one single-threaded worker per core); "
              "on a machine whose load changes during the run it moves with the load, while plain Monte Carlo's is "
              "the pilot's cost per sample. The ratio at the median costs prices every sample of every model, and "
              "plain Monte Carlo's, at the median wall time of all that model's samples: one cost model for both, "
              "less exposed to the load of the pilot alone."]
    lines += ["", f"Run: {rec['chosen']} with {', '.join(f'{models[c]} {n}' for c, n in zip(a['models'], a['samples']))} "
              "samples beyond the pilot. The ratio is the CPU spent (measured) over plain Monte Carlo's for the interval "
              "reached (below 1: the multifidelity estimate is cheaper). The allocation aims at "
              f"{ALLOCATION_MARGIN:g} x the target half-width of {rec['quantity']} (a margin for the pilot's "
              "estimation error); with both targets run, the stores hold the larger of the two allocations and "
              "every estimate uses all their samples. A quantity the allocation was not made for reaches "
              "the interval these samples give it."]
    return "\n".join(lines)


def _load() -> str:
    from uqdrill.provenance import load_average

    v = load_average()
    return "unknown" if v is None else f"{v:.2f}"


def held_samples(mf) -> tuple[list[int], list[float]]:
    """The samples each model's store holds (a nested window: those of its own store, beyond the
    high-fidelity samples that give it for free), and the median wall time per sample over all of them
    (a nested window: the high-fidelity median scaled by its share of the run, as the allocation does)."""
    import numpy as np

    from uqdrill.study.mf_estimates import Columns

    cols = Columns(ROOT / "results" / f"{mf.name}.mf")
    counts = [cols.size(m) if cols.exists(m) else 0 for m in mf.models]
    med = {m: float(np.nanmedian(cols.wall_time(m))) for m in mf.models if not mf.nested(m)}
    t_end = SIMULATION["t_end"]
    medians = [med["high"] * mf.nested_windows[m] / t_end if mf.nested(m) else med[m] for m in mf.models]
    return counts, medians


def predicted(mf, quantity: str, target: float) -> dict:
    """The allocation for ``quantity``'s own target from the pilot of the run (both nested estimators, the
    lower predicted variance), and what plain Monte Carlo of the high-fidelity model needs for it."""
    import numpy as np

    from uqdrill.stats import multifidelity as mfs
    from uqdrill.study import multifidelity as mfm

    d = ROOT / "results" / f"{mf.name}.mf"
    outputs, costs, pilot_cost = mfm.pilot(mf, d)
    y = outputs[quantity]
    hw = target * abs(float(np.mean(y[:, 0])))
    best = min((mfs.allocate(y, mfm._hf_costs(mf, costs), method=m, pilot_cost=pilot_cost, half_width=hw)
                for m in mfm.NESTED_METHODS), key=lambda a: a.total_cost)
    mc = float(np.var(y[:, 0], ddof=1)) * (1.959964 / hw) ** 2 * float(costs[0])
    return {"method": best.method, "fell_back": best.fell_back, "models": list(best.models),
            "samples": list(best.samples), "total_cost": best.total_cost, "mc_cost": mc}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--inputs", choices=["quick", "sensitivity"], default="quick")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--primary", choices=list(TARGETS), default="mean_weight_on_bit",
                    help="the quantity the allocation is made for (its target: 0.25 %% for mean_weight_on_bit, "
                         "1 %% for bit_speed_cov); run again with the other to grow the same stores for it")
    ap.add_argument("--alone", action="store_true",
                    help="a folder of its own for the --primary quantity (its own pilot and allocation) instead of "
                         "growing the stores of the other target")
    ap.add_argument("--no-docs", action="store_true")
    ap.add_argument("--accept-code-change", action="store_true",
                    help="continue stores made by other code (recorded in their run history)")
    args = ap.parse_args()
    from uqdrill.provenance import update_markdown_section
    from uqdrill.study import run_multifidelity

    mf = make(args.inputs, args.primary, args.alone)
    res = run_multifidelity(mf, ROOT / "results" / f"{mf.name}.mf", workers=args.workers,
                            accept_code_change=args.accept_code_change,
                            echo=lambda m: print(m, flush=True))
    text = table(mf, res)
    print(text)
    if not args.no_docs:
        update_markdown_section(ROOT / "docs" / "multifidelity.md",
                                f"Drillstring: multifidelity against plain Monte Carlo ({args.inputs} inputs"
                                + (f", allocated for {args.primary} alone)" if args.alone else ")"), text)


if __name__ == "__main__":
    main()
