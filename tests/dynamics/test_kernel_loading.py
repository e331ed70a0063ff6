"""A kernel function loaded from numba's cache (phases/linking.py `KernelCache`): without numba's compiler
set-up, its shared LLVM module parsed only when another library links it; an unreadable entry is compiled
again. Each load runs in a process of its own (a process loads a function once)."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import numpy as np
import pytest

from uqdrill.physics.integrate.phases import cachekey

if not cachekey.LINKING:
    pytest.skip("the kernel uses numba's own pipelines and cache here (cachekey.LINKING is off)", allow_module_level=True)

# a cached entry (allocating: numba's runtime) that calls a function of its own, and a function compiled later
# that links the entry
MODULE = '''
import numba
import numpy as np
from uqdrill.physics.integrate.phases import linking


@numba.njit
def _scaled(a):
    return 2.0 * a


def _entry(a):
    return _scaled(np.cumsum(a)).sum()


entry = numba.njit(pipeline_class=linking.EntryCompiler)(_entry)
entry._cache = linking.KernelCache(entry.py_func)  # as cachekey.kernel_cache gives every kernel function


@numba.njit
def caller(a):
    return entry(a) + 1.0
'''

RUN = '''
import json, sys, warnings
import numpy as np
from numba.core.imputils import builtin_registry
from numba.core.registry import cpu_target
sys.path.insert(0, sys.argv[1])
import cached_mod as m
from uqdrill.physics.integrate.phases import linking

with warnings.catch_warnings(record=True) as caught:
    warnings.simplefilter("always")
    value = m.entry(np.arange(6.0))
lib = m.entry.overloads[m.entry.signatures[0]].library
out = {"value": value, "hits": sum(m.entry._cache_hits.values()), "misses": sum(m.entry._cache_misses.values()),
       "cached_library": isinstance(lib, linking.CachedLibrary), "parsed": lib._shared_module is not None,
       "compiler_set_up": builtin_registry in cpu_target.target_context._registries,
       "warnings": [str(w.message) for w in caught]}
out["caller"] = m.caller(np.arange(6.0))  # compiles a function that links the loaded entry
out["parsed_after_link"] = lib._shared_module is not None
print(json.dumps(out))
'''


def _run(tmp_path):
    env = {**os.environ, "NUMBA_CACHE_DIR": str(tmp_path / "cache")}
    r = subprocess.run([sys.executable, "-c", RUN, str(tmp_path)], env=env, capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    return json.loads(r.stdout.strip().splitlines()[-1])


def test_a_cached_entry_loads_without_the_compiler_and_links_on_demand_and_a_damaged_one_is_compiled_again(tmp_path):
    (tmp_path / "cached_mod.py").write_text(MODULE)
    expected = 2.0 * np.cumsum(np.arange(6.0)).sum()
    first = _run(tmp_path)  # compiles and saves
    assert first["value"] == expected and first["misses"] == 1 and not first["cached_library"] and first["compiler_set_up"]
    second = _run(tmp_path)  # loads: the compiler is not set up, the shared module is not parsed until linked
    assert second["value"] == expected and second["hits"] == 1 and second["misses"] == 0
    assert second["cached_library"] and not second["parsed"] and not second["compiler_set_up"]
    assert second["caller"] == expected + 1.0 and second["parsed_after_link"]
    assert not second["warnings"]
    data = [f for f in (tmp_path / "cache").rglob("*.nbc")]
    assert len(data) == 1
    data[0].write_bytes(data[0].read_bytes()[:100])  # a truncated entry
    damaged = _run(tmp_path)
    assert damaged["value"] == expected and damaged["misses"] == 1 and not damaged["cached_library"]
    assert any("unreadable" in w and "compiling it again" in w for w in damaged["warnings"])
    again = _run(tmp_path)  # saved over: loaded again
    assert again["value"] == expected and again["hits"] == 1 and again["cached_library"]


KERNEL_RUN = '''
import hashlib, json
import numpy as np
from uqdrill.physics.integrate import newmark
from uqdrill.physics.integrate.phases import linking
from uqdrill.physics.simulation import run_simulation

o = run_simulation(t_end=0.05, n_elements=12, progress=False, keep_modal_coordinates=True)
lib = newmark.kernel.overloads[newmark.kernel.signatures[0]].library
print(json.dumps({"digests": {k: hashlib.sha256(np.ascontiguousarray(v).tobytes()).hexdigest()
                              for k, (_, v, _) in o.variables.items() if np.asarray(v).dtype != object},
                  "hits": sum(newmark.kernel._cache_hits.values()), "cached_library": isinstance(lib, linking.CachedLibrary)}))
'''


def test_a_second_process_loads_the_kernel_from_the_cache_and_gives_the_same_results():
    from uqdrill.physics.integrate import newmark
    from uqdrill.physics.simulation import run_simulation

    import hashlib

    # compiles the kernel when the cache is cold (and saves it)
    here = run_simulation(t_end=0.05, n_elements=12, progress=False, keep_modal_coordinates=True)
    assert isinstance(newmark.kernel._cache, linking_cache()) and "modal_coordinates" in here
    r = subprocess.run([sys.executable, "-c", KERNEL_RUN], capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr
    there = json.loads(r.stdout.strip().splitlines()[-1])
    assert there["hits"] == 1 and there["cached_library"]
    assert there["digests"] == {k: hashlib.sha256(np.ascontiguousarray(v).tobytes()).hexdigest()
                                for k, (_, v, _) in here.variables.items() if np.asarray(v).dtype != object}


def linking_cache():
    from uqdrill.physics.integrate.phases import linking

    return linking.KernelCache
