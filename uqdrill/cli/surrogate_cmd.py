"""``uqdrill surrogate STORE --qoi NAME [--degree D]``: a polynomial chaos surrogate of a finished store."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

DESCRIPTION = """\
Fit a polynomial chaos expansion (PCE) of one or more scalar quantities to a study store (any
sampling rule): the orthonormal polynomial basis of the study's own joint input distribution
(chaospy), truncated at total degree D, fitted by least squares to every usable realisation.
Prints the validation Q^2 (leave-one-out by default) and the first and total Sobol' indices
from the coefficients, and saves the surrogate as JSON (load it with uqdrill.surrogate.load).
The inputs must be independent. See docs/sensitivity.md.
"""

EPILOG = """\
examples:
  uqdrill surrogate results/sensitivity.zarr --qoi rop --degree 2
  uqdrill surrogate results/quick.zarr --qoi rop stick_slip_severity            # degree chosen by Q^2
  uqdrill surrogate results/quick.zarr --qoi rop --validation kfold --folds 5 --out rop_pce.json
"""


def _degree(text: str):
    if text == "auto":
        return "auto"
    try:
        v = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"a total degree >= 1 or 'auto', got {text!r}") from None
    if v < 1:
        raise argparse.ArgumentTypeError(f"a total degree >= 1 or 'auto', got {text!r}")
    return v


def register(subparsers) -> None:
    p = subparsers.add_parser("surrogate", help="polynomial chaos surrogate of a store's quantity (Q^2, Sobol' indices)",
                              description=DESCRIPTION, epilog=EPILOG,
                              formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("store", metavar="STORE", help="study store (zarr directory) written by uqdrill run")
    p.add_argument("--qoi", metavar="NAME", nargs="+", action="extend", required=True,
                   help="scalar quantities to fit (one surrogate each)")
    p.add_argument("--degree", type=_degree, default="auto",
                   help="total degree of the expansion, or 'auto' (best validation Q^2; default)")
    p.add_argument("--validation", choices=("loo", "kfold"), default="loo",
                   help="leave-one-out (closed form, default) or K-fold cross-validation")
    p.add_argument("--folds", type=int, default=10, metavar="K", help="folds of --validation kfold (default 10)")
    p.add_argument("--study", metavar="STUDY.py", default=None,
                   help="take the joint input distribution from this study file (default: rebuilt from the store)")
    p.add_argument("--out", metavar="PATH", default=None,
                   help="JSON file (one --qoi) or directory (default: <store>_report/pce_<qoi>.json)")
    p.set_defaults(func=run)


def run(args) -> int:
    from uqdrill import surrogate
    from uqdrill.report import default_out_dir
    from uqdrill.store.reader import open_store

    if args.folds < 2:
        raise ValueError(f"--folds must be at least 2, got {args.folds}")
    ds = open_store(args.store)
    study = None
    if args.study:
        from uqdrill.study import load_study

        study = load_study(args.study)
    for qoi in dict.fromkeys(args.qoi):
        pce = surrogate.fit(ds, qoi, degree=args.degree, study=study, validation=args.validation, k=args.folds)
        pce.store = str(args.store)
        if args.out and len(args.qoi) == 1 and args.out.endswith(".json"):
            path = Path(args.out)
        else:
            path = (Path(args.out) if args.out else default_out_dir(args.store)) / f"pce_{qoi}.json"
        pce.save(path)
        print(pce.summary())
        if pce.q2 < 0.9:
            print(f"  note: Q^2 = {pce.q2:.3g} < 0.9: the expansion explains the data poorly; its indices are "
                  "indicative only (try another degree, or more realisations)")
        print(f"  saved: {path}")
    sys.stdout.flush()
    return 0
