"""``uqdrill report STORE [--out DIR] [--qoi NAME ...]``: statistics and convergence report."""

from __future__ import annotations

import argparse
import math
import sys


def _threshold(text: str) -> tuple[str, float | str]:
    """NAME=VALUE: a bare number (in the stored unit, SI for the drillstring) or a number with a unit
    (``rop=3m/h``), converted when the store's unit is known."""
    name, sep, val = text.partition("=")
    name, val = name.strip(), val.strip()
    if not sep or not name:
        raise argparse.ArgumentTypeError(f"expected NAME=VALUE, got {text!r}")
    try:
        v = float(val)
    except ValueError:
        from uqdrill.units import registry

        try:
            q = registry().parse_expression(val)
            mag = float(getattr(q, "magnitude", q))
        except Exception:
            raise argparse.ArgumentTypeError(f"threshold of {name!r} is not a number or a number with a unit "
                                             f"(e.g. {name}=3m/h): {val!r}") from None
        if not math.isfinite(mag):
            raise argparse.ArgumentTypeError(f"threshold of {name!r} must be a finite number, got {val!r}")
        return name, val
    if not math.isfinite(v):
        raise argparse.ArgumentTypeError(f"threshold of {name!r} must be a finite number, got {val!r}")
    return name, v


def _unit_interval(text: str) -> float:
    v = float(text)
    if not 0.0 < v < 1.0:
        raise argparse.ArgumentTypeError(f"must be in (0, 1), got {text}")
    return v


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "report",
        help="statistics and convergence report of a study store (HTML + summary.json/csv)",
        description=(
            "Write report.html (self-contained), summary.json and summary.csv for a study store: run "
            "accounting, statistics with confidence intervals valid for the sampling rule, convergence "
            "figures, PDFs/PMFs, scatter plots with rank correlations, series envelopes and one verdict "
            "line per quantity. See docs/report.md."
        ),
    )
    p.add_argument("store", metavar="STORE", help="study store (zarr directory) written by uqdrill run, or the folder "
                                                  "of a multifidelity study (results/<name>.mf: report.md and "
                                                  "report.html from its estimates)")
    p.add_argument("--out", metavar="DIR", default=None,
                   help="output directory (default: <store>_report/ next to the store, .zarr dropped)")
    p.add_argument("--qoi", metavar="NAME", nargs="+", action="extend", default=None,
                   help="quantities / kept series to report (default: all)")
    p.add_argument("--level", type=_unit_interval, default=0.95, help="confidence level (default 0.95)")
    p.add_argument("--target-rel-error", type=_unit_interval, default=None, metavar="E",
                   help="relative half-width target of the verdicts (default 0.05 = ±5 %%)")
    p.add_argument("--threshold", type=_threshold, action="append", default=[], metavar="NAME=VALUE",
                   help="exceedance threshold P(NAME > VALUE); repeatable (default: chosen from the data). A bare "
                        "number is in the stored unit (SI for the drillstring); give a unit for another: rop=3m/h")
    p.add_argument("--no-bootstrap", action="store_true", help="skip the bootstrap intervals")
    p.add_argument("--n-resamples", type=int, default=999, help="bootstrap resamples (default 999)")
    sur = p.add_mutually_exclusive_group()
    sur.add_argument("--surrogate", dest="surrogate", action="store_true", default=None,
                     help="fit a polynomial chaos expansion per quantity and show its Sobol' indices and Q^2 "
                          "(default: for stores of the saltelli design only)")
    sur.add_argument("--no-surrogate", dest="surrogate", action="store_false",
                     help="no polynomial chaos fit, not even for a saltelli store")
    p.add_argument("--incomplete", choices=("drop_tuple", "pairwise"), default="drop_tuple",
                   help="saltelli stores: leave out a pick-freeze tuple with any missing realisation (drop_tuple, "
                        "default) or use, for each input, every tuple whose A, B and AB_i are present (pairwise)")
    p.set_defaults(func=run)


def _report_multifidelity(args) -> int:
    """The report of a multifidelity study's folder (results/<name>.mf): report.md and report.html from its
    estimates.json, and the estimates printed."""
    from uqdrill.study.mf_report import estimate_lines, report_folder

    res = report_folder(args.store, args.out)
    print("\n".join(estimate_lines(res["result"])))
    print(f"written: {res['markdown']}, {res['html']}")
    return 0


def run(args) -> int:
    from uqdrill.report import build_report
    from uqdrill.study.mf_report import is_multifidelity_folder

    if is_multifidelity_folder(args.store):
        return _report_multifidelity(args)

    if args.n_resamples < 10:
        raise ValueError(f"--n-resamples must be at least 10, got {args.n_resamples}")
    thresholds: dict[str, list[float | str]] = {}
    for name, val in args.threshold:
        thresholds.setdefault(name, []).append(val)
    try:
        res = build_report(
            args.store,
            args.out,
            args.qoi,
            level=args.level,
            target_rel_error=args.target_rel_error,
            thresholds=thresholds,
            bootstrap=not args.no_bootstrap,
            n_resamples=args.n_resamples,
            surrogate=args.surrogate,
            incomplete=args.incomplete,
        )
    except Exception as exc:
        from uqdrill.store.verify import damage_error

        err = damage_error(exc, args.store)
        if err is None:
            raise
        raise err from None
    from uqdrill.report.html import DIAGNOSTICS, accounting_line, answer_rows

    s = res["summary"]
    print(accounting_line(s))
    opt = s.get("optimisation") or {}
    if opt.get("verdict"):
        print(opt["verdict"])
    rows = answer_rows(s)
    if rows:
        lvl = f"{100 * s['level']:g} %"
        w = max(len("quantity"), *(len(r["quantity"]) for r in rows))
        print(f"{'quantity':<{w}}  {'mean':>10}  {lvl + ' interval of the mean':>26}  {'5 %':>10}  {'median':>10}  "
              f"{'95 %':>10}  unit")
        for r in rows:
            g = lambda x: "-" if x is None else f"{x:.4g}"  # noqa: E731
            print(f"{r['quantity']:<{w}}  {g(r['mean']):>10}  {'[' + g(r['ci_low']) + ', ' + g(r['ci_high']) + ']':>26}  "
                  f"{g(r['q05']):>10}  {g(r['q50']):>10}  {g(r['q95']):>10}  {r['units']}")
    for k, d in s["quantities"].items():
        if k not in DIAGNOSTICS:
            print(d["verdict"])
    for note in s.get("threshold_notes") or []:
        print(f"note: {note}")
    from uqdrill.report.intrinsic import intrinsic_lines
    from uqdrill.report.sensitivity import sensitivity_verdicts

    for line in intrinsic_lines(s.get("intrinsic")):
        print(line)
    w = s.get("window") or {}
    for line in [*w.get("warnings", []), *([w["line"]] if w else [])]:
        print(f"warning: {line}" if line in w.get("warnings", []) else line)
    for line in sensitivity_verdicts(s.get("sensitivity") or {}):
        print(line)
    print(f"report: {res['html']}")
    print(f"summary: {res['json']}, {res['csv']}")
    sys.stdout.flush()
    return 0
