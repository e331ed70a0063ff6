"""The driver's supervision of a Dask run: who runs what, time limits, the workers' state.

* :class:`StartLog`: the starts of one-realisation tasks, logged by the workers on a topic, so a
  worker's death is charged to the realisation that was running on it and the driver's time limit
  (:class:`~uqdrill.study.driver.TimeLimit`) knows what has run how long.
* :class:`LongRunning`: when a running task stops counting as progress (a model that may never
  return): :data:`LONG_RUNNING_FACTOR` x the median wall time of the finished realisations.
* :class:`ClusterWatch`: what the workers do, looked at every :data:`POLL_SECONDS`: workers
  paused for memory and memory kills reported, a worker executing something counted as progress;
  the cluster's worker threads.
* :class:`Watchdog`: the time since the last progress, the long-running tasks reported, and the
  stop of a run that made no progress for the watchdog time (:class:`WatchdogStop`, saying why).
* :class:`SchedulerWatch`: the stop of a run whose scheduler has been unreachable for a while
  (:class:`SchedulerLost`; every finished realisation is in the store).

What the driver sees through them:

* **Memory.** A worker paused at ``distributed.worker.memory.pause`` and a worker restarted by
  its nanny at ``distributed.worker.memory.terminate`` are reported by a line in the progress
  output.
* **Watchdog.** No progress (no result, no realisation starting, none running on a worker
  the scheduler still has) for ``watchdog`` seconds, no live worker among them included (and
  workers paused for memory once their running realisations are done), stops the run with a
  message saying why (:class:`WatchdogStop`); every finished realisation is in
  the store and the others are pending (``--resume`` later).
* **Hangs.** A running task counts as progress only while it is not *long-running*: running
  longer than :data:`LONG_RUNNING_FACTOR` times the median wall time of the realisations
  finished so far in this run (times its number of realisations), and at least the watchdog
  time (:data:`LONG_RUNNING_MIN` without a watchdog), or :data:`DEFAULT_LONG_RUNNING` seconds
  while none has finished. A long-running task is reported by one line (realisations, worker,
  time); the watchdog then stops the run after ``watchdog`` more seconds unless something
  progresses, naming the realisations (a model that never returns). With a time limit such a
  realisation is recorded as failed instead. (The synchronous driver cannot watch its own
  model call: use Dask for a model that may hang.)

The policy that uses them (retries, time limits, charging lost workers:
:class:`uqdrill.study.failfast.LossLedger`) is the :class:`~uqdrill.study.driver.Driver`'s.
``TimeLimit`` was defined here; it is the driver's (:class:`uqdrill.study.driver.TimeLimit`) and
importable from here with a DeprecationWarning.
"""

from __future__ import annotations

import collections
import threading
import time
from typing import Callable

import numpy as np

__all__ = ["StartLog", "ClusterWatch", "LongRunning", "Watchdog", "WatchdogStop", "SchedulerWatch",
           "SchedulerLost", "POLL_SECONDS",
           "LONG_RUNNING_FACTOR", "DEFAULT_LONG_RUNNING", "LONG_RUNNING_MIN"]

#: seconds between two looks at the cluster's workers
POLL_SECONDS = 2.0
#: a worker whose last heartbeat is older than this does not count as running anything
_STALE_WORKER_SECONDS = 30.0


