"""The physics moved under uqdrill/physics/: old import paths and old stores keep working."""

from __future__ import annotations

import importlib
import subprocess
import sys
import warnings

import pytest

from uqdrill.study.code import CodeIdentity, compare, physics_files
from uqdrill.study.code_moves import PHYSICS_MOVE

OLD_PATHS = ["uqdrill.params", "uqdrill.fe", "uqdrill.fe.assembly", "uqdrill.rom.random_reduced", "uqdrill.forces.laws",
             "uqdrill.integrate", "uqdrill.integrate.solver", "uqdrill.integrate.newmark", "uqdrill.simulation",
             "uqdrill.model", "uqdrill.random_matrices", "uqdrill.determinism"]


@pytest.mark.parametrize("old", OLD_PATHS)
def test_an_old_import_path_warns_and_gives_the_module_of_the_new_path_itself(old):
    code = (f"import warnings, importlib; warnings.simplefilter('always')\n"
            f"with warnings.catch_warnings(record=True) as w:\n"
            f"    a = importlib.import_module({old!r})\n"
            f"b = importlib.import_module({old.replace('uqdrill.', 'uqdrill.physics.', 1)!r})\n"
            f"assert a is b, (a, b)\n"
            f"assert a.__spec__.name == b.__name__ == {old.replace('uqdrill.', 'uqdrill.physics.', 1)!r}\n"
            f"assert any(issubclass(x.category, DeprecationWarning) and 'moved to uqdrill.physics' in str(x.message) "
            f"for x in w), [str(x.message) for x in w]\n")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr


def test_from_old_module_import_names_and_monkeypatching_see_one_object(monkeypatch):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", DeprecationWarning)
        from uqdrill.params import Parameters as old
        old_sim = importlib.import_module("uqdrill.simulation")
    from uqdrill.physics import simulation as new_sim
    from uqdrill.physics.params import Parameters

    assert old is Parameters
    monkeypatch.setattr(old_sim, "QOI_NAMES", ("patched",))
    assert new_sim.QOI_NAMES == ("patched",)


def _pre_move_identity() -> tuple[CodeIdentity, list[str]]:
    """The physics entries a store made before the move holds: old keys, pre-move digests; and
    the moved files that changed since the move (their rows of PHYSICS_MOVE are inert now)."""
    from uqdrill.study.code import file_digest

    entries, changed_since = {}, []
    for name, p in physics_files().items():
        after, before = PHYSICS_MOVE.get(name, (None, None))
        d = file_digest(p)
        if name in PHYSICS_MOVE:
            if d != after:
                changed_since.append(name)  # a real change since the move (e.g. new outputs of simulation.py)
            if before is None:
                continue  # new with the move
            d = before
        entries[name] = {"kind": "uqdrill physics", "file": name, "sha256": d}
    return CodeIdentity(entries), changed_since


def test_a_store_made_before_the_move_continues_and_a_real_change_is_still_one():
    from uqdrill.study.code import _physics_entry

    now = CodeIdentity({name: _physics_entry(name, p) for name, p in physics_files().items()})
    old, changed_since = _pre_move_identity()
    # the move alone is no change; a moved file edited since is one (--accept-code-change on resume)
    diff = compare(old, now)
    assert [(d["name"], d["change"]) for d in diff] == [
        (n, "changed" if PHYSICS_MOVE[n][1] is not None else "added") for n in sorted(changed_since)]
    old = CodeIdentity({k: v for k, v in old.entries.items() if k not in changed_since})
    now = CodeIdentity({k: v for k, v in now.entries.items() if k not in changed_since})
    assert compare(old, now) == []
    # a real change of a file both identities hold (newmark.py, unless it changed since the move)
    name = "uqdrill/integrate/newmark.py" if "uqdrill/integrate/newmark.py" in now.entries else sorted(now.entries)[0]
    changed = CodeIdentity({**old.entries, name: {"kind": "uqdrill physics", "file": name, "sha256": "0" * 64}})
    diff = compare(changed, now)
    assert [d["name"] for d in diff] == [name] and diff[0]["change"] == "changed"


def test_every_module_of_the_kernel_is_in_the_code_identity():
    """The kernel is split into modules (integrate/phases/...): each one the kernel or its twin
    imports is a physics file of the code identity, named by its path (uqdrill/integrate/...)."""
    import importlib
    from pathlib import Path

    for name in ("newmark", "reference", "solver"):
        importlib.import_module(f"uqdrill.physics.integrate.{name}")
    files = {p.resolve(): key for key, p in physics_files().items()}
    kernel = {n: Path(m.__file__).resolve() for n, m in list(sys.modules.items())
              if n.startswith("uqdrill.physics.integrate") and getattr(m, "__file__", None)}
    assert "uqdrill.physics.integrate.phases.local" in kernel and "uqdrill.physics.integrate.control" in kernel
    missing = sorted(n for n, f in kernel.items() if f not in files)
    assert not missing, f"kernel modules outside the code identity: {missing}"
    assert files[kernel["uqdrill.physics.integrate.phases.solve"]] == "uqdrill/integrate/phases/solve.py"
