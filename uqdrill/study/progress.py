"""Progress of a run for people: a tqdm bar, or a line every 30 s in logs."""

from __future__ import annotations

import sys
import time
from typing import Callable

__all__ = ["Progress", "WAITING_NOTE", "WAITING_NOTE_AFTER"]

#: seconds without any result before the note below is shown (once)
WAITING_NOTE_AFTER = 10.0
WAITING_NOTE = ("waiting for the first results: each worker first builds the model; the drillstring compiles its "
                "numba kernel, usually 1-4 minutes per worker on the first run after installation (a few seconds "
                "once cached). The elapsed time keeps moving; `uqdrill status STORE` shows the counts.")


class Progress:
    """A tqdm bar (``mode`` True), a line every 30 s (``"log"``) or nothing (False)."""

    def __init__(self, mode, total: int, name: str, echo: Callable[[str], None]):
        self.mode = mode
        self.echo = echo
        self.total = total
        self.bar = None
        self.t0 = time.monotonic()
        self.last_log = self.t0
        self.done = self.ok = self.failed = 0
        self.last_refresh = self.t0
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
            msg = WAITING_NOTE
            if self.bar is not None:
                self.bar.write(f"uqdrill run: {msg}", file=sys.stderr)
            else:
                self.echo(msg)
        if self.bar is not None:
            if k:
                self.bar.update(k)
                self.bar.set_postfix(ok=self.ok, failed=self.failed, refresh=False)
            elif now - self.last_refresh >= 1.0:  # the elapsed time moves while nothing arrives
                self.last_refresh = now
                self.bar.refresh()
        elif self.mode == "log":
            now = time.monotonic()
            if force or now - self.last_log >= 30.0:
                self.last_log = now
                self.echo(self.line())

    def line(self) -> str:
        el = time.monotonic() - self.t0
        rate = self.done / el if el > 0 else 0.0
        left = self.total - self.done
        eta = f", ETA {left / rate:.0f} s" if rate and left else ""
        return (f"{self.done}/{self.total} run: ok {self.ok}, failed {self.failed}, "
                f"{rate:.3g}/s{eta}")

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()
        elif self.mode == "log" and self.total:
            self.echo(self.line())
