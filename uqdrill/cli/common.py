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
        help="override one parameter (repeatable); a bare number is SI, a unit may be given: --set mu_fs=0.001, "
             "--set omega=50rpm, --set v0=5m/h",
    )


def assignment(text: str):
    """``name=value`` of --set; the value may carry a unit (``omega=50rpm``, ``v0=5m/h``), converted to SI
    by pint; a bare number is SI. (In the CLI, not in uqdrill.physics: the physics' code identity stays.)"""
    from ..physics.params import PARAMETER_UNITS
    from ..units import parse_value

    try:
        return parse_assignment(text)
    except ValueError:
        name, sep, raw = (x.strip() for x in text.partition("="))
        if not sep or name not in PARAMETER_UNITS:
            raise
        try:
            return name, parse_value(raw, PARAMETER_UNITS[name], what=f"parameter {name!r}")
        except ValueError as exc:
            raise ValueError(f"{exc} (a bare number is in SI units: {PARAMETER_UNITS[name]})") from None


def parameters_from_args(args: argparse.Namespace) -> Parameters:
    changes = dict(assignment(a) for a in args.assignments)
    if getattr(args, "params", None):
        try:
            base = Parameters.load(args.params)
        except ValueError as exc:  # the file's own mistake, named with the file
            raise ValueError(f"--params {args.params!r}: {exc}") from None
        except OSError as exc:
            raise ValueError(f"--params {args.params!r}: cannot be read ({exc.strerror or exc})") from None
        except (TypeError, KeyError, AttributeError) as exc:
            raise ValueError(f"--params {args.params!r}: not a parameter file: it must hold a table of parameter "
                             f"names and values ({type(exc).__name__}: {exc})") from None
        return base.replace(**changes)
    return Parameters.preset(args.preset, **changes)
