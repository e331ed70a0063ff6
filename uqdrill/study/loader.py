"""Study files: a Python script that defines a module-level ``study = Study(...)``.

The script runs in a fresh module whose functions and classes are pickled by value, so
a model defined in the study file reaches the Dask workers without being importable there.
The study file's directory is put on ``sys.path`` (last: after the standard library and
site-packages, so a study or helper named like one of their modules, ``random.py``, does not
replace it in the driver or the workers; a helper the study imports under such a name is
refused in one line), so that it can import helper modules next to it; those local modules are pickled by value too (the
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
#: folders of study files this module put on sys.path
_STUDY_FOLDERS: set[str] = set()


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
    # after the standard library and site-packages: a study file or a helper named like one of
    # their modules (random.py, queue.py) must not replace it, here or in the workers (which
    # inherit sys.path); one the study imports by that name is refused below
    _put_on_path(folder)
    _forget_local_modules(path.resolve().parent)
    _refuse_shadowing(path)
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
    except (Exception, SystemExit) as exc:
        lineno = None
        for frame in traceback.extract_tb(exc.__traceback__):
            if frame.filename == str(path):
                lineno = frame.lineno
        where = f"{path}:{lineno}" if lineno else str(path)
        if isinstance(exc, SystemExit):  # not the run's exit status: a study file only defines `study`
            raise ValueError(f"{where}: the study file called sys.exit ({exc.code!r}) while loading; a study file "
                             "must define `study = Study(...)` and not exit (guard script code with "
                             "`if __name__ == \"__main__\":`)") from None
        raise ValueError(f"{where}: error in study file: {type(exc).__name__}: {exc}") from None
    study = module.__dict__.get("study")
    if study is None:
        raise ValueError(f"{path}: the study file must define a module-level `study = Study(...)`")
    from .multifidelity import MultifidelityStudy

    if isinstance(study, MultifidelityStudy):  # its high-fidelity study is the file's study
        object.__setattr__(study.study, "_source_file", str(path.resolve()))
        _ship_local_modules(path.resolve())
        return study
    if not isinstance(study, Study):
        raise ValueError(f"{path}: `study` is a {type(study).__name__}, not a uqdrill.study.Study")
    try:
        study.validate()
    except ValueError as exc:
        raise ValueError(f"{path}: {exc}") from None
    object.__setattr__(study, "_source_file", str(path.resolve()))
    _ship_local_modules(path.resolve())
    return study


def _put_on_path(folder: str) -> None:
    """``folder`` after every other entry of ``sys.path`` but before the folders of studies
    loaded earlier (a later study's helper of the same name is its own). A folder the
    interpreter put there itself (a script's folder) stays where it is."""
    if folder in sys.path and folder not in _STUDY_FOLDERS:
        return
    while folder in sys.path:
        sys.path.remove(folder)
    ours = [i for i, p in enumerate(sys.path) if p in _STUDY_FOLDERS]
    sys.path.insert(ours[0] if ours else len(sys.path), folder)
    _STUDY_FOLDERS.add(folder)


def _refuse_shadowing(path: Path) -> None:
    """A module next to the study file that the study imports under the name of a module of the
    standard library or site-packages would not be the one imported (that one comes first on
    ``sys.path``): refused in one line, naming both."""
    from .code import _imports, is_local_file

    folder = path.resolve().parent
    for name in dict.fromkeys(n.split(".")[0] for n in _imports(path, None)):
        local = next((p for p in (folder / f"{name}.py", folder / name / "__init__.py") if p.is_file()), None)
        if local is None or local.resolve() == path.resolve():
            continue
        mod = sys.modules.get(name)
        origin = getattr(mod, "__file__", None) if mod is not None else None
        if mod is None:
            try:
                spec = importlib.util.find_spec(name)
            except (ImportError, ValueError):
                continue
            origin = spec.origin if spec is not None else None
            if spec is not None and origin in (None, "built-in", "frozen"):
                origin = origin or "built-in"
        if origin is None or (origin not in ("built-in", "frozen") and Path(origin).resolve() == local.resolve()):
            continue
        if origin not in ("built-in", "frozen") and is_local_file(origin):
            continue
        where = "the standard library" if name in sys.stdlib_module_names else "an installed package"
        raise ValueError(f"{path}: the study imports {name!r}, but {local.relative_to(folder)} next to it has the "
                         f"name of a module of {where} ({origin}), which Python imports instead; rename "
                         f"{local.relative_to(folder)}")


def _forget_local_modules(folder: Path) -> None:
    """Local modules under the study's folder imported before (a study loaded again in one
    process) are imported afresh, as a new ``uqdrill run`` would: the code that runs is the
    code on disk, the code the study identity digests."""
    from .code import is_local_file

    for name, mod in list(sys.modules.items()):
        f = getattr(mod, "__file__", None)
        if not f or name.startswith("uqdrill") or name in ("__main__", "__mp_main__"):
            continue  # the running script (a driver next to the study) is not a helper of it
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
