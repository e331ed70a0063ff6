"""Run a study into its store: how the parts of the study layer compose.

:func:`run` checks everything before any work (the study, the options, the store plan:
:func:`plan_store`), starts or connects the Dask client (:func:`~uqdrill.study.cluster.connect`),
creates or extends the store (:class:`uqdrill.store.Store`), lets the
:class:`~uqdrill.study.driver.Driver` run the pending realisations and, with a stopping rule
(:mod:`uqdrill.study.stopping`), grows the store in batches until the rule is met. Workers
run :func:`uqdrill.study.worker.run_batch`; only the driver writes the store.
"""

from __future__ import annotations

import os
import platform
import time
import warnings
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

import numpy as np

from uqdrill import __version__
from uqdrill.store import Attr, Rule, Status, Store

from .cluster import connect
from .driver import Driver, ExecutionOptions
from .sampling import Sample, extension, generate
from .spec import Study
from .stopping import StoppingRule

__all__ = ["run", "default_store_path", "StorePlan", "plan_store", "grow"]


def default_store_path(study: Study) -> Path:
    """``results/<study name>.zarr``."""
    return Path("results") / f"{study.name}.zarr"


# ------------------------------------------------------------------ the store before any work
@dataclass
class StorePlan:
    """What will be written to the store, computed and checked before anything is."""

    path: Path
    existing: Store | None  # an existing store of this study (None: a new store)
    sample: Sample | None  # rows to write: all rows of a new store, or an extension (None: none)

    @property
    def first_total(self) -> int:
        """Realisations in the store once the plan is carried out."""
        return self.sample.stop if self.sample is not None else self.existing.n

    def carry_out(self, study: Study, chunk_size: int | None, echo: Callable[[str], None]) -> Store:
        """Create the store, or extend the existing one as planned."""
        if self.existing is None:
            return Store.create(self.path, study.store_layout(), self.sample, version=__version__, chunk=chunk_size)
        if self.sample is not None:
            _extend(study, self.existing, self.sample, echo)
        return self.existing


def plan_store(study: Study, path: Path, resume: bool, n_samples: int | None) -> StorePlan:
    """The plan for ``path``: refuses a store of another study, or one not to be touched."""
    if n_samples is not None and (isinstance(n_samples, bool) or not isinstance(n_samples, (int, np.integer))
                                  or n_samples <= 0):
        raise ValueError(f"n_samples = {n_samples!r} must be a positive integer")
    if not path.exists():
        target = int(n_samples) if n_samples is not None else study.n_samples
        if target % study.sample_round:
            raise ValueError(f"n_samples = {target} must be a multiple of {study.sample_round} for the "
                             f"{study.rule!r} rule ({study.round_description()})")
        return StorePlan(path, None, generate(study, 0, target, block=0))
    if not (path / "zarr.json").exists():
        raise ValueError(f"{str(path)!r} exists but is not a zarr store; choose another --store")
    store = Store.open(path)
    study.check_store(store)
    if not resume and n_samples is None:
        raise FileExistsError(
            f"store {str(path)!r} already exists ({store.n} realisations); use --resume to continue it "
            "(add --n-samples N to extend it), or choose another --store")
    target = int(n_samples) if n_samples is not None else max(store.n, study.n_samples)
    if n_samples is not None and target < store.n:
        raise ValueError(f"store {str(path)!r} already has {store.n} realisations; --n-samples can only "
                         f"extend it (got {target})")
    return StorePlan(path, store, extension(study, store, target) if target > store.n else None)


def _extend(study: Study, store: Store, sample: Sample, echo: Callable[[str], None]) -> None:
    n0 = store.n
    store.extend(sample)
    echo(f"extended {store.path} from {n0} to {store.n} realisations"
         + (f" (new Latin hypercube block {int(sample.block[0])})" if study.rule == Rule.LATIN_HYPERCUBE else ""))


def grow(study: Study, store: Store, target: int, echo: Callable[[str], None]) -> None:
    """Extend ``store`` to ``target`` realisations, continuing its sampling."""
    _extend(study, store, extension(study, store, target), echo)


# ------------------------------------------------------------------ the run record
class RunLog:
    """This run's entry in the store attribute ``runs``: written when it starts and when it ends."""

    def __init__(self):
        self.record = {"started": time.strftime("%Y-%m-%dT%H:%M:%S%z"), "started_unix": time.time(),
                       "host": platform.node(), "pid": os.getpid(), "uqdrill_version": __version__,
                       "scheduler": None, "workers": None, "ended": None, "ended_unix": None, "outcome": None}
        self.t0 = time.monotonic()
        self.store: Store | None = None
        self.runs: list = []

    def start(self, store: Store, scheduler: str, client) -> None:
        self.record["scheduler"] = scheduler
        if client is None:
            self.record["workers"] = 1
        else:
            try:
                self.record["workers"] = sum(client.nthreads().values())
            except Exception:
                pass
        self.store = store
        self.runs = store.json_attr(Attr.RUNS, []) + [self.record]
        store.set_json_attr(Attr.RUNS, self.runs)

    def end(self, outcome: str) -> None:
        self.record.update(ended=time.strftime("%Y-%m-%dT%H:%M:%S%z"), ended_unix=time.time(), outcome=outcome,
                           seconds=round(time.monotonic() - self.t0, 3))
        if self.store is not None:
            try:
                self.store.set_json_attr(Attr.RUNS, self.runs)
            except Exception:
                pass


