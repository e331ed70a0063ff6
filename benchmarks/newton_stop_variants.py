"""What other Newton stops would do on the paper configuration, replayed from one run's iterations.

The NumPy twin (`uqdrill.physics.integrate.reference`, the same algorithm and the same
`control.newton_stop` as the kernel) runs the `enoc2014` preset on --elements elements to --t-end,
with the stop wrapped to record every iteration after --after seconds: its increment |da|, the last
one, and the scale tol (|a| + |f_const| + 1). The script then replays each step's iterations under
other stops and prints, for each, the iterations it would take and the error it would leave: the
increment that followed the iteration it stops at (about the error of that iterate), in units of
the scale.

It also counts the ranks of the low-rank (Woodbury) updates of the local tangents after --after:
rank 2 is the bit alone, each node in contact adds 3.

The stops replayed are Hairer & Wanner's estimate eta |da| <= scale (eta = rho / (1 - rho), rho =
|da_k| / |da_k-1|) with eta floored at `floor` from iteration `from_it` on (the present stop: floor 1
from the second iteration, i.e. the plain test |da| <= scale while rho <= 1/2). The replay stops
a step no later than the present stop did, so it uses only recorded iterations.

    python benchmarks/newton_stop_variants.py [--elements 500] [--t-end 2] [--after 0.5]
"""

from __future__ import annotations

import argparse
import collections
import math
import time

import numpy as np

VARIANTS = ((1.0, 2), (0.3, 3), (0.1, 3), (0.03, 3), (0.01, 3), (0.1, 2), (0.01, 2), (1e-16, 2))


def record(elements: int, t_end: float, after: float) -> list[list[tuple]]:
    """The iterations of each converged step attempt after `after`: (it, |da|, |da_prev|, scale)."""
    import uqdrill
    from uqdrill.physics.integrate import control, reference, solver
    from uqdrill.physics.integrate.contract import S_T
    from uqdrill.physics.simulation import Drillstring, SimulationSettings

    p = uqdrill.Parameters.preset("enoc2014")
    d = Drillstring(p, elements)
    log: list[tuple] = []
    stop = control.newton_stop
    tangent = reference.low_rank_tangent
    ranks: collections.Counter = collections.Counter()
    now = [0.0]

    def counted(*args):
        U, S = tangent(*args)
        if now[0] >= after:
            ranks[U.shape[1]] += 1
        return U, S

    def logged(it, dn, dn_prev, an, tol, fnorm, sf):
        converged, refresh = stop(it, dn, dn_prev, an, tol, fnorm, sf)
        now[0] = sf[S_T]  # the start of the step
        if sf[S_T] >= after:
            log.append((it, math.sqrt(dn), math.sqrt(dn_prev), tol * (math.sqrt(an) + fnorm), converged))
        return converged, refresh

    control.newton_stop = logged
    reference.low_rank_tangent = counted
    try:
        s = SimulationSettings(t_end=t_end)
        t0 = time.perf_counter()
        r = solver.integrate(d.ops, p, s.solver, s.t_end, s.output_grid(), s.snapshots(), kernel="numpy")
        print(f"{elements} elements, 0 to {t_end} s with the NumPy twin in {time.perf_counter() - t0:.0f} s: "
              f"{r.stats['steps']} steps, {r.stats['iterations']} iterations; recorded from {after} s")
    finally:
        control.newton_stop = stop
        reference.low_rank_tangent = tangent
    n = sum(ranks.values())
    print(f"low-rank updates after {after} s: {n}, of them rank 2 (the bit alone) {ranks[2]} ({100 * ranks[2] / n:.0f} %), "
          f"mean rank {sum(k * v for k, v in ranks.items()) / n:.1f}")
    steps, cur = [], []
    for e in log:
        if e[0] == 1 and cur:
            steps.append(cur)
            cur = []
        cur.append(e)
    if cur:
        steps.append(cur)
    return [s for s in steps if s[-1][4]]


def replay(steps: list[list[tuple]], floor: float, from_it: int) -> tuple[int, int, np.ndarray]:
    """(iterations now, iterations with the variant, the error left where the variant stops earlier)."""
    now = new = 0
    left = []
    for s in steps:
        now += len(s)
        stop_at = len(s)
        for it, da, da_prev, scale, _ in s:
            if it >= from_it and 0.0 < da_prev < math.inf:
                rho = da / da_prev
                eta = max(rho / (1.0 - rho), floor) if rho < 1.0 else math.inf
                if eta * da <= scale:
                    stop_at = it
                    break
        new += stop_at
        if stop_at < len(s):
            left.append(s[stop_at][1] / s[stop_at][3])
    return now, new, np.asarray(left)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--elements", type=int, default=500)
    ap.add_argument("--t-end", type=float, default=2.0)
    ap.add_argument("--after", type=float, default=0.5)
    a = ap.parse_args()
    steps = record(a.elements, a.t_end, a.after)
    print(f"{len(steps)} converged step attempts")
    est = np.array([s[-1][1] ** 2 / s[-1][2] / s[-1][3] for s in steps if 0.0 < s[-1][2] < math.inf])
    print(f"the present stop's iterates: their error estimated as rho |da| / scale: median {np.median(est):.3g}, "
          f"99 % {np.percentile(est, 99):.3g}, max {est.max():.3g}")
    print("| eta floor | from iteration | iterations | error left / scale: median, 99 %, max | steps above 1 |")
    print("|---|---|---|---|---|")
    for floor, from_it in VARIANTS:
        now, new, left = replay(steps, floor, from_it)
        q = (f"{np.median(left):.3g}, {np.percentile(left, 99):.3g}, {left.max():.3g}" if left.size else "-")
        print(f"| {floor:g} | {from_it} | {now} -> {new} ({100 * (new - now) / now:+.1f} %) | {q} | "
              f"{int(np.sum(left > 1))} of {left.size} |")


if __name__ == "__main__":
    main()
