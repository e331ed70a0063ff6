"""``uqdrill plot RUN --out DIR``: the paper's figures 3-6 from a saved simulation."""

from __future__ import annotations

import argparse


def register(sub) -> None:
    p = sub.add_parser("plot", help="figures of a saved simulation", description=__doc__)
    p.add_argument("run", metavar="RUN", help="a simulation written by `uqdrill simulate --out` (.zarr or .nc)")
    p.add_argument("--out", metavar="DIR", required=True, help="directory for the PNG figures")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from ..plots import open_run, plot_run

    ds = open_run(args.run)
    if "uqdrill_study_hash" in ds.attrs:
        raise ValueError(f"{args.run!r} is a study store (written by `uqdrill run`), not a simulation; use "
                         f"`uqdrill report {args.run}` for its figures")
    missing = [k for k in ("time", "bit_displacement", "bit_velocity") if k not in ds.variables]
    if missing:
        raise ValueError(f"{args.run!r} is not a simulation written by `uqdrill simulate --out` (it has no "
                         f"{', '.join(missing)})")
    files = plot_run(ds, args.out)
    for f in files:
        print(f)
    return 0
