"""Run a study into its store: how the parts of the study layer compose.

:func:`run` checks everything before any work (the study, the options, the store plan:
:func:`plan_store`), starts or connects the Dask client (:func:`~uqdrill.study.cluster.connect`),
creates or extends the store (:class:`uqdrill.store.Store`), lets the
:class:`~uqdrill.study.driver.Driver` run the pending realisations and, with a stopping rule
(:mod:`uqdrill.study.stopping`), grows the store in batches until the rule is met. Workers
run :func:`uqdrill.study.worker.run_batch`; only the driver writes the store.
"""

from __future__ import annotations

import json
import os
import platform
import time
import warnings
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

import numpy as np

from uqdrill.version import __version__
from uqdrill.store import Attr, Rule, Status, Store, provenance
from uqdrill.store.schema import Layout
from uqdrill.store.lock import StoreLock
from uqdrill.store.verify import verify as verify_store
from uqdrill.store.writer import check_store_parent, writing

from .cluster import connect, find_profile, load_profile
from .code import CodeChanged, CodeIdentity, changes_text, compare, with_runtime_modules
from .driver import DEFAULT_WATCHDOG, Driver, ExecutionOptions, WatchdogStop
from .options import check_run_flags
from .failfast import FailureStop
from .repair import repair_store
from .sampling import Sample, extension, generate
from .spec import Study, check_sample_count
from .stopping import StoppingRule
from .worker import WorkPlan

__all__ = ["run", "default_store_path", "StorePlan", "plan_store", "grow", "repair_store"]


def default_store_path(study: Study) -> Path:
    """``results/<study name>.zarr``."""
    return Path("results") / f"{study.name}.zarr"


# ------------------------------------------------------------------ the store before any work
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

    @property
    def first_total(self) -> int:
        """Realisations in the store once the plan is carried out."""
        return self.sample.stop if self.sample is not None else self.existing.n

    def carry_out(self, chunk_size: int | None, echo: Callable[[str], None]) -> Store:
        """Create the store, or extend the existing one as planned."""
        if self.existing is None:
            st = Store.create(self.path, self.layout, self.sample, version=__version__, chunk=chunk_size,
                              lock=self.lock, echo=echo, resume=self.resume)
            st.lock = self.lock
            if self.lock is not None:
                self.lock.start_heartbeat()
            return st
        if self.sample is not None:
            _extend(self.rule, self.existing, self.sample, echo)
        return self.existing

    def release(self) -> None:
        if self.lock is not None:
            self.lock.release()


def plan_store(study: Study, path: Path, resume: bool, n_samples: int | None, *, accept_code_change: bool = False,
               verify: bool = True, echo: Callable[[str], None] | None = None) -> StorePlan:
    """The plan for ``path``: refuses a store of another study, or one not to be touched.

    For an existing store it takes the store's lock (refused while another driver holds it),
    rolls back an interrupted extension, compares the code (:mod:`uqdrill.study.code`) and,
    with ``verify``, reads every chunk back and makes the realisations of damaged chunks
    pending again. The caller releases the lock (:meth:`StorePlan.release`)."""
    say = echo or (lambda msg: None)
    if n_samples is not None and (isinstance(n_samples, bool) or not isinstance(n_samples, (int, np.integer))
                                  or n_samples <= 0):
        raise ValueError(f"n_samples = {n_samples!r} must be a positive integer")
    width = len(study.input_names) + len(study.design_layout().names if study.design_layout() else ())
    check_sample_count(int(n_samples) if n_samples is not None else study.n_samples, "n_samples", width)
    if not path.exists():
        check_store_parent(path)
        target = int(n_samples) if n_samples is not None else study.n_samples
        if target % study.sample_round:
            raise ValueError(f"n_samples = {target} must be a multiple of {study.sample_round} for "
                             + (f"replicates = {study.replicates}" if study.replicates > 1
                                else f"the {study.rule!r} rule") + f" ({study.round_description()})")
        sample = generate(study, 0, target, block=0)
        code = study.code_identity()
        return StorePlan(path, None, sample, lock=StoreLock(path), code=code, resume=bool(resume),
                         layout=study.store_layout(code=code), **_record(study))
    if not (path / "zarr.json").exists():
        raise ValueError(f"{str(path)!r} exists but is not a zarr store; choose another --store")
    from uqdrill.store.lock import remove_broken_lock

    remove_broken_lock(path, say)  # a lock zarr cannot read, no driver behind it
    store = Store.open(path)
    changes: list = []
    try:
        study.check_store(store)
    except CodeChanged as exc:  # a store of format 1 whose model function changed
        if not accept_code_change:
            raise
        changes += exc.changes
    if not resume and n_samples is None:
        raise FileExistsError(
            f"store {str(path)!r} already exists ({store.n} realisations); use --resume to continue it "
            "(add --n-samples N to extend it), or choose another --store")
    with writing(f"taking the lock of {path}", "the store is not writable here"):
        lock = StoreLock(path).acquire(say)
    try:
        store.lock = lock
        lock.start_heartbeat()
        store.recover(say)
        stored = CodeIdentity.from_json(store.attrs.get(Attr.CODE))
        # the modules the model loaded at run time in earlier runs, digested again now
        code = with_runtime_modules(study.code_identity(), stored)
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
        if verify:
            report = verify_store(store)
            if not report.ok:
                repair_store(study, store, report, say)
        target = int(n_samples) if n_samples is not None else max(store.n, study.n_samples)
        if n_samples is not None and target < store.n:
            raise ValueError(f"store {str(path)!r} already has {store.n} realisations; --n-samples can only "
                             f"extend it (got {target})")
        sample = extension(study, store, target) if target > store.n else None
    except BaseException:
        lock.release()
        raise
    return StorePlan(path, store, sample, lock=lock, code=code, code_changes=changes,
                     legacy_hash=study.legacy_hash if store.format < 2 else None, **_record(study))


