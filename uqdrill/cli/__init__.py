"""Command-line interface: ``uqdrill <command> ...``.

Each sub-command lives in its own module of this package exposing
``register(subparsers)``; the module adds its parser and sets ``func`` to a
callable ``func(args) -> int``. A module may list in ``PRELOAD`` the modules its
command imports when it runs (see `main`).
"""

from __future__ import annotations

import argparse
import gc
import importlib
import importlib.util
import sys

# Order of the commands in --help.
_COMMAND_MODULES = ("modes", "simulate", "plot", "run", "status", "report", "surrogate", "window")


def build_parser(command: str | None = None) -> argparse.ArgumentParser:
    """The parser of every command, or of ``command`` alone (`main`, when the arguments name one: the other
    commands' modules, and what they import for their options' defaults, are not imported)."""
    from uqdrill.version import __version__

    parser = argparse.ArgumentParser(
        prog="uqdrill",
        description="Monte Carlo uncertainty quantification of horizontal drillstring dynamics",
    )
    parser.add_argument("--version", action="version", version=f"uqdrill {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name in _COMMAND_MODULES:
        if command is not None and name != command:
            continue
        modname = f"{__name__}.{name}_cmd"
        if importlib.util.find_spec(modname) is None:
            continue
        importlib.import_module(modname).register(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    """Run the command of ``argv`` (default: the process's arguments); its exit status.

    Run as the program (``argv`` None: ``uqdrill ...``, ``python -m uqdrill ...``), the cyclic garbage
    collector is kept off the objects of the imported libraries (`_freeze_imports`), and frozen again
    when the command ends: otherwise each full collection, and the collections of the interpreter's
    exit, walk every object of numpy, scipy and numba. Called with ``argv`` from Python, the collector
    is left alone."""
    program = argv is None
    first = (sys.argv[1:] if argv is None else argv)[:1]
    parser = build_parser(first[0] if first and first[0] in _COMMAND_MODULES else None)
    args = parser.parse_args(argv)
    if not getattr(args, "func", None):
        parser.print_help()
        return 2
    try:
        if program:
            _freeze_imports(args.func)
        return int(args.func(args) or 0)
    except (ValueError, FileNotFoundError, FileExistsError) as exc:
        print(f"uqdrill {args.command}: error: {_one_line(exc)}", file=sys.stderr)
        return 2
    except OSError as exc:  # disk full, read-only file system, permissions, ...
        what = exc.strerror or str(exc) or type(exc).__name__
        where = f": {exc.filename}" if getattr(exc, "filename", None) else ""
        print(f"uqdrill {args.command}: error: {type(exc).__name__}: {what}{where}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"uqdrill {args.command}: interrupted", file=sys.stderr)
        return 130
    finally:
        if program:
            gc.freeze()  # the process ends: nothing left that a collection needs to walk


def _freeze_imports(func) -> None:
    """Import the modules that the module of ``func`` lists in ``PRELOAD`` with the cyclic garbage
    collector off (imports leave no cyclic garbage to collect), then move every object alive into the
    collector's permanent generation (`gc.freeze`): later collections walk only the command's own
    objects. Only the objects that exist now are frozen; what the command makes is collected as usual."""
    names = getattr(sys.modules.get(getattr(func, "__module__", "")), "PRELOAD", ())
    enabled = gc.isenabled()
    gc.disable()
    try:
        for name in names:
            importlib.import_module(name)
    finally:
        if enabled:
            gc.enable()
    gc.freeze()


def _one_line(exc: BaseException) -> str:
    """The message on one line (a study-file syntax error keeps its indented source lines)."""
    text = str(exc) or type(exc).__name__
    return text if "\n    " in text else " ".join(text.split("\n"))


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
