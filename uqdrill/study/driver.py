"""The driver: runs realisations serially or on Dask and records their results in the store.

The driver (this process) is the only writer of the store. It submits realisations in
batches with a bounded number of tasks in flight (``as_completed``), records every result
in the :class:`~uqdrill.store.Store`, flushes it at most every ``flush_interval`` seconds and shows
the progress (:class:`Progress`: a tqdm bar, or a line every 30 s).

On Dask it also watches the cluster:

* **Lost workers.** Each realisation of a task lost with its worker runs again *alone* (its own task,
  at most one task per worker thread in flight meanwhile); a task of one realisation logs its start
  before calling the model, so a worker's death is charged to the realisation that ran on it, and only
  to it (:class:`~uqdrill.study.failfast.LossLedger`: who pays, and when it is recorded as failed).
* **Memory, watchdog, hangs**: :mod:`uqdrill.study.supervision` (what the driver watches).
* **Time limits.** With a time limit a realisation running longer is recorded as failed
  and its worker restarted (:class:`TimeLimit`: which ones, from the start log).
* **Lost scheduler.** A scheduler unreachable for :data:`SCHEDULER_LOST_SECONDS` stops the run.
"""

from __future__ import annotations

import collections
import math
import sys
import time
import uuid
from typing import Any, Callable

import numpy as np

from uqdrill.store.schema import Status

# FailureStop is re-exported (the runner and the CLI catch it)
from .failfast import FailureGuard, FailureStop, LossLedger
# ExecutionOptions, DEFAULT_WATCHDOG (options.py), WatchdogStop and SchedulerLost (supervision.py) were defined here
from .options import DEFAULT_WATCHDOG, ExecutionOptions  # noqa: F401
from .supervision import (DEFAULT_LONG_RUNNING, LONG_RUNNING_FACTOR, LONG_RUNNING_MIN, POLL_SECONDS,  # noqa: F401
                          ClusterWatch, LongRunning, SchedulerLost, SchedulerWatch, StartLog, Watchdog, WatchdogStop)
from .worker import BatchResult, WorkPlan, restart_worker, run_batch

__all__ = ["Driver", "Progress", "ExecutionOptions", "TimeLimit", "WatchdogStop", "SchedulerLost",
           "TASK_TARGET_SECONDS", "MAX_BATCH", "SCHEDULER_LOST_SECONDS", "DEFAULT_WATCHDOG", "POLL_SECONDS",
           "LONG_RUNNING_FACTOR", "DEFAULT_LONG_RUNNING", "LONG_RUNNING_MIN", "WAITING_NOTE", "WAITING_NOTE_AFTER"]

#: seconds a task should last (several realisations of a fast model are grouped)
TASK_TARGET_SECONDS = 0.25
MAX_BATCH = 1024
#: seconds without a scheduler connection before the run stops (results so far are kept)
SCHEDULER_LOST_SECONDS = 60.0
#: seconds to fetch finished results (a result lost with its worker is then waited for again)
GATHER_TIMEOUT = 20.0
#: seconds without any result before the note below is shown (once)
WAITING_NOTE_AFTER = 10.0
WAITING_NOTE = ("waiting for the first results: each worker first builds the model; the drillstring compiles its "
                "numba kernel on the first run after installation, usually 1-4 minutes, once for a machine's workers "
                "(a few seconds once cached). The elapsed time keeps moving; `uqdrill status STORE` shows the counts.")


