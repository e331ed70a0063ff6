"""Store benchmark: what the safety of the store costs (checksums, verification, transactions).

    python benchmarks/bench_store.py            # prints the results
    python benchmarks/bench_store.py --write    # and rewrites its section of docs/performance.md

A store of N realisations with 11 scalar quantities and one kept series of T points (the
drillstring's outputs at their default chunking) is written through ``uqdrill.store.Store``
(every row recorded, flushed chunk by chunk), then:

1. ``verify`` (what ``uqdrill status --verify`` and every ``--resume`` do): every chunk read back,
   its CRC-32C checked, in MB/s of stored (compressed) data and in realisations/s;
2. an extension by N/10 realisations (the transaction: journal, resize, new rows, commit) and
   the roll-back of an interrupted one;
3. the same writes into a store without the CRC-32C codec, for the cost of the checksum
   (alternating, best of 3).
"""

from __future__ import annotations

import argparse
import shutil
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

SECTION = "Store: checksums, verification, transactions"


def _study(n: int, t: int):
    import chaospy

    from uqdrill.study import Study

    def model(v):  # never called: the benchmark writes the rows itself
        return {}

    qois = [f"q{k}" for k in range(11)]
    return Study(name="bench_store", model=model, random={"a": chaospy.Uniform(0, 1), "b": chaospy.Normal(0, 1)},
                 qois=qois, series={"s": {"dim": "time", "grid": np.linspace(0.0, 1.0, t)}}, n_samples=n,
                 seed=1).validate()


def _fill(store, n: int, t: int, rng) -> float:
    t0 = time.perf_counter()
    q = rng.random((n, len(store.qoi_names)))
    s = rng.random((n, t))
    for i in range(n):
        store.record(i, 1, q[i], {"s": s[i]}, "", 0.1, "bench", 1.0)
        if (i + 1) % store.chunk == 0:
            store.flush()
    store.flush(final=True)
    return time.perf_counter() - t0


def _size(path: Path) -> int:
    return sum(p.stat().st_size for p in path.rglob("*") if p.is_file())


def bench(tmp: Path, n: int, t: int) -> dict:
    import uqdrill.store.writer as writer
    from uqdrill.store import Store
    from uqdrill.store.verify import verify
    from uqdrill.study.sampling import extension, generate

    s = _study(n, t)
    layout = s.store_layout()
    out: dict = {"n": n, "t": t}
    from zarr.codecs import ZstdCodec

    orig = writer.chunk_codecs
    out["write_s"] = out["write_plain_s"] = np.inf
    for rep in range(3):  # alternating, best of 3: the machine's speed drifts
        for key, codecs in (("write_s", orig), ("write_plain_s", lambda: (ZstdCodec(level=0),))):
            path = tmp / ("crc.zarr" if key == "write_s" else "plain.zarr")
            shutil.rmtree(path, ignore_errors=True)
            writer.chunk_codecs = codecs
            try:
                st = Store.create(path, layout, generate(s, 0, n), version="bench")
            finally:
                writer.chunk_codecs = orig
            out[key] = min(out[key], _fill(st, n, t, np.random.default_rng(0)))
    out["chunk"] = st.chunk
    out["bytes"] = _size(tmp / "crc.zarr")
    best = None
    for _ in range(3):
        rep = verify(Store.open(tmp / "crc.zarr", writable=False))
        assert rep.ok
        best = rep.seconds if best is None else min(best, rep.seconds)
    out["verify_s"], out["chunks"] = best, rep.chunks
    st = Store.open(tmp / "crc.zarr")
    t0 = time.perf_counter()
    st.extend(extension(s, st, n + n // 10))
    out["extend_s"] = time.perf_counter() - t0
    st = Store.open(tmp / "crc.zarr")
    import uqdrill.store.faults as faults

    def stop(name, detail):
        if name == "extend.commit":
            raise KeyboardInterrupt

    smp = extension(s, st, st.n + n // 10)
    faults.set_hook(stop)
    t0 = time.perf_counter()
    try:
        st.extend(smp)  # interrupted just before its commit: rolled back at once
    except KeyboardInterrupt:
        pass
    finally:
        faults.set_hook(None)
    out["extend_rollback_s"] = time.perf_counter() - t0
    assert Store.open(tmp / "crc.zarr").n == n + n // 10
    return out


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--n", type=int, default=20000, help="realisations")
    p.add_argument("--t", type=int, default=500, help="points of the kept series")
    p.add_argument("--write", action="store_true", help="rewrite the section in docs/performance.md")
    a = p.parse_args(argv)
    tmp = Path(tempfile.mkdtemp(prefix="bench_store_"))
    try:
        r = bench(tmp, a.n, a.t)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    print(r)
    from _perfdoc import stamp, update_section

    mb = r["bytes"] / 1e6
    import os

    load = os.getloadavg()[0]
    body = f"""{stamp()} Load average at the end: {load:.1f} (a shared machine: other jobs ran).

`benchmarks/bench_store.py`: a store of {r['n']} realisations, 11 quantities and one series of
{r['t']} points (random values, {mb:.0f} MB stored, chunks of {r['chunk']} realisations), written
through `uqdrill.store.Store`.

| measure | value |
|---|---|
| writing every row (record + flush per chunk), CRC-32C on every chunk, best of 3 | {r['write_s']:.2f} s |
| same without the CRC-32C codec, best of 3 | {r['write_plain_s']:.2f} s |
| `verify` (every `--resume`, `uqdrill status --verify`): {r['chunks']} chunks read back, best of 3 | **{r['verify_s']:.2f} s** ({mb / r['verify_s']:.0f} MB/s, {r['n'] / r['verify_s']:.0f} realisations/s) |
| extension by {r['n'] // 10} realisations (journal, resize, new rows, commit) | {r['extend_s']:.3f} s |
| an extension interrupted before its commit, with its roll-back | {r['extend_rollback_s']:.3f} s |

Verification reads the whole store; for a store too large to read at every resume,
`uqdrill run --resume --no-verify` skips it (`uqdrill status --verify` remains).
"""
    print(body)
    if a.write:
        print(f"wrote {update_section(SECTION, body)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
