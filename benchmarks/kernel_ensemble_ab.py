"""The main quantities of the drillstring as ensemble means, with the kernel of two source trees.

A change of the kernel that changes its rounding (a Newton stop, a first iterate) changes the
trajectory: the dynamics is chaotic, so one trajectory is one sample, and two kernels are compared
by ensembles. Each tree runs the same --n trajectories (the `enoc2014` preset, mu_fs perturbed by
1e-3 k relative, k = --first, --first + 1, ...; --elements elements, window --transient to --t-end)
in a process of its own (single-threaded BLAS; the two trees side by side, one process each). Prints
the mean and its standard error of each quantity for A and B and the difference of the means in
units of the standard error of the difference, sqrt(se_A^2 + se_B^2): within 2, the two kernels are
samples of the same dynamics at this ensemble size.

The window starts at --transient = 5 s by default: the trajectories of these small perturbations have
not parted in the first seconds, so a window from 1 s holds a part of the transient that is common to
all of them and set by the step sequence, which their standard error does not see (docs/model.md,
"Why the window 1-20 s disagrees").

The steps and Newton iterations are deterministic for each trajectory but vary by several per cent
from one trajectory to the next: a change that aims at fewer iterations is judged on their ensemble
mean too, not on the paper run alone (one trajectory).

Run: python benchmarks/kernel_ensemble_ab.py BASE_TREE [NEW_TREE] [--n 5] [--first 0] [--elements 500] [--t-end 20] [--transient 5]
(a tree: a directory holding the `uqdrill` package, as for `kernel_ab.py`; fill both kernels' caches
first, or each process compiles its kernel). CPU: with the defaults (the paper mesh and run), about
3 min per tree (AMD EPYC); --t-end 5 about a quarter of that.
"""

from __future__ import annotations

import argparse
import math
import statistics
import sys
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))
from bench_simulate import _py  # noqa: E402

Q = ("rop", "n_shocks", "mean_impact_speed", "stick_slip_severity", "efficiency")
LABELS = ("ROP [mm/s]", "episodes", "mean impact speed [m/s]", "stick-slip severity", "efficiency",
          "max energy residual [J]", "steps", "iterations", "run CPU [s]", "rejected steps")
SCALE = (1e3, 1, 1, 1, 1, 1, 1, 1, 1, 1)

RUNS = """
import json, time
from uqdrill import Parameters
from uqdrill.physics.simulation import run_simulation
rows = []
for k in range({first}, {first} + {n}):
    c0 = time.process_time()
    o = run_simulation(Parameters.preset("enoc2014", mu_fs=5e-4 * (1 + 1e-3 * k)), t_end={t_end},
                       n_elements={elements}, transient={transient}, snapshot_times=[], progress=False)
    st = json.loads(o.attrs["solver_stats"])
    rows.append([float(o[q]) for q in {q!r}] + [float(o["energy_error"]), st["steps"], st["iterations"],
                                               time.process_time() - c0, st["rejected_steps"]])
print(json.dumps(rows))
"""


def _run(tree: Path, a) -> list[list[float]]:
    """The rows of ``tree``'s trajectories (the two trees run side by side, so no core is pinned)."""
    code = RUNS.format(n=a.n, first=a.first, t_end=a.t_end, elements=a.elements, transient=a.transient, q=Q)
    return _py(code, one_core=False, tree=tree)


def _mean_se(col: list[float]) -> tuple[float, float]:
    """The mean and its standard error (0 for a single value)."""
    se = statistics.stdev(col) / math.sqrt(len(col)) if len(col) > 1 else 0.0
    return statistics.fmean(col), se


def table(rows_a: list[list[float]], rows_b: list[list[float]]) -> str:
    """The markdown table: quantity, A mean +- se, B mean +- se, (B - A) / se of the difference."""
    lines = ["| quantity | A | B | (B - A) / se |", "|---|---|---|---|"]
    for j, (label, sc) in enumerate(zip(LABELS, SCALE)):
        (ma, ea), (mb, eb) = _mean_se([r[j] for r in rows_a]), _mean_se([r[j] for r in rows_b])
        se = math.hypot(ea, eb)
        z = (mb - ma) / se if se > 0 else 0.0
        lines.append(f"| {label} | {ma * sc:.4g} +- {ea * sc:.2g} | {mb * sc:.4g} +- {eb * sc:.2g} | {z:+.2f} |")
    return "\n".join(lines)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("base", type=Path)
    ap.add_argument("new", type=Path, nargs="?", default=HERE.parent)
    ap.add_argument("--n", type=int, default=5)
    ap.add_argument("--first", type=int, default=0, help="the perturbation index k of the first trajectory")
    ap.add_argument("--elements", type=int, default=500)
    ap.add_argument("--t-end", type=float, default=20.0)
    ap.add_argument("--transient", type=float, default=5.0,
                    help="the window's start [s]: late enough for the trajectories to have parted (docs/model.md)")
    a = ap.parse_args()
    with ThreadPoolExecutor(2) as pool:
        ra, rb = pool.map(lambda tree: _run(tree.resolve(), a), (a.base, a.new))
    print(f"{a.n} trajectories each (k = {a.first} to {a.first + a.n - 1}), {a.elements} elements, window {a.transient:g}-{a.t_end:g} s; A {a.base}, B {a.new}")
    print(table(ra, rb))
    for name, rows in (("A", ra), ("B", rb)):
        print(f"{name} per trajectory (steps, iterations, rejected, ROP [mm/s]): "
              + ", ".join(f"{r[6]:.0f} {r[7]:.0f} {r[9]:.0f} {1e3 * r[0]:.5f}" for r in rows))
    print("run CPU: of each run_simulation call, model build and outputs included, the two trees side by side "
          "(not an A/B timing: benchmarks/kernel_ab.py is)")


if __name__ == "__main__":
    main()
