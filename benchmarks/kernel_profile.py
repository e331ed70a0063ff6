"""Where the warm kernel's time goes, sampled in place: the paper run under Linux `perf`, by compiled function.

The table of `bench_simulate.py` times each part alone in a compiled loop and leaves the rest as a
remainder. This one samples the real run instead: a child process (one core, single-threaded BLAS,
an empty numba cache of its own, so the kernel is compiled in it and its machine code is at hand)
builds the 500-element model of the `enoc2014` preset, compiles the kernel on a 0.01 s run, writes a
perf map of the kernel's compiled functions (their names and sizes from the kernel's object code,
their addresses from the JIT), and runs --t-end (default 20 s) under `perf record`. The samples of
that run alone (between two CLOCK_MONOTONIC stamps) are counted by function: the kernel's compiled
functions, OpenBLAS, libc/libm, the Python interpreter, the operating system.

A compiled function's share includes what LLVM inlined into it: the kernel's functions are linked
into one module and optimised together (`uqdrill.physics.integrate.phases.linking`), so a callee
with a single caller is usually inlined (e.g. the local forces of an iteration appear under
`solve.residual`, those of the end of a step under `local.local_forces`); the script prints which
of the kernel's functions kept a symbol of their own.

    python benchmarks/kernel_profile.py [--t-end 20] [--freq 999]

Needs `perf` (Debian: linux-perf) allowed to sample the user's processes
(/proc/sys/kernel/perf_event_paranoid <= 2). About 40 s of compile and the run itself.
"""

from __future__ import annotations

import argparse
import collections
import json
import os
import re
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))
from bench_simulate import ONE_CORE_ENV  # noqa: E402

CHILD = "--child"


def _symbols(object_code: bytes, workdir: Path) -> list[tuple[int, str]]:
    """(size, name) of the functions defined in an ELF object (nm -S)."""
    path = workdir / "kernel.o"
    path.write_bytes(object_code)
    out = subprocess.run(["nm", "-S", "--defined-only", str(path)], capture_output=True, text=True, check=True)
    syms = []
    for line in out.stdout.splitlines():
        p = line.split()
        if len(p) == 4 and p[2] in "tTwW":
            syms.append((int(p[1], 16), p[3]))
    return syms


def child(t_end: float, workdir: Path) -> None:
    import numpy as np

    import uqdrill
    from uqdrill.physics.integrate import newmark as nk
    from uqdrill.physics.integrate.solver import integrate
    from uqdrill.physics.simulation import Drillstring, SimulationSettings

    p = uqdrill.Parameters.preset("enoc2014")
    d = Drillstring(p, 500)
    s = SimulationSettings(t_end=t_end)
    integrate(d.ops, p, s.solver, 0.01, np.arange(11) * 1e-3)  # compiles the kernel in this process
    lib = nk.kernel.overloads[nk.kernel.signatures[0]].library
    _, _, (object_code, _) = lib.serialize_using_object_code()
    engine = lib._codegen._engine
    mapped = []
    with open(f"/tmp/perf-{os.getpid()}.map", "a") as f:  # where perf looks for JIT symbols
        for size, name in _symbols(object_code, workdir):
            try:
                addr = engine.get_function_address(name)
            except Exception:  # a local symbol: not reachable by name (its samples count as unnamed JIT code)
                addr = 0
            if addr:
                f.write(f"{addr:x} {size:x} {name}\n")
                mapped.append(name)
    t_out = np.arange(int(round(t_end / 1e-3)) + 1) * 1e-3
    m0, c0 = time.clock_gettime(time.CLOCK_MONOTONIC), time.process_time()
    res = integrate(d.ops, p, s.solver, t_end, t_out)
    c1, m1 = time.process_time(), time.clock_gettime(time.CLOCK_MONOTONIC)
    st = res.stats
    (workdir / "child.json").write_text(json.dumps({
        "pid": os.getpid(), "t0": m0, "t1": m1, "cpu": c1 - c0, "mapped": [_short(n) for n in mapped],
        "steps": st["steps"], "rejected": st["rejected_steps"], "iterations": st["iterations"],
        "energy_error": res.energy_error,
    }))


