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
* ``saltelli`` (the pick-freeze design of variance-based sensitivity, Saltelli 2010): base
  points (a, b) in [0, 1)^(2d) -- a scrambled Sobol' sequence of dimension 2d in R =
  ``n_replicates`` replicates scrambled from ``SeedSequence(s, spawn_key=(SALTELLI_TAG, r))``,
  or with base ``random`` the stream ``Generator(PCG64(SeedSequence(s, spawn_key=(SALTELLI_TAG,))))``,
  2d draws per base point. Base point t is the tuple of rows ``t*k .. t*k+k-1``
  (k = 2 + d, or 2 + 2d with second order): A = a, B = b, AB_i = a with column i from b,
  then BA_i = b with column i from a; with Sobol' points, t is point ``t // R`` of replicate
  ``t % R``. Store variables ``saltelli_matrix`` (0 A, 1 B, 2+i AB_i, 2+d+i BA_i) and
  ``saltelli_point`` (t) tell them apart; sizes are multiples of k R, and an extension
  appends whole rounds of tuples, continuing every sequence. The first d and the last d
  columns of one Sobol' sequence are the usual way to draw A and B together (Saltelli 2010).
* Inside a realisation: ``SeedSequence(s, spawn_key=(i,))`` (passed to the model as
  ``rng`` when it accepts one; made on the worker, :func:`uqdrill.study.worker.row_rng`). The tags
  make the sampling streams distinct from these.
* Replicate trajectories (``Study(replicates=R)``, R >= 2): rows are sample-major, row
  ``i*R + r`` is trajectory r of input sample i; the inputs of sample i are row i of the same
  study without replicates (drawn by its rule), repeated R times, and the stream of the row
  is ``SeedSequence(s, spawn_key=(i, r))``: a function of the row alone, so resuming and
  extending give the same trajectories.

Each rule is a :class:`Design` in :data:`DESIGNS`: how it makes the uniforms of rows
``start .. stop-1``. How a store of it may grow (continuation, rounds) and what its intervals
mean are declared once, with the rule, in :mod:`uqdrill.store.rules`. A new sampling design is
a new `Rule` and its `RuleInfo` there and a new entry here; a rule missing from either table
is an import error.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass
from typing import Callable

import numpy as np

from uqdrill.store.rules import Rule, check_complete, rule_info

# the streams inside a realisation are made where they are used, on the worker; importable here
from .worker import realisation_rng, row_rng, sample_rng  # noqa: F401

__all__ = ["Sample", "Design", "DESIGNS", "generate", "draw", "extension", "realisation_rng", "row_rng", "LHS_TAG", "QMC_TAG",
           "SALTELLI_TAG", "pick_freeze"]

LHS_TAG = 0x4C48_5300  # "LHS"
QMC_TAG = 0x514D_4300  # "QMC"
SALTELLI_TAG = 0x5341_4C00  # "SAL"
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
    matrix: np.ndarray | None = None  # (n,) int16, saltelli only: 0 A, 1 B, 2+i AB_i, 2+d+i BA_i
    point: np.ndarray | None = None  # (n,) int64, saltelli only: the base point (tuple) of each row
    design: np.ndarray | None = None  # (n, p), design studies only: the design variables of each row
    design_point: np.ndarray | None = None  # (n,) int32: the design-grid point of each row
    design_sample: np.ndarray | None = None  # (n,) int64: the common-random-numbers sample of each row
    trajectory: np.ndarray | None = None  # (n,) int32, replicate stores only: the trajectory r of each row
    input_sample: np.ndarray | None = None  # (n,) int64, replicate stores only: the input sample i of each row

    @property
    def stop(self) -> int:
        return self.start + len(self.values)


def _random_uniforms(study, start: int, stop: int, block: int):
    d = len(study.input_names)
    bitgen = np.random.PCG64(np.random.SeedSequence(study.seed))
    # PCG64 uses one 64-bit draw per double: skip the rows before `start` (and the first_sample before row 0)
    bitgen.advance((start + getattr(study, "first_sample", 0)) * d)
    return np.random.Generator(bitgen).random((stop - start, d)), None


