"""How well does the lumped axial-torsional model follow the finite-element drillstring? Correlation and cost.

16 input samples of the distribution of studies/quick.py (alpha_BR ~ Gamma, mean 180 s/m, CoV 10 %;
mu_FS ~ U(2.5e-4, 7.5e-4)), or with --study sensitivity of studies/sensitivity.py (seven inputs), drawn
with the study's chaospy joint distribution (rule "random", seed 2014); on each
the FE model `DrillstringModel` (100 elements, the rest of the settings as the defaults) and the lumped
model `LumpedDrillstringModel` (1, 2 and 4 segments of lumped masses, and 1 segment with the masses
of the first-mode equivalence, "1fm") over the same window. Per quantity: the Pearson
correlation of FE and lumped over the 16 samples (Fisher-z 95 % interval and a percentile bootstrap, 2000
resamples), the mean of each model, and the CPU time per realisation (time.process_time; the lumped
model's one-time compilation left out, the FE model's reduced basis built before the timing). The FE
model's trajectory noise: 4 twins (mu_FS x (1 + 1e-9)) of the first samples, and the correlation ceiling
sqrt(1 - noise share) it sets.

    nice -n 10 python benchmarks/lumped_correlation.py                  # window [1.5, 5] s
    nice -n 10 python benchmarks/lumped_correlation.py --settled        # also [13.45, 33.85] s (~4 min more)
    nice -n 10 python benchmarks/lumped_correlation.py --study sensitivity --settled
    python benchmarks/lumped_correlation.py --reuse                     # lumped only, the FE runs of the JSON

Results: benchmarks/reference/lumped_correlation[_sensitivity].json; the section "Lumped model:
correlation with the FE model" (" (sensitivity inputs)") of docs/multifidelity.md.
"""

from __future__ import annotations

import argparse
import json
import math
import runpy
import subprocess
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
STUDIES = ("quick", "sensitivity")
N_SAMPLES, SEED, N_ELEMENTS = 16, 2014, 100
WINDOWS = {"short": (1.5, 5.0), "settled": (13.45, 33.85)}
#: the lumped variants: name -> (segments, masses)
VARIANTS = {"1": (1, "lumped"), "2": (2, "lumped"), "4": (4, "lumped"), "1fm": (1, "first_mode")}
SEGMENTS = tuple(VARIANTS)
N_TWINS = 4  # FE twins (mu_fs x (1 + 1e-9)) of the first samples: the trajectory noise of each quantity
QOIS = ("rop", "mean_weight_on_bit", "mean_torque_on_bit", "stick_slip_severity", "bit_speed_cov",
        "stick_fraction", "efficiency", "axial_efficiency")


def out_path(study: str) -> Path:
    return ROOT / "benchmarks" / "reference" / ("lumped_correlation.json" if study == "quick"
                                                else f"lumped_correlation_{study}.json")


def samples(study_name: str = "quick") -> list[dict]:
    study = runpy.run_path(str(ROOT / "studies" / f"{study_name}.py"))["study"]
    names = list(study.random)
    np.random.seed(SEED)
    x = np.atleast_2d(study.joint.sample(N_SAMPLES, rule="random"))
    return [{n: float(x[k, i]) for k, n in enumerate(names)} for i in range(N_SAMPLES)]


def run_fe(xs: list[dict], window) -> dict:
    from uqdrill import Parameters
    from uqdrill.physics.model import DrillstringModel

    tr, te = window
    model = DrillstringModel(Parameters.preset("enoc2014"), n_elements=N_ELEMENTS, t_end=te, transient=tr)
    model(xs[0])  # loads (or compiles) the kernel
    out, cpu = [], []
    for i, x in enumerate(xs):
        t0 = time.process_time()
        q = model(x)
        cpu.append(time.process_time() - t0)
        out.append({k: float(q[k]) for k in QOIS})
        print(f"  FE {i + 1}/{len(xs)}: {cpu[-1]:.2f} s CPU, rop {q['rop'] * 1e3:.4f} mm/s", flush=True)
    return {"qoi": out, "cpu": cpu}