def _record(study: Study) -> dict:
    """The plain values of the study that the store plan carries to the store and the run record."""
    return {"rule": study.rule, "design_json": study.design_layout().to_json() if study.is_design else None}


def _extend(rule: str, store: Store, sample: Sample, echo: Callable[[str], None]) -> None:
    n0 = store.n
    store.extend(sample)
    echo(f"extended {store.path} from {n0} to {store.n} realisations"
         + (f" (new Latin hypercube block {int(sample.block[0])})" if rule == Rule.LATIN_HYPERCUBE else ""))


def grow(study: Study, store: Store, target: int, echo: Callable[[str], None]) -> None:
    """Extend ``store`` to ``target`` realisations, continuing its sampling."""
    _extend(study.rule, store, extension(study, store, target), echo)


# ------------------------------------------------------------------ the run record
class RunLog:
    """This run's entry in the store attribute ``runs``: written when it starts and when it ends."""

    def __init__(self):
        self.record = {"started": time.strftime("%Y-%m-%dT%H:%M:%S%z"), "started_unix": time.time(),
                       "host": platform.node(), "pid": os.getpid(), "uqdrill_version": __version__,
                       "driver_environment": provenance.kind(),
                       "scheduler": None, "workers": None, "ended": None, "ended_unix": None, "outcome": None}
        self.t0 = time.monotonic()
        self.store: Store | None = None
        self.runs: list = []

    def start(self, store: Store, scheduler: str, client, plan: StorePlan) -> None:
        self.record["scheduler"] = scheduler
        if client is None:
            self.record["workers"] = 1
        else:
            try:
                self.record["workers"] = sum(client.nthreads().values())
            except Exception:
                pass
        extra: dict = {}
        code = plan.code
        self.record["code_sha256"] = code.digest
        if plan.code_changes:
            self.record["code_change"] = {"accepted": True, "changes": plan.code_changes}
        if plan.design_json is not None:  # the objective and constraints of this run (the grid is the store's: same hash)
            extra[Attr.DESIGN] = plan.design_json
        if plan.existing is not None and (plan.code_changes or Attr.CODE not in store.attrs):
            extra[Attr.CODE] = code.to_json()  # the code the store continues with
            if store.format < 2:
                extra[Attr.STUDY_HASH] = plan.legacy_hash
        self.store = store
        self.runs = store.json_attr(Attr.RUNS, []) + [self.record]
        store.set_attrs(**{Attr.RUNS: json.dumps(self.runs)}, **extra)

    def end(self, outcome: str, environments: dict | None = None) -> None:
        if environments:  # ok realisations of this run by machine kind (attribute environments)
            self.record["environments"] = dict(environments)
        self.record.update(ended=time.strftime("%Y-%m-%dT%H:%M:%S%z"), ended_unix=time.time(), outcome=outcome,
                           seconds=round(time.monotonic() - self.t0, 3))
        if self.store is not None:
            try:
                self.store.set_json_attr(Attr.RUNS, self.runs)
            except Exception:
                pass


# ------------------------------------------------------------------ public entry point
def dashboard_line(client) -> str:
    """Where Dask's dashboard of this run is (``client.dashboard_link``), or how to get one: it needs
    bokeh, the extra ``uqdrill[dashboard]``."""
    try:
        import bokeh  # noqa: F401
    except ImportError:
        return "dashboard: not available (it needs bokeh: pip install 'uqdrill[dashboard]')"
    try:
        link = client.dashboard_link
    except KeyError:  # a scheduler reached by address that serves no HTTP
        link = None
    if not link:
        return "dashboard: off for this cluster (its profile sets dashboard: false; docs/cluster.md)"
    return f"dashboard: {link}"