# ------------------------------------------------------------------ public entry point
def run(study: Study, store: str | os.PathLike | None = None, scheduler=None, cluster: str | None = None,
        workers: int | None = None, resume: bool = False, n_samples: int | None = None,
        progress: bool | str = False, target_rel_error: float | None = None, qoi: str | None = None,
        max_samples: int | None = None, *, batch_size: int | None = None, flush_interval: float = 0.5,
        max_attempts: int = 3, retries: int = 1, retry_failed: bool = False, chunk_size: int | None = None,
        max_in_flight: int | None = None, time_limit: float | None = None,
        echo: Callable[[str], None] | None = None):
    """Run ``study`` into the zarr store ``store`` and return the store as an xarray Dataset.

    Parameters
    ----------
    store
        Store path (default ``results/<study name>.zarr``). An existing store is refused
        unless ``resume`` (or ``n_samples``, to extend it) is given, and a store made by
        another study always is.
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
    """
    if not isinstance(study, Study):
        raise TypeError(f"run() needs a uqdrill.study.Study, got {type(study).__name__}")
    study.validate()
    say = echo or (lambda msg: None)
    if target_rel_error is not None and study.is_saltelli:
        raise ValueError("the stopping rule (target_rel_error / --target-rel-error) controls the mean of one "
                         "quantity and is not available for the 'saltelli' design; grow it with --n-samples "
                         "(whole rounds of pick-freeze tuples) and read the sensitivity intervals in the report")
    if target_rel_error is not None:
        rule = StoppingRule(study, target_rel_error, qoi, max_samples)
    elif qoi is not None or max_samples is not None:
        raise ValueError("qoi= and max_samples= belong to the stopping rule: give target_rel_error= too")
    else:
        rule = None
    options = ExecutionOptions(batch_size=batch_size, flush_interval=flush_interval, max_attempts=max_attempts,
                               retries=retries, max_in_flight=max_in_flight, time_limit=time_limit,
                               progress=progress)
    if time_limit is not None and scheduler == "synchronous":
        say("note: time_limit is not enforced with scheduler='synchronous'")
    if workers is not None and (isinstance(workers, bool) or not isinstance(workers, int) or workers <= 0):
        raise ValueError(f"workers = {workers!r} must be a positive integer")
    path = Path(store) if store is not None else default_store_path(study)
    # every check before any work: the store is written only once the cluster is up
    plan = plan_store(study, path, resume, n_samples)
    if rule is not None:
        rule.begin(plan.first_total, plan.existing)
    if plan.existing is not None and __version__ != plan.existing.attrs.get(Attr.VERSION):
        say(f"note: store created by uqdrill {plan.existing.attrs.get(Attr.VERSION)}, running {__version__}")
    log = RunLog()
    outcome = "error"
    try:
        with connect(scheduler, cluster, workers, study.source_file) as (client, desc):
            st = plan.carry_out(study, chunk_size, say)
            log.start(st, desc, client)
            say(f"running {study.name!r} on {desc} into {path}")
            driver = Driver(study, st, client, options, say)
            _run_batches(study, st, driver, rule, retry_failed, say)
        outcome = "complete"
    except KeyboardInterrupt:
        outcome = "interrupted"
        raise
    finally:
        log.end(outcome)
    return _result(study, path, warn=echo is None)


def _run_batches(study: Study, store: Store, driver: Driver, rule: StoppingRule | None, retry_failed: bool,
                 say: Callable[[str], None]) -> None:
    """Run what is pending; with a stopping rule, check it and grow the store until it is met."""
    while True:
        todo = store.unfinished(include_failed=retry_failed)
        retry_failed = False
        if todo.size:
            if store.n - todo.size:
                say(f"{store.n - todo.size} realisations already finished, {todo.size} to run")
            driver.execute(todo)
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
        grow(study, store, nxt, say)


def _result(study: Study, path: Path, warn: bool):
    import xarray as xr

    # lazily indexed numpy arrays (no dask): reading it never needs the closed cluster
    ds = xr.open_zarr(path, consolidated=False, chunks=None)
    n_failed = int((ds["status"] == Status.FAILED).sum())
    if n_failed and warn:
        warnings.warn(f"study {study.name!r}: {n_failed} of {ds.sizes['realization']} realisations failed "
                      f"(status {int(Status.FAILED)}; messages in the 'error' variable)", RuntimeWarning,
                      stacklevel=3)
    return ds