class Progress:
    """A tqdm bar (``mode`` True), a line every 30 s (``"log"``) or nothing (False)."""

    def __init__(self, mode, total: int, name: str, echo: Callable[[str], None]):
        self.mode = mode
        self.echo = echo
        self.total = total
        self.bar = None
        self.t0 = self.last_log = self.last_refresh = time.monotonic()
        self.done = self.ok = self.failed = 0
        self.waiting_noted = False
        if mode is True and total:
            from tqdm.auto import tqdm

            self.bar = tqdm(total=total, desc=name, unit="real", file=sys.stderr, dynamic_ncols=True,
                            smoothing=0.05)

    def update(self, ok: int, failed: int, force: bool = False) -> None:
        k = ok + failed
        self.done += k
        self.ok += ok
        self.failed += failed
        now = time.monotonic()
        if not self.done and not self.waiting_noted and now - self.t0 >= WAITING_NOTE_AFTER and self.mode:
            self.waiting_noted = True
            if self.bar is not None:
                self.bar.write(f"uqdrill run: {WAITING_NOTE}", file=sys.stderr)
            else:
                self.echo(WAITING_NOTE)
        if self.bar is not None:
            if k:
                self.bar.update(k)
                self.bar.set_postfix(ok=self.ok, failed=self.failed, refresh=False)
            elif now - self.last_refresh >= 1.0:  # the elapsed time moves while nothing arrives
                self.last_refresh = now
                self.bar.refresh()
        elif self.mode == "log" and (force or now - self.last_log >= 30.0):
            self.last_log = now
            self.echo(self.line())

    def line(self) -> str:
        el = time.monotonic() - self.t0
        rate = self.done / el if el > 0 else 0.0
        left = self.total - self.done
        eta = f", ETA {left / rate:.0f} s" if rate and left else ""
        return f"{self.done}/{self.total} run: ok {self.ok}, failed {self.failed}, {rate:.3g}/s{eta}"

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()
        elif self.mode == "log" and self.total:
            self.echo(self.line())


class TimeLimit:
    """Realisations running longer than ``seconds`` (their start from the :class:`~.supervision.StartLog`)."""

    def __init__(self, starts: StartLog, seconds: float):
        self.starts, self.seconds, self._checked = starts, seconds, -1e9

    def overdue(self, inflight: dict) -> list[tuple[Any, int, str, float]]:
        """(future, index, worker, seconds running) of the tasks over the limit (at most every 0.5 s)."""
        now = time.monotonic()
        if now - self._checked < 0.5:
            return []
        self._checked = now
        out = []
        for f, (idx, _) in list(inflight.items()):
            if len(idx) != 1:
                continue
            st = self.starts.started(int(idx[0]))
            if st is None or now - st[0] <= self.seconds or f.done():
                continue
            self.starts.forget(idx)
            out.append((f, int(idx[0]), st[1], now - st[0]))
        return out


