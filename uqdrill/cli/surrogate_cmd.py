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
    p.add_argument("--design-point", type=int, default=None, metavar="K",
                   help="design stores: fit at design point K (0 .. D-1; the rows of that point) - the design "
                        "variables are not random inputs, a surrogate over all points would mix D models")
    p.add_argument("--out", metavar="PATH", default=None,
                   help="JSON file (one --qoi) or directory (default: <store>_report/pce_<qoi>.json)")
    p.set_defaults(func=run)


def _design_rows(ds, k):
    """The rows of design point ``k`` of a design store (ValueError without it); other stores as they are."""
    import numpy as np

    from uqdrill.store.schema import Attr, json_attr

    design = json_attr(ds.attrs, Attr.DESIGN, None)
    if not isinstance(design, dict):
        if k is not None:
            raise ValueError(f"--design-point {k}: {ds.encoding.get('source', 'the store')} is not a design store")
        return ds
    n = int(design.get("n_points") or 0)
    names = ", ".join(design.get("variables", []))
    if k is None:
        raise ValueError(f"a design store ({n} design points over {names}): the design variables are not random "
                         f"inputs, so one surrogate over every row mixes {n} models; choose one with "
                         f"--design-point K (0 .. {n - 1})")
    if not 0 <= k < n:
        raise ValueError(f"--design-point {k} is outside 0 .. {n - 1} (the store has {n} design points)")
    return ds.isel(realization=np.flatnonzero(np.asarray(ds["design_point"].values) == k))


def _excluded(ds, qoi: str) -> str | None:
    """A note on the rows the fit leaves out (failed, pending, non-finite), None when it uses them all."""
    import numpy as np

    from uqdrill.store.schema import Status

    st = np.asarray(ds["status"].values)
    if qoi not in ds.variables:
        return None
    ok = st == Status.OK
    nonfinite = int(np.sum(ok & ~np.isfinite(np.asarray(ds[qoi].values, dtype=float))))
    failed, pending = int(np.sum(st == Status.FAILED)), int(np.sum(st == Status.PENDING))
    if not (failed or pending or nonfinite):
        return None
    parts = [f"{n} {w}" for n, w in ((failed, "failed"), (pending, "pending"), (nonfinite, "with a non-finite value"))
             if n]
    return (f"note: {qoi}: fitted to {int(ok.sum()) - nonfinite} of {st.size} realisations ({', '.join(parts)} "
            "left out; failed ones may lie where the model breaks, outside what the surrogate has seen)")


def run(args) -> int:
    from uqdrill import surrogate
    from uqdrill.report import default_out_dir
    from uqdrill.store.reader import open_store

    if args.folds < 2:
        raise ValueError(f"--folds must be at least 2, got {args.folds}")
    ds = open_store(args.store)
    ds = _design_rows(ds, args.design_point)
    study = None
    if args.study:
        from uqdrill.study import load_study

        study = load_study(args.study)
    for qoi in dict.fromkeys(args.qoi):  # every name checked before the first fit is written
        surrogate.check_fittable(ds, qoi)
    for qoi in dict.fromkeys(args.qoi):
        note = _excluded(ds, qoi)
        if note:
            print(note)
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