class StartLog:
    """The starts of one-realisation tasks, logged by the workers on a topic (:func:`run_batch`):
    which realisation runs on which worker, for the time limit and for charging worker deaths."""

    def __init__(self, client, topic: str):
        self.client = client
        self.topic = topic
        self.last_event = time.monotonic()
        self._lock = threading.Lock()
        self._by_key: dict[str, tuple[int, str, float]] = {}  # task key -> (index, worker, monotonic)
        self._by_index: dict[int, tuple[float, str]] = {}  # index -> latest (monotonic, worker)
        self._on_worker: dict[str, str] = {}  # worker -> key of the latest start there
        self._tasks: dict[str, tuple[int, int, str, float]] = {}  # key -> (first index, n, worker, monotonic)

    def subscribe(self) -> None:
        self.client.subscribe_topic(self.topic, self._on_start)

    def unsubscribe(self) -> None:
        if self.client.status == "running":
            try:
                self.client.unsubscribe_topic(self.topic)
            except Exception:
                pass

    def _on_start(self, event) -> None:
        _, msg = event
        now = time.monotonic()
        index, worker = int(msg[0]), str(msg[1])
        key = str(msg[2]) if len(msg) > 2 else ""
        n = int(msg[3]) if len(msg) > 3 else 1
        with self._lock:
            if key:
                self._tasks[key] = (index, n, worker, now)
            self.last_event = now
            if n > 1:  # a batch: only for the hang detection
                return
            self._by_index[index] = (now, worker)
            if key:
                self._by_key[key] = (index, worker, now)
                self._on_worker[worker] = key
            self.last_event = now

    def forget(self, indices, key: str | None = None) -> None:
        with self._lock:
            for i in indices:
                self._by_index.pop(int(i), None)
            if key is not None:
                self._by_key.pop(key, None)
                self._tasks.pop(key, None)

    def running_at_death(self, key: str, dead_worker: str) -> bool:
        """Whether task ``key`` was the one running on ``dead_worker`` (its latest start there)."""
        with self._lock:
            st = self._by_key.get(key)
            return bool(st and st[1] == dead_worker and self._on_worker.get(dead_worker) == key)

    def running(self, keys, alive) -> bool:
        """Whether one of the tasks ``keys`` has started on a worker in ``alive`` (and not finished)."""
        with self._lock:
            for k in keys:
                st = self._by_key.get(str(k))
                if st is not None and st[1] in alive:
                    return True
        return False

    def running_tasks(self, keys, alive) -> list[tuple[str, int, int, str, float]]:
        """(key, first index, number of realisations, worker, start) of the tasks ``keys`` started
        on a worker in ``alive``."""
        out = []
        with self._lock:
            for k in keys:
                st = self._tasks.get(str(k))
                if st is not None and st[2] in alive:
                    out.append((str(k), *st))
        return out

    def started(self, index: int) -> tuple[float, str] | None:
        with self._lock:
            return self._by_index.get(int(index))


def _gib(x: float | None) -> str:
    return "?" if not x else f"{x / 2**30:.2g} GiB"


