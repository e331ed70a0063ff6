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

    files = plot_run(open_run(args.run), args.out)
    for f in files:
        print(f)
    return 0