def run_lumped(xs: list[dict], window, variant: str) -> dict:
    from uqdrill import Parameters
    from uqdrill.physics.lumped import LumpedDrillstringModel

    tr, te = window
    segments, masses = VARIANTS[variant]
    model = LumpedDrillstringModel(Parameters.preset("enoc2014"), segments=segments, masses=masses, t_end=te,
                                   transient=tr)
    model(xs[0])  # compiles the kernel once per process
    out, cpu = [], []
    for x in xs:
        t0 = time.process_time()
        q = model(x)
        cpu.append(time.process_time() - t0)
        out.append({k: float(q[k]) for k in QOIS})
    return {"qoi": out, "cpu": cpu}


def correlation(a: np.ndarray, b: np.ndarray, rng: np.random.Generator) -> dict:
    if np.ptp(a) == 0 or np.ptp(b) == 0:
        return {"r": float("nan"), "fisher": [float("nan")] * 2, "bootstrap": [float("nan")] * 2}
    r = float(np.corrcoef(a, b)[0, 1])
    z, s = math.atanh(max(min(r, 1 - 1e-15), -1 + 1e-15)), 1.0 / math.sqrt(a.size - 3)
    boot = []
    for _ in range(2000):
        i = rng.integers(0, a.size, a.size)
        if np.ptp(a[i]) > 0 and np.ptp(b[i]) > 0:
            boot.append(np.corrcoef(a[i], b[i])[0, 1])
    return {"r": r, "fisher": [math.tanh(z - 1.96 * s), math.tanh(z + 1.96 * s)],
            "bootstrap": [float(np.percentile(boot, 2.5)), float(np.percentile(boot, 97.5))]}