class ClusterWatch:
    """What the workers do, looked at every :data:`POLL_SECONDS`: paused workers and memory kills
    are reported (``note``), a worker executing something counts as progress."""

    def __init__(self, client, note: Callable[[str], None]):
        self.client = client
        self.note = note
        self.workers: dict[str, dict] = {}
        self.paused: set[str] = set()
        self.memory_killed: dict[str, str] = {}  # worker -> description of the nanny's restart
        self.deaths = 0
        self.polled = -1e9
        self.executing_seen = -1e9
        self.executing_at: dict[str, float] = {}  # worker -> last poll that saw it executing
        self.no_workers_since: float | None = None
        self._pause = self._terminate = None
        self._threads, self._threads_at = 1, -1e9

    def subscribe(self) -> None:
        try:
            self.client.subscribe_topic("worker-restart-memory", self._on_memory_kill)
        except Exception:  # pragma: no cover - very old distributed
            pass
        try:
            import dask

            self._pause = dask.config.get("distributed.worker.memory.pause", None)
            self._terminate = dask.config.get("distributed.worker.memory.terminate", None)
        except Exception:  # pragma: no cover
            pass

    def unsubscribe(self) -> None:
        if self.client.status == "running":
            try:
                self.client.unsubscribe_topic("worker-restart-memory")
            except Exception:
                pass

    def refresh_memory_events(self, wait: float = 0.5) -> None:
        """Read the nannies' memory restarts from the scheduler's event log (after ``wait``)."""
        time.sleep(wait)
        if self.client.status != "running":
            return
        try:
            events = self.client.get_events("worker-restart-memory")
        except Exception:
            return
        for ev in events or ():
            self._on_memory_kill(ev, quiet=True)

    def _on_memory_kill(self, event, quiet: bool = False) -> None:
        _, msg = event
        try:
            worker, rss = str(msg["worker"]), float(msg.get("rss") or 0)
        except (TypeError, KeyError, ValueError):
            return
        limit = (self.workers.get(worker) or {}).get("memory_limit")
        frac = f" ({100 * rss / limit:.0f} % of its limit {_gib(limit)})" if limit else ""
        text = (f"the worker was restarted by its nanny for memory: {_gib(rss)}{frac} passed "
                f"distributed.worker.memory.terminate" + (f" = {self._terminate:g}" if self._terminate else ""))
        known = worker in self.memory_killed
        self.memory_killed[worker] = text
        if quiet and known:
            return
        self.note(f"worker {worker} used too much memory ({_gib(rss)}{frac}) and was restarted by its nanny; "
                  "the realisation it was running is charged for it")

    def poll(self, force: bool = False) -> bool:
        """Refresh the view of the workers (at most every POLL_SECONDS); False if the scheduler
        could not be asked."""
        now = time.monotonic()
        if not force and now - self.polled < POLL_SECONDS:
            return True
        self.polled = now
        if self.client.status != "running":  # reconnecting: asking would block
            return False
        try:
            try:
                info = self.client.scheduler_info(n_workers=-1)
            except TypeError:  # older distributed: no n_workers
                info = self.client.scheduler_info()
        except Exception:
            return False
        wall = time.time()
        new: dict[str, dict] = {}
        for addr, w in (info.get("workers") or {}).items():
            metrics = w.get("metrics") or {}
            counts = metrics.get("task_counts") or {}
            executing = counts.get("executing", metrics.get("executing", 0)) or 0
            new[addr] = {"status": str(w.get("status", "running")), "memory": metrics.get("memory"),
                         "memory_limit": w.get("memory_limit"), "executing": int(executing),
                         "last_seen": w.get("last_seen"), "nthreads": w.get("nthreads", 1)}
        for addr in set(self.workers) - set(new):
            self.deaths += 1
            self.paused.discard(addr)
        for addr, w in new.items():
            if w["status"] == "paused" and addr not in self.paused:
                self.paused.add(addr)
                lim = w["memory_limit"]
                frac = f" = {100 * w['memory'] / lim:.0f} % of its limit {_gib(lim)}" if w["memory"] and lim else ""
                self.note(f"worker {addr} is paused: its memory ({_gib(w['memory'])}{frac}) passed "
                          "distributed.worker.memory.pause" + (f" = {self._pause:g}" if self._pause else "")
                          + "; it starts no new realisation until its memory drops (a model that leaks memory, "
                          "or a memory limit too low for it)")
            elif w["status"] != "paused" and addr in self.paused:
                self.paused.discard(addr)
                self.note(f"worker {addr} is running again (its memory dropped below the pause threshold)")
            fresh = w["last_seen"] is None or wall - float(w["last_seen"]) < _STALE_WORKER_SECONDS
            if w["executing"] > 0 and fresh:
                self.executing_seen = now
                self.executing_at[addr] = now
        self.workers = new
        if new:
            self.no_workers_since = None
        elif self.no_workers_since is None:
            self.no_workers_since = now
        return True

    def threads(self) -> int:
        """The cluster's worker threads (asked of the client at most every 2 s; the last answer while it
        cannot be asked)."""
        now = time.monotonic()
        if now - self._threads_at > 2.0 and self.client.status == "running":
            try:
                self._threads = max(1, sum(self.client.nthreads().values()))
            except Exception:
                pass
            self._threads_at = now
        return self._threads

    def alive(self, worker: str) -> bool:
        return worker in self.workers

    def diagnosis(self) -> str:
        n = len(self.workers)
        if not n:
            return ("there is no live worker (the cluster lost them all, or none ever connected"
                    + (f"; {self.deaths} worker(s) died during the run" if self.deaths else "") + ")")
        paused = [a for a, w in self.workers.items() if w["status"] == "paused"]
        if paused:
            return (f"{len(paused)} of {n} worker(s) are paused for memory (distributed.worker.memory.pause): "
                    "a model that leaks memory, or a memory limit too low for it")
        stale = [a for a, w in self.workers.items()
                 if w["last_seen"] is not None and time.time() - float(w["last_seen"]) > _STALE_WORKER_SECONDS]
        if stale:
            return f"{len(stale)} of {n} worker(s) stopped answering the scheduler"
        return f"{n} worker(s) are connected but none runs a realisation"