def _short(sym: str) -> str:
    """module.function of a numba symbol (_ZN<len><name>...B<n>v<n>...), else the symbol cut short."""
    names, i = [], 3 if sym.startswith("_ZN") else 0
    while i < len(sym) and sym[i].isdigit():
        j = i
        while j < len(sym) and sym[j].isdigit():
            j += 1
        n = int(sym[i:j])
        names.append(sym[j:j + n])
        i = j + n
    return ".".join(names[-2:]) if names else sym[:50]


def _family(sym: str, dso: str) -> tuple[str, str]:
    """(group, name) of one sample."""
    if "perf-" in dso or "[JIT]" in dso:
        return "kernel (compiled)", _short(sym) if sym and sym != "[unknown]" else "(unnamed JIT code)"
    base = os.path.basename(dso)
    if "openblas" in base:
        return "OpenBLAS", sym
    if base.startswith(("libc.", "libm.", "libc-", "libm-")):
        return "libc, libm", sym
    if "python" in base:
        return "Python", sym
    if "kernel" in dso or "kallsyms" in dso:
        return "operating system", sym
    return "other", f"{base} {sym}"


def _samples(perf_data: Path, t0: float, t1: float) -> list[tuple[str, str]]:
    out = subprocess.run(["perf", "script", "-i", str(perf_data), "-F", "time,ip,sym,dso"],
                         capture_output=True, text=True, check=True).stdout
    rows = []
    pat = re.compile(r"\s*([\d.]+):\s+[0-9a-f]+\s+(.*?)\s+\((.*)\)\s*$")
    for line in out.splitlines():
        m = pat.match(line)
        if m and t0 <= float(m.group(1)) <= t1:
            rows.append(_family(m.group(2).strip(), m.group(3)))
    return rows


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--t-end", type=float, default=20.0)
    ap.add_argument("--freq", type=int, default=999, help="samples per second")
    ap.add_argument("--top", type=int, default=20)
    a = ap.parse_args()
    if shutil.which("perf") is None or shutil.which("nm") is None:
        sys.exit("kernel_profile.py needs `perf` (Debian: linux-perf) and `nm` (binutils) on PATH")
    with tempfile.TemporaryDirectory() as tmp:
        work = Path(tmp)
        env = dict(os.environ, NUMBA_CACHE_DIR=str(work / "numba"), **ONE_CORE_ENV)
        cmd = ["perf", "record", "-q", "-k", "CLOCK_MONOTONIC", "-F", str(a.freq), "-o", str(work / "perf.data"),
               "--", sys.executable, __file__, CHILD, str(a.t_end), str(work)]
        if sys.platform.startswith("linux") and shutil.which("taskset"):
            cmd = ["taskset", "-c", "0"] + cmd
        subprocess.run(cmd, env=env, check=True)
        info = json.loads((work / "child.json").read_text())
        rows = _samples(work / "perf.data", info["t0"], info["t1"])
        Path(f"/tmp/perf-{info['pid']}.map").unlink(missing_ok=True)
    n = len(rows)
    if not n:
        sys.exit("no samples in the run's window: is perf allowed to sample (perf_event_paranoid)?")
    cpu = info["cpu"]
    print(f"{a.t_end:g} s paper run (500 elements, enoc2014): kernel CPU {cpu:.2f} s; {info['steps']} steps, "
          f"{info['rejected']} rejected, {info['iterations']} iterations; energy residual {info['energy_error']:.3g} J; "
          f"{n} samples at {a.freq} Hz")
    print("the kernel's functions with a symbol of their own:", ", ".join(sorted(set(info["mapped"]))))
    groups = collections.Counter(g for g, _ in rows)
    print("\n| group | share | s |\n|---|---|---|")
    for g, k in groups.most_common():
        print(f"| {g} | {100 * k / n:.1f} % | {cpu * k / n:.2f} |")
    funcs = collections.Counter(rows)
    print("\n| group | function | share | s |\n|---|---|---|---|")
    for (g, f), k in funcs.most_common(a.top):
        print(f"| {g} | `{f}` | {100 * k / n:.1f} % | {cpu * k / n:.2f} |")


if __name__ == "__main__":
    if CHILD in sys.argv:
        i = sys.argv.index(CHILD)
        child(float(sys.argv[i + 1]), Path(sys.argv[i + 2]))
    else:
        main()
