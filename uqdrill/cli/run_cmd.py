"""``uqdrill run STUDY.py``: run a Monte Carlo study into a zarr store."""

from __future__ import annotations

import argparse
import signal
import sys

HELP = "run a Monte Carlo study (a study script) into a resumable zarr store"

DESCRIPTION = """\
Run the study defined by STUDY.py (a module-level `study = Study(...)`) on Dask and write
every realisation to a zarr store (default results/<study name>.zarr). By default a
LocalCluster with one single-threaded worker process per core is started on 127.0.0.1.

An existing store is never overwritten: --resume continues it (finished realisations are
kept, inputs are read back, not regenerated, damaged chunks are found and run again),
--n-samples N extends it to N realisations consistently with the sampling rule. A store
made by another study is refused, and so is one made by other code (the study file, a local
module it imports, the uqdrill physics) unless --accept-code-change. One driver per store:
a second one is refused while the first runs. Ctrl-C (or SIGTERM) stops cleanly and keeps
every finished realisation; so does the watchdog when nothing progresses (--watchdog).
"""

EPILOG = """\
examples:
  uqdrill run studies/quick.py
  uqdrill run studies/quick.py --resume
  uqdrill run studies/bit_rock_uncertainty.py --n-samples 400 --store results/br.zarr
  uqdrill run studies/friction_stiffness.py --cluster slurm
  uqdrill run studies/quick.py --scheduler tcp://127.0.0.1:8786
  uqdrill run studies/quick.py --target-rel-error 0.01 --qoi rop --max-samples 2000
"""