def _lhs_uniforms(study, start: int, stop: int, block: int):
    from scipy.stats import qmc

    rng = np.random.default_rng(np.random.SeedSequence(study.seed, spawn_key=(LHS_TAG, int(block))))
    return qmc.LatinHypercube(len(study.input_names), rng=rng).random(stop - start), None


def _qmc_engine(rule: str, seed: int, d: int, replicate: int):
    from scipy.stats import qmc

    rng = np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(QMC_TAG, int(replicate))))
    if rule == Rule.SOBOL:
        return qmc.Sobol(d, scramble=True, rng=rng)
    return qmc.Halton(d, scramble=True, rng=rng)


def _qmc_uniforms(study, start: int, stop: int, block: int):
    R, d = study.n_replicates, len(study.input_names)
    if start % R or stop % R:
        raise ValueError(f"QMC samples come in rounds of n_replicates = {R}: "
                         f"{start} and {stop} must be multiples of it")
    m0, m1 = start // R, stop // R
    u = np.empty((stop - start, d))
    with warnings.catch_warnings():
        # the balance warning for non powers of 2 is documented, not repeated per replicate
        warnings.filterwarnings("ignore", message=".*balance properties of Sobol.*")
        for r in range(R):
            eng = _qmc_engine(study.rule, study.seed, d, r)
            if m0:
                eng.fast_forward(m0)
            u[r::R] = eng.random(m1 - m0)
    replicate = np.tile(np.arange(R, dtype=np.int32), m1 - m0)
    return u, replicate


def pick_freeze(study, start: int, stop: int) -> tuple[np.ndarray, np.ndarray]:
    """(matrix, base point) of rows ``start .. stop-1`` of a saltelli design."""
    k = study.tuple_size
    rows = np.arange(start, stop, dtype=np.int64)
    return (rows % k).astype(np.int16), rows // k


def _saltelli_base(study, t0: int, t1: int) -> tuple[np.ndarray, np.ndarray]:
    """Base points t0 .. t1-1 in [0, 1)^(2d) and their replicate ids (-1 for random points)."""
    from scipy.stats import qmc

    d = len(study.input_names)
    if study.sensitivity["base"] == Rule.RANDOM:
        bitgen = np.random.PCG64(np.random.SeedSequence(study.seed, spawn_key=(SALTELLI_TAG,)))
        bitgen.advance(t0 * 2 * d)
        return np.random.Generator(bitgen).random((t1 - t0, 2 * d)), np.full(t1 - t0, -1, dtype=np.int32)
    R = study.n_replicates
    m0, m1 = t0 // R, t1 // R
    ab = np.empty((t1 - t0, 2 * d))
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", message=".*balance properties of Sobol.*")
        for r in range(R):
            rng = np.random.default_rng(np.random.SeedSequence(study.seed, spawn_key=(SALTELLI_TAG, r)))
            eng = qmc.Sobol(2 * d, scramble=True, rng=rng)
            if m0:
                eng.fast_forward(m0)
            ab[r::R] = eng.random(m1 - m0)
    return ab, np.tile(np.arange(R, dtype=np.int32), m1 - m0)


