"""``uqdrill window STUDY.py``: is the study's window [transient, t_end] past the spin-up and long enough?"""

from __future__ import annotations

import argparse

DESCRIPTION = """\
Run a pilot of long trajectories of a drillstring study (the median point of its distribution plus
--samples random points, and --corners of the support) with --twins twin trajectories each
(mu_fs x (1 + 1e-9 u), as Study(replicates=R)), and give per quantity: the spin-up (MSER-5), the
long-window average with its within-trajectory error (batch means / integrated autocorrelation
time), the window needed for a relative half-width --target, and the bias of the study's window
against the long one. Writes <store>.window.json (+ .csv, .png) next to the study's store, where
`uqdrill report` finds it. For a multifidelity study (MultifidelityStudy), the check is that of its
high-fidelity study, each nested window ({"stop": t1}: [transient, t1]) judged beside the study's
own, and the JSON goes next to the high-fidelity store (results/<name>.mf/high.window.json). See
docs/time-averages.md ("The window check")."""


def _window(text: str) -> tuple[float, float]:
    try:
        a, b = (float(v) for v in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected START,END in seconds, got {text!r}") from None
    return a, b


def register(subparsers) -> None:
    from uqdrill.study.options import WINDOW_SAMPLES, WINDOW_T_END, WINDOW_TWINS

    p = subparsers.add_parser("window", help="check a study's time window (spin-up, trajectory noise, bias)",
                              description=DESCRIPTION, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("study", metavar="STUDY.py", help="study script defining `study = Study(...)` or a MultifidelityStudy (drillstring model)")
    p.add_argument("--t-end", type=float, default=None,
                   help=f"length of the long trajectories [s] (longer than the study's t_end; default {WINDOW_T_END:g}, "
                        "or 1.5 x the study's t_end when that is longer)")
    p.add_argument("--twins", type=int, default=WINDOW_TWINS, help=f"twin trajectories per point (default {WINDOW_TWINS}; >= 1)")
    p.add_argument("--samples", type=int, default=WINDOW_SAMPLES,
                   help=f"random pilot points beside the median point (default {WINDOW_SAMPLES})")
    p.add_argument("--corners", action="store_true", help="add the corners of the support (at most 3 inputs)")
    p.add_argument("--qoi", metavar="NAME", nargs="+", default=None, help="quantities to check (default: all covered)")
    p.add_argument("--target", type=float, default=None, metavar="E",
                   help="relative 95 %% half-width of the trajectory noise the needed window aims at (default: the "
                        "tolerance)")
    p.add_argument("--tolerance", type=float, default=None, metavar="E",
                   help="relative bias a window may have (default 1 %% for rop and mean_weight_on_bit, 3 %% otherwise)")
    p.add_argument("--noise", choices=("twins", "within"), default=None,
                   help="trajectory noise of the needed window: the twins' spread (default with 3 or more twins) or "
                        "the within-trajectory estimate (integrated autocorrelation time)")
    p.add_argument("--window", type=_window, action="append", default=[], metavar="START,END",
                   help="another window to judge beside the study's own (repeatable)")
    p.add_argument("--elements", type=int, default=None, help="another mesh for the pilot (default: the study's)")
    p.add_argument("--out", metavar="FILE", default=None,
                   help="the check's JSON (default: results/<name>.window.json, next to the study's store)")
    p.add_argument("--store", metavar="PATH", default=None, help="the study's store (the check is written next to it)")
    where = p.add_mutually_exclusive_group()
    where.add_argument("--scheduler", metavar="ADDR", help="a running Dask scheduler ('synchronous': in this process)")
    where.add_argument("--cluster", metavar="PROFILE", help="cluster profile (as uqdrill run)")
    p.add_argument("--workers", type=int, default=None, help="worker processes (default: one per core, at most one per run)")
    p.add_argument("--no-figure", action="store_true", help="no PNG figure")
    p.set_defaults(func=run)


def run(args) -> int:
    from uqdrill.study import load_study
    from uqdrill.study.runner import default_store_path
    from uqdrill.study.window import check_window, default_check_path, format_table, write_check

    from uqdrill.study.multifidelity import MultifidelityStudy

    study = load_study(args.study)
    windows = list(args.window)
    if isinstance(study, MultifidelityStudy):  # the high-fidelity study, and its nested windows beside its own
        from uqdrill.study.mf_estimates import HIGH, folder

        mf, study = study, study.study
        t0 = study.adapter.face.settings(study.simulation).transient
        windows += [(t0, t1) for t1 in sorted(set(mf.nested_windows.values()))]
        store = args.store or folder(mf) / f"{HIGH}.zarr"
    else:
        store = args.store or default_store_path(study)
    out = args.out or default_check_path(store)
    res = check_window(study, t_end=args.t_end, twins=args.twins, samples=args.samples, corners=args.corners,
                       qois=args.qoi, target=args.target, tolerance=args.tolerance, windows=windows,
                       n_elements=args.elements, noise=args.noise, scheduler=args.scheduler, cluster=args.cluster, workers=args.workers)
    print(format_table(res))
    paths = write_check(res, out, with_figure=not args.no_figure)
    print("written: " + ", ".join(map(str, paths)))
    return 0
