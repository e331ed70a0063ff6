"""Benchmark: `uqdrill report` on a store of 100 000 scalar realisations.

Target: the report builds in under 30 s on the 2-core dev machine,
with bounded memory. The store follows docs/store-format.md and is written by
the synthetic writer (uqdrill.store.synthetic; running 1e5 realisations
through the study runner would benchmark the runner, not the report): five
random inputs, a continuous ROP-like quantity, a shock count, a continuous
force-like quantity, 1 % failed and 0.5 % pending realisations, chunks of 1000.

The store is written by one child process and the report runs in another
(the `uqdrill report STORE` command), so the wall time includes start-up and
imports, and the peak resident set size is the report process's own high-water
mark (VmHWM of /proc/self/status, read at its end). getrusage(RUSAGE_CHILDREN)
is not used: on Linux a child's ru_maxrss can include the parent's RSS at
fork time, before exec.

    python benchmarks/bench_report.py                 # 1e5 scalar realisations
    python benchmarks/bench_report.py --series 500    # plus one kept series of 500 points

Prints a JSON line with the numbers recorded in docs/performance.md.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import shutil
import subprocess
import sys
import time
from pathlib import Path

import numpy as np


def make_store(path: Path, n: int, n_time: int, seed: int = 2014) -> float:
    from uqdrill.store.synthetic import write_store

    t0 = time.perf_counter()
    rng = np.random.default_rng(seed)
    mu_fs = rng.uniform(0.2, 0.4, n)
    k_fs1 = rng.lognormal(np.log(1e7), 0.2, n)
    alpha_br = rng.gamma(25.0, 180.0 / 25.0, n)
    gamma_br = rng.uniform(0.5, 1.5, n)
    mu_br = rng.uniform(0.3, 0.5, n)
    rop = 1.0 / alpha_br * (1.0 + 0.3 * (0.3 - mu_fs)) * rng.lognormal(0, 0.05, n)  # m/s
    lam = 2.0 + 20.0 * (mu_fs - 0.2) + 0.5 * np.log(k_fs1 / 1e7)
    n_shocks = rng.negative_binomial(5, 5.0 / (5.0 + np.clip(lam, 0.1, None))).astype(float)
    force = 1e3 * k_fs1 / 1e7 * (1 + rng.gamma(2.0, 0.5, n))
    status = np.ones(n, np.int8)
    status[rng.random(n) < 0.01] = 2
    status[-n // 200:] = 0
    series = None
    if n_time:
        t = np.linspace(0.0, 5.0, n_time)
        # written chunk by chunk would be kinder; for the benchmark the array fits (n x n_time x 8 B)
        v = (rop[:, None] * 3600.0) * (1.0 + 0.2 * np.sin(2 * np.pi * t[None, :] * gamma_br[:, None]))
        series = {"bit_velocity": ("time", t, v)}
    write_store(
        path,
        inputs={"mu_fs": mu_fs, "k_fs1": k_fs1, "alpha_br": alpha_br, "gamma_br": gamma_br, "mu_br": mu_br},
        qois={"rop": rop, "n_shocks": n_shocks, "max_contact_force": force},
        series=series,
        status=status,
        units={"rop": "m/s", "max_contact_force": "N", "k_fs1": "N/m", "alpha_br": "s/m", "bit_velocity": "m/h"},
        study={"name": "bench_report", "rule": "random", "n_samples": n, "seed": seed},
        chunk=1000,
        seed=seed,
    )
    return time.perf_counter() - t0


_REPORT_CHILD = """
import sys
from uqdrill.cli import main
rc = main(sys.argv[1:])
hwm = [l for l in open('/proc/self/status') if l.startswith('VmHWM')][0].split()[1]
print('VmHWM', hwm)
sys.exit(rc)
"""


def store_bytes(path: Path) -> int:
    return sum(p.stat().st_size for p in path.rglob("*") if p.is_file())


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=100_000)
    ap.add_argument("--series", type=int, default=0, metavar="N_TIME", help="also keep one series of N_TIME points")
    ap.add_argument("--dir", default="/tmp/uqdrill_bench_report")
    ap.add_argument("--keep", action="store_true", help="keep the store and the report")
    ap.add_argument("--limit", type=float, default=30.0, help="time limit in seconds (exit 1 above)")
    ap.add_argument("--make-store", metavar="PATH", help=argparse.SUPPRESS)  # child: write the store only
    args = ap.parse_args()

    if args.make_store:
        print(make_store(Path(args.make_store), args.n, args.series))
        return 0
    work = Path(args.dir)
    if work.exists():
        shutil.rmtree(work)
    work.mkdir(parents=True)
    store = work / "bench.zarr"
    mk = subprocess.run([sys.executable, __file__, "--make-store", str(store), "--n", str(args.n),
                         "--series", str(args.series)], capture_output=True, text=True, check=True)
    t_make = float(mk.stdout.strip().splitlines()[-1])

    env = dict(os.environ, MPLBACKEND="Agg")
    t0 = time.perf_counter()
    proc = subprocess.run([sys.executable, "-c", _REPORT_CHILD, "report", str(store)], env=env,
                          capture_output=True, text=True)
    wall = time.perf_counter() - t0
    if proc.returncode:
        print(proc.stdout, proc.stderr, file=sys.stderr)
        return 2
    lines = proc.stdout.strip().splitlines()
    peak_kb = int(lines[-1].split()[1])
    proc.stdout = "\n".join(lines[:-1])
    rep = work / "bench_report"
    summary = json.loads((rep / "summary.json").read_text())
    res = {
        "n_realizations": args.n,
        "n_time": args.series,
        "store_mb": round(store_bytes(store) / 2**20, 1),
        "make_store_s": round(t_make, 1),
        "report_wall_s": round(wall, 2),
        "report_peak_rss_mb": round(peak_kb / 1024, 1),
        "html_kb": round((rep / "report.html").stat().st_size / 1024, 1),
        "n_ok": summary["accounting"]["n_ok"],
        "n_failed": summary["accounting"]["n_failed"],
        "n_pending": summary["accounting"]["n_pending"],
        "cpu": platform.processor() or platform.machine(),
        "n_cpu": os.cpu_count(),
        "python": platform.python_version(),
        "date": time.strftime("%Y-%m-%d"),
        "limit_s": args.limit,
        "pass": wall < args.limit,
    }
    print(proc.stdout.strip())
    print(json.dumps(res))
    if not args.keep:
        shutil.rmtree(work)
    return 0 if res["pass"] else 1


if __name__ == "__main__":
    sys.exit(main())
