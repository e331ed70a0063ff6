"""The code that produces a study's numbers, as digests (store attribute ``uqdrill_code``).

A store must hold the results of one model. The study hash covers what the study declares
(inputs, rule, seed, settings, the model's name); this module covers the code behind it:

* the **study file** (when the study was loaded from one), whole: a helper function or a
  module constant next to the model counts;
* every **local module** the study file, or the module that defines the model, imports,
  directly or through other local modules (local: not in the standard library, not in
  site-packages, not uqdrill itself), and the model's own module;
* the **model function or class** itself, by its source, when no file of it is digested
  (a model defined interactively);
* the **uqdrill physics** (every file of :mod:`uqdrill.physics`: ``params``, ``model``,
  ``simulation``, ``determinism``, ``random_matrices`` (model uncertainty), ``fe``, ``rom``,
  ``forces``, ``integrate``) when the study runs the drillstring or a local module imports
  it (by its path or by an old one, :mod:`uqdrill._moved`): an upgrade of uqdrill that changes the physics is a change of the model, one that
  changes only the stochastic side (``study``, ``store``, ``stats``, ``report``, ``cli``) is not.

* every **module loaded at run time** by the model (``importlib.import_module``,
  ``__import__``, an import inside a function of a module not scanned): the workers record
  the local modules that appeared in ``sys.modules`` while they built the model and ran its
  realisations (:func:`loaded_local_modules`), the driver adds them to the store's identity
  (kind ``"module loaded at run time"``), and ``--resume`` digests the module of that name
  again (found as the model would import it, without importing it) and compares.

Each file is digested by its syntax tree (``ast.dump``; :mod:`uqdrill.study.digests`): comments
and formatting do not count, anything Python executes (code, constants, docstrings) does. Files a model reads
(data, meshes) and compiled extensions are not digested: put what defines the model into
the study (``base``, ``simulation``) or into a local module.

``uqdrill run --resume`` (and ``--n-samples``) on a store whose code differs refuses,
naming what changed; ``--accept-code-change`` continues anyway and records the change in
the store's run history (docs/store-format.md).
"""

from __future__ import annotations

import ast
import hashlib
import importlib.util
import inspect
import json
import site
import sys
import sysconfig
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Iterable

# file_digest, study_file_digest and NON_RESULT_KEYWORDS were defined here before the digests had
# their own module; they stay importable from this one
from .digests import NON_RESULT_KEYWORDS, _parse, file_digest, study_file_digest  # noqa: F401

__all__ = ["CodeIdentity", "code_identity", "compare", "PHYSICS_PARTS", "CodeChanged", "local_modules",
           "is_local_file", "changes_text", "RUNTIME_KIND", "loaded_local_modules", "with_runtime_modules",
           "record_runtime_modules"]

#: kind of the identity entry of a module the model loaded at run time
RUNTIME_KIND = "module loaded at run time"

#: the parts of uqdrill that are the drillstring model
PHYSICS_PARTS = ("params", "model", "simulation", "determinism", "random_matrices", "fe", "rom", "forces",
                 "integrate")
_MAX_MODULES = 500


class CodeChanged(ValueError):
    """The code of a store differs from the code of this run (``--accept-code-change`` overrides)."""

    def __init__(self, message: str, changes: list[dict]):
        super().__init__(message)
        self.changes = changes


_ROOTS: list[Path] | None = None


def _cached_roots() -> list[Path]:
    global _ROOTS
    if _ROOTS is None:
        _ROOTS = _non_local_roots()
    return _ROOTS


def _non_local_roots() -> list[Path]:
    roots: set[str] = set()
    for k in ("stdlib", "platstdlib", "purelib", "platlib"):
        v = sysconfig.get_paths().get(k)
        if v:
            roots.add(v)
    try:
        roots.update(site.getsitepackages())
    except AttributeError:  # pragma: no cover - virtualenv's old site module
        pass
    try:
        roots.add(site.getusersitepackages())
    except AttributeError:  # pragma: no cover
        pass
    import uqdrill

    roots.add(str(Path(uqdrill.__file__).resolve().parent))
    return [Path(r).resolve() for r in roots if r]