def run(study: Study, store: str | os.PathLike | None = None, scheduler=None, cluster: str | None = None,
        workers: int | None = None, resume: bool = False, n_samples: int | None = None,
        progress: bool | str = False, target_rel_error: float | None = None, qoi: str | None = None,
        max_samples: int | None = None, *, batch_size: int | None = None, flush_interval: float = 0.5,
        max_attempts: int = 3, retries: int = 1, retry_failed: bool = False, chunk_size: int | None = None,
        max_in_flight: int | None = None, time_limit: float | None = None, watchdog: float | None = None,
        accept_code_change: bool = False, verify: bool = True, max_failure_rate: float | None = None,
        echo: Callable[[str], None] | None = None):
    """Run ``study`` into the zarr store ``store`` and return the store as an xarray Dataset.

    Parameters
    ----------
    store
        Store path (default ``results/<study name>.zarr``). An existing store is refused
        unless ``resume`` (or ``n_samples``, to extend it) is given, and a store made by
        another study always is. One driver at a time writes a store (its lock).
    scheduler
        ``None``: a LocalCluster sized to the machine (processes, one thread each); an
        address ``"tcp://host:port"``; a ``distributed.Client``; or ``"synchronous"`` (in
        this process, no Dask; for debugging).
    cluster
        A cluster profile: name in ``environments/`` or a YAML path.
    workers
        Number of workers for the local cluster (or to scale a profile's cluster to).
    resume
        Continue an existing store: finished realisations (ok, failed) are kept, pending
        ones are run; inputs are read from the store, never regenerated.
    n_samples
        Size of the store: creates it with this many realisations, or extends an existing
        one consistently with the sampling rule (see ``uqdrill.study.sampling``).
    progress
        ``False`` quiet; ``True`` a tqdm bar; ``"log"`` a line every 30 s.
    target_rel_error, qoi, max_samples
        Sequential stopping: batches until the 95 % half-width of the mean of ``qoi`` is
        <= target_rel_error * |mean|, or ``max_samples`` (default 16 x n_samples).
    retry_failed
        On resume, run failed realisations again.
    chunk_size
        Realisations per zarr chunk of a new store (default: by the length of the series).
    batch_size, flush_interval, max_attempts, retries, max_in_flight, time_limit
        How realisations are executed: :class:`uqdrill.study.driver.ExecutionOptions`.
        ``time_limit``: seconds a realisation may run; a longer one is recorded as failed
        (TimeoutError) and its worker is restarted (needs nanny-managed workers:
        LocalCluster, `dask worker` without --no-nanny, dask-jobqueue). Tasks then hold one
        realisation each. Not enforced with ``scheduler="synchronous"``.
        ``max_attempts``: deaths of its worker while a realisation runs alone before it is
        recorded as failed.
    watchdog
        Seconds without progress (no result, no realisation running on a live worker)
        before the run stops with a message (default: the cluster profile's ``watchdog``,
        else 120 s; 0: never). Not with ``scheduler="synchronous"``.
    accept_code_change
        Continue a store although the code behind its numbers changed (the study file, a
        local module it imports, the model, the uqdrill physics); recorded in the run history.
        Without it such a store is refused, naming what changed.
    max_failure_rate
        Fail fast (:mod:`uqdrill.study.failfast`): the run stops with :class:`~uqdrill.study.failfast.FailureStop`
        when its first 5 realisations all fail, or when more than this fraction of its finished realisations
        failed after at least 50 (default 0.5; 1: never stop).
    verify
        Before continuing a store, read every chunk back and run again the realisations of
        damaged or missing chunks (``uqdrill status --verify`` only reports them).
    """
    if not isinstance(study, Study):
        raise TypeError(f"run() needs a uqdrill.study.Study, got {type(study).__name__}")
    study.validate()
    say = echo or (lambda msg: None)
    if target_rel_error is not None and study.is_design:
        raise ValueError("the stopping rule (target_rel_error / --target-rel-error) controls the mean of one "
                         "quantity over all rows and is not available for a design study; grow it with "
                         "--n-samples (whole samples of the design grid) and read the interval of the optimum in "
                         "the report")
    if target_rel_error is not None and study.replicates > 1:
        raise ValueError(f"the stopping rule (target_rel_error / --target-rel-error) treats rows as independent and "
                         f"is not available with replicates = {study.replicates}; grow the store with --n-samples "
                         "(whole input samples)")
    if target_rel_error is not None and study.is_saltelli:
        raise ValueError("the stopping rule (target_rel_error / --target-rel-error) controls the mean of one "
                         "quantity and is not available for the 'saltelli' design; grow it with --n-samples "
                         "(whole rounds of pick-freeze tuples) and read the sensitivity intervals in the report")
    check_run_flags(store=store, scheduler=scheduler, workers=workers, resume=resume, retry_failed=retry_failed,
                    n_samples=n_samples, watchdog=watchdog, target_rel_error=target_rel_error, qoi=qoi,
                    max_samples=max_samples)
    rule = StoppingRule(study, target_rel_error, qoi, max_samples) if target_rel_error is not None else None
    profile = None  # the cluster profile, when its watchdog is read here (connect reads it otherwise)
    if watchdog is None and cluster is not None and scheduler is None:
        profile = load_profile(find_profile(cluster, study.source_file))
        watchdog = profile.get("watchdog")
    watchdog = DEFAULT_WATCHDOG if watchdog is None else (float(watchdog) or None)
    options = ExecutionOptions(batch_size=batch_size, flush_interval=flush_interval, max_attempts=max_attempts,
                               retries=retries, max_in_flight=max_in_flight, time_limit=time_limit,
                               progress=progress, watchdog=watchdog, max_failure_rate=max_failure_rate)
    if time_limit is not None and scheduler == "synchronous":
        say("note: time_limit is not enforced with scheduler='synchronous'")
    path = Path(store) if store is not None else default_store_path(study)
    # every check before any work: the store is written only once the cluster is up
    plan = plan_store(study, path, resume, n_samples, accept_code_change=accept_code_change, verify=verify,
                      echo=say)
    log = RunLog()
    outcome = "error"
    driver = None
    try:
        if rule is not None:
            rule.begin(plan.first_total, plan.existing)
        if plan.existing is not None and __version__ != plan.existing.attrs.get(Attr.VERSION):
            say(f"note: store created by uqdrill {plan.existing.attrs.get(Attr.VERSION)}, running {__version__}")
        with connect(scheduler, cluster, workers, study.source_file, profile=profile) as (client, desc):
            st = plan.carry_out(chunk_size, say)
            log.start(st, desc, client, plan)
            say(f"running {study.name!r} on {desc} into {path}")
            if client is not None:
                say(dashboard_line(client))
            work = WorkPlan.of(study, plan.code.digest)  # what the workers run: the driver takes plain values
            driver = Driver(work, st, client, options, say)
            driver.on_modules = lambda entries: _record_runtime_modules(st, entries)
            _run_batches(st, driver, rule, retry_failed, say,
                         grow=None if rule is None else lambda n: grow(study, st, n, say))
        outcome = "complete"
    except KeyboardInterrupt:
        outcome = "interrupted"
        raise
    except WatchdogStop:
        outcome = "stalled"
        raise
    except FailureStop:
        outcome = "failing"
        raise
    finally:
        log.end(outcome, driver.environments if driver is not None else None)
        plan.release()
    return _result(study.name, path, warn=echo is None)


