"""The step attempts whose Newton iteration does not converge, from one run of the NumPy twin.

The twin (`uqdrill.physics.integrate.reference`, the kernel's algorithm and its very `control`
functions) runs the `enoc2014` preset on --elements elements to --t-end, with `control.newton_stop`
wrapped to record every iteration: its increment |da| in units of the stop's scale tol (|a| +
|f_const| + 1), and whether it converged. Printed: the step attempts, those that did not converge
within max_iter (halved), how many of these cycled (their last ten increments within a factor 10 of
each other, never contracting), the converged attempts by their iterations, and the run's counters.
--damping off runs with `SolverSettings.newton_damping = False` (every increment taken whole).

    python benchmarks/newton_cycles.py [--elements 500] [--t-end 3] [--damping on|off]

CPU: the twin is about 30x slower than the kernel: 3 s of the paper run take about a minute.
"""

from __future__ import annotations

import argparse
import collections
import math

import numpy as np


def main() -> None:
    import uqdrill
    from uqdrill.physics.integrate import control, solver
    from uqdrill.physics.simulation import Drillstring, SimulationSettings

    ap = argparse.ArgumentParser()
    ap.add_argument("--elements", type=int, default=500)
    ap.add_argument("--t-end", type=float, default=3.0)
    ap.add_argument("--damping", choices=("on", "off"), default="on")
    a = ap.parse_args()
    p = uqdrill.Parameters.preset("enoc2014")
    d = Drillstring(p, a.elements)
    log: list[tuple] = []
    stop = control.newton_stop

    def logged(it, dn, dn_prev, an, tol, fnorm, sf):
        converged, refresh = stop(it, dn, dn_prev, an, tol, fnorm, sf)
        log.append((it, math.sqrt(dn) / (tol * (math.sqrt(an) + fnorm)), converged))
        return converged, refresh

    control.newton_stop = logged
    try:
        s = SimulationSettings.from_dict(t_end=a.t_end, solver={"newton_damping": a.damping == "on"})
        r = solver.integrate(d.ops, p, s.solver, s.t_end, s.output_grid(), s.snapshots(), kernel="numpy")
    finally:
        control.newton_stop = stop
    attempts, cur = [], []
    for e in log:
        if e[0] == 1 and cur:
            attempts.append(cur)
            cur = []
        cur.append(e)
    attempts.append(cur)
    conv = [x for x in attempts if x[-1][2]]
    unc = [x for x in attempts if not x[-1][2]]
    cycling = [x for x in unc if len(x) >= 10 and max(e[1] for e in x[-10:]) < 10 * min(e[1] for e in x[-10:])]
    hist = collections.Counter(len(x) for x in conv)
    print(f"{a.elements} elements, 0 to {a.t_end:g} s, the NumPy twin, newton_damping {a.damping}: "
          f"{len(attempts)} step attempts, {len(unc)} not converged within max_iter (halved), {len(cycling)} of "
          f"them cycling; {sum(v for k, v in hist.items() if k > 12)} converged after more than 12 iterations")
    if unc:
        lev = np.array([e[1] for x in unc for e in x[-10:]])
        print(f"increments of the last ten iterations of those not converged, in units of the scale: "
              f"{lev.min():.1e} to {lev.max():.1e}")
    print("converged attempts by iterations:", dict(sorted(hist.items())))
    print({k: r.stats[k] for k in ("steps", "rejected_steps", "rejected_for_contact", "iterations", "damped_iterations")})


if __name__ == "__main__":
    main()