class Driver:
    """Runs a study's pending realisations into its store, serially (``client`` None) or on Dask."""

    def __init__(self, work: WorkPlan, store, client, options: ExecutionOptions, echo: Callable[[str], None],
                 on_modules: Callable[[dict], None] | None = None):
        self.name = work.name
        self.store = store
        self.client = client
        self.options = options
        self.echo = echo
        self.token = uuid.uuid4().hex[:8]
        dask = client is not None
        topic = f"uqdrill-start-{self.token}" if dask else None
        self.starts = StartLog(client, topic) if dask else None
        self.time_limit = TimeLimit(self.starts, options.time_limit) if dask and options.time_limit else None
        self.watch = ClusterWatch(client, self._note) if dask else None
        self.scheduler = SchedulerWatch(client, SCHEDULER_LOST_SECONDS) if dask else None
        self.mean_wall: float | None = None
        #: modules the workers saw the model load at run time (code identity entries); who is told of new ones
        self.runtime_modules: dict[str, dict] = {}
        self.on_modules = on_modules
        self.n_ok = self.n_failed = self.lost = self.timed_out = 0
        #: ok realisations of this run by machine kind (`uqdrill.store.provenance`)
        self.environments: collections.Counter = collections.Counter()
        self.build_error: str | None = None
        self._n_submitted = 0
        self._probation: set[int] = set()  # realisations to run alone
        self.long_running = LongRunning(options.watchdog)
        self.watchdog = Watchdog(options.watchdog, self.starts, self.watch, self.long_running, self._note)
        self.losses = LossLedger(options.max_attempts, options.uncharged_limit)
        self.progress = None
        self.failures = FailureGuard(work.name, options.max_failure_rate)
        self.job = work.job(store, topic)  # what every task carries (the store's layout)

    def _note(self, msg: str) -> None:
        """A line in the progress output (the bar is redrawn after it)."""
        bar = getattr(self.progress, "bar", None)
        if bar is not None:
            bar.clear()
        self.echo(msg)
        if bar is not None:
            bar.refresh()

    # ------------------------------------------------------------ one pass over realisations
    def execute(self, todo: np.ndarray) -> None:
        """Run realisations ``todo`` (ascending indices) with the inputs stored for them."""
        self.values = self.store.model_inputs()  # the random inputs, then the design variables
        self._last_flush = time.monotonic()
        self.progress = Progress(self.options.progress, len(todo), self.name, self.echo)
        try:
            if self.client is None:
                self._execute_serial(todo)
            else:
                self._execute_dask(todo)
        except BaseException:
            try:  # keep what arrived; the error that stopped the run is the one reported
                self.store.flush(final=True)
            except Exception as exc:
                self.echo(f"warning: the last results could not be written ({type(exc).__name__}: {exc}); "
                          "they will be run again")
            raise
        else:
            self.store.flush(final=True)
        finally:
            self.progress.close()
        if self.build_error:
            raise ValueError(f"study {self.name!r}: {self.build_error}")

    def _execute_serial(self, todo: np.ndarray) -> None:
        pos = 0
        while pos < len(todo) and not self.build_error:
            b = self._batch_size(len(todo) - pos)
            idx = todo[pos:pos + b]
            pos += b
            self.store.add_attempt(idx)
            self._handle_result(run_batch(self.job, idx, self.values[idx]))
            self._maybe_flush()

    def _execute_dask(self, todo: np.ndarray) -> None:
        from distributed import as_completed

        self._todo, self._pos = todo, 0
        self._retry: collections.deque = collections.deque()  # (idx array, attempt)
        self._inflight: dict[Any, tuple[np.ndarray, int]] = {}
        self.watchdog.progressed()
        ac = as_completed()
        idle = 0.001
        try:
            self.starts.subscribe()
            self.watch.subscribe()
            self.watch.poll(force=True)
            while True:
                self._submit_more(ac)
                if not self._inflight:
                    break
                ready = ac.has_ready()
                if ready:
                    idle = 0.001
                    self._settle(ac.next_batch(block=False), ac)
                    if self.build_error:
                        break
                self._maybe_flush()
                self.scheduler.check()
                self._check_progress()
                if not ready:  # back off while nothing completes (the driver shares the cores with workers)
                    idle = min(0.05, idle * 1.5)
                    time.sleep(idle)
                if self.time_limit:
                    self._fail_overdue()
                if not ready:
                    self.progress.update(0, 0)  # "log" mode: a line every 30 s even while waiting
        except (WatchdogStop, SchedulerLost, KeyboardInterrupt, FailureStop):
            raise
        except Exception as exc:
            if self.client.status != "running":  # ClosedClientError, CommClosedError, ... of a lost scheduler
                raise self.scheduler.lost(f"{type(exc).__name__}: {exc}") from None
            raise
        finally:
            self._stop_dask()

    def _stop_dask(self) -> None:
        self.starts.unsubscribe()
        self.watch.unsubscribe()
        if self._inflight and self.client.status == "running":
            try:
                self.client.cancel(list(self._inflight), force=True)
            except Exception:
                pass

    # ------------------------------------------------------------ submitting
    def _nthreads(self) -> int:
        return 1 if self.watch is None else self.watch.threads()

    def _batch_size(self, remaining: int) -> int:
        if self.time_limit:
            return 1  # a time limit is enforced per task
        if self.options.batch_size:
            return int(self.options.batch_size)
        if self.mean_wall is None:
            return 1
        b = int(TASK_TARGET_SECONDS / max(self.mean_wall, 1e-6))
        # keep every worker busy until the end
        b = min(b, MAX_BATCH, math.ceil(remaining / (2 * self._nthreads())))
        if not self.n_ok:  # until one succeeds, small tasks: fail-fast (failfast.py) stops within a few
            b = min(b, self.failures.first_all_failed)
        return max(1, b)

    def _limit(self) -> int:
        if self._probation and any(int(i[0]) in self._probation for i, _ in self._inflight.values()) or self._retry:
            # a realisation lost with a worker runs alone on its worker: no task queued beside it
            return max(1, self._nthreads())
        return self.options.max_in_flight or max(4, 2 * self._nthreads())

    def _submit_more(self, ac) -> None:
        while (not self.build_error and (self._retry or self._pos < len(self._todo))
               and len(self._inflight) < self._limit()):
            if self._retry:
                idx, attempt = self._retry.popleft()
            else:
                b = self._batch_size(len(self._todo) - self._pos)
                idx, attempt = self._todo[self._pos:self._pos + b], 1
                self._pos += b
            fut = self._submit(idx, attempt)
            self._inflight[fut] = (idx, attempt)
            ac.add(fut)

    def _submit(self, idx: np.ndarray, attempt: int):
        self._n_submitted += 1
        key = (f"uqdrill-{self.job.model_key[:10]}-{int(idx[0])}-{len(idx)}-a{attempt}-{self.token}-"
               f"{self._n_submitted}")
        self.store.add_attempt(idx)
        self.starts.forget(idx)
        return self.client.submit(run_batch, self.job, idx, self.values[idx], key=key, pure=False,
                                  retries=self.options.retries)

    # ------------------------------------------------------------ results
    def _settle(self, batch: list, ac) -> None:
        """Record finished tasks; resubmit or fail those lost with a worker."""
        finished = [f for f in batch if f.status == "finished"]
        others = [f for f in batch if f.status != "finished"]
        if finished:
            others += self._collect(finished)
        for f in others:
            self._settle_unfinished(f, ac)

    def _collect(self, finished: list) -> list:
        """Gather and record results; returns the futures whose result could not be fetched."""
        unfetched = []
        try:  # with a timeout: a result held by a worker that died meanwhile would be waited for forever
            results = self.client.sync(self.client._gather, finished, callback_timeout=GATHER_TIMEOUT)
        except Exception:
            results = []
            for f in finished:
                try:
                    results.append(f.result(timeout=GATHER_TIMEOUT / 4))
                except Exception:
                    unfetched.append(f)
        for res in results:
            self._handle_result(res)
        for f in finished:
            if f not in unfetched:
                idx, _ = self._inflight.pop(f, (None, None))
                if idx is not None:
                    self.starts.forget(idx, str(f.key))
                    self._probation.difference_update(int(i) for i in idx)
                f.release()
        return unfetched

    def _settle_unfinished(self, f, ac) -> None:
        if f not in self._inflight:  # already settled (time limit)
            return
        if f.status not in ("error", "cancelled"):
            # its result was lost with a worker after it finished: the scheduler recomputes
            # it; wait for it again
            ac.add(f)
            return
        idx, attempt = self._inflight.pop(f)
        key = str(f.key)
        try:
            exc = f.exception(timeout=5)
        except Exception as e:  # cancelled futures raise here
            exc = e
        f.release()
        self.watchdog.progressed()
        failed = self.losses.settle(idx, exc, f.status == "cancelled", key, self.starts, self.watch)
        self.starts.forget(idx, key)
        self._probation.update(int(i) for i in idx)  # each runs alone from now on
        if failed:
            self._record_lost(int(idx[0]), exc, attempt)
        else:
            self._retry.extend((np.array([i], dtype=np.int64), attempt + 1) for i in idx)

    def _handle_result(self, res: BatchResult) -> None:
        if res.build_error:
            self.build_error = res.build_error
            return
        modules = getattr(res, "modules", None)
        if modules:
            new = {k: v for k, v in modules.items() if k not in self.runtime_modules}
            if new:
                self.runtime_modules.update(new)
                if self.on_modules is not None:
                    self.on_modules(new)
        now = time.time()
        self.watchdog.progressed()
        if res.environment:  # before its rows: a row never names a kind the store does not describe
            self.store.note_environment(res.environment, res.environment_info,
                                        str(res.environment_info.get("host", "")))
        for r, i in enumerate(res.index):
            series = {k: v[r] for k, v in res.series.items()}
            self.store.record(int(i), int(res.status[r]), res.qoi[r], series, res.error[r],
                              float(res.wall_time[r]), res.worker, now,
                              warning=res.warning[r] if r < len(res.warning) else "", environment=res.environment)
        ok = int(np.sum(res.status == Status.OK))
        if ok and res.environment:
            self.environments[res.environment] += ok
        failed = int(np.sum(res.status == Status.FAILED))
        self.n_ok += ok
        self.n_failed += failed
        w = res.wall_time[np.isfinite(res.wall_time)]
        self.long_running.add(w)
        if w.size:
            m = float(np.mean(w))
            self.mean_wall = m if self.mean_wall is None else 0.7 * self.mean_wall + 0.3 * m
        self.progress.update(ok, failed)
        self.failures.add(ok, [res.error[r] for r in np.flatnonzero(res.status == Status.FAILED)])

    def _record_failed(self, indices, msg: str, wall_time: float, worker: str) -> None:
        now = time.time()
        for i in indices:
            self.store.record(int(i), Status.FAILED, None, None, msg, wall_time, worker, now)
        self.n_failed += len(indices)
        self.progress.update(0, len(indices))
        self.failures.add(0, [msg] * len(indices))

    def _record_lost(self, i: int, exc: BaseException, attempt: int) -> None:
        why = self.losses.why(i, self.watch)
        msg = (f"worker lost: {type(exc).__name__}: {exc} ({why}; see distributed.scheduler.allowed-failures)")
        self._record_failed([i], msg, math.nan, "")
        self._probation.discard(i)
        self.lost += 1

    def _maybe_flush(self) -> None:
        now = time.monotonic()
        if self.store.dirty and now - self._last_flush >= self.options.flush_interval:
            self.store.flush()
            self._last_flush = now

    # ------------------------------------------------------------ watchdog, time limits, lost scheduler
    def _check_progress(self) -> None:
        """Stop the run when nothing progressed for the watchdog time (:class:`~.supervision.Watchdog`)."""
        if self.client.status != "running":  # the lost-scheduler check decides
            return
        self.watchdog.check({str(f.key) for f in self._inflight}, self.n_ok + self.n_failed)

    def _fail_overdue(self) -> None:
        """Fail realisations running longer than the time limit and restart their workers
        (a running Python/numba call cannot be interrupted otherwise)."""
        for f, i, worker, elapsed in self.time_limit.overdue(self._inflight):
            self._inflight.pop(f, None)
            try:
                self.client.cancel([f], force=True)
            except Exception:
                pass
            msg = (f"TimeoutError: the realisation ran longer than the time limit of {self.time_limit.seconds:g} s "
                   f"on {worker}; the worker was restarted")
            self._record_failed([i], msg, elapsed, worker)
            self.watchdog.progressed()
            self.timed_out += 1
            try:
                restart_worker(self.client, worker)
            except Exception as exc:
                self.echo(f"warning: realisation {i} timed out but its worker {worker} could not be restarted "
                          f"({type(exc).__name__}: {exc}); it may stay busy (time limits need nanny workers)")
