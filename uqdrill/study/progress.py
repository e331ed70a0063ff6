"""Progress of a run for people: :class:`~uqdrill.study.driver.Progress`, now beside the driver that
shows it; importable from here as before."""

from .driver import WAITING_NOTE, WAITING_NOTE_AFTER, Progress

__all__ = ["Progress", "WAITING_NOTE", "WAITING_NOTE_AFTER"]
