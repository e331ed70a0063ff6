"""``uqdrill simulate``: one deterministic run of the drillstring model."""

from __future__ import annotations

import argparse
import json
import os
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


def _check_writable(flag: str, path: Path, folders_made: bool) -> None:
    """Refuse an output of ``flag`` that cannot be written, naming it: below a file, in a folder that
    is missing (``folders_made``: the writer makes them) or not writable, or a file where a folder is
    written (``--plots``, a ``.zarr``) or a folder where a file is (``.nc``)."""
    wants_folder = flag == "--plots" or path.suffix == ".zarr"
    if path.exists() and path.is_dir() != wants_folder:
        raise ValueError(f"{flag} {str(path)!r}: it exists and is {'a file' if wants_folder else 'a folder'}; "
                         f"give {'a folder' if wants_folder else 'a file name'} to write")
    up, missing = path.parent, []
    while not up.exists():
        if up.is_symlink():
            raise ValueError(f"{flag} {str(path)!r}: {str(up)!r} is a broken symbolic link")
        missing.append(up)
        up = up.parent
    if not up.is_dir():
        raise ValueError(f"{flag} {str(path)!r}: {str(up)!r} is a file, not a folder, so nothing can be written below it")
    if missing and not folders_made:
        raise ValueError(f"{flag} {str(path)!r}: the folder {str(missing[-1])!r} does not exist; create it first")
    if not os.access(up, os.W_OK | os.X_OK):
        raise ValueError(f"{flag} {str(path)!r}: the folder {str(up)!r} is not writable here")


def run(args: argparse.Namespace) -> int:
    from ..physics.integrate.solver import SimulationError, SolverSettings
    from ..physics.simulation import QOI_NAMES, run_simulation

    params = parameters_from_args(args)
    if args.out and Path(args.out).suffix not in (".zarr", ".nc"):
        raise ValueError(f"--out {args.out!r}: the file name must end in .zarr or .nc")
    if args.out:  # before the simulation: a path that cannot be written would lose its result
        _check_writable("--out", Path(args.out), folders_made=Path(args.out).suffix == ".zarr")
    if args.plots:
        _check_writable("--plots", Path(args.plots), folders_made=True)
    default = SolverSettings()
    if not default.dt_min <= args.dt < float("inf"):  # named as the flag (the solver would name its dt_min)
        raise ValueError(f"--dt {args.dt!r}: the nominal time step must be a number >= {default.dt_min:g} s")
    solver = SolverSettings(method=args.method, dt=args.dt, dt_contact=min(default.dt_contact, args.dt))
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
