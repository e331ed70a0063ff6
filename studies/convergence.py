"""Are ROP and shock statistics properties of the drillstring, or of the mesh, the basis and the step?

    python studies/convergence.py                 # every case (~15 min on 2 cores), then docs
    python studies/convergence.py --from-json     # rewrite the docs section from the last run
    python studies/convergence.py --only mesh     # one group: mesh band step episode scheme startup paper

Runs the paper's string (ENOC 2014 Table 1, default settings unless a case changes one) and
measures ROP, impact episodes (n_shocks), their rate, the mean impact speed, node entries, the
energy-balance residual, steps and time:

* mesh: 100 / 250 / 500 / 1000 elements (5 s);
* band: bending band of the basis 10 / 20 / 40 Hz (500 elements, 5 s);
* step: nominal step 2.5 / 1.25 ms (500 elements, 5 s);
* episode: separation length 1 / 1.5 / 2 m x release indentation 0.1 / 0.5 / 2 mm (250 elements, 5 s);
* scheme: the wall scheme before and after the energy audit, and the static axial correction
  (250 elements, 5 s);
* startup: minimum bit velocity over the first 0.1 s for start-up steps 25 / 12.5 / 6.25 us;
* paper: the paper's 20 s run, energy-consistent and with the trapezoidal wall of before.

Writes results/convergence/convergence.json and the section "Convergence in mesh, basis and step"
of docs/validation.md (every number from the run, with its acceptance checks).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

import uqdrill
from uqdrill.physics.integrate.solver import BEFORE_AUDIT, SolverSettings
from uqdrill.provenance import load_average, machine, update_markdown_section
from uqdrill.physics.rom import Bands
from uqdrill.physics.simulation import simulate

ROOT = Path(__file__).resolve().parents[1]
OUT = ROOT / "results" / "convergence"
DOC = ROOT / "docs" / "validation.md"
SECTION = "Convergence in mesh, basis and step"
GROUPS = ("mesh", "band", "step", "episode", "scheme", "startup", "paper")


def run_case(name, *, n_elements=500, t_end=5.0, solver=None, bands=None, **kw) -> dict:
    p = uqdrill.Parameters.preset("enoc2014")
    t0, c0 = time.perf_counter(), time.process_time()
    ds = simulate(p, t_end=t_end, n_elements=n_elements, solver=SolverSettings(**(solver or {})),
                  bands=Bands(**(bands or {})), snapshot_times=[], progress=False, **kw)
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    st = json.loads(ds.attrs["solver_stats"])
    et = ds.episode_time.values

    def rate(a, b):
        return float(((et >= a) & (et < b)).sum() / (b - a)) if t_end >= b else None

    t = ds.time.values
    r = {
        "case": name, "n_elements": n_elements, "t_end": t_end, "solver": solver or {}, "bands": bands or {}, **kw,
        "basis_size": int(ds.attrs["basis_size"]),
        "rop_mm_s": float(ds.rop) * 1e3,
        "n_shocks": int(ds.n_shocks),
        "n_node_entries": int(ds.n_node_entries),
        "mean_impact_speed": float(ds.mean_impact_speed),
        "max_impact_speed": float(ds.max_impact_speed),
        "energy_error_J": float(ds.energy_error),
        "work_imposed_J": float(ds.work_imposed[-1]),
        "min_bit_velocity_0_0p1_mm_s": float(ds.bit_velocity.values[t <= 0.1].min()) * 1e3,
        "rate_5_10": rate(5, 10), "rate_15_20": rate(15, 20),
        "steps": st["steps"], "iterations": st["iterations"],
        "kernel_s": st["wall_time"], "wall_s": wall, "cpu_s": cpu,
        "lag_mm": float(ds.bit_lag[-1]) * 1e3, "compression_mm": float(ds.lag_compression[-1]) * 1e3,
        "shortening_mm": float(ds.lag_shortening[-1]) * 1e3,
        "mean_axial_force_spread": float(ds.mean_axial_force.std() / abs(ds.mean_axial_force.mean())),
        "reaction_over_wob": float(ds.reaction_force.mean() / ds.weight_on_bit.mean()),
    }
    print(json.dumps({k: (round(v, 5) if isinstance(v, float) else v) for k, v in r.items()}), flush=True)
    return r


def cases(groups):
    if "mesh" in groups:
        for n in (100, 250, 500, 1000):
            yield "mesh", dict(name=f"{n} elements", n_elements=n)
    if "band" in groups:
        for hz in (10.0, 20.0, 40.0):
            yield "band", dict(name=f"bending band {hz:g} Hz", bands={"bending_hz": hz})
    if "step" in groups:
        for dt in (2.5e-3, 1.25e-3):
            yield "step", dict(name=f"dt {dt * 1e3:g} ms", solver={"dt": dt})
    if "episode" in groups:
        for sep in (1.0, 1.5, 2.0):
            for rel in (1e-4, 5e-4, 2e-3):
                yield "episode", dict(name=f"separation {sep:g} m, release {rel * 1e3:g} mm", n_elements=250,
                                      shock_separation=sep, shock_release=rel)
    if "scheme" in groups:
        yield "scheme", dict(name="trapezoidal wall (before the audit)", n_elements=250,
                             solver=BEFORE_AUDIT, bands={"static_correction": False})
        yield "scheme", dict(name="trapezoidal wall, release refined", n_elements=250,
                             solver={**BEFORE_AUDIT, "refine_release": True}, bands={"static_correction": False})
        yield "scheme", dict(name="discrete-gradient wall, no static correction", n_elements=250,
                             bands={"static_correction": False})
        yield "scheme", dict(name="discrete-gradient wall + static correction (default)", n_elements=250)
    if "startup" in groups:
        yield "startup", dict(name="start-up off (2.5 ms steps from t = 0)", t_end=0.1, solver={"t_startup": 0.0},
                              output_interval=1e-4)
        for dts in (2.5e-5, 1.25e-5, 6.25e-6):
            yield "startup", dict(name=f"start-up step {dts * 1e6:g} us", t_end=0.1, solver={"dt_startup": dts},
                                  output_interval=1e-4)
    if "paper" in groups:
        yield "paper", dict(name="paper run (default)", t_end=20.0)
        yield "paper", dict(name="paper run, trapezoidal wall (before the audit)", t_end=20.0,
                            solver=BEFORE_AUDIT, bands={"static_correction": False})


def _rel(a, b):
    return abs(a / b - 1.0)


def _f(x, fmt=".3g"):
    return "–" if x is None else format(x, fmt)


def write_doc(res: dict, meta: dict) -> Path:
    def rows(group, cols):
        return "\n".join("| " + " | ".join(c(r) for _, c in cols) + " |" for r in res.get(group, []))

    def header(cols):
        return "| " + " | ".join(h for h, _ in cols) + " |\n|" + "---|" * len(cols)

    base = [
        ("case", lambda r: r["case"]),
        ("modes", lambda r: str(r["basis_size"])),
        ("ROP [mm/s]", lambda r: f"{r['rop_mm_s']:.4f}"),
        ("episodes", lambda r: str(r["n_shocks"])),
        ("node entries", lambda r: str(r["n_node_entries"])),
        ("mean impact speed [m/s]", lambda r: f"{r['mean_impact_speed']:.3f}"),
        ("energy error [J]", lambda r: f"{r['energy_error_J']:.3g}"),
        ("steps", lambda r: str(r["steps"])),
        ("CPU [s]", lambda r: f"{r['cpu_s']:.1f}"),
    ]
    parts = []
    checks = []

    def check(label, ok, detail):
        checks.append(f"| {label} | {detail} | {'yes' if ok else '**no**'} |")

    mesh = {r["n_elements"]: r for r in res.get("mesh", [])}
    if mesh:
        parts.append("### Mesh (5 s, default basis and step)\n\n" + header(base) + "\n" + rows("mesh", base))
        trio = [mesh[n] for n in (100, 250, 500) if n in mesh]
        if len(trio) == 3:
            rops = [r["rop_mm_s"] for r in trio]
            eps = [r["n_shocks"] for r in trio]
            spread = (max(rops) - min(rops)) / np.mean(rops)
            espread = max(_rel(e, np.mean(eps)) for e in eps)
            check("ROP over 5 s at 100 / 250 / 500 elements within 0.5 %", spread <= 5e-3,
                  f"{' / '.join(f'{x:.4f}' for x in rops)} mm/s: spread {100 * spread:.2f} %")
            check("episode counts at 100 / 250 / 500 elements within +-5 %", espread <= 0.05,
                  f"{' / '.join(map(str, eps))}: largest deviation from their mean {100 * espread:.1f} %")
        if 250 in mesh:
            check("energy residual < 100 J at 250 elements over 5 s", mesh[250]["energy_error_J"] < 100,
                  f"{mesh[250]['energy_error_J']:.3g} J")
    if res.get("band"):
        parts.append("### Bending band of the basis (500 elements, 5 s)\n\nEvery count above is recorded "
                     "with the bending band of the basis beside it (`n_shocks.attrs['bending_band_hz']`): more "
                     "bending modes resolve shorter bending waves, hence more, smaller impacts.\n\n"
                     + header(base) + "\n" + rows("band", base))
    if res.get("step"):
        parts.append("### Nominal step (500 elements, 5 s)\n\n" + header(base) + "\n" + rows("step", base))
    if res.get("episode"):
        ecols = [("case", lambda r: r["case"]), ("episodes", lambda r: str(r["n_shocks"])),
                 ("mean impact speed [m/s]", lambda r: f"{r['mean_impact_speed']:.3f}")]
        parts.append("### Episode definition (250 elements, 5 s)\n\n" + header(ecols) + "\n" + rows("episode", ecols))
        ref = next((r for r in res["episode"] if r.get("shock_separation") == 1.0 and r.get("shock_release") == 5e-4), None)
        sel = [r for r in res["episode"] if 1.0 <= r.get("shock_separation", 0) <= 2.0]
        if ref and sel:
            dev = max(_rel(r["n_shocks"], ref["n_shocks"]) for r in sel)
            check("episode count within +-10 % over separation 1-2 m and release 0.1-2 mm", dev <= 0.10,
                  f"largest change from the default (1 m, 0.5 mm: {ref['n_shocks']}) {100 * dev:.1f} %")
    if res.get("scheme"):
        scols = base + [("reaction / WOB", lambda r: f"{r['reaction_over_wob']:.4f}"),
                        ("axial force spread", lambda r: f"{100 * r['mean_axial_force_spread']:.2f} %")]
        parts.append("### Wall scheme and static axial correction (250 elements, 5 s)\n\n" + header(scols) + "\n"
                     + rows("scheme", scols))
        d = res["scheme"][-1]
        check("with the static correction, the time-mean axial force is uniform within 1 %",
              d["mean_axial_force_spread"] < 0.01, f"std / mean = {100 * d['mean_axial_force_spread']:.3f} %")
        check("with the static correction, reaction / WOB within 0.5 %", _rel(d["reaction_over_wob"], 1.0) < 5e-3,
              f"{d['reaction_over_wob']:.4f} (mean over the whole run)")
    if res.get("startup"):
        ucols = [("case", lambda r: r["case"]), ("steps", lambda r: str(r["steps"])),
                 ("min bit velocity over 0-0.1 s [mm/s]", lambda r: f"{r['min_bit_velocity_0_0p1_mm_s']:.3f}")]
        parts.append("### Start-up (500 elements, first 0.1 s)\n\n" + header(ucols) + "\n" + rows("startup", ucols))
        v = [r["min_bit_velocity_0_0p1_mm_s"] for r in res["startup"]]
        if len(v) >= 2:
            check("minimum bit velocity over the first 0.1 s within 10 % between the two finest start-up steps",
                  _rel(v[-1], v[-2]) <= 0.10, f"{v[-2]:.3f} vs {v[-1]:.3f} mm/s ({100 * _rel(v[-1], v[-2]):.1f} %)")
    if res.get("paper"):
        pcols = base + [("episodes/s 5-10 s", lambda r: _f(r["rate_5_10"], ".0f")),
                        ("episodes/s 15-20 s", lambda r: _f(r["rate_15_20"], ".0f"))]
        parts.append("### The paper's 20 s run (500 elements)\n\n" + header(pcols) + "\n" + rows("paper", pcols))
        d = res["paper"][0]
        check("energy residual < 400 J for the paper run (500 elements, 20 s)", d["energy_error_J"] < 400,
              f"{d['energy_error_J']:.3g} J")
        drift = d["rate_15_20"] / d["rate_5_10"] - 1.0
        check("episodes per second in 15-20 s within +-25 % of 5-10 s", abs(drift) <= 0.25,
              f"{d['rate_5_10']:.0f} /s -> {d['rate_15_20']:.0f} /s ({100 * drift:+.0f} %)")
        old_steps = 100896  # docs/performance.md, issue 3 benchmark of the kernel before this change
        check("steps of the paper run at most +10 % over the kernel before the audit (100 896)",
              d["steps"] <= 1.1 * old_steps, f"{d['steps']} ({100 * (d['steps'] / old_steps - 1):+.1f} %)")
    body = (
        f"Generated by `studies/convergence.py` on {meta['date']} (uqdrill {meta['version']}); {meta['machine']}; "
        f"load average {meta['load']} at the start (other jobs shared the machine: CPU seconds are the "
        "single-thread cost of each run, wall time would be inflated). Preset `enoc2014`, default settings unless "
        "the case says otherwise; ROP is the mean bit velocity over [0, t_end]; episodes and impact speeds as in "
        "docs/model.md section 8; the energy error is the largest |residual| of the energy balance over the run "
        "(docs/model.md section 7).\n\n"
        "### Acceptance checks\n\n| check | measured | met |\n|---|---|---|\n" + "\n".join(checks) + "\n\n"
        + "\n\n".join(parts)
    )
    return update_markdown_section(DOC, SECTION, body)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--only", nargs="*", choices=GROUPS, help="run only these groups (the others are kept from the json)")
    ap.add_argument("--from-json", action="store_true", help="rewrite the docs section from the last results")
    args = ap.parse_args(argv)
    OUT.mkdir(parents=True, exist_ok=True)
    path = OUT / "convergence.json"
    saved = json.loads(path.read_text()) if path.exists() else {"results": {}, "meta": {}}
    if not args.from_json:
        groups = args.only or GROUPS
        saved["meta"] = {"date": time.strftime("%Y-%m-%d"), "version": uqdrill.__version__, "machine": machine(),
                         "load": f"{load_average():.1f}" if load_average() is not None else "unknown"}
        simulate(t_end=0.01, n_elements=10, progress=False)  # compile (cached) outside the timings
        for g in groups:
            saved["results"][g] = []
        for g, kw in cases(groups):
            saved["results"][g].append(run_case(**kw))
            path.write_text(json.dumps(saved, indent=1))
    doc = write_doc(saved["results"], saved["meta"])
    print(f"docs: {doc}", file=sys.stderr)


if __name__ == "__main__":
    main()
