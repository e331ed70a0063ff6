"""The kernel's Python entries compile once for the processes that start at once with an empty cache.

`jit.CompileOnce` takes the cache's file lock (`cachekey.compile_lock`) around numba's compile, or
load from the cache, at a call from Python. Two processes share an empty cache directory: the first
holds the lock while it compiles a cached function; the second calls the function meanwhile. With
the lock it waits and then loads the first one's entry (a cache hit, no compile); as numba alone does
(the control), it compiles the function itself.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import textwrap
import time

import pytest

FUNCTION = "import numba\n\n@numba.njit(cache=True)\ndef twice(x):\n    return 2.0 * x\n"

FIRST = textwrap.dedent("""
    import pathlib, sys, time
    from uqdrill.physics.integrate.phases import cachekey
    flags = pathlib.Path(sys.argv[1])
    with cachekey.compile_lock():
        (flags / "locked").touch()
        while not (flags / "second-calls").exists():
            time.sleep(0.02)
        time.sleep(1.0)  # the second process is inside its call by now
        from lockmod import twice
        assert twice(2.0) == 4.0
        (flags / "saved").touch()
""")

SECOND = textwrap.dedent("""
    import json, pathlib, sys, time
    from uqdrill.physics.integrate.phases import jit
    from lockmod import twice
    flags, locked = pathlib.Path(sys.argv[1]), sys.argv[2] == "1"
    if locked:
        twice.__class__ = jit.CompileOnce
    while not (flags / "locked").exists():
        time.sleep(0.02)
    (flags / "second-calls").touch()
    assert twice(3.0) == 6.0
    print(json.dumps({"hits": sum(twice.stats.cache_hits.values()), "misses": sum(twice.stats.cache_misses.values()),
                      "after_first_saved": (flags / "saved").exists()}))
""")


def _race(tmp_path, locked: bool) -> dict:
    mod = tmp_path / "mod"
    mod.mkdir()
    (mod / "lockmod.py").write_text(FUNCTION)
    cache = tmp_path / "cache"
    flags = tmp_path / "flags"
    flags.mkdir()
    env = dict(os.environ, NUMBA_CACHE_DIR=str(cache), PYTHONPATH=os.pathsep.join(
        [str(mod)] + [p for p in os.environ.get("PYTHONPATH", "").split(os.pathsep) if p]))
    first = subprocess.Popen([sys.executable, "-c", FIRST, str(flags)], env=env, cwd=tmp_path)
    try:
        second = subprocess.run([sys.executable, "-c", SECOND, str(flags), "1" if locked else "0"], env=env,
                                cwd=tmp_path, capture_output=True, text=True, timeout=120)
    finally:
        assert first.wait(timeout=120) == 0
    assert second.returncode == 0, second.stderr
    return json.loads(second.stdout.strip().splitlines()[-1])


def test_a_second_process_waits_and_loads_the_first_ones_compile(tmp_path):
    got = _race(tmp_path, locked=True)
    assert got == {"hits": 1, "misses": 0, "after_first_saved": True}


def test_without_the_lock_the_second_process_compiles_itself(tmp_path):
    got = _race(tmp_path, locked=False)
    assert got["misses"] == 1 and got["hits"] == 0


def _hold_lock(directory, seconds: float) -> subprocess.Popen:
    """A process holding `cachekey.compile_lock` of ``directory`` for ``seconds``, returned once it holds it."""
    holder = subprocess.Popen([sys.executable, "-c", textwrap.dedent(f"""
        import pathlib, time
        from uqdrill.physics.integrate.phases import cachekey
        with cachekey.compile_lock(pathlib.Path({str(directory)!r})):
            (pathlib.Path({str(directory)!r}) / "held").touch()
            time.sleep({seconds})
    """)])
    deadline = time.monotonic() + 60
    while not (directory / "held").exists():
        if time.monotonic() > deadline or holder.poll() is not None:
            holder.kill()
            raise AssertionError("the holder did not take the lock")
        time.sleep(0.02)
    return holder


def test_the_lock_is_given_up_after_its_timeout(tmp_path):
    """A process holding the lock for longer than the wait (a stuck compile) does not stop another one."""
    from uqdrill.physics.integrate.phases import cachekey

    holder = _hold_lock(tmp_path, 30)
    try:
        t0 = time.monotonic()
        with cachekey.compile_lock(tmp_path, timeout=0.5):
            waited = time.monotonic() - t0
        assert 0.4 < waited < 10.0
    finally:
        holder.kill()
        holder.wait()


@pytest.mark.parametrize("name", ["kernel", "new_work", "geometric_tangent"])
def test_the_python_entries_compile_once(name):
    from uqdrill.physics.integrate import newmark
    from uqdrill.physics.integrate.phases import jit

    assert type(getattr(newmark, name)) is jit.CompileOnce


def test_a_killed_compile_frees_the_lock(tmp_path):
    """The process holding the lock is killed (a worker restarted mid-compile): the next one takes the
    lock at once (the operating system releases it), without waiting for the timeout."""
    from uqdrill.physics.integrate.phases import cachekey

    holder = _hold_lock(tmp_path, 60)
    holder.kill()
    holder.wait()
    t0 = time.monotonic()
    with cachekey.compile_lock(tmp_path, timeout=20.0):
        waited = time.monotonic() - t0
    assert waited < 5.0


def test_a_workers_model_build_makes_the_kernel_ready(tmp_path):
    """A study's worker builds its model with the kernel compiled or loaded (`physics.face.build`): the
    first realisation's time, which --time-limit bounds and the store records, holds no compile.
    In a new process: no kernel signature before the build, one after it, and none added by a call."""
    code = textwrap.dedent("""
        from uqdrill.physics import face
        from uqdrill.physics.integrate import newmark
        from uqdrill.physics.params import Parameters
        before = len(newmark.kernel.signatures)
        model = face.build(Parameters(), {"n_elements": 4, "t_end": 0.002, "transient": 0.0})
        built = len(newmark.kernel.signatures)
        model({})
        print(before, built, len(newmark.kernel.signatures))
    """)
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=600, cwd=tmp_path)
    assert out.returncode == 0, out.stderr
    assert out.stdout.split() == ["0", "1", "1"]