#: a task running longer than this many times the median wall time of the realisations finished
#: so far (times its number of realisations) is long-running: reported, and no longer progress
LONG_RUNNING_FACTOR = 20.0
#: before any realisation has finished, seconds after which a running task is long-running
DEFAULT_LONG_RUNNING = 1800.0
#: the least time a task runs before it is long-running (without a watchdog; with one, the watchdog time)
LONG_RUNNING_MIN = 60.0
#: wall times kept for the median (the latest ones)
_WALLS_KEPT = 2001


class LongRunning:
    """When a running task of ``n`` realisations is long-running: it no longer counts as progress."""

    def __init__(self, watchdog: float | None):
        self.watchdog = watchdog
        self.walls: collections.deque = collections.deque(maxlen=_WALLS_KEPT)  # the latest wall times

    def add(self, walls) -> None:
        """Wall times of finished realisations (finite)."""
        self.walls.extend(float(x) for x in walls[-_WALLS_KEPT:])

    def median(self) -> float | None:
        return float(np.median(np.fromiter(self.walls, float))) if self.walls else None

    def after(self, n: int) -> float:
        """Seconds after which a running task of ``n`` realisations is long-running."""
        med = self.median()
        floor = self.watchdog or LONG_RUNNING_MIN
        return max(floor, DEFAULT_LONG_RUNNING if med is None else LONG_RUNNING_FACTOR * med * n)

    def rule(self, n: int) -> str:
        """The rule of :meth:`after` in words, with its numbers."""
        med = self.median()
        floor = f"the watchdog time {self.watchdog:g} s" if self.watchdog else f"{LONG_RUNNING_MIN:g} s"
        if med is None:
            return f"the {DEFAULT_LONG_RUNNING:g} s allowed before any realisation has finished (and {floor})"
        per = f" x {n} realisations" if n > 1 else ""
        return (f"{self.after(n):.0f} s = the larger of {LONG_RUNNING_FACTOR:g} x the median wall time "
                f"{med:.3g} s of the {len(self.walls)} realisation(s) finished{per} and {floor}")


class SchedulerLost(ValueError):
    """The Dask scheduler is gone."""


class SchedulerWatch:
    """The connection to the scheduler: lost once unreachable for ``seconds`` (:class:`SchedulerLost`)."""

    def __init__(self, client, seconds: float):
        self.client = client
        self.seconds = seconds
        self.checked = -1e9
        self.lost_since: float | None = None

    def lost(self, detail: str) -> SchedulerLost:
        return SchedulerLost(f"lost the Dask scheduler ({detail}; client status {self.client.status!r}); every "
                             "finished realisation is in the store, continue with --resume")

    def check(self) -> None:
        """Raise :class:`SchedulerLost` when the scheduler has been unreachable for ``seconds``."""
        now = time.monotonic()
        if now - self.checked < 1.0:
            return
        self.checked = now
        if self.client.status == "running":
            self.lost_since = None
            return
        if self.lost_since is None:
            self.lost_since = now
        elif now - self.lost_since > self.seconds:
            raise self.lost(f"unreachable for {now - self.lost_since:.0f} s")


