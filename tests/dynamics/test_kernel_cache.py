"""The kernel's numba cache is keyed by the hash of the kernel's sources (phases/cachekey.py).

Numba checks a cached function against its own file only; `newmark.run` inlines and calls
functions of other files, so an edit of one of those would leave the old kernel in the cache. The
cache directory of every kernel function is named by the hash of all the sources, so any edit is a
new directory (a fresh compile)."""

from __future__ import annotations

import os
import shutil

from uqdrill.physics.integrate import newmark
from uqdrill.physics.integrate.phases import cachekey, jit, solve, woodbury


def test_every_compiled_entry_caches_under_the_directory_of_this_codes_hash():
    suffix = "" if cachekey.LINKING else "-unlinked"
    assert cachekey.CACHE_DIR is not None and cachekey.CACHE_DIR.name == f"kernel-{cachekey.KERNEL_HASH}{suffix}"
    for d in (newmark.kernel, newmark.geometric_force, jit.hunt_crossley):
        assert str(d._cache._cache_path).startswith(str(cachekey.CACHE_DIR)), d
    for d in (woodbury.factor, solve.newton_solve):
        if cachekey.LINKING:  # linked into the entries as IR (phases.linking): no cache of their own
            assert not hasattr(d._cache, "_cache_path"), d
        else:  # numba's own pipelines: each function cached, in the same directory
            assert str(d._cache._cache_path).startswith(str(cachekey.CACHE_DIR)), d


def test_without_linking_numba_compiles_and_caches_each_function_in_its_own_directory(tmp_path):
    """UQDRILL_NUMBA_LINKING=0 (as on a numba version `linking` was not written for): numba's own
    pipelines, every compiled-only function cached on its own, in a cache directory of its own (nothing
    is compiled here: the dispatchers are inspected after import)."""
    import subprocess
    import sys

    code = ("from uqdrill.physics.integrate.phases import cachekey, solve, jit\n"
            "assert not cachekey.LINKING and cachekey.CACHE_DIR.name.endswith('-unlinked')\n"
            "assert str(solve.newton_solve._cache._cache_path).startswith(str(cachekey.CACHE_DIR))\n"
            "assert solve.newton_solve._compiler.pipeline_class.__name__ == 'Compiler'\n"
            "print('ok')\n")
    env = {**os.environ, "UQDRILL_NUMBA_LINKING": "0", "NUMBA_CACHE_DIR": str(tmp_path)}
    r = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=120)
    assert r.returncode == 0 and r.stdout.strip() == "ok", r.stderr
def test_an_edit_of_any_kernel_source_changes_the_hash(tmp_path):
    copies = [tmp_path / d.name for d in cachekey.SOURCE_DIRS]
    for d, c in zip(cachekey.SOURCE_DIRS, copies):
        if d.is_file():  # rom/operators.py (its lifted_load is compiled into the kernel)
            shutil.copy(d, c)
        else:
            shutil.copytree(d, c, ignore=shutil.ignore_patterns("__pycache__"))
    h0 = cachekey.source_hash(copies)
    assert h0 == cachekey.KERNEL_HASH  # the hash of the installed sources
    f = copies[0] / "phases" / "solve.py"  # a callee of newmark.run in another file
    f.write_text(f.read_text() + "\n# an edit\n")
    assert cachekey.source_hash(copies) != h0
    law = copies[1] / "laws.py"
    f.write_text(f.read_text()[: -len("\n# an edit\n")])
    assert cachekey.source_hash(copies) == h0
    law.write_text(law.read_text().replace("def ", "def  ", 1))
    assert cachekey.source_hash(copies) != h0
    ops = copies[2]  # rom/operators.py
    assert ops.name == "operators.py"
    ops.write_text(ops.read_text() + "\n# an edit\n")
    h1 = cachekey.source_hash(copies)
    ops.write_text(ops.read_text()[: -len("\n# an edit\n")])
    assert h1 != cachekey.source_hash(copies)


def test_a_function_compiled_from_a_file_the_hash_does_not_cover_is_refused():
    import pytest

    from uqdrill.physics import simulation

    assert cachekey.covers(solve.__file__) and cachekey.covers(jit.laws.__file__)
    assert not cachekey.covers(simulation.__file__)
    with pytest.raises(RuntimeError, match=r"simulation_settings_stub .* add it to .*SOURCE_DIRS"):
        def simulation_settings_stub():
            return 0
        simulation_settings_stub.__code__ = simulation_settings_stub.__code__.replace(co_filename=simulation.__file__)
        jit.jcompile(simulation_settings_stub)


def test_the_user_numba_cache_dir_is_the_base(monkeypatch, tmp_path):
    monkeypatch.setenv("NUMBA_CACHE_DIR", str(tmp_path))
    assert cachekey.base_dir() == tmp_path
    monkeypatch.delenv("NUMBA_CACHE_DIR")
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "x"))
    assert cachekey.base_dir() == tmp_path / "x" / "uqdrill" / "numba"