def register(subparsers) -> None:
    p = subparsers.add_parser("run", help=HELP, description=DESCRIPTION, epilog=EPILOG,
                              formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("study", metavar="STUDY.py", help="study script defining `study = Study(...)`")
    p.add_argument("--store", metavar="PATH", help="zarr store (default results/<study name>.zarr)")
    where = p.add_mutually_exclusive_group()
    where.add_argument("--scheduler", metavar="ADDR",
                       help="address of a running Dask scheduler, e.g. tcp://HOST:8786 "
                            "('synchronous' runs in this process, for debugging)")
    where.add_argument("--cluster", metavar="PROFILE",
                       help="cluster profile: a name in environments/ (local, slurm, pbs, ssh) or a YAML path")
    p.add_argument("--workers", metavar="N", type=int,
                   help="worker processes of the local cluster (default: one per core); with --cluster: "
                        "scale the profile's cluster to N workers; not with --scheduler")
    p.add_argument("--resume", action="store_true",
                   help="continue an existing store: keep finished realisations, run the pending ones "
                        "(a missing store is created)")
    p.add_argument("--n-samples", metavar="N", type=int,
                   help="number of realisations (creates, or extends an existing store to N)")
    p.add_argument("--target-rel-error", metavar="E", type=float,
                   help="stopping rule: run batches until the 95%% half-width of the mean of --qoi "
                        "is <= E * |mean|")
    p.add_argument("--qoi", metavar="NAME", help="quantity controlled by --target-rel-error")
    p.add_argument("--max-samples", metavar="N", type=int,
                   help="stopping rule: at most N realisations (default 16 x the first batch)")
    p.add_argument("--retry-failed", action="store_true", help="with --resume: run failed realisations again")
    p.add_argument("--time-limit", metavar="SECONDS", type=float,
                   help="fail a realisation that runs longer (TimeoutError) and restart its worker")
    p.add_argument("--batch-size", metavar="K", type=int,
                   help="realisations per Dask task (default adaptive, ~0.25 s tasks)")
    p.add_argument("--watchdog", metavar="SECONDS", type=float,
                   help="stop (resumable) after SECONDS without progress: no result and no realisation running "
                        "on a live worker (default: the cluster profile's, else 120; 0: never)")
    p.add_argument("--accept-code-change", action="store_true",
                   help="continue a store although the code behind its numbers changed (recorded in its run "
                        "history); without it such a store is refused, naming what changed")
    p.add_argument("--no-verify", action="store_true",
                   help="continue a store without reading every chunk back first (large stores)")
    p.add_argument("--max-failure-rate", metavar="F", type=float, default=None,
                   help="fail fast: stop (exit 2, resumable) when more than this fraction of the finished "
                        "realisations of the run failed, judged after 50 (default 0.5); a run whose first 5 "
                        "realisations all fail always stops, unless F is 1 (never stop)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar / progress lines")
    p.set_defaults(func=main)


def _sigterm(signum, frame):  # pragma: no cover - exercised through subprocess tests
    raise KeyboardInterrupt


def main(args) -> int:
    from uqdrill.study import load_study
    from uqdrill.study.options import RunOptions

    if args.no_progress:
        progress = False
    else:
        progress = True if sys.stderr.isatty() else "log"
    # every flag checked once, as typed, before the study file runs
    options = RunOptions(store=args.store, scheduler=args.scheduler, cluster=args.cluster, workers=args.workers,
                         resume=args.resume, n_samples=args.n_samples, target_rel_error=args.target_rel_error,
                         qoi=args.qoi, max_samples=args.max_samples, retry_failed=args.retry_failed,
                         accept_code_change=args.accept_code_change, verify=not args.no_verify, progress=progress,
                         batch_size=args.batch_size, time_limit=args.time_limit, watchdog=args.watchdog,
                         max_failure_rate=args.max_failure_rate, spelling="cli")

    from uqdrill.study.spec import MAX_N_SAMPLES, check_sample_count

    for flag in ("n_samples", "max_samples"):  # bounded before the study file runs, then by memory
        v = getattr(args, flag)
        if v is not None and v > MAX_N_SAMPLES:
            check_sample_count(v, options.flag(flag))
    study = load_study(args.study)
    from uqdrill.study.multifidelity import MultifidelityStudy

    if isinstance(study, MultifidelityStudy):
        return _run_multifidelity(study, args)

    def echo(msg: str) -> None:
        print(f"uqdrill run: {msg}", file=sys.stderr, flush=True)

    from uqdrill.study.driver import WatchdogStop
    from uqdrill.study.failfast import FailureStop
    from uqdrill.study.runner import default_store_path, run_with

    store = args.store or str(default_store_path(study))
    try:
        old = signal.signal(signal.SIGTERM, _sigterm)
    except ValueError:  # pragma: no cover - not the main thread
        old = None
    try:
        ds = run_with(study, options, echo=echo)
    except (KeyboardInterrupt, WatchdogStop, FailureStop) as exc:
        _summary(store, echo, interrupted=True, study_path=args.study,
                 how="interrupted" if isinstance(exc, KeyboardInterrupt) else "stopped",
                 retry=isinstance(exc, FailureStop))
        raise
    finally:
        if old is not None:
            signal.signal(signal.SIGTERM, old)
    del ds
    _summary(store, echo, interrupted=False, study_path=args.study)
    return 0


def _run_multifidelity(mf, args) -> int:
    """A multifidelity study: pilot, allocation, estimation samples, estimates (resumable as it is)."""
    from uqdrill.study.multifidelity import folder, run_multifidelity

    for flag in ("n_samples", "target_rel_error", "max_samples"):
        if getattr(args, flag) is not None:
            raise ValueError(f"--{flag.replace('_', '-')} does not apply to a multifidelity study: its sizes come "
                             "from the pilot and the allocation (budget or half_width in the study file)")

    def echo(msg: str) -> None:
        print(f"uqdrill run: {msg}", file=sys.stderr, flush=True)

    d = args.store or str(folder(mf))
    res = run_multifidelity(mf, d, echo=echo, scheduler=args.scheduler, cluster=args.cluster, workers=args.workers,
                            retry_failed=args.retry_failed, accept_code_change=args.accept_code_change,
                            verify=not args.no_verify, progress=False)
    from uqdrill.study.mf_report import estimate_lines

    for line in estimate_lines(res):
        echo(line)
    echo(f"report: {d}/report.md, {d}/report.html")
    return 0


def _summary(store: str, echo, interrupted: bool, study_path: str, how: str = "interrupted",
             retry: bool = False) -> None:
    from pathlib import Path

    from uqdrill.store.status import status

    if not Path(store).exists():
        return
    try:
        st = status(store)
    except Exception:  # pragma: no cover
        return
    c = st["counts"]
    n = st["n"]
    line = (f"{how if interrupted else 'done'}: {n} realisations: {c['ok']} ok, {c['failed']} failed"
            f" ({100 * c['failed'] / n if n else 0:.1f} %), {c['pending']} pending; store {store}")
    echo(line)
    for msg, k in list(st["errors"].items())[:3]:
        echo(f"  {k} x {msg[:200]}")
    if c["pending"] or retry:
        extra = f" --store {store}" + (" --retry-failed" if retry else "")
        echo(f"continue with: uqdrill run {study_path} --resume{extra}")
