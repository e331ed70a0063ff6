"""The driver's verdicts on failures: fail fast, and who pays for a lost worker.

Fail fast: stop a study whose realisations keep failing, with the causes grouped.

A run stops (:class:`FailureStop`, a ValueError: ``uqdrill run`` exits 2) when

* its first ``FIRST_ALL_FAILED`` finished realisations all failed (a typo in the model, a missing
  input: nothing will succeed), or every realisation of a shorter run did, or
* after at least ``MIN_FINISHED`` finished realisations of this run, the fraction that failed
  exceeds ``max_failure_rate`` (default ``DEFAULT_MAX_FAILURE_RATE``, ``--max-failure-rate``;
  1 never stops).

Everything finished is in the store (the failed rows with their messages); fix the cause and
continue with ``uqdrill run STUDY.py --resume --retry-failed``. Messages are grouped by their first
line with the numbers replaced (:func:`group_messages`), as in ``uqdrill status`` and the report.

Who pays for a lost worker (:class:`LossLedger`, the charging policy for realisations lost on Dask):
a task of several realisations lost with its worker is not charged to any of them: each runs
again alone. A realisation running *alone* on a worker that dies is charged a strike (the
:class:`~uqdrill.study.supervision.StartLog` says it was running); one lost beside another, or
cancelled, is recorded as lost without a strike. A realisation fails after ``max_attempts``
strikes, or after ``uncharged_limit`` losses without one (a worker that keeps dying under
others), with a message naming the workers and, where the nanny said so, the memory cause.
"""

from __future__ import annotations

import collections
from typing import Iterable

from uqdrill.store.reader import group_messages, message_key

__all__ = ["FailureStop", "FailureGuard", "LossLedger", "group_messages", "message_key",
           "DEFAULT_MAX_FAILURE_RATE", "MIN_FINISHED", "FIRST_ALL_FAILED"]

#: default bound of the failure rate (failed / finished in this run)
DEFAULT_MAX_FAILURE_RATE = 0.5
#: finished realisations of a run before the failure rate is judged
MIN_FINISHED = 50
#: a run whose first this many finished realisations all failed stops
FIRST_ALL_FAILED = 5

class FailureStop(ValueError):
    """The realisations of a run keep failing (the message gives the grouped causes)."""


class FailureGuard:
    """Counts the finished realisations of a run and raises :class:`FailureStop` by the rules above."""

    def __init__(self, name: str, max_failure_rate: float | None = DEFAULT_MAX_FAILURE_RATE,
                 min_finished: int = MIN_FINISHED, first_all_failed: int = FIRST_ALL_FAILED):
        r = DEFAULT_MAX_FAILURE_RATE if max_failure_rate is None else max_failure_rate
        if isinstance(r, bool) or not isinstance(r, (int, float)) or not 0.0 <= r <= 1.0:
            raise ValueError(f"max_failure_rate = {max_failure_rate!r} must be a fraction in [0, 1] (1: never stop)")
        self.name, self.max_rate = name, float(r)
        self.min_finished, self.first_all_failed = min_finished, first_all_failed
        self.ok = self.failed = 0
        self.messages: list[str] = []

    def add(self, ok: int, failed_messages: Iterable[str]) -> None:
        msgs = list(failed_messages)
        self.ok += ok
        self.failed += len(msgs)
        if len(self.messages) < 1000:
            self.messages.extend(msgs[:1000 - len(self.messages)])
        self.check()

    def finish(self) -> None:
        """At the end of a pass: a run in which every realisation failed (fewer than the first few) fails too."""
        self.check(final=True)

    def check(self, final: bool = False) -> None:
        if self.max_rate >= 1.0:
            return
        done = self.ok + self.failed
        if self.ok == 0 and self.failed and (final or self.failed >= self.first_all_failed):
            why = (f"all {self.failed} realisations of this run failed" if final and self.failed < self.first_all_failed
                   else f"its first {self.failed} realisations all failed")
        elif done >= self.min_finished and self.failed / done > self.max_rate:
            why = (f"{self.failed} of its {done} finished realisations failed ({100 * self.failed / done:.0f} %), "
                   f"above --max-failure-rate {self.max_rate:g}")
        else:
            return
        causes = "; ".join(f"{g['count']} x {g['message'][:200]}" for g in group_messages(self.messages, top=3))
        raise FailureStop(
            f"study {self.name!r} stopped: {why}. Most frequent causes: {causes}. The finished realisations are "
            "in the store (failed ones with their messages: uqdrill status STORE); fix the cause, then continue "
            "with --resume --retry-failed (or --max-failure-rate 1 to run on regardless)")


