"""Processes that start at once with an empty kernel cache: how many compile the kernel.

Starts ``--processes`` Python processes at the same moment, all with one empty ``NUMBA_CACHE_DIR``,
each running one short simulation (20 elements, 0.05 s, one BLAS thread), as the workers of a node
do on their first realisation. Prints, for each process, its CPU time (user + sys, from the operating
system's accounting of the finished process, ``os.wait4``), its peak memory (max RSS) and its wall
time; then the sum of the CPU times. With the compile lock (`uqdrill.physics.integrate.phases.cachekey.
compile_lock`) one process compiles and the others wait and load the kernel from the cache;
``--tree DIR`` runs the uqdrill of another source tree instead (a copy of an older commit, on
``PYTHONPATH``) for a comparison. docs/performance.md reports the results.

    python benchmarks/compile_concurrent.py [--processes 2] [--tree DIR]
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time

CHILD = ("import time; t0 = time.perf_counter(); "
         "from uqdrill.physics.simulation import run_simulation; "
         "run_simulation(t_end=0.05, n_elements=20, progress=False); "
         "print(f'{time.perf_counter() - t0:.2f}')")


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--processes", type=int, default=2)
    ap.add_argument("--tree", help="a source tree whose uqdrill to run (default: the installed one)")
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as cache:
        env = dict(os.environ, NUMBA_CACHE_DIR=cache, OPENBLAS_NUM_THREADS="1")
        if args.tree:
            env["PYTHONPATH"] = os.path.abspath(args.tree)
        t0 = time.perf_counter()
        procs = [subprocess.Popen([sys.executable, "-c", CHILD], env=env, cwd=tempfile.gettempdir(),
                                  stdout=subprocess.PIPE, text=True) for _ in range(args.processes)]
        rows = []
        for p in procs:
            _, status, ru = os.wait4(p.pid, 0)
            p.returncode = os.waitstatus_to_exitcode(status)
            out = p.stdout.read().strip()
            p.stdout.close()
            if p.returncode != 0:
                raise SystemExit(f"a process failed (exit {p.returncode})")
            rows.append((ru.ru_utime + ru.ru_stime, ru.ru_maxrss / 1024.0, float(out)))
        wall = time.perf_counter() - t0
    print(f"{args.processes} processes at once, empty cache ({args.tree or 'installed uqdrill'}); "
          f"load average {os.getloadavg()[0]:.1f}")
    print(f"{'process':>8} {'CPU [s]':>8} {'max RSS [MiB]':>14} {'wall [s]':>9}")
    for i, (cpu, rss, w) in enumerate(rows):
        print(f"{i:8d} {cpu:8.1f} {rss:14.0f} {w:9.1f}")
    print(f"CPU of all processes: {sum(r[0] for r in rows):.1f} s; the last one done after {wall:.1f} s")


if __name__ == "__main__":
    main()
