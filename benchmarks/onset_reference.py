"""Which step control is nearer the converged dynamics: ensembles over the contact step and the onset look-ahead.

The onset look-ahead (`SolverSettings.onset_lookahead`) changes which steps are taken at dt_contact,
so it changes the time discretisation of the wall impacts, and with it the trajectory and, by a little,
the ensemble means. Whether that shift is towards the converged answer or away from it is a question
for a finer contact step: this script runs the same trajectories (the `enoc2014` preset, mu_fs perturbed
by 1e-3 k relative, k = --first, --first + 1, ..., as `kernel_ensemble_ab.py`) under each --variant
LOOKAHEAD:DT_CONTACT[:DT][,NAME=VALUE...] (DT: the nominal step, default the solver's; any other
solver setting by name, a number, true or false) and prints, for each quantity, every variant's ensemble mean with its standard
error, and each variant's distance to the last (finest) variant in standard errors of the difference.
The same k in two variants is the same perturbation, not the same trajectory (chaos), so the
differences are of independent samples once the trajectories have parted; the window starts at
--transient = 5 s by default, because in the first seconds they have not, and a window from 1 s holds a
common part of the transient set by the step sequence that their standard error does not see
(docs/model.md, "Why the window 1-20 s disagrees").

Each finished trajectory is appended to --out as one JSON line (variant, k, quantities), and a rerun
skips the (variant, k) already there: a run can be stopped and continued, and the table is printed
from the file alone with --table.

    python benchmarks/onset_reference.py --variant off:2.5e-4 --variant on:2.5e-4 \\
        --variant off:1.25e-4 --variant on:1.25e-4 --variant off:6.25e-5 --n 10 --out onset.jsonl

The runs of docs/model.md's table (2026-12-24) are in benchmarks/reference/onset_reference.jsonl: the
same command with --table and --out that file prints them.

CPU: about 5 s per trajectory at dt_contact 2.5e-4 on the paper mesh (AMD EPYC), about twice that
at each halving (most steps of the paper run are contact steps); --jobs processes side by side.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import statistics
import time
from concurrent.futures import ProcessPoolExecutor, as_completed
from pathlib import Path

from uqdrill.physics.integrate.solver import SolverSettings

Q = ("rop", "n_shocks", "mean_impact_speed", "stick_slip_severity", "efficiency", "energy_error")
LABELS = {"rop": "ROP [mm/s]", "n_shocks": "episodes", "mean_impact_speed": "mean impact speed [m/s]",
          "stick_slip_severity": "stick-slip severity", "efficiency": "efficiency",
          "energy_error": "energy residual [J]", "steps": "steps", "iterations": "iterations",
          "rejected_steps": "rejected steps", "cpu": "run CPU [s]"}
SCALE = {"rop": 1e3}
_MODEL: dict = {}


def _one(variant: str, k: int, elements: int, t_end: float, transient: float) -> dict:
    """One trajectory of ``variant`` ("off:2.5e-4"): its quantities, counts and CPU."""
    from uqdrill import Parameters
    from uqdrill.physics.simulation import Drillstring, run_simulation

    solver = _solver(variant)
    p = Parameters.preset("enoc2014", mu_fs=5e-4 * (1 + 1e-3 * k))
    if elements not in _MODEL:  # the mesh and basis do not depend on mu_fs (run_simulation adapts it)
        _MODEL[elements] = Drillstring(p, elements)
    c0 = time.process_time()
    o = run_simulation(p, t_end=t_end, n_elements=elements, transient=transient, snapshot_times=[],
                       progress=False, solver=solver,
                       model=_MODEL[elements])
    st = json.loads(o.attrs["solver_stats"])
    row = {q: float(o[q]) for q in Q}
    row.update(steps=st["steps"], iterations=st["iterations"], rejected_steps=st["rejected_steps"],
               cpu=time.process_time() - c0)
    return {"variant": variant, "k": k, "elements": elements, "t_end": t_end, "transient": transient, **row}


def _solver(variant: str) -> dict:
    """The solver settings of "on:2.5e-4[:2.5e-3][,name=value...]" (other settings by name: numbers, true, false)."""
    head, *extra = variant.split(",")
    look, dtc, *dt = head.split(":")
    solver = {"onset_lookahead": look, "dt_contact": float(dtc)}
    if dt:
        solver["dt"] = float(dt[0])
    for item in extra:
        name, _, value = item.partition("=")
        if value in ("true", "false"):
            solver[name] = value == "true"
        else:
            solver[name] = int(value) if value.lstrip("-").isdigit() else float(value)
    return solver


def _mean_se(col: list[float]) -> tuple[float, float]:
    se = statistics.stdev(col) / math.sqrt(len(col)) if len(col) > 1 else float("nan")
    return statistics.fmean(col), se


def table(rows: list[dict], variants: list[str]) -> str:
    """Each variant's mean +- se, and its distance to the last variant in se of the difference."""
    ref = variants[-1]
    head = "| quantity | " + " | ".join(f"{v} (n)" for v in variants) + " |"
    lines = [head, "|" + "---|" * (len(variants) + 1)]
    for q in list(Q) + ["steps", "iterations", "rejected_steps", "cpu"]:
        sc = SCALE.get(q, 1.0)
        stats = {v: _mean_se([r[q] for r in rows if r["variant"] == v]) for v in variants}
        cells = []
        for v in variants:
            n = sum(r["variant"] == v for r in rows)
            m, e = stats[v]
            cell = f"{m * sc:.6g} +- {e * sc:.2g} ({n})"
            if v != ref and q in Q:
                mr, er = stats[ref]
                z = (m - mr) / math.hypot(e, er) if math.hypot(e, er) > 0 else float("nan")
                cell += f" [{z:+.1f}]"
            cells.append(cell)
        lines.append(f"| {LABELS[q]} | " + " | ".join(cells) + " |")
    return "\n".join(lines) + f"\n[z]: (mean - mean of {ref}) / se of the difference"


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--variant", action="append", required=True,
                    help="LOOKAHEAD:DT_CONTACT[:DT][,NAME=VALUE...], e.g. on:1.25e-4, off:6.25e-5:1.25e-3 (DT: the "
                         "nominal step) or on:2.5e-4,geometric_tangent_every=10 (any other solver setting: a number, true or false)")
    ap.add_argument("--n", type=int, default=10)
    ap.add_argument("--first", type=int, default=0)
    ap.add_argument("--elements", type=int, default=500)
    ap.add_argument("--t-end", type=float, default=20.0)
    ap.add_argument("--transient", type=float, default=5.0,
                    help="the window's start [s]: late enough for the trajectories to have parted (docs/model.md)")
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--out", type=Path, required=True)
    ap.add_argument("--table", action="store_true", help="print the table of --out, run nothing")
    a = ap.parse_args()
    for v in a.variant:
        look, *steps = v.split(",")[0].split(":")
        if look not in ("off", "on", "count") or len(steps) not in (1, 2):
            ap.error(f"--variant {v!r}: LOOKAHEAD:DT_CONTACT[:DT][,NAME=VALUE...] with LOOKAHEAD off, on or count")
        try:
            SolverSettings(**_solver(v))
        except (ValueError, TypeError) as e:
            ap.error(f"--variant {v!r}: {e}")
    key = (a.elements, a.t_end, a.transient)
    done = []
    if a.out.exists():
        done = [json.loads(s) for s in a.out.read_text().splitlines() if s.strip()]
        done = [r for r in done if (r["elements"], r["t_end"], r["transient"]) == key]
    have = {(r["variant"], r["k"]) for r in done}
    todo = [(v, k) for k in range(a.first, a.first + a.n) for v in a.variant if (v, k) not in have]
    if not a.table and todo:
        os.environ.setdefault("OMP_NUM_THREADS", "1")
        os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
        with ProcessPoolExecutor(a.jobs) as pool, a.out.open("a") as f:
            futs = [pool.submit(_one, v, k, *key) for v, k in todo]
            for fut in as_completed(futs):
                r = fut.result()
                f.write(json.dumps(r) + "\n")
                f.flush()
                done.append(r)
                print(f"{r['variant']} k={r['k']}: ROP {1e3 * r['rop']:.5f} mm/s, {r['steps']} steps, "
                      f"{r['rejected_steps']} rejected, {r['cpu']:.1f} s", flush=True)
    ks = set(range(a.first, a.first + a.n))
    rows = [r for r in done if r["k"] in ks]
    print(f"{a.elements} elements, window {a.transient:g}-{a.t_end:g} s, k = {a.first} to {a.first + a.n - 1}")
    print(table(rows, a.variant))


if __name__ == "__main__":
    main()