class WatchdogStop(ValueError):
    """The run made no progress for the watchdog time (the message says what the cluster looked like)."""


def _task_text(i0: int, n: int) -> str:
    return f"realisation {i0}" if n == 1 else f"the task of realisations {i0}..{i0 + n - 1}"


class Watchdog:
    """Stops a run that made no progress for ``seconds`` (None: never): no result, no realisation
    starting, none running on a worker the scheduler still has that is not long-running."""

    def __init__(self, seconds: float | None, starts: StartLog | None, watch: ClusterWatch | None,
                 long_running: LongRunning, note: Callable[[str], None]):
        self.seconds = seconds
        self.starts = starts
        self.watch = watch
        self.long_running = long_running
        self.note = note
        self.last_progress = time.monotonic()
        self._long: dict[str, tuple[int, int, str, float]] = {}  # long-running tasks reported

    def progressed(self) -> None:
        """Something progressed now (a result, a task settled)."""
        self.last_progress = time.monotonic()

    def check(self, inflight: set[str], done: int) -> None:
        """Report the newly long-running tasks of ``inflight`` (task keys); raise :class:`WatchdogStop`
        when nothing progressed for the watchdog time (``done``: realisations finished in this run)."""
        self.watch.poll()
        now = time.monotonic()
        for key in [k for k in self._long if k not in inflight]:
            del self._long[key]
        long_workers = set()
        for key, i0, n, worker, t0 in self.starts.running_tasks(inflight, self.watch.workers):
            if now - t0 <= self.long_running.after(n):
                # a realisation runs on a worker the scheduler still has (its heartbeats may lag while
                # the model holds the GIL, e.g. a first numba compilation): that is progress
                self.last_progress = now
                continue
            long_workers.add(worker)
            if key not in self._long:
                self._long[key] = (i0, n, worker, t0)
                self.note(f"{_task_text(i0, n)} has been running for {now - t0:.0f} s on {worker}, longer "
                          f"than {self.long_running.rule(n)}: it no longer counts as progress"
                          + (f" (the watchdog stops the run in {self.seconds:g} s unless something "
                             "finishes; --time-limit SECONDS records such realisations as failed instead)"
                             if self.seconds else ""))
        executing = max((t for w, t in self.watch.executing_at.items() if w not in long_workers), default=-1e9)
        last = max(self.last_progress, self.starts.last_event, executing)
        limit = self.seconds
        if limit is None:
            return
        if now - last > limit:
            self.watch.poll(force=True)
            long = [v for k, v in self._long.items() if k in inflight]
            if long and not self.watch.paused:
                shown = "; ".join(f"{_task_text(i0, n)} for {now - t0:.0f} s on {w}" for i0, n, w, t0 in long[:5])
                more = f" and {len(long) - 5} more task(s)" if len(long) > 5 else ""
                why = (f"{len(long)} task(s) running far longer than the others ({shown}{more}; long-running: "
                       f"{self.long_running.rule(long[0][1])}): a model that never returns? (--time-limit SECONDS records "
                       "such realisations as failed and goes on)")
            else:
                why = self.watch.diagnosis()
            raise WatchdogStop(
                f"stopped by the watchdog: no progress for {now - last:.0f} s (no result, no realisation running; "
                f"watchdog = {limit:g} s): {why}. {done} realisation(s) finished in this run "
                "and are in the store, the others are pending: fix the cause and continue with --resume "
                "(--watchdog SECONDS changes the time)")


def __getattr__(name: str):
    if name == "TimeLimit":  # the driver enforces the time limit: defined beside it
        import warnings

        warnings.warn("uqdrill.study.supervision.TimeLimit is uqdrill.study.driver.TimeLimit", DeprecationWarning,
                      stacklevel=2)
        from .driver import TimeLimit

        return TimeLimit
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
