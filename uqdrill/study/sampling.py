"""Input samples, generated once on the driver from the root seed.

Uniforms come from a NumPy ``Generator`` (``random``) or ``scipy.stats.qmc`` engines
(``latin_hypercube``, ``sobol``, ``halton``) and are mapped to the inputs through the
inverse Rosenblatt transform of the chaospy joint (``dist.inv``); chaospy's own sampling
(which uses NumPy's global legacy state) is never used.

Streams (all derived from the root seed ``s``):

* ``random``: one stream ``Generator(PCG64(SeedSequence(s)))``, drawn row by row
  (realisation i uses draws ``i*d .. i*d+d-1``). Extending N -> M continues the stream,
  so the first N rows are the same whatever the final size.
* ``latin_hypercube``: a Latin hypercube cannot be enlarged and stay one. Each extension
  adds an independent LHS *block* (``sample_block`` = 0, 1, ...) of the requested size,
  block b drawn from ``SeedSequence(s, spawn_key=(LHS_TAG, b))``. The union is unbiased
  for means; treating it as iid gives a conservative error bar.
* ``sobol`` / ``halton``: ``R = n_replicates`` independent scrambled sequences, replicate
  r scrambled from ``SeedSequence(s, spawn_key=(QMC_TAG, r))``. Realisation i belongs to
  replicate ``i % R`` and is point ``i // R`` of that replicate's sequence, so any
  extension (a multiple of R) continues every sequence and the replicates stay balanced.
  Sobol' points keep their balance properties when the points per replicate are a power
  of 2.
* Inside a realisation: ``SeedSequence(s, spawn_key=(i,))`` (passed to the model as
  ``rng`` when it accepts one). The tags make the sampling streams distinct from these.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass

import numpy as np

__all__ = ["Sample", "generate", "realisation_rng", "LHS_TAG", "QMC_TAG"]

LHS_TAG = 0x4C48_5300  # "LHS"
QMC_TAG = 0x514D_4300  # "QMC"
_U_MIN = 2.0**-53
_U_MAX = 1.0 - 2.0**-53


@dataclass
class Sample:
    """Rows ``start .. stop-1`` of a study's input sample."""

    start: int
    u: np.ndarray  # (n, d) uniforms
    values: np.ndarray  # (n, d) inputs
    replicate: np.ndarray  # (n,) int32, -1 when not QMC
    block: np.ndarray  # (n,) int32

    @property
    def stop(self) -> int:
        return self.start + len(self.values)


def realisation_rng(seed: int, index: int) -> np.random.Generator:
    """The random stream of realisation ``index`` (independent of workers and order)."""
    return np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(int(index),)))


def _random_uniforms(seed: int, d: int, start: int, stop: int) -> np.ndarray:
    bitgen = np.random.PCG64(np.random.SeedSequence(seed))
    # PCG64 uses one 64-bit draw per double: skip the rows before `start`
    bitgen.advance(start * d)
    return np.random.Generator(bitgen).random((stop - start, d))


def _lhs_uniforms(seed: int, d: int, block: int, size: int) -> np.ndarray:
    from scipy.stats import qmc

    rng = np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(LHS_TAG, int(block))))
    return qmc.LatinHypercube(d, rng=rng).random(size)


def _qmc_engine(rule: str, seed: int, d: int, replicate: int):
    from scipy.stats import qmc

    rng = np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(QMC_TAG, int(replicate))))
    if rule == "sobol":
        return qmc.Sobol(d, scramble=True, rng=rng)
    return qmc.Halton(d, scramble=True, rng=rng)


def _qmc_uniforms(rule: str, seed: int, d: int, R: int, start: int, stop: int):
    if start % R or stop % R:
        raise ValueError(f"QMC samples come in rounds of n_replicates = {R}: "
                         f"{start} and {stop} must be multiples of it")
    m0, m1 = start // R, stop // R
    u = np.empty((stop - start, d))
    with warnings.catch_warnings():
        # the balance warning for non powers of 2 is documented, not repeated per replicate
        warnings.filterwarnings("ignore", message=".*balance properties of Sobol.*")
        for r in range(R):
            eng = _qmc_engine(rule, seed, d, r)
            if m0:
                eng.fast_forward(m0)
            u[r::R] = eng.random(m1 - m0)
    replicate = np.tile(np.arange(R, dtype=np.int32), m1 - m0)
    return u, replicate


def generate(study, start: int, stop: int, block: int = 0) -> Sample:
    """Rows ``start:stop`` of the input sample of ``study``.

    ``block`` is the sampling block the rows belong to (0 at creation, then one more per
    extension); it selects the LHS stream and is stored as ``sample_block``.
    """
    if not 0 <= start < stop:
        raise ValueError(f"empty or negative sample range {start}:{stop}")
    d = len(study.input_names)
    n = stop - start
    replicate = np.full(n, -1, dtype=np.int32)
    if d == 0:
        u = np.zeros((n, 0))
    elif study.rule == "random":
        u = _random_uniforms(study.seed, d, start, stop)
    elif study.rule == "latin_hypercube":
        u = _lhs_uniforms(study.seed, d, block, n)
    else:
        u, replicate = _qmc_uniforms(study.rule, study.seed, d, study.n_replicates, start, stop)
    u = np.clip(u, _U_MIN, _U_MAX)
    values = study.inv(u) if d else np.zeros((n, 0))
    bad = ~np.isfinite(values)
    if bad.any():
        i, j = np.argwhere(bad)[0]
        raise ValueError(f"study {study.name!r}: the inverse CDF gave {values[i, j]!r} for "
                         f"{study.input_names[j]!r} at u = {u[i, j]!r} (realisation {start + i})")
    _check_values(study, values, start)
    return Sample(start=start, u=u, values=values, replicate=replicate,
                  block=np.full(n, block, dtype=np.int32))


def _check_values(study, values: np.ndarray, start: int) -> None:
    """Every drillstring sample must give valid `Parameters` (range and cross-field rules)."""
    if not study.is_drillstring or values.shape[1] == 0:
        return
    from uqdrill.params import Parameters

    names = study.input_names
    base = Parameters.preset(study.preset, **study.base)
    for j, k in enumerate(names):
        low, li, high, hi = Parameters.allowed_range(k)
        col = values[:, j]
        ok = ((col >= low) if li else (col > low)) & ((col <= high) if hi else (col < high))
        if not ok.all():
            i = int(np.argmin(ok))
            raise ValueError(f"study {study.name!r}: realisation {start + i} has {k} = {col[i]!r}, "
                             f"outside its allowed range")
    for i in range(values.shape[0]):
        try:
            base.replace(**{k: float(values[i, j]) for j, k in enumerate(names)})
        except ValueError as exc:
            raise ValueError(f"study {study.name!r}: realisation {start + i} gives invalid parameters: {exc}") from None
