"""Options shared by several commands."""

from __future__ import annotations

import argparse

from ..physics.params import Parameters, parse_assignment


def add_parameter_options(p: argparse.ArgumentParser) -> None:
    p.add_argument("--preset", default="enoc2014", choices=Parameters.preset_names(), help="parameter preset (default enoc2014)")
    p.add_argument(
        "--params", metavar="FILE", default=None, help="parameter file (.toml or .json) to start from instead of a preset"
    )
    p.add_argument(
        "--set",
        dest="assignments",
        metavar="NAME=VALUE",
        action="append",
        default=[],
        help="override one parameter (SI units; repeatable), e.g. --set mu_fs=0.001",
    )


def parameters_from_args(args: argparse.Namespace) -> Parameters:
    changes = dict(parse_assignment(a) for a in args.assignments)
    if getattr(args, "params", None):
        return Parameters.load(args.params).replace(**changes)
    return Parameters.preset(args.preset, **changes)