def _saltelli_uniforms(study, start: int, stop: int, block: int):
    plan = study.plan  # the tuple size and the round, asked once
    k, d, rnd = plan.tuple_size, len(study.input_names), plan.sample_round
    if start % rnd or stop % rnd:
        raise ValueError(f"the saltelli design comes in rounds of {rnd} realisations "
                         f"({k} per base point x {max(study.n_replicates, 1)} replicate(s)): "
                         f"{start} and {stop} must be multiples of it")
    ab, rep = _saltelli_base(study, start // k, stop // k)
    a, b = ab[:, :d], ab[:, d:]
    u = np.empty((len(ab), k, d))
    u[:, 0], u[:, 1] = a, b
    for i in range(d):
        u[:, 2 + i] = a
        u[:, 2 + i, i] = b[:, i]
        if study.sensitivity["second_order"]:
            u[:, 2 + d + i] = b
            u[:, 2 + d + i, i] = a[:, i]
    return u.reshape(-1, d), np.repeat(rep, k)


@dataclass(frozen=True)
class Design:
    """How a sampling rule makes its uniforms (the rest of the rule: :mod:`uqdrill.store.rules`)."""

    #: ``(study, start, stop, block) -> (uniforms (n, d), replicate ids (n,) or None)``
    uniforms: Callable
    #: ``(study, start, stop) -> (matrix, base point)`` of the rows of a pick-freeze design
    pick_freeze: Callable | None = None


DESIGNS: dict[str, Design] = {
    Rule.RANDOM: Design(_random_uniforms),
    Rule.LATIN_HYPERCUBE: Design(_lhs_uniforms),
    Rule.SOBOL: Design(_qmc_uniforms),
    Rule.HALTON: Design(_qmc_uniforms),
    Rule.SALTELLI: Design(_saltelli_uniforms, pick_freeze=pick_freeze),
}
check_complete(DESIGNS, "uqdrill.study.sampling.DESIGNS")


def generate(study, start: int, stop: int, block: int = 0) -> Sample:
    """Rows ``start:stop`` of the input sample of ``study``, each checked as a valid input of its model.

    ``block`` is the sampling block the rows belong to (0 at creation, then one more per
    extension); it selects the LHS stream and is stored as ``sample_block``.
    """
    smp = draw(study, start, stop, block)
    _check_rows(study, smp)
    return smp


def draw(study, start: int, stop: int, block: int = 0) -> Sample:
    """:func:`generate` without the model's check of the rows: the rows drawn again to be compared with
    stored ones (a repair, the continuation of a stream), which were checked when they were written."""
    if not 0 <= start < stop:
        raise ValueError(f"empty or negative sample range {start}:{stop}")
    if study.design_layout() is not None:
        return _design_rows(study, start, stop, block)
    if study.replicates > 1:
        return _replicate_rows(study, start, stop, block)
    d = len(study.input_names)
    n = stop - start
    replicate = None
    if d == 0:
        u = np.zeros((n, 0))
    else:
        u, replicate = DESIGNS[study.rule].uniforms(study, start, stop, block)
    if replicate is None:
        replicate = np.full(n, -1, dtype=np.int32)
    u = np.clip(u, _U_MIN, _U_MAX)
    values = study.inv(u) if d else np.zeros((n, 0))
    bad = ~np.isfinite(values)
    if bad.any():
        i, j = np.argwhere(bad)[0]
        raise ValueError(f"study {study.name!r}: the inverse CDF gave {values[i, j]!r} for "
                         f"{study.input_names[j]!r} at u = {u[i, j]!r} (realisation {start + i})")
    matrix = point = None
    if DESIGNS[study.rule].pick_freeze is not None:
        matrix, point = DESIGNS[study.rule].pick_freeze(study, start, stop)
    return Sample(start=start, u=u, values=values, replicate=replicate,
                  block=np.full(n, block, dtype=np.int32), matrix=matrix, point=point)


def _check_rows(study, smp: Sample) -> None:
    """Every row of ``smp`` is a valid input of the study's model (its adapter's ``check_sample``), with its
    design variables in a design study, once per input sample with replicate trajectories (the sample's
    rows repeat it); the refusal names the study."""
    names, values, start = study.input_names, smp.values, smp.start
    if not values.shape[1]:
        return
    if smp.design is not None:
        names, values = (*names, *study.design_layout().names), np.column_stack([values, smp.design])
    elif study.replicates > 1:
        values, start = values[::study.replicates], start // study.replicates
    try:
        study.adapter.check_sample(names, values, start)
    except ValueError as exc:
        raise ValueError(f"study {study.name!r}: {exc}") from None


def _design_rows(study, start: int, stop: int, block: int) -> Sample:
    """Rows ``start .. stop-1`` of a design study: sample-major, row = i * D + d.

    Samples i = start // D .. stop // D - 1 are drawn by the study's rule exactly as rows of a
    study without design variables (so the random inputs of sample i do not depend on the design
    grid), then every sample is repeated at the D points of the grid (common random numbers)."""
    lay = study.design_layout()
    D = lay.n_points
    if start % D or stop % D:
        raise ValueError(f"a design study comes in whole samples of {D} rows (one per design point): "
                         f"{start} and {stop} must be multiples of {D}")
    i0, i1 = start // D, stop // D
    base = draw(study.without_design(), i0, i1, block)
    n = stop - start
    return Sample(start=start, u=np.repeat(base.u, D, axis=0), values=np.repeat(base.values, D, axis=0),
                  replicate=np.repeat(base.replicate, D), block=np.full(n, block, dtype=np.int32),
                  design=np.tile(lay.points, (i1 - i0, 1)),
                  design_point=np.tile(np.arange(D, dtype=np.int32), i1 - i0),
                  design_sample=np.repeat(np.arange(i0, i1, dtype=np.int64), D))


def _replicate_rows(study, start: int, stop: int, block: int) -> Sample:
    """Rows ``start .. stop-1`` of a study with R replicate trajectories: sample-major, row = i * R + r.

    Samples i = start // R .. stop // R - 1 are drawn by the study's rule exactly as rows of the same
    study without replicates, then every sample is repeated R times (one row per trajectory)."""
    R = study.replicates
    if start % R or stop % R:
        raise ValueError(f"a study with replicates = {R} comes in whole samples of {R} rows (one per trajectory): "
                         f"{start} and {stop} must be multiples of {R}")
    i0, i1 = start // R, stop // R
    base = draw(study.without_replicates(), i0, i1, block)
    n = stop - start
    return Sample(start=start, u=np.repeat(base.u, R, axis=0), values=np.repeat(base.values, R, axis=0),
                  replicate=np.repeat(base.replicate, R), block=np.full(n, block, dtype=np.int32),
                  trajectory=np.tile(np.arange(R, dtype=np.int32), i1 - i0),
                  input_sample=np.repeat(np.arange(i0, i1, dtype=np.int64), R))


def extension(study, store, target: int, plan=None) -> Sample:
    """The rows that grow ``store`` (a :class:`uqdrill.store.Store` of ``study``) to
    ``target`` realisations, continuing its sampling: a new block after its last one; ``store`` None: the
    rows of a new store (block 0). ``plan``: the study's :class:`~uqdrill.study.plan.SamplingPlan` when it
    is at hand (``study.plan`` otherwise)."""
    plan = plan if plan is not None else study.plan
    if store is None:
        plan.check_multiple(target, f"n_samples = {target}")
        start, block = 0, 0
    else:
        info = rule_info(plan.rule)
        in_rounds = info.in_rounds or plan.design is not None or plan.trajectories > 1
        plan.check_multiple(target, f"--n-samples {target}")  # the round is 1 unless in_rounds
        start, block = store.n, store.last_block() + 1
        if info.continues and plan.input_names:  # regenerate the last stored rows and compare, before extending
            _check_continues(study, store, plan.sample_round if in_rounds else min(start, 4))
    return generate(study, start, target, block=block)


def _check_continues(study, store, k: int) -> None:
    """Regenerate the last ``k`` stored rows and compare, before extending a stream."""
    n = store.n
    block = int(store.read("sample_block", slice(n - 1, n))[0])
    again = draw(study, n - k, n, block=block).values
    stored = np.column_stack([store.read(name, slice(n - k, n)) for name in study.input_names])
    if not np.allclose(again, stored, rtol=1e-12, atol=0.0):
        raise ValueError(
            f"store {str(store.path)!r}: the inputs this installation generates for the last stored "
            "realisations differ from the stored ones (another numpy/scipy/chaospy version?); "
            "extending would not continue the same sampling sequence. Start a new store instead")
