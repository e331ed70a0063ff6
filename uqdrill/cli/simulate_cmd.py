"""``uqdrill simulate``: one deterministic run of the drillstring model."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from .common import add_parameter_options, parameters_from_args

#: the modules `run` imports, imported before it when run as the program (`uqdrill.cli.main`)
PRELOAD = ("uqdrill.physics.simulation",)


def register(sub) -> None:
    p = sub.add_parser("simulate", help="one deterministic simulation", description=__doc__)
    add_parameter_options(p)
    p.add_argument("--t-end", type=float, default=20.0, help="simulated time [s] (default 20)")
    p.add_argument("--elements", type=int, default=500, help="number of finite elements (default 500)")
    p.add_argument("--transient", type=float, default=0.0, help="time [s] excluded from the quantities of interest")
    p.add_argument("--output-interval", type=float, default=1e-3, help="output grid spacing [s] (default 1e-3)")
    p.add_argument("--method", choices=("newton", "fixed_point"), default="newton", help="Newmark iteration")
    p.add_argument("--dt", type=float, default=2.5e-3, help="nominal time step [s] (default 2.5e-3)")
    p.add_argument("--out", metavar="FILE", help="write the Dataset to FILE.zarr or FILE.nc")
    p.add_argument("--plots", metavar="DIR", help="write the figures (paper figures 3-6) into DIR")
    p.add_argument("--json", action="store_true", help="print the scalar quantities of interest as JSON")
    p.add_argument("--keep-modal", action="store_true", help="keep the modal coordinates in the written Dataset")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from ..physics.integrate.solver import SimulationError, SolverSettings
    from ..physics.simulation import QOI_NAMES, run_simulation

    params = parameters_from_args(args)
    if args.out and Path(args.out).suffix not in (".zarr", ".nc"):
        raise ValueError(f"--out {args.out!r}: the file name must end in .zarr or .nc")
    solver = SolverSettings(method=args.method, dt=args.dt, dt_contact=min(SolverSettings().dt_contact, args.dt))
    import warnings

    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)  # printed below, from the dataset
            outputs = run_simulation(
                params,
                t_end=args.t_end,
                n_elements=args.elements,
                transient=args.transient,
                output_interval=args.output_interval,
                solver=solver,
                progress=False if args.no_progress else None,
                keep_modal_coordinates=bool(args.keep_modal),
            )
    except SimulationError as exc:
        print(f"uqdrill simulate: {exc}", file=sys.stderr)
        return 3
    # the xarray Dataset only when it is written or plotted
    ds = outputs.to_dataset() if (args.out or args.plots) else outputs
    if args.out:
        out = Path(args.out)
        if out.suffix == ".nc":
            ds.to_netcdf(out)
        else:
            ds.to_zarr(out, mode="w", consolidated=False)
    if args.plots:
        from ..plots import plot_run

        plot_run(ds, args.plots)
    q = {k: float(outputs[k]) for k in QOI_NAMES}
    if args.json:
        print(json.dumps(q))
    else:
        st = json.loads(outputs.attrs["solver_stats"])
        print(f"simulated {args.t_end:g} s with {args.elements} elements, {outputs.attrs['basis_size']} modes "
              f"in {st['wall_time']:.1f} s ({st['steps']} steps, {st['rejected_steps']} rejected, min step {st['min_step']:.2g} s)")
        for k, v in q.items():
            print(f"  {k:<26} {v:.6g} {outputs.variables[k][2]['units']}")
        from ..physics.simulation import warnings_of

        for w in warnings_of(outputs):
            print(f"warning: {w['name']}: {w['message']}")
        if args.out:
            print(f"results: {args.out}")
        if args.plots:
            print(f"figures: {args.plots}")
    return 0
