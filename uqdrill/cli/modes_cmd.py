"""``uqdrill modes``: linear modes of the drillstring and the reduced basis."""

from __future__ import annotations

import argparse
import json
import sys

from .common import add_parameter_options, parameters_from_args


def register(sub) -> None:
    p = sub.add_parser("modes", help="linear modes and the reduced basis", description=__doc__)
    add_parameter_options(p)
    p.add_argument("--elements", type=int, default=500, help="number of finite elements (default 500)")
    p.add_argument("--max-modes", type=int, default=None, help="list the K lowest modes (default: the basis and the first mode above each band)")
    p.add_argument("--bending-hz", type=float, default=10.0, help="bending band upper limit [Hz]")
    p.add_argument("--axial-hz", type=float, default=200.0, help="axial band upper limit [Hz]")
    p.add_argument("--torsional-hz", type=float, default=200.0, help="torsional band upper limit [Hz]")
    p.add_argument("--json", action="store_true", help="print a JSON list of modes")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from ..physics.fe import assemble
    from ..physics.rom import Bands, reduced_basis

    if args.max_modes is not None and args.max_modes < 1:
        raise ValueError(f"--max-modes = {args.max_modes} must be >= 1")
    params = parameters_from_args(args)
    bands = Bands(args.bending_hz, args.axial_hz, args.torsional_hz)
    fe = assemble(params, args.elements)
    rb = reduced_basis(fe, bands, min_modes=args.max_modes or 0)
    modes = rb.analysis.modes
    if args.max_modes is not None:
        modes = modes[: args.max_modes]
    if args.json:
        json.dump([m.as_dict() for m in modes], sys.stdout, indent=1)
        sys.stdout.write("\n")
        return 0
    print(params.summary())
    print(rb.summary())
    print(f"{'#':>4} {'f [Hz]':>11} {'kind':<10} {'plane':<5} {'basis':<5} energy share (axial/torsional/xy/xz)")
    for m in modes:
        s = m.energy_share
        print(
            f"{m.index:>4} {m.frequency_hz:>11.5f} {m.kind:<10} {m.plane or '-':<5} {'yes' if m.in_basis else 'no':<5} "
            f"{s['axial']:.2f}/{s['torsional']:.2f}/{s['bending_xy']:.2f}/{s['bending_xz']:.2f}"
        )
    return 0
