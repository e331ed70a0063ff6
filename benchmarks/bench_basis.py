"""Assembly of the 500-element model and its reduced basis (target: < 5 s).

Run: python benchmarks/bench_basis.py [--elements 500] [--repeat 5]
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _perfdoc import stamp, update_section  # noqa: E402

from uqdrill import Parameters  # noqa: E402
from uqdrill.physics.fe import assemble  # noqa: E402
from uqdrill.physics.rom import reduced_basis  # noqa: E402


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--elements", type=int, default=500)
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--no-write", action="store_true")
    a = ap.parse_args()
    p = Parameters.preset("enoc2014")
    t_asm, t_rom, size = [], [], 0
    for _ in range(a.repeat):
        t0 = time.perf_counter()
        fe = assemble(p, a.elements)
        t1 = time.perf_counter()
        rb = reduced_basis(fe)
        t2 = time.perf_counter()
        t_asm.append(t1 - t0)
        t_rom.append(t2 - t1)
        size = rb.size
    tot = [x + y for x, y in zip(t_asm, t_rom)]
    body = f"""{stamp()}

`benchmarks/bench_basis.py`: preset `enoc2014`, {a.elements} elements ({fe.n_dof} DOF), basis of {size} modes;
median of {a.repeat} runs in one process (the first includes imports warm-up).

| step | median [s] | min [s] |
|---|---|---|
| assembly (M, K, G, gravity; scipy.sparse) | {statistics.median(t_asm):.3f} | {min(t_asm):.3f} |
| modes + band selection + projection (eigsh shift-invert per DOF family) | {statistics.median(t_rom):.3f} | {min(t_rom):.3f} |
| total | {statistics.median(tot):.3f} | {min(tot):.3f} |

Target: under 5 s on this 2-core machine."""
    print(body)
    if not a.no_write:
        print("written to", update_section("Finite elements and reduced basis", body))


if __name__ == "__main__":
    main()