def is_local_file(path: str | Path, roots: list[Path] | None = None) -> bool:
    """A Python source file outside the standard library, site-packages and uqdrill."""
    p = Path(path)
    if p.suffix != ".py" or not p.is_file():
        return False
    p = p.resolve()
    for r in roots if roots is not None else _non_local_roots():
        if p == r or r in p.parents:
            return False
    return True


def _imports(path: Path, package: str | None) -> list[str]:
    """Module names imported anywhere in a file (``from a import b``: ``a`` and ``a.b``)."""
    try:
        tree = _parse(path.read_bytes(), str(path))
    except (SyntaxError, ValueError, OSError):
        return []
    names: list[str] = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names += [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                if not package:
                    continue
                try:
                    base = importlib.util.resolve_name("." * node.level + base, package)
                except (ImportError, ValueError):
                    continue
            if base:
                names.append(base)
            names += [f"{base}.{a.name}" if base else a.name for a in node.names if a.name != "*"]
    return names


def _module_file(name: str) -> tuple[str | None, bool]:
    """(source file, is a package) of module ``name``, without importing it when it is not yet."""
    mod = sys.modules.get(name)
    if mod is not None:
        f = getattr(mod, "__file__", None)
        return f, hasattr(mod, "__path__")
    try:
        spec = importlib.util.find_spec(name)
    except (ImportError, ValueError, AttributeError):
        return None, False
    if spec is None or not spec.origin or not spec.has_location:
        return None, False
    return spec.origin, spec.submodule_search_locations is not None


def local_modules(start: Iterable[tuple[Path, str | None]]) -> tuple[dict[str, Path], bool]:
    """Local modules imported, transitively, by the files ``start`` ((path, package) pairs):
    ``{module name: file}``, and whether any of them (or a start file) imports the uqdrill physics."""
    roots = _non_local_roots()
    found: dict[str, Path] = {}
    physics = False
    todo = list(start)
    seen_files: set[Path] = set()
    while todo and len(found) < _MAX_MODULES:
        path, package = todo.pop()
        if path in seen_files:
            continue
        seen_files.add(path)
        for name in _imports(path, package):
            top = name.split(".")
            if top[0] == "uqdrill":
                if len(top) > 1 and (top[1] in PHYSICS_PARTS or top[1] == "physics"):
                    physics = True
                continue
            if name in found:
                continue
            f, is_pkg = _module_file(name)
            if not f or not is_local_file(f, roots):
                continue
            found[name] = Path(f).resolve()
            todo.append((found[name], name if is_pkg else name.rpartition(".")[0] or None))
    return found, physics


def physics_files() -> dict[str, Path]:
    """Identity name -> file, for every file of the uqdrill physics (:mod:`uqdrill.physics`).

    A file is named by its path below ``uqdrill/physics/`` with the prefix ``uqdrill/``
    (``uqdrill/integrate/newmark.py``): the names stores have held since the code identity
    exists, kept through the move of the physics into its folder, so that a store made before
    continues. The package's own ``__init__.py`` is ``uqdrill/physics/__init__.py``."""
    from .adapters import DrillstringAdapter  # the study layer's one door to the physics

    root = DrillstringAdapter.face.CODE_ROOT
    out: dict[str, Path] = {}
    for f in sorted(root.rglob("*.py")):
        if f.is_file() and "__pycache__" not in f.parts:
            rel = f.relative_to(root).as_posix()
            out["uqdrill/physics/__init__.py" if rel == "__init__.py" else f"uqdrill/{rel}"] = f
    return out


def _physics_entry(name: str, path: Path) -> dict[str, str]:
    """The identity entry of a physics file; ``sha256_before_move``: the digest the file had
    before the move under ``uqdrill/physics/`` (`code_moves`), while it is unchanged since."""
    from .code_moves import PHYSICS_MOVE

    d = file_digest(path)
    entry = {"kind": "uqdrill physics", "file": name, "sha256": d}
    after, before = PHYSICS_MOVE.get(name, (None, None))
    if after == d:
        entry["sha256_before_move"] = before or "absent"
    return entry


@dataclass
class CodeIdentity:
    """Digests of the code of a study: ``{name: {"kind", "file", "sha256"}}``."""

    entries: dict[str, dict[str, str]] = field(default_factory=dict)

    @property
    def digest(self) -> str:
        canon = json.dumps({k: v["sha256"] for k, v in sorted(self.entries.items())}, separators=(",", ":"))
        return hashlib.sha256(canon.encode()).hexdigest()

    def to_json(self) -> str:
        return json.dumps({"digest": self.digest, "entries": self.entries}, sort_keys=True, separators=(",", ":"))

    @classmethod
    def from_json(cls, text: Any) -> "CodeIdentity | None":
        try:
            data = json.loads(text) if isinstance(text, str) else text
            entries = data["entries"]
            return cls({str(k): dict(v) for k, v in entries.items()})
        except (TypeError, ValueError, KeyError, AttributeError):
            return None


def record_runtime_modules(store, entries: dict) -> None:
    """Add the modules the workers saw the model load at run time to the code identity of ``store`` (a
    :class:`uqdrill.store.Store`): names it does not hold yet (an entry written at the start of this run
    is this run's code)."""
    from uqdrill.store.schema import Attr

    stored = CodeIdentity.from_json(store.attrs.get(Attr.CODE)) or CodeIdentity({})
    new = {k: v for k, v in entries.items() if k not in stored.entries}
    if new:
        store.set_attrs(**{Attr.CODE: CodeIdentity({**stored.entries, **new}).to_json()})


def _model_target(model: Any) -> Any:
    if model is None:
        return None
    if inspect.isfunction(model) or inspect.isclass(model) or inspect.ismethod(model):
        return model
    return type(model)


def code_identity(study) -> CodeIdentity:
    """The code identity of ``study`` (see the module docstring)."""
    entries: dict[str, dict[str, str]] = {}
    start: list[tuple[Path, str | None]] = []
    digested: set[Path] = set()
    src = study.source_file
    if src and Path(src).is_file():
        p = Path(src).resolve()
        entries["study file"] = {"kind": "study file", "file": p.name, "sha256": study_file_digest(p),
                                 # what stores written before study_file_digest hold
                                 "sha256_full": file_digest(p)}
        start.append((p, None))
        digested.add(p)
    target = _model_target(study.model)
    if target is not None:
        mod = sys.modules.get(getattr(target, "__module__", "") or "")
        mfile = getattr(mod, "__file__", None) if mod is not None else None
        if mfile and Path(mfile).is_file() and Path(mfile).resolve() not in digested and is_local_file(mfile):
            p = Path(mfile).resolve()
            entries[mod.__name__] = {"kind": "module", "file": p.name, "sha256": file_digest(p)}
            package = mod.__name__ if hasattr(mod, "__path__") else mod.__name__.rpartition(".")[0] or None
            start.append((p, package))
            digested.add(p)
        elif not (mfile and Path(mfile).resolve() in digested):
            try:
                source = inspect.getsource(target)
            except (OSError, TypeError):
                source = None
            if source is not None:
                name = getattr(target, "__qualname__", getattr(target, "__name__", "model"))
                entries[f"model {name}"] = {"kind": "model", "file": "",
                                            "sha256": hashlib.sha256(source.encode()).hexdigest()}
    modules, physics = local_modules(start)
    for name, p in sorted(modules.items()):
        if p in digested:
            continue
        digested.add(p)
        entries[name] = {"kind": "module", "file": p.name, "sha256": file_digest(p)}
    if study.is_drillstring or physics:
        for name, p in physics_files().items():
            entries[name] = _physics_entry(name, p)
    return CodeIdentity(entries)


def loaded_local_modules(names: Iterable[str]) -> dict[str, dict[str, str]]:
    """Identity entries of the local modules among ``names`` (keys of ``sys.modules``): what a
    worker records of the modules that appeared while it ran a model."""
    roots = _cached_roots()
    out: dict[str, dict[str, str]] = {}
    for name in names:
        if name in ("__main__", "__mp_main__") or name.startswith(("uqdrill.", "uqdrill_study_")) or name == "uqdrill":
            continue
        f = getattr(sys.modules.get(name), "__file__", None)
        if not f:
            continue
        try:
            if not is_local_file(f, roots):
                continue
            p = Path(f).resolve()
            out[name] = {"kind": RUNTIME_KIND, "file": p.name, "sha256": file_digest(p)}
        except OSError:  # the file went away
            continue
    return out


def with_runtime_modules(code: CodeIdentity, stored: CodeIdentity | None) -> CodeIdentity:
    """``code`` (this run's static identity) plus, for each module the store records as loaded at
    run time, the digest of the module of that name now (found on ``sys.path`` as the model
    would import it; absent when it is not found, which :func:`compare` reports as removed)."""
    if stored is None:
        return code
    entries = dict(code.entries)
    roots = _cached_roots()
    for name, e in stored.entries.items():
        if e.get("kind") != RUNTIME_KIND or name in entries:
            continue
        f, _ = _module_file(name)
        if f and is_local_file(f, roots):
            p = Path(f).resolve()
            entries[name] = {"kind": RUNTIME_KIND, "file": p.name, "sha256": file_digest(p)}
    return CodeIdentity(entries)


def compare(old: CodeIdentity, new: CodeIdentity) -> list[dict]:
    """What differs: ``[{"name", "kind", "change": "changed" | "added" | "removed", "old", "new"}]``."""
    out = []
    olds = old.entries
    # a store made before the physics move: no entry of the physics package's own __init__.py
    moved = "uqdrill/physics/__init__.py" not in olds and any(
        v.get("kind") == "uqdrill physics" for v in olds.values())
    for name in sorted(set(olds) | set(new.entries)):
        a, b = olds.get(name), new.entries.get(name)
        if a is not None and b is not None and a.get("sha256") in (b.get("sha256"), b.get("sha256_full")):
            continue  # the same (an older store digested the whole study file)
        if moved and b is not None and (a or {}).get("sha256", "absent") == b.get("sha256_before_move"):
            continue  # the same file before and after the move of the physics (imports and paths only)
        change = "changed" if a is not None and b is not None else ("added" if a is None else "removed")
        e = b or a
        out.append({"name": name, "kind": e.get("kind", ""), "file": e.get("file", ""), "change": change,
                    "old": (a or {}).get("sha256", "")[:16], "new": (b or {}).get("sha256", "")[:16]})
    return out


def changes_text(changes: list[dict], limit: int = 8) -> str:
    """``module 'helpers' (helpers.py) changed; the study file (s.py) changed; ...``."""
    parts = []
    physics = [c for c in changes if c["kind"] == "uqdrill physics"]
    for c in changes:
        if c["kind"] == "uqdrill physics":
            continue
        if c["kind"] == "study file":
            what = f"the study file ({c['file']})"
        elif c["kind"] == "model":
            what = f"the {c['name']}"
        elif c["kind"] == RUNTIME_KIND:
            what = f"module {c['name']!r} ({c['file'] + ', ' if c['file'] else ''}loaded at run time)"
            if c["change"] == "removed":
                parts.append(f"{what} is not found any more")
                continue
        else:
            what = f"module {c['name']!r}" + (f" ({c['file']})" if c["file"] else "")
        verb = {"changed": "changed", "added": "is new (now imported)", "removed": "is no longer imported"}[c["change"]]
        parts.append(f"{what} {verb}")
    if physics:
        files = ", ".join(c["name"] for c in physics[:limit]) + (" ..." if len(physics) > limit else "")
        parts.append(f"the uqdrill physics changed ({files})")
    return "; ".join(parts[:limit] + (["..."] if len(parts) > limit else []))
