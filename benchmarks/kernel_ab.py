"""The warm kernel of two source trees side by side: the paper configuration, one core, alternating runs.

Each run is a fresh process (`taskset -c 0`, single-threaded BLAS) that builds the 500-element model of
the `enoc2014` preset, runs a 0.01 s window (the kernel's compile, from the cache once filled), then
times the kernel's CPU on the window --t-end (the KERNEL measurement of `bench_simulate.py`). The runs
alternate A B A B ..., so both trees meet the same load; prints each run and the medians.

Run: python benchmarks/kernel_ab.py BASE_TREE [NEW_TREE] [--pairs 3] [--t-end 20]
(a tree: a directory holding the `uqdrill` package, e.g. a `git archive` of a commit; NEW_TREE defaults
to this checkout). Fill both kernels' caches first (one short run each), or the first pair holds a compile.
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))
from bench_simulate import KERNEL, _py  # noqa: E402


def _run(tree: Path, t_end: float) -> dict:
    r = _py(KERNEL.format(t_end=t_end), tree=tree)
    r["load"] = os.getloadavg()[0]
    return r


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("base", type=Path)
    ap.add_argument("new", type=Path, nargs="?", default=HERE.parent)
    ap.add_argument("--pairs", type=int, default=3)
    ap.add_argument("--t-end", type=float, default=20.0)
    a = ap.parse_args()
    res = {"A": [], "B": []}
    for _ in range(a.pairs):
        for k, tree in (("A", a.base), ("B", a.new)):
            r = _run(tree.resolve(), a.t_end)
            res[k].append(r)
            st = r["stats"]
            print(f"{k} cpu {r['cpu']:.2f} s wall {r['wall']:.2f} s load {r['load']:.1f} steps {st['steps']} "
                  f"rejected {st['rejected_steps']} iterations {st['iterations']}", flush=True)
    ma, mb = (statistics.median(r["cpu"] for r in res[k]) for k in ("A", "B"))
    ratios = [b["cpu"] / a_["cpu"] for a_, b in zip(res["A"], res["B"])]
    print(f"median CPU: A {ma:.2f} s, B {mb:.2f} s ({100 * (mb / ma - 1):+.1f} %); pairwise B/A "
          f"{', '.join(f'{x:.3f}' for x in ratios)} (median {statistics.median(ratios):.3f})")


if __name__ == "__main__":
    main()
