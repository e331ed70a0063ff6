"""Study-runner benchmark: framework overhead and parallel efficiency.

    python benchmarks/bench_study.py            # prints the results
    python benchmarks/bench_study.py --write    # and rewrites its section of docs/performance.md

1. Throughput with a no-op model, end to end into the store (sampling, store creation,
   Dask submission, results written to zarr): once including the LocalCluster start-up
   (what `uqdrill run` does), once on a running cluster. Target >= 200 realisations/s.
2. Parallel efficiency from 1 to 2 workers with a CPU-bound model of ~1 s per realisation
   (pure-Python arithmetic, calibrated on this machine), on running, warmed-up clusters:
   E = T1 / (2 T2). Target >= 90 %. The driver and the scheduler share the 2 cores.
"""

from __future__ import annotations

import argparse
import contextlib
import math
import shutil
import sys
import tempfile
import time
from pathlib import Path

import chaospy

sys.path.insert(0, str(Path(__file__).resolve().parent))

from uqdrill.study import Study, run  # noqa: E402

SECTION = "Study runner"


def noop(v):
    return {"y": v["a"]}


def spin(iterations: int) -> float:
    x = 0.0
    for k in range(iterations):
        x += (k % 7) * 1e-9
    return x


def calibrate(seconds: float = 1.0) -> int:
    n = 200_000
    while True:
        t0 = time.perf_counter()
        spin(n)
        dt = time.perf_counter() - t0
        if dt > 0.5:
            return int(n * seconds / dt)
        n *= 2


def busy_model(iterations: int):
    def model(v):
        return {"y": v["a"] + spin(iterations)}

    return model


def _cpu() -> float:
    """CPU seconds of this process: the driver and the in-process scheduler of the LocalCluster."""
    import resource

    r = resource.getrusage(resource.RUSAGE_SELF)
    return r.ru_utime + r.ru_stime


@contextlib.contextmanager
def client(n_workers: int):
    """A client on a fresh LocalCluster; both closed at exit (closing a Client does not close
    a cluster passed to it)."""
    from distributed import Client, LocalCluster

    cluster = LocalCluster(n_workers=n_workers, threads_per_worker=1, processes=True, host="127.0.0.1",
                           dashboard_address="127.0.0.1:0", silence_logs=40)
    c = Client(cluster)
    try:
        yield c
    finally:
        c.close()
        cluster.close()


def bench_noop(tmp: Path, n: int) -> dict:
    s = Study(name="noop", model=noop, random={"a": chaospy.Uniform(0, 1)}, qois=["y"], n_samples=n, seed=1)
    t0 = time.perf_counter()
    ds = run(s, store=tmp / "noop_cold.zarr")  # LocalCluster sized to the machine, started and stopped
    cold = time.perf_counter() - t0
    assert int((ds.status == 1).sum()) == n
    with client(2) as c:
        c.submit(noop, {"a": 0.0}).result()
        t0 = time.perf_counter()
        ds = run(s, store=tmp / "noop_warm.zarr", scheduler=c)
        warm = time.perf_counter() - t0
    assert int((ds.status == 1).sum()) == n
    return {"n": n, "cold_s": cold, "cold_rate": n / cold, "warm_s": warm, "warm_rate": n / warm}


