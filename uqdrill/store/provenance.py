"""Which machine and which libraries computed a realisation: the store's provenance.

The dynamics is chaotic: two CPUs, two BLAS kernels or two numba versions round differently,
and after a few seconds of model time the same realisation follows two trajectories. uqdrill
promises results *bit-identical on the same kind of machine with the same libraries* (resume,
extension, 1 or N workers, 1 or 4 BLAS threads) and *statistically equal across machines*
(docs/store-format.md, "Reproducibility"). To let a store say which of the two it holds, every
worker describes its environment once (:func:`environment`, cached per process):

* ``host``: the worker's host name (where, not what: not part of the kind);
* ``cpu``: the CPU model (``/proc/cpuinfo``, else :func:`platform.processor`), the machine
  architecture and the CPU numba compiles for (LLVM's host CPU name);
* ``blas``: each BLAS library threadpoolctl finds (internal API, version, kernel architecture,
  e.g. OpenBLAS ``Haswell`` or ``SkylakeX``, and the library file's name);
* ``versions``: Python, uqdrill, numpy, scipy, numba, llvmlite.

Its *kind* (:func:`kind`) is a 12-hex digest of everything but the host: realisations of one
kind are reproducible bit for bit. Each realisation's row holds its kind (meta variable
``environment``) and the store attribute ``environments`` maps each kind to its description
and the hosts seen; `uqdrill status` and the report flag a store filled by more than one kind.
"""

from __future__ import annotations

import functools
import hashlib
import json
import platform
import sys
from typing import Any

__all__ = ["environment", "kind", "count_kinds", "describe_kinds", "mixed_message"]


def _cpu_model() -> str:
    try:
        with open("/proc/cpuinfo", encoding="utf-8", errors="replace") as f:
            for line in f:
                if line.lower().startswith(("model name", "hardware", "cpu model")):
                    return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine() or "unknown"


def _llvm_cpu() -> str:
    try:
        import llvmlite.binding as llvm

        return str(llvm.get_host_cpu_name())
    except Exception:
        return "unknown"


def _blas() -> list[dict[str, str]]:
    try:
        import numpy  # noqa: F401  (load both BLAS libraries first: the description
        import scipy.linalg  # noqa: F401  must not depend on what the model imported so far)
        from threadpoolctl import threadpool_info

        info = threadpool_info()
    except Exception:
        return []
    out = []
    for lib in info:
        if lib.get("user_api") != "blas":
            continue
        out.append({"library": str(lib.get("internal_api", "")), "version": str(lib.get("version") or ""),
                    "kernel": str(lib.get("architecture") or ""),
                    "file": str(lib.get("filepath", "")).rsplit("/", 1)[-1]})
    return sorted(out, key=lambda d: (d["library"], d["file"]))


def _version(name: str) -> str:
    from importlib import metadata

    try:
        return metadata.version(name)
    except metadata.PackageNotFoundError:
        return "absent"


@functools.lru_cache(maxsize=1)
def _cached() -> str:
    desc = {
        "host": platform.node(),
        "cpu": {"model": _cpu_model(), "machine": platform.machine(), "compile_target": _llvm_cpu()},
        "blas": _blas(),
        "versions": {"python": platform.python_version(),
                     **{k: _version(k) for k in ("uqdrill", "numpy", "scipy", "numba", "llvmlite")}},
    }
    return json.dumps(desc, sort_keys=True)


def environment() -> dict[str, Any]:
    """This process's environment (host, cpu, blas, versions); computed once per process."""
    return json.loads(_cached())


def kind(env: dict[str, Any] | None = None) -> str:
    """The 12-hex digest of an environment without its host: equal kinds compute equal bits."""
    env = environment() if env is None else env
    what = {k: v for k, v in env.items() if k != "host"}
    return hashlib.sha256(json.dumps(what, sort_keys=True).encode()).hexdigest()[:12]


def count_kinds(values) -> dict[str, int]:
    """{kind: rows} of an ``environment`` column (empty strings, i.e. unrecorded, left out)."""
    import collections

    return {k: n for k, n in sorted(collections.Counter(str(v) for v in values).items()) if k}


def describe_kinds(kinds: dict[str, Any]) -> list[str]:
    """One line per kind of the store attribute ``environments``: what differs is legible."""
    lines = []
    for k, d in sorted(kinds.items()):
        if not isinstance(d, dict):
            continue
        cpu = d.get("cpu") or {}
        blas = ", ".join(f"{b.get('library', '?')} {b.get('version', '')} {b.get('kernel', '')}".strip()
                         for b in d.get("blas") or [] if isinstance(b, dict)) or "no BLAS found"
        v = d.get("versions") or {}
        vers = " ".join(f"{n} {v[n]}" for n in ("uqdrill", "numpy", "scipy", "numba") if n in v)
        hosts = ", ".join(map(str, (d.get("hosts") or [])[:4]))
        lines.append(f"{k}: {cpu.get('model', '?')} ({cpu.get('compile_target', '?')}); {blas}; {vers}"
                     + (f"; hosts {hosts}" if hosts else ""))
    return lines


def mixed_message(counts: dict[str, int]) -> str | None:
    """The warning for realisations (ok ones, by kind) computed on more than one kind, else None."""
    counts = {k: int(n) for k, n in counts.items() if k and n}
    if len(counts) < 2:
        return None
    parts = ", ".join(f"{n} on {k}" for k, n in sorted(counts.items(), key=lambda kv: -kv[1]))
    return (f"mixed machines: the realisations were computed on {len(counts)} kinds of machine or library "
            f"set ({parts}); rows of different kinds agree statistically, not bit for bit "
            "(attribute environments lists them)")


def noted(envs: Any, kind: str, info: dict, host: str) -> dict | None:
    """The store attribute ``environments`` (``envs``, as read) with machine kind ``kind`` and its host
    added (``info``: the kind's description, :func:`environment`); None when it holds them already."""
    if not kind:
        return None
    envs = dict(envs) if isinstance(envs, dict) else {}
    entry = envs.get(kind)
    if isinstance(entry, dict) and host in entry.get("hosts", []):
        return None
    if not isinstance(entry, dict):
        entry = {k: v for k, v in info.items() if k != "host"}
        entry["hosts"] = []
    entry["hosts"] = sorted({*entry.get("hosts", []), host})[:64]
    envs[kind] = entry
    return envs


if __name__ == "__main__":  # pragma: no cover - a look at this machine
    json.dump({"kind": kind(), **environment()}, sys.stdout, indent=2)
