"""Where a fresh numba compile of the kernel goes: CPU seconds per compiled function.

Runs one short simulation (20 elements, 0.05 s) in a process whose numba cache is an empty
temporary directory, and prints, per compiled function (the kernel's own and numba's overloads
they call), the CPU time spent compiling it, exclusive of the functions it compiles in turn
(numba's "numba:compile" events), and of that the time under numba's LLVM lock (code
generation and LLVM optimisation; a function for compiled callers only is lowered to LLVM IR with
numba's per-function passes only, and its entry optimises and compiles the whole tree,
`uqdrill.physics.integrate.phases.linking`). Also checks that every kernel function was compiled for one
signature only (a literal argument, e.g. a constant True passed down an inlined phase, compiles a
copy per value). Then where the same CPU went by stage, exclusive of the stages nested in it: each
numba compiler pass (type inference, lowering, inlining, ...; summed over every function compiled)
and LLVM's three stages (a library's function passes, its module passes, its machine code); the
compiled functions summed by package (uqdrill's own, numba's overloads); and the first simulation's
CPU split into LLVM's stages and the rest.
docs/performance.md, "Nonlinear simulation", reports the results.

    python benchmarks/compile_profile.py        (about 45-55 s of CPU on this 2-core machine)
"""

from __future__ import annotations

import collections
import importlib
import os
import pkgutil
import subprocess
import sys
import tempfile
import time

CHILD = "--child"


def _stage_profile() -> dict[str, list]:
    """CPU seconds and count per numba pass and per LLVM stage, exclusive of the stages nested in it
    (a pass that compiles a callee, a lowering that optimises a library): numba's pass manager and code
    library wrapped for this process."""
    from numba.core import codegen, compiler_machinery

    stages: dict[str, list] = collections.defaultdict(lambda: [0.0, 0])
    stack: list[list] = []

    def timed(name, fn, *args):
        stack.append([time.process_time(), 0.0])
        try:
            return fn(*args)
        finally:
            t0, inner = stack.pop()
            dt = time.process_time() - t0
            stages[name][0] += dt - inner
            stages[name][1] += 1
            if stack:
                stack[-1][1] += dt

    run_pass = compiler_machinery.PassManager._runPass
    compiler_machinery.PassManager._runPass = lambda self, i, pss, state: timed(
        pss.name(), run_pass, self, i, pss, state)
    for meth, name in (("_optimize_functions", "LLVM function passes"),
                       ("_optimize_final_module", "LLVM module passes"),
                       ("_finalize_specific", "LLVM machine code")):
        orig = getattr(codegen.JITCodeLibrary, meth)
        setattr(codegen.JITCodeLibrary, meth,
                lambda self, *a, _f=orig, _n=name: timed(_n, _f, self, *a))
    return stages


def child() -> None:
    from numba.core import event as ev
    from numba.core.registry import CPUDispatcher

    stack: list[list] = []
    excl: dict[str, float] = collections.defaultdict(float)
    llvm: dict[str, float] = collections.defaultdict(float)
    t_llvm = [0.0]
    package: dict[str, str] = {}

    class Listener(ev.Listener):
        def on_start(self, e):
            if e.kind == "numba:compile":
                fn = e.data["dispatcher"].py_func
                stack.append([fn.__qualname__, time.process_time(), 0.0])
                package[fn.__qualname__] = fn.__module__.split(".")[0]
            else:
                t_llvm[0] = time.process_time()

        def on_end(self, e):
            if e.kind == "numba:compile":
                name, t0, inner = stack.pop()
                dt = time.process_time() - t0
                excl[name] += dt - inner
                if stack:
                    stack[-1][2] += dt
            elif stack:
                llvm[stack[-1][0]] += time.process_time() - t_llvm[0]

    stages = _stage_profile()
    lis = Listener()
    ev.register("numba:compile", lis)
    ev.register("numba:llvm_lock", lis)
    from uqdrill.physics.simulation import run_simulation

    c0 = time.process_time()
    run_simulation(t_end=0.05, n_elements=20, progress=False)
    total = time.process_time() - c0
    print(f"first simulation (fresh compile): {total:.1f} s CPU; compiled functions: {sum(excl.values()):.1f} s")
    print(f"{'exclusive [s]':>14} {'LLVM lock [s]':>14}  function")
    for name, v in sorted(excl.items(), key=lambda kv: -kv[1])[:20]:
        print(f"{v:14.2f} {llvm[name]:14.2f}  {name}")
    print(f"{'exclusive [s]':>14} {'count':>6}  numba pass or LLVM stage")
    for name, (v, n) in sorted(stages.items(), key=lambda kv: -kv[1][0])[:12]:
        print(f"{v:14.2f} {n:6d}  {name}")
    by_package: dict[str, list] = collections.defaultdict(lambda: [0.0, 0])
    for name, v in excl.items():
        by_package[package[name]][0] += v
        by_package[package[name]][1] += 1
    print("compiled functions by package: " + ", ".join(
        f"{k} {v:.1f} s ({n})" for k, (v, n) in sorted(by_package.items(), key=lambda kv: -kv[1][0])))
    llvm_s = sum(v for k, (v, n) in stages.items() if k.startswith("LLVM"))
    print(f"of the first simulation's {total:.1f} s: LLVM {llvm_s:.1f} s (its three stages), the rest "
          f"{total - llvm_s:.1f} s (numba's typing and lowering in Python, the model build, the run)")
    import uqdrill.physics.forces as forces
    import uqdrill.physics.integrate as integrate

    several = []
    for pkg in (integrate, forces):
        for mi in pkgutil.walk_packages(pkg.__path__, pkg.__name__ + "."):
            for v in vars(importlib.import_module(mi.name)).values():
                if isinstance(v, CPUDispatcher) and len(v.signatures) > 1:
                    several.append(f"{v.py_func.__module__}.{v.py_func.__qualname__}: {len(v.signatures)}")
    print("kernel functions compiled for more than one signature:", ", ".join(sorted(set(several))) or "none")


def main() -> None:
    with tempfile.TemporaryDirectory() as cache:
        env = dict(os.environ, NUMBA_CACHE_DIR=cache, OPENBLAS_NUM_THREADS="1")
        subprocess.run([sys.executable, __file__, CHILD], env=env, check=True)


if __name__ == "__main__":
    child() if CHILD in sys.argv else main()