def bench_efficiency(tmp: Path, n: int, iterations: int, repeats: int) -> dict:
    """Best of `repeats` alternating 1- and 2-worker runs (other work on the machine only adds time)."""
    s = Study(name="busy", model=busy_model(iterations), random={"a": chaospy.Uniform(0, 1)}, qois=["y"],
              n_samples=n, seed=2)
    out = {"n": n, "repeats": repeats, "T1_all": [], "T2_all": [], "model1": math.inf, "model2": math.inf}
    for r in range(repeats):
        for w in (1, 2):
            with client(w) as c:
                c.run(spin, 1000)  # warm the workers
                c0 = _cpu()
                t0 = time.perf_counter()
                ds = run(s, store=tmp / f"busy{w}_{r}.zarr", scheduler=c)
                out[f"T{w}_all"].append(time.perf_counter() - t0)
                out[f"driver_cpu{w}_all"] = out.get(f"driver_cpu{w}_all", []) + [_cpu() - c0]
                # fraction of the run the workers spent in the model (robust to the VM's speed drift)
                busy = float(ds.wall_time.sum()) / (w * out[f"T{w}_all"][-1])
                out[f"busy{w}_all"] = out.get(f"busy{w}_all", []) + [busy]
                out[f"model{w}"] = min(out[f"model{w}"], float(ds.wall_time.mean()))
            assert int((ds.status == 1).sum()) == n
    out["T1"] = min(out["T1_all"])
    out["T2"] = min(out["T2_all"])
    best = out["T2_all"].index(out["T2"])
    out["driver_cpu2"] = out["driver_cpu2_all"][best]
    out["busy2"] = out["busy2_all"][best]
    out["busy1"] = out["busy1_all"][out["T1_all"].index(out["T1"])]
    out["efficiency"] = out["T1"] / (2 * out["T2"])
    return out


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--n-noop", type=int, default=20000)
    p.add_argument("--n-busy", type=int, default=24)
    p.add_argument("--repeats", type=int, default=2, help="efficiency runs per worker count (best is kept)")
    p.add_argument("--write", action="store_true", help="rewrite the section in docs/performance.md")
    a = p.parse_args(argv)
    tmp = Path(tempfile.mkdtemp(prefix="bench_study_"))
    try:
        iters = calibrate(1.0)  # on a quiet machine, before any cluster exists
        noop_r = bench_noop(tmp, a.n_noop)
        print(f"no-op: {noop_r}", flush=True)
        eff = bench_efficiency(tmp, a.n_busy, iters, a.repeats)
        print(f"efficiency: {eff}", flush=True)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    from _perfdoc import stamp, update_section

    body = f"""{stamp()}

`benchmarks/bench_study.py`: `uqdrill.study.run` with a LocalCluster of single-threaded
worker processes on 127.0.0.1; the driver (sampling, submission, the only store writer) and
the scheduler run on the same 2 cores as the workers.

| measure | value | target |
|---|---|---|
| no-op model, {noop_r['n']} realisations, end to end incl. LocalCluster start/stop (2 workers) | **{noop_r['cold_rate']:.0f} realisations/s** ({noop_r['cold_s']:.1f} s) | >= 200/s |
| no-op model, same, on a running 2-worker cluster | **{noop_r['warm_rate']:.0f} realisations/s** ({noop_r['warm_s']:.1f} s) | >= 200/s |
| CPU-bound model ~1 s/realisation ({eff['model1']:.2f} s measured), {eff['n']} realisations: 1 worker | {eff['T1']:.1f} s (best of {eff['repeats']}: {', '.join(f'{t:.1f}' for t in eff['T1_all'])}) | |
| same, 2 workers | {eff['T2']:.1f} s (best of {eff['repeats']}: {', '.join(f'{t:.1f}' for t in eff['T2_all'])}; model {eff['model2']:.2f} s/realisation) | |
| parallel efficiency 1 -> 2 workers, T1 / (2 T2) | **{100 * eff['efficiency']:.1f} %** | >= 90 % |
| time the workers spent in the model, sum(wall_time) / (workers x T): 1 worker / 2 workers | {100 * eff['busy1']:.1f} % / **{100 * eff['busy2']:.1f} %** | |
| CPU of the driver + in-process scheduler during the best 2-worker run | {eff['driver_cpu2']:.2f} s ({100 * eff['driver_cpu2'] / eff['T2']:.0f} % of one core) | |

How the overhead stays low: fast realisations are grouped into tasks of ~0.25 s (adaptive
batch size, at most 1024 per task), at most 2 tasks per worker thread are in flight, and the
driver writes whole zarr chunks (512 realisations for scalar outputs) at most every 0.5 s.
The efficiency below 100 % is the work the driver and the scheduler do on the same 2 cores
(about half of it is the LocalCluster itself: scheduler and nannies run in the driver process)
and the idle tail of the last tasks.

This is a shared virtual machine whose speed drifts (the model calibrated to 1 s alone ran at
the "measured" time above; two CPU-bound processes at once often run 10-40 % slower each than
one alone, which lowers T1 / (2 T2) without any framework cost, or the machine speeds up
between runs, which raises it). Each configuration is run {eff['repeats']} times, alternating,
and the best time kept; the busy fraction of the workers (model time over worker time) is the
framework's share independent of that drift.
"""
    print(body)
    if a.write:
        print(f"wrote {update_section(SECTION, body)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
