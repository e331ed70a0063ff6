"""Run a study into its store: how the parts of the study layer compose.

:func:`run` checks everything before any work: the study resolved once into plain values
(:func:`~uqdrill.study.resolve.resolve_study`), the flags once (:class:`~uqdrill.study.options.RunOptions`),
the store (:func:`~uqdrill.study.store_plan.plan_store`); then it starts or connects the Dask client
(:func:`~uqdrill.study.cluster.connect`), creates or extends the store (:class:`uqdrill.store.Store`), lets the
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
from pathlib import Path
from typing import Callable

from uqdrill.version import __version__
from uqdrill.store import Attr, Status, Store, provenance

from .cluster import connect, find_profile, load_profile
from .code import record_runtime_modules
from .driver import Driver, WatchdogStop
from .options import RunOptions
from .failfast import FailureStop
from .repair import repair_store  # importable from here, as before the store plan had its module
from .resolve import ResolvedStudy, resolve_study
from .sampling import extension
from .spec import Study, check_sample_count
from .stopping import StoppingRule
from .store_plan import StorePlan, extend, grow, plan_resolved, plan_store  # StorePlan, grow: importable here as before
from .worker import WorkPlan

__all__ = ["run", "run_with", "default_store_path", "StorePlan", "plan_store", "grow", "repair_store"]


def default_store_path(study: Study | ResolvedStudy) -> Path:
    """``results/<study name>.zarr``."""
    return Path("results") / f"{study.name}.zarr"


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
    return _execute(study, echo, flags=dict(
        store=store, scheduler=scheduler, cluster=cluster, workers=workers, resume=resume, n_samples=n_samples,
        target_rel_error=target_rel_error, qoi=qoi, max_samples=max_samples, retry_failed=retry_failed,
        chunk_size=chunk_size, accept_code_change=accept_code_change, verify=verify, progress=progress,
        batch_size=batch_size, flush_interval=flush_interval, max_attempts=max_attempts, retries=retries,
        max_in_flight=max_in_flight, time_limit=time_limit, watchdog=watchdog, max_failure_rate=max_failure_rate))


def run_with(study: Study, options: RunOptions, echo: Callable[[str], None] | None = None):
    """:func:`run` with its flags in a :class:`~uqdrill.study.options.RunOptions`, checked already
    (``uqdrill run`` checks them, as typed, before it loads the study file)."""
    return _execute(study, echo, opts=options)


def _resolved(study: Study, target_rel_error: float | None) -> ResolvedStudy:
    """The study resolved for a run (:func:`~uqdrill.study.resolve.resolve_study`: validated), refused
    for the stopping rule where it does not apply."""
    if not isinstance(study, Study):
        raise TypeError(f"run() needs a uqdrill.study.Study, got {type(study).__name__}")
    resolved = resolve_study(study)
    if target_rel_error is None:
        return resolved
    if resolved.is_design:
        raise ValueError("the stopping rule (target_rel_error / --target-rel-error) controls the mean of one "
                         "quantity over all rows and is not available for a design study; grow it with "
                         "--n-samples (whole samples of the design grid) and read the interval of the optimum in "
                         "the report")
    if resolved.replicates > 1:
        raise ValueError(f"the stopping rule (target_rel_error / --target-rel-error) treats rows as independent and "
                         f"is not available with replicates = {resolved.replicates}; grow the store with --n-samples "
                         "(whole input samples)")
    if resolved.sampling.is_saltelli:
        raise ValueError("the stopping rule (target_rel_error / --target-rel-error) controls the mean of one "
                         "quantity and is not available for the 'saltelli' design; grow it with --n-samples "
                         "(whole rounds of pick-freeze tuples) and read the sensitivity intervals in the report")
    return resolved


def _execute(given: Study, echo: Callable[[str], None] | None, opts: RunOptions | None = None,
             flags: dict | None = None):
    """:func:`run` of the study ``given``, resolved first (:func:`_resolved`), with its flags checked already
    (``opts``) or, from :func:`run`'s keywords (``flags``), checked once it is resolved: an error of the
    study is the one reported."""
    study = _resolved(given, opts.target_rel_error if opts is not None else flags["target_rel_error"])
    opts = opts if opts is not None else RunOptions(**flags)
    say = echo or (lambda msg: None)
    rule: StoppingRule | None = (StoppingRule.of(study, opts.target_rel_error, opts.qoi, opts.max_samples)
                                 if opts.target_rel_error is not None else None)
    # the cluster profile, read once before any work: its watchdog, then the cluster it describes
    profile = (load_profile(find_profile(opts.cluster, study.source_file))
               if opts.cluster is not None and opts.scheduler is None else None)
    options = opts.execution(profile.get("watchdog") if profile is not None else None)
    if opts.time_limit is not None and opts.scheduler == "synchronous":
        say("note: time_limit is not enforced with scheduler='synchronous'")
    path = Path(opts.store) if opts.store is not None else default_store_path(study)
    # the memory the inputs of the first batch need, and of the most the stopping rule may run
    n = opts.n_samples
    check_sample_count(n if n is not None else study.n_samples, opts.flag("n_samples") if n is not None
                       else "n_samples", study.width)
    if opts.max_samples is not None:
        check_sample_count(opts.max_samples, opts.flag("max_samples"), study.width)
    # every check before any work (the plan refuses before it repairs an existing store, and the
    # stopping rule's checks are among its refusals); the new rows are written once the cluster is up
    plan = plan_resolved(study, path, opts.resume, opts.n_samples, opts.accept_code_change, opts.verify, say, rule)
    log = RunLog()
    outcome = "error"
    driver = None
    try:
        if plan.existing is not None and __version__ != plan.existing.attrs.get(Attr.VERSION):
            say(f"note: store created by uqdrill {plan.existing.attrs.get(Attr.VERSION)}, running {__version__}")
        with connect(opts.scheduler, opts.cluster, opts.workers, profile=profile) as (client, desc):
            st = plan.carry_out(opts.chunk_size, say)
            log.start(st, desc, client, plan)
            say(f"running {study.name!r} on {desc} into {path}")
            if client is not None:
                say(dashboard_line(client))
            # what the workers run: the driver takes plain values
            work = WorkPlan.of(study.study, plan.code.digest, study_hash=study.study_hash)
            driver = Driver(work, st, client, options, say,
                            on_modules=lambda entries: record_runtime_modules(st, entries))
            # what is pending; with a stopping rule, checked after each batch and grown until it is met
            retry_failed = opts.retry_failed
            while True:
                todo = st.unfinished(include_failed=retry_failed)
                retry_failed = False
                if todo.size:
                    if st.n - todo.size:
                        say(f"{st.n - todo.size} realisations already finished, {todo.size} to run")
                    driver.execute(todo)
                    driver.failures.finish()  # every realisation of the run failed: not a success either
                if rule is None:
                    break
                checks = st.json_attr(Attr.STOPPING, [])
                c, nxt = rule.check(st, batch=len(checks))
                st.set_json_attr(Attr.STOPPING, checks + [c.as_dict()])
                say("stopping rule: " + c.line())
                if c.met:
                    break
                if nxt <= st.n:
                    say(f"stopping rule: max_samples = {rule.max_samples} reached without meeting the target")
                    break
                extend(study.rule, st, extension(study.study, st, nxt, study.sampling), say)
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


def _result(name: str, path: Path, warn: bool):
    import xarray as xr

    # lazily indexed numpy arrays (no dask): reading it never needs the closed cluster
    ds = xr.open_zarr(path, consolidated=False, chunks=None)
    n_failed = int((ds["status"] == Status.FAILED).sum())
    if n_failed and warn:
        warnings.warn(f"study {name!r}: {n_failed} of {ds.sizes['realization']} realisations failed "
                      f"(status {int(Status.FAILED)}; messages in the 'error' variable)", RuntimeWarning,
                      stacklevel=4)  # the caller of run or run_with
    return ds
