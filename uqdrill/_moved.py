"""Deprecated import paths of the uqdrill physics, kept working for one release.

The physics (``params``, ``fe``, ``rom``, ``forces``, ``integrate``, ``simulation``, ``model``,
``random_matrices``, ``determinism``) lives in :mod:`uqdrill.physics` since uqdrill 0.2. An
import of an old path (``import uqdrill.integrate.solver``, ``from uqdrill.params import
Parameters``) warns with a DeprecationWarning and gives the module of the new path itself
(one module object under both names, so a monkeypatch or an ``isinstance`` sees one class).
"""

from __future__ import annotations

import importlib
import importlib.abc
import importlib.util
import sys
import warnings

#: the old top-level names of the physics, each now ``uqdrill.physics.<name>``
MOVED = ("params", "fe", "rom", "forces", "integrate", "simulation", "model", "random_matrices", "determinism")
_PREFIX = "uqdrill."


def new_name(fullname: str) -> str | None:
    """``uqdrill.physics.X...`` for an old ``uqdrill.X...`` path of the physics, else None."""
    if not fullname.startswith(_PREFIX):
        return None
    rest = fullname[len(_PREFIX):]
    if rest.split(".", 1)[0] not in MOVED:
        return None
    return f"{_PREFIX}physics.{rest}"


class _MovedFinder(importlib.abc.MetaPathFinder, importlib.abc.Loader):
    def find_spec(self, fullname, path=None, target=None):
        new = new_name(fullname)
        if new is None or importlib.util.find_spec(new) is None:
            return None
        return importlib.util.spec_from_loader(fullname, self, is_package=False)

    def create_module(self, spec):
        new = new_name(spec.name)
        warnings.warn(f"{spec.name} moved to {new}; the old path works until uqdrill 0.3",
                      DeprecationWarning, stacklevel=2)
        module = importlib.import_module(new)
        _SPECS[module.__name__] = module.__spec__
        return module

    def exec_module(self, module):
        # the import system put the alias's spec on the module: give it back its own
        module.__spec__ = _SPECS.get(module.__name__, module.__spec__)


_SPECS: dict = {}


def install() -> None:
    if not any(isinstance(f, _MovedFinder) for f in sys.meta_path):
        sys.meta_path.insert(0, _MovedFinder())
