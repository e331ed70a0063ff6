"""The store of a run before any work: what will be written, computed and checked first.

:func:`plan_store` (the runner's :func:`~uqdrill.study.runner.run`, before the cluster is up)
refuses a store of another study or one not to be touched, and returns a :class:`StorePlan`:
the rows to write (:mod:`uqdrill.study.sampling`), a new store's
:class:`~uqdrill.store.schema.Layout`, the code identity compared with an existing store's
(:mod:`uqdrill.study.code`). An existing store is read under its lock (what another driver wrote
before it was free is planned from), and its damaged chunks are repaired (:mod:`uqdrill.study.repair`)
once every refusal is passed: a refused run releases the lock and leaves the store as it was. It
reads the study resolved once (:class:`~uqdrill.study.resolve.ResolvedStudy`);
:meth:`StorePlan.carry_out` creates or extends the store and asks the study nothing.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

import numpy as np

from uqdrill.version import __version__
from uqdrill.store import Attr, Rule, Store
from uqdrill.store.schema import Layout
from uqdrill.store.lock import StoreLock
from uqdrill.store.verify import verify as verify_store
from uqdrill.store.writer import check_store_parent, writing

from .code import CodeChanged, CodeIdentity, changes_text, compare, with_runtime_modules
from .identity import check_resolved
from .repair import repair_damage
from .resolve import ResolvedStudy, resolve_study
from .sampling import Sample, extension
from .spec import Study, check_sample_count
from .stopping import StoppingRule

__all__ = ["StorePlan", "plan_store", "grow", "extend"]


@dataclass
class StorePlan:
    """What will be written to the store, computed and checked before anything is.

    It holds plain values asked of the study once (the layout of a new store, the code, the run
    record's design): creating or extending the store and recording the run ask the study nothing."""

    path: Path
    existing: Store | None  # an existing store of this study (None: a new store)
    sample: Sample | None  # rows to write: all rows of a new store, or an extension (None: none)
    lock: StoreLock | None = None  # held for an existing store; the new store is born with it
    code: CodeIdentity | None = None  # the code of this run
    code_changes: list = field(default_factory=list)  # accepted changes of code (recorded in the runs)
    resume: bool = False  # asked to continue (a lost creation race then says to wait, not "use --resume")
    layout: Layout | None = None  # what a new store holds (None: the store exists)
    rule: str = Rule.RANDOM.value  # the sampling rule (an extension's message names its Latin hypercube block)
    design_json: str | None = None  # a design study's objective and constraints (recorded in the runs)
    legacy_hash: str | None = None  # the study hash of format 1, for an existing store of that format

    def carry_out(self, chunk_size: int | None, echo: Callable[[str], None]) -> Store:
        """Extend the existing store as planned, or create the new one."""
        if self.existing is not None:
            if self.sample is not None:
                extend(self.rule, self.existing, self.sample, echo)
            return self.existing
        st = Store.create(self.path, self.layout, self.sample, version=__version__, chunk=chunk_size,
                          lock=self.lock, echo=echo, resume=self.resume)
        st.lock = self.lock
        if self.lock is not None:
            self.lock.start_heartbeat()
        return st

    def release(self) -> None:
        if self.lock is not None:
            self.lock.release()


def plan_store(study: Study | ResolvedStudy, path: Path, resume: bool, n_samples: int | None, *,
               accept_code_change: bool = False, verify: bool = True,
               echo: Callable[[str], None] | None = None) -> StorePlan:
    """The plan for ``path``: refuses a store of another study, or one not to be touched.

    For an existing store it takes the store's lock (refused while another driver holds it), reads the
    store under it and compares the code (:mod:`uqdrill.study.code`) and the size asked for, then rolls
    back an interrupted extension and, with ``verify``, reads every chunk back and makes the
    realisations of damaged chunks pending again. The caller releases the lock
    (:meth:`StorePlan.release`). ``study``: a Study (resolved here,
    :func:`~uqdrill.study.resolve.resolve_study`) or a study resolved already."""
    if n_samples is not None and (isinstance(n_samples, bool) or not isinstance(n_samples, (int, np.integer))
                                  or n_samples <= 0):
        raise ValueError(f"n_samples = {n_samples!r} must be a positive integer")
    resolved = study if isinstance(study, ResolvedStudy) else resolve_study(study)
    check_sample_count(int(n_samples) if n_samples is not None else resolved.n_samples, "n_samples",
                       resolved.width)
    return plan_resolved(resolved, path, resume, n_samples, accept_code_change, verify, echo or (lambda msg: None))


def plan_resolved(study: ResolvedStudy, path: Path, resume: bool, n_samples: int | None, accept_code_change: bool,
                  verify: bool, say: Callable[[str], None], rule: StoppingRule | None = None) -> StorePlan:
    """:func:`plan_store` of a resolved study, its sizes checked (the runner checks them with its flags);
    ``rule``: the run's stopping rule, which checks the store size of the first batch and an existing
    store (:meth:`~uqdrill.study.stopping.StoppingRule.begin`).

    An existing store is read for the plan under its lock, so that what another driver wrote before the
    lock was free (an extension, a run record) is planned from, not written over. Every refusal comes
    before the store is written: before an interrupted extension is rolled back and damaged chunks are
    repaired; a refused run releases the lock. A path that is not a study store is refused before a
    lock is made in it."""
    lock = None
    if path.exists():
        _open_existing(path, say)
        lock = _lock_existing(path, say)
    try:
        if lock is None:
            check_store_parent(path)
            store = None
            target = int(n_samples) if n_samples is not None else study.n_samples
            plan = StorePlan(path, None, None, lock=StoreLock(path), code=study.code, resume=bool(resume),
                             layout=study.layout, rule=study.rule, design_json=study.design_json)
        else:
            store = Store.open(path)  # read again, under the lock
            plan, target = _plan_existing(study, store, resume, n_samples, accept_code_change, say)
            plan.lock = store.lock = lock
        if rule is not None:
            rule.begin(target, store)
        if store is not None:
            store.recover(say)
            if verify:
                report = verify_store(store)
                if not report.ok:
                    repair_damage(study.study, store, report, say, study.outputs.series_specs)
        # the rows to write, made in one place: all rows of a new store, or an existing store's extension
        if store is None or target > store.n:
            plan.sample = extension(study.study, store, target, study.sampling)
    except BaseException:
        if lock is not None:
            lock.release()
        raise
    return plan


def _open_existing(path: Path, say: Callable[[str], None]) -> Store:
    """The store at ``path``, which exists, opened to refuse it before a lock is made in it when it is not
    a zarr store or not a study store this uqdrill reads; a lock zarr cannot read, no driver behind it,
    removed first."""
    if not (path / "zarr.json").exists():
        raise ValueError(f"{str(path)!r} exists but is not a zarr store; choose another --store")
    from uqdrill.store.lock import remove_broken_lock

    remove_broken_lock(path, say)
    return Store.open(path)


def _plan_existing(study: ResolvedStudy, store: Store, resume: bool, n_samples: int | None, accept_code_change: bool,
                   say: Callable[[str], None]) -> tuple[StorePlan, int]:
    """The refusals of an existing store, which read it and write nothing: made by another study, or by
    other code (unless accepted), nothing asked of it, or a smaller size asked. The plan without its lock
    and rows, and the store size asked for."""
    path = store.path
    changes: list = []
    try:
        check_resolved(study, store)
    except CodeChanged as exc:  # a store of format 1 whose model function changed
        if not accept_code_change:
            raise
        changes += exc.changes
    if not resume and n_samples is None:
        raise FileExistsError(
            f"store {str(path)!r} already exists ({store.n} realisations); use --resume to continue it "
            "(add --n-samples N to extend it), or choose another --store")
    stored = CodeIdentity.from_json(store.attrs.get(Attr.CODE))
    # the modules the model loaded at run time in earlier runs, digested again now
    code = with_runtime_modules(study.code, stored)
    if stored is not None:
        changes += compare(stored, code)
    if changes and not accept_code_change:
        raise CodeChanged(
            f"store {str(path)!r} was made by other code than this run's: {changes_text(changes)}. Resuming "
            "would put the results of two different models in one store; use another --store (or delete this "
            "one) to start again, or pass --accept-code-change to continue anyway (the change is recorded in "
            "the store's run history)", changes)
    if changes:
        say(f"note: continuing {path} with changed code ({changes_text(changes)}), as asked with "
            "--accept-code-change; recorded in the store's run history")
    # store.n is the committed size, which rolling back an interrupted extension keeps
    target = int(n_samples) if n_samples is not None else max(store.n, study.n_samples)
    if n_samples is not None and target < store.n:
        raise ValueError(f"store {str(path)!r} already has {store.n} realisations; --n-samples can only "
                         f"extend it (got {target})")
    return StorePlan(path, store, None, code=code, code_changes=changes, rule=study.rule,
                     design_json=study.design_json,
                     legacy_hash=study.legacy_hash if store.format < 2 else None), target


def _lock_existing(path: Path, say: Callable[[str], None]) -> StoreLock:
    """The lock of the store at ``path`` taken for this run (refused while another driver holds it), its
    heartbeat started; released again on any error."""
    with writing(f"taking the lock of {path}", "the store is not writable here"):
        lock = StoreLock(path).acquire(say)
    try:
        lock.start_heartbeat()
    except BaseException:
        lock.release()
        raise
    return lock


def extend(rule: str, store: Store, sample: Sample, echo: Callable[[str], None]) -> None:
    """Append ``sample`` to ``store`` and say so (``rule``: a Latin hypercube extension names its block)."""
    n0 = store.n
    store.extend(sample)
    echo(f"extended {store.path} from {n0} to {store.n} realisations"
         + (f" (new Latin hypercube block {int(sample.block[0])})" if rule == Rule.LATIN_HYPERCUBE else ""))


def grow(study: Study, store: Store, target: int, echo: Callable[[str], None]) -> None:
    """Extend ``store`` to ``target`` realisations, continuing its sampling."""
    extend(study.rule, store, extension(study, store, target), echo)
