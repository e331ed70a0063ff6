"""Who pays for a lost worker: the driver's charging policy for realisations lost on Dask.

A task of several realisations lost with its worker is not charged to any of them: each runs
again alone. A realisation running *alone* on a worker that dies is charged a strike (the
:class:`~uqdrill.study.supervision.StartLog` says it was running); one lost beside another, or
cancelled, is recorded as lost without a strike. A realisation fails after ``max_attempts``
strikes, or after ``uncharged_limit`` losses without one (a worker that keeps dying under
others), with a message naming the workers and, where the nanny said so, the memory cause.
"""

from __future__ import annotations

import collections

__all__ = ["LossLedger"]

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