def table(res: dict, name: str) -> list[str]:
    tr, te = res["window"]
    fe = res["fe"]
    rng = np.random.default_rng(SEED)
    cpu_fe = float(np.median(fe["cpu"]))
    lines = [f"**Window [{tr:g}, {te:g}] s** (FE: {N_ELEMENTS} elements, the FE code of commit {res.get('fe_commit', '?')} "
             f"(twins: {res.get('twins_commit', '?')}), median {cpu_fe:.2f} s CPU per realisation; "
             "lumped: " + ", ".join(f"{s} {1e3 * np.median(res['lumped'][str(s)]['cpu']):.1f} ms"
                                    for s in SEGMENTS) + " CPU per realisation, cost ratio "
             + ", ".join(f"{cpu_fe / np.median(res['lumped'][str(s)]['cpu']):.0f}" for s in SEGMENTS) + ")", "",
             "| quantity | FE mean | FE noise share | r ceiling | " + " | ".join(
                 f"lumped {s} mean | r ({s}) [Fisher 95 %] [bootstrap 95 %]" for s in SEGMENTS) + " |",
             "|---|---|---|---|" + "---|---|" * len(SEGMENTS)]
    for q in QOIS:
        a = np.array([x[q] for x in fe["qoi"]])
        tw = np.array([x[q] for x in res["twins"]["qoi"]])
        noise = float(np.mean((tw - a[: tw.size]) ** 2) / 2)  # sd^2 of one realisation's trajectory noise
        share = noise / float(np.var(a, ddof=1)) if np.var(a) > 0 else float("nan")
        ceiling = math.sqrt(max(0.0, 1.0 - share)) if math.isfinite(share) else float("nan")
        row = f"| {q} | {a.mean():.4g} | {100 * share:.0f} % | {ceiling:.2f} |"
        for s in SEGMENTS:
            b = np.array([x[q] for x in res["lumped"][str(s)]["qoi"]])
            c = correlation(a, b, rng)
            row += (f" {b.mean():.4g} | {c['r']:.3f} [{c['fisher'][0]:.2f}, {c['fisher'][1]:.2f}] "
                    f"[{c['bootstrap'][0]:.2f}, {c['bootstrap'][1]:.2f}] |")
        lines.append(row)
    return lines


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--settled", action="store_true", help="also the settled window [13.45, 33.85] s")
    ap.add_argument("--reuse", action="store_true", help="reuse the FE runs of the JSON")
    ap.add_argument("--study", choices=STUDIES, default="quick", help="whose input distribution (studies/<name>.py)")
    args = ap.parse_args()
    xs = samples(args.study)
    OUT = out_path(args.study)
    old = json.loads(OUT.read_text()) if OUT.exists() else {}
    try:
        commit = subprocess.run(["git", "-C", str(ROOT), "rev-parse", "--short", "HEAD"], capture_output=True,
                                text=True, check=True).stdout.strip()
    except Exception:  # pragma: no cover - not a checkout
        commit = "?"
    results = {}
    for name in ("short", "settled") if args.settled else ("short",):
        window = WINDOWS[name]
        prev = old.get("windows", {}).get(name, {})
        r = {"window": window}
        for key, inputs in (("fe", xs), ("twins", [{**x, "mu_fs": x["mu_fs"] * (1 + 1e-9)} for x in xs[:N_TWINS]])):
            if args.reuse and key in prev:
                r[key], r[f"{key}_commit"] = prev[key], prev.get(f"{key}_commit", "?")
            else:
                print(f"window {name} {window}: {len(inputs)} FE runs ({key})", flush=True)
                r[key], r[f"{key}_commit"] = run_fe(inputs, window), commit
        r["lumped"] = {str(s): run_lumped(xs, window, s) for s in SEGMENTS}
        results[name] = r
    for name, r in old.get("windows", {}).items():
        results.setdefault(name, r)
    from uqdrill.provenance import machine, update_markdown_section

    OUT.parent.mkdir(parents=True, exist_ok=True)
    OUT.write_text(json.dumps({"samples": xs, "windows": results}, indent=1))
    lines = [f"Output of `benchmarks/lumped_correlation.py` (uqdrill at commit {commit}; with --reuse the FE runs "
             "are those of the JSON, made with the FE code of the commit named with each window), "
             f"{time.strftime('%Y-%m-%d', time.gmtime())}, {machine()}, one process at nice 10 on a machine shared "
             f"with other jobs (load {', '.join(f'{x:.1f}' for x in _load())}). {N_SAMPLES} inputs of "
             f"studies/{args.study}.py's distribution ({', '.join(xs[0])}; chaospy, rule random, seed {SEED}); the FE model "
             f"(`DrillstringModel`, {N_ELEMENTS} elements) and the lumped model "
             "(`uqdrill.physics.lumped.LumpedDrillstringModel`, docs/model.md) on the same inputs and window; its variants "
             "`1`, `2`, `4`: that many segments of lumped masses, `1fm`: one segment with the first-mode masses "
             "(`masses=\"first_mode\"`). r: "
             "Pearson correlation over the 16 pairs with its Fisher-z and percentile-bootstrap (2000 resamples) 95 % "
             "intervals; NaN when a model's quantity does not vary. FE noise share: the trajectory noise of one FE "
             f"realisation, from {N_TWINS} twins (mu_FS x (1 + 1e-9) on the first samples; mean of (twin - run)^2 / 2), "
             "over the variance of the 16 FE runs; r ceiling = sqrt(1 - share), the largest correlation a "
             "noise-free cheap model can reach (the inputs explain at most 1 - share of the FE variance; a share above "
             "100 % is the sampling error of 4 twins). CPU: time.process_time per realisation, "
             "median (the FE basis and the lumped compilation left out). Raw numbers: "
             f"benchmarks/reference/{OUT.name}.", ""]
    for name in ("short", "settled"):
        if name in results:
            lines += table(results[name], name) + [""]
    title = "Lumped model: correlation with the FE model" + ("" if args.study == "quick" else f" ({args.study} inputs)")
    update_markdown_section(ROOT / "docs" / "multifidelity.md", title,
                            "\n".join(lines).rstrip() + "\n")
    print("\n".join(lines))


def _load():
    try:
        import os
        return os.getloadavg()
    except OSError:  # pragma: no cover
        return (float("nan"),) * 3


if __name__ == "__main__":
    main()