def _record_runtime_modules(store: Store, entries: dict) -> None:
    """Add the modules the workers saw the model load at run time to the store's code identity
    (names it does not hold yet: an entry written at the start of this run is this run's code)."""
    stored = CodeIdentity.from_json(store.attrs.get(Attr.CODE)) or CodeIdentity({})
    new = {k: v for k, v in entries.items() if k not in stored.entries}
    if new:
        store.set_attrs(**{Attr.CODE: CodeIdentity({**stored.entries, **new}).to_json()})


def _run_batches(store: Store, driver: Driver, rule: StoppingRule | None, retry_failed: bool,
                 say: Callable[[str], None], grow: Callable[[int], None] | None = None) -> None:
    """Run what is pending; with a stopping rule, check it and ``grow`` the store until it is met."""
    while True:
        todo = store.unfinished(include_failed=retry_failed)
        retry_failed = False
        if todo.size:
            if store.n - todo.size:
                say(f"{store.n - todo.size} realisations already finished, {todo.size} to run")
            driver.execute(todo)
            driver.failures.finish()  # every realisation of the run failed: not a success either
        if rule is None:
            return
        checks = store.json_attr(Attr.STOPPING, [])
        c = rule.check(store, batch=len(checks))
        store.set_json_attr(Attr.STOPPING, checks + [c.as_dict()])
        say("stopping rule: " + c.line())
        if c.met:
            return
        nxt = rule.next_total(store.n, c)
        if nxt <= store.n:
            say(f"stopping rule: max_samples = {rule.max_samples} reached without meeting the target")
            return
        grow(nxt)


def _result(name: str, path: Path, warn: bool):
    import xarray as xr

    # lazily indexed numpy arrays (no dask): reading it never needs the closed cluster
    ds = xr.open_zarr(path, consolidated=False, chunks=None)
    n_failed = int((ds["status"] == Status.FAILED).sum())
    if n_failed and warn:
        warnings.warn(f"study {name!r}: {n_failed} of {ds.sizes['realization']} realisations failed "
                      f"(status {int(Status.FAILED)}; messages in the 'error' variable)", RuntimeWarning,
                      stacklevel=3)
    return ds
