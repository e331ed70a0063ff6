"""Who pays for a lost worker: :class:`~uqdrill.study.failfast.LossLedger`, now beside fail-fast in
:mod:`uqdrill.study.failfast` (the driver's verdicts on failures); importable from here."""

from .failfast import LossLedger

__all__ = ["LossLedger"]
