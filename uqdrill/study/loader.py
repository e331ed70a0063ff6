"""Study files: a Python script that defines a module-level ``study = Study(...)``.

The script runs in a fresh module whose functions and classes are pickled by value, so
a model defined in the study file reaches the Dask workers without being importable there.
As for ``python STUDY.py``, the study file's directory is put on ``sys.path``, so that it
can import helper modules next to it; those local modules are pickled by value too (the
workers need not have them), and they are part of the study's code identity
(:mod:`uqdrill.study.code`): a changed helper makes ``--resume`` refuse.
"""

from __future__ import annotations

import importlib.util
import itertools
import re
import sys
import traceback
from pathlib import Path

from .spec import Study

__all__ = ["load_study"]

_loaded_counter = itertools.count()
#: local modules imported by the study files loaded so far (imported afresh by the next load)
_STUDY_MODULES: set[str] = set()


def load_study(path: str | Path) -> Study:
    """Execute a study script and return its module-level ``study`` (validated).

    Errors (missing file, syntax error, exception while running the script, missing or
    wrong ``study``, invalid study) raise FileNotFoundError / ValueError naming the file and line.
    """
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"study file {str(path)!r} does not exist")
    source = path.read_text()
    try:
        code = compile(source, str(path), "exec")
    except SyntaxError as exc:
        line = (exc.text or "").rstrip("\n")
        caret = ""
        if line and exc.offset:
            caret = "\n    " + " " * (max(exc.offset, 1) - 1) + "^"
        raise ValueError(f"{path}:{exc.lineno}: syntax error in study file: {exc.msg}"
                         + (f"\n    {line}{caret}" if line else "")) from None
    folder = str(path.resolve().parent)
    if folder in sys.path:
        sys.path.remove(folder)
    sys.path.insert(0, folder)
    _forget_local_modules(path.resolve().parent)
    modname = f"uqdrill_study_{re.sub(r'[^A-Za-z0-9_]', '_', path.stem)}_{next(_loaded_counter)}"
    spec = importlib.util.spec_from_loader(modname, loader=None, origin=str(path))
    module = importlib.util.module_from_spec(spec)
    module.__file__ = str(path)
    sys.modules[modname] = module
    try:
        import cloudpickle

        # functions and classes of the study file travel to the workers by value
        cloudpickle.register_pickle_by_value(module)
    except (ImportError, ValueError):  # pragma: no cover
        pass
    try:
        exec(code, module.__dict__)
    except Exception as exc:
        lineno = None
        for frame in traceback.extract_tb(exc.__traceback__):
            if frame.filename == str(path):
                lineno = frame.lineno
        where = f"{path}:{lineno}" if lineno else str(path)
        raise ValueError(f"{where}: error in study file: {type(exc).__name__}: {exc}") from None
    study = module.__dict__.get("study")
    if study is None:
        raise ValueError(f"{path}: the study file must define a module-level `study = Study(...)`")
    if not isinstance(study, Study):
        raise ValueError(f"{path}: `study` is a {type(study).__name__}, not a uqdrill.study.Study")
    try:
        study.validate()
    except ValueError as exc:
        raise ValueError(f"{path}: {exc}") from None
    object.__setattr__(study, "_source_file", str(path.resolve()))
    _ship_local_modules(path.resolve())
    return study


def _forget_local_modules(folder: Path) -> None:
    """Local modules under the study's folder imported before (a study loaded again in one
    process) are imported afresh, as a new ``uqdrill run`` would: the code that runs is the
    code on disk, the code the study identity digests."""
    from .code import is_local_file

    for name, mod in list(sys.modules.items()):
        f = getattr(mod, "__file__", None)
        if not f or name.startswith("uqdrill"):
            continue
        if name in _STUDY_MODULES:  # a helper of a study loaded before (maybe another one of that name)
            del sys.modules[name]
            continue
        try:
            p = Path(f).resolve()
        except (OSError, RuntimeError):  # pragma: no cover
            continue
        if folder in p.parents and is_local_file(p):
            del sys.modules[name]


def _ship_local_modules(path: Path) -> None:
    """Local modules the study file imports (next to it or below) travel to the workers by value."""
    try:
        import cloudpickle
    except ImportError:  # pragma: no cover
        return
    from .code import local_modules

    modules, _ = local_modules([(path, None)])
    _STUDY_MODULES.update(modules)
    for name, file in modules.items():
        mod = sys.modules.get(name)
        if mod is None or path.parent not in file.parents:
            continue
        try:
            cloudpickle.register_pickle_by_value(mod)
        except (ValueError, TypeError):  # pragma: no cover
            pass