#: worker addresses start with a scheme; other causes are task errors
_ADDRESS_PREFIXES = ("tcp://", "tls://", "inproc://", "ucx://")


class LossLedger:
    """Strikes and uncharged losses per realisation, and the verdict on each."""

    def __init__(self, max_attempts: int, uncharged_limit: int):
        self.max_attempts = max_attempts
        self.uncharged_limit = uncharged_limit
        self.strikes: collections.Counter = collections.Counter()  # deaths of the worker while it ran
        self.uncharged: collections.Counter = collections.Counter()  # lost beside another one
        self.causes: dict[int, list[str]] = collections.defaultdict(list)

    def lost_beside(self, i: int) -> None:
        """Lost with a worker while another realisation ran (or cancelled): no strike."""
        self.uncharged[i] += 1

    def charge(self, i: int, cause: str) -> None:
        """A strike: its worker died while it ran alone (cause: the worker address), or the task raised."""
        self.strikes[i] += 1
        self.causes[i].append(cause[:300])

    def exhausted(self, i: int) -> bool:
        """True when ``i`` is to be recorded as failed rather than run again."""
        return self.strikes[i] >= self.max_attempts or self.uncharged[i] >= self.uncharged_limit

    def settle(self, idx, exc: BaseException, cancelled: bool, key: str, starts, watch) -> bool:
        """The verdict on the realisations ``idx`` of the task ``key``, lost with ``exc`` (``cancelled``: its
        future was); ``starts``, ``watch``: the run's StartLog and ClusterWatch. Each of a task of several
        runs again alone without a strike; one alone is charged when its worker died while it ran, or when
        the task itself raised. True when that one is to be recorded as failed rather than run again."""
        from distributed.scheduler import KilledWorker

        if len(idx) > 1:  # lost with a worker, not known to be the cause
            for i in idx:
                self.lost_beside(int(i))
            return False
        i = int(idx[0])
        if isinstance(exc, KilledWorker):
            dead = exc.last_worker.address
            watch.poll(force=True)
            if starts.running_at_death(key, dead):
                self.charge(i, dead)
            else:
                self.lost_beside(i)
        elif cancelled or type(exc).__name__ in ("CancelledError", "FutureCancelledError"):
            self.lost_beside(i)
        else:  # the task itself raised (not the model: run_batch catches that): a deterministic error
            self.charge(i, f"task error {type(exc).__name__}: {exc}")
        return self.exhausted(i)

    def why(self, i: int, watch) -> str:
        """Why ``i`` failed, naming its last workers and their memory kills (``watch``: a ClusterWatch)."""
        strikes, causes = self.strikes[i], self.causes.get(i, [])
        if not strikes:
            return (f"the task was lost with its worker {self.uncharged[i]} times without being seen running "
                    "(its worker died while another realisation ran)")
        last = causes[-3:]
        if any(c.startswith(_ADDRESS_PREFIXES) and c not in watch.memory_killed for c in last):
            watch.refresh_memory_events()  # the nanny's event may arrive after the worker's death
        texts = [c + (f": {watch.memory_killed[c]}" if c in watch.memory_killed else "") for c in last]
        return (f"the realisation was running alone on its worker when the worker died, {strikes} time(s) "
                f"(max_attempts = {self.max_attempts}): " + "; ".join(texts))
