"""A run's flags, checked once: the same rules for ``uqdrill run --flag`` and ``run(flag=...)``.

:class:`RunOptions` holds the flags of one run and checks every one of them, and their
combinations, once, when it is made (:func:`check_run_flags`): ``uqdrill run`` makes it with
``spelling="cli"`` before the study file is even loaded, so that the error names the flag as it was
typed (``--watchdog must be a number of seconds >= 0 (0: no watchdog), got -1``), and
:func:`uqdrill.study.run` from its keywords, the error naming the keyword
(``watchdog = -1 must be ...``). Nothing downstream checks them again: :meth:`RunOptions.execution`
gives the :class:`ExecutionOptions` of the driver (how realisations are executed), which checks its
own fields only when made directly. The stopping rule's own settings (target, quantity) are checked
by :class:`uqdrill.study.stopping.StoppingRule`, the sample counts' upper bound by
:func:`uqdrill.study.plan.check_sample_count`.
"""

from __future__ import annotations

import math
from dataclasses import InitVar, dataclass
from typing import Any

__all__ = ["OptionError", "check_run_flags", "check_option", "ExecutionOptions", "RunOptions", "DEFAULT_WATCHDOG",
           "WINDOW_T_END", "WINDOW_TWINS", "WINDOW_SAMPLES"]

#: default seconds without progress before the watchdog stops a run
DEFAULT_WATCHDOG = 120.0

# the defaults of ``uqdrill window`` (:func:`uqdrill.study.window.check_window`), here so that the
# command line reads them without importing the window check (statistics, xarray, pandas: 2 s)
#: length of the window check's long trajectories [s] (or 1.5 x the study's t_end when that is longer)
WINDOW_T_END = 30.0
#: twin trajectories per point of the window check
WINDOW_TWINS = 4
#: random pilot points of the window check beside the median point
WINDOW_SAMPLES = 2


def _number(v) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool) and not math.isnan(v)


def _positive_int(v) -> bool:
    return isinstance(v, int) and not isinstance(v, bool) and v > 0


def _seconds(v) -> bool:  # a finite number of seconds >= 0
    return _number(v) and 0 <= v < math.inf


_POSITIVE_INT = (_positive_int, "must be a positive integer")
#: the flags of :class:`ExecutionOptions` that have a range
_EXECUTION_FLAGS = ("batch_size", "flush_interval", "max_attempts", "max_in_flight", "time_limit", "watchdog",
                    "max_failure_rate")

#: flag -> (test, requirement); None values are "not given" and always pass
_RULES: dict[str, tuple[Any, str]] = {
    **dict.fromkeys(("n_samples", "max_samples", "workers", "batch_size", "max_attempts", "max_in_flight"),
                    _POSITIVE_INT),
    "time_limit": (lambda v: _seconds(v) and v > 0, "must be a positive number of seconds"),
    "flush_interval": (_seconds, "must be a number of seconds >= 0"),
    "watchdog": (_seconds, "must be a number of seconds >= 0 (0: no watchdog)"),
    "max_failure_rate": (lambda v: _number(v) and 0.0 <= v <= 1.0, "must be a fraction in [0, 1] (1: never stop)"),
    "target_rel_error": (lambda v: _number(v) and 0.0 < v < math.inf,
                         "must be a positive finite number (a fraction of |mean|: 0.05 for 5 %)"),
}


class OptionError(ValueError):
    """A run flag outside its allowed range (``field``: its keyword name)."""

    def __init__(self, message: str, field: str):
        super().__init__(message)
        self.field = field


def _name(field: str, spelling: str) -> str:
    return f"--{field.replace('_', '-')}" if spelling == "cli" else field


def check_option(field: str, value: Any, spelling: str = "python") -> None:
    """Raise :class:`OptionError` when ``value`` is outside the range of ``field`` (None passes)."""
    if value is None or field not in _RULES:
        return
    test, requirement = _RULES[field]
    if not test(value):
        name = _name(field, spelling)
        msg = f"{name} {requirement}, got {value}" if spelling == "cli" else f"{name} = {value!r} {requirement}"
        raise OptionError(msg, field)


def check_run_flags(spelling: str = "python", **flags: Any) -> None:
    """Check the flags of one run, each against its range, then their combinations.

    ``spelling``: ``"python"`` (errors name the keyword) or ``"cli"`` (the ``--flag``).
    """
    for field, value in flags.items():
        check_option(field, value, spelling)
    n = lambda f: _name(f, spelling)  # noqa: E731
    store = flags.get("store")
    if store is not None and not str(store).strip():
        raise OptionError(f"{n('store')} is empty: give a store path (or leave it out for "
                          "results/<study name>.zarr)", "store")
    if flags.get("target_rel_error") is None and (flags.get("qoi") is not None
                                                   or flags.get("max_samples") is not None):
        raise OptionError(f"{n('qoi')} and {n('max_samples')} belong to the stopping rule: give "
                          f"{n('target_rel_error')} too", "target_rel_error")
    if flags.get("target_rel_error") is not None and "qoi" in flags and flags["qoi"] is None:
        raise OptionError("--target-rel-error needs --qoi NAME" if spelling == "cli" else
                          "target_rel_error needs qoi=NAME (the quantity whose mean is controlled)", "qoi")
    if flags.get("scheduler") is not None and flags.get("cluster") is not None:
        raise OptionError(f"{n('cluster')} starts a cluster of its own: give it or {n('scheduler')} (an existing "
                          "scheduler), not both", "cluster")
    if flags.get("scheduler") is not None and flags.get("workers") is not None:
        raise OptionError(f"{n('workers')} applies to the local cluster or a cluster profile, not to an existing "
                          f"{n('scheduler')} (scale that cluster itself)", "workers")
    if flags.get("retry_failed") and not flags.get("resume", True):
        raise OptionError(f"{n('retry_failed')} needs {n('resume')}", "retry_failed")


@dataclass(frozen=True)
class ExecutionOptions:
    """How realisations are executed (the keyword arguments of :func:`uqdrill.study.run`)."""

    batch_size: int | None = None  # realisations per task (None: adaptive, tasks of ~0.25 s)
    flush_interval: float = 0.5  # seconds between store flushes while results arrive
    max_attempts: int = 3  # deaths of its worker while a realisation runs (alone) before it fails
    retries: int = 1  # Dask retries= of each task
    max_in_flight: int | None = None  # tasks in flight (None: 2 per worker thread, at least 4)
    time_limit: float | None = None  # seconds a realisation may run
    progress: bool | str = False  # False, True (tqdm bar) or "log" (a line every 30 s)
    watchdog: float | None = DEFAULT_WATCHDOG  # seconds without progress before the run stops (None: never)
    max_failure_rate: float | None = None  # fail fast (uqdrill.study.failfast; None: its default, 1: never)
    #: made by :meth:`RunOptions.execution` from flags it checked: not checked again
    checked: InitVar[bool] = False

    def __post_init__(self, checked: bool):
        if checked:
            return
        for f in _EXECUTION_FLAGS:
            check_option(f, getattr(self, f))

    @property
    def uncharged_limit(self) -> int:
        """Losses of a realisation never seen running when its worker died, before it fails anyway."""
        return 2 * self.max_attempts + 2


@dataclass(frozen=True)
class RunOptions:
    """The flags of one run (the keyword arguments of :func:`uqdrill.study.run`, the flags of
    ``uqdrill run``), checked once, when made (:func:`check_run_flags`, errors in ``spelling``).

    ``watchdog`` as given: None takes the cluster profile's, else :data:`DEFAULT_WATCHDOG`
    (:meth:`execution`); 0: no watchdog."""

    store: Any = None
    scheduler: Any = None
    cluster: str | None = None
    workers: int | None = None
    resume: bool = False
    n_samples: int | None = None
    target_rel_error: float | None = None
    qoi: str | None = None
    max_samples: int | None = None
    retry_failed: bool = False
    chunk_size: int | None = None
    accept_code_change: bool = False
    verify: bool = True
    progress: bool | str = False
    batch_size: int | None = None
    flush_interval: float = ExecutionOptions.flush_interval
    max_attempts: int = ExecutionOptions.max_attempts
    retries: int = ExecutionOptions.retries
    max_in_flight: int | None = None
    time_limit: float | None = None
    watchdog: float | None = None
    max_failure_rate: float | None = None
    spelling: str = "python"  # how errors name the flags: "python" (keywords) or "cli" (--flags)

    def __post_init__(self):
        check_run_flags(self.spelling, store=self.store, scheduler=self.scheduler, cluster=self.cluster,
                        workers=self.workers,
                        resume=self.resume, retry_failed=self.retry_failed, n_samples=self.n_samples,
                        target_rel_error=self.target_rel_error, qoi=self.qoi, max_samples=self.max_samples,
                        **{f: getattr(self, f) for f in _EXECUTION_FLAGS})

    def flag(self, field: str) -> str:
        """``field`` as the caller spells it (``n_samples`` or ``--n-samples``)."""
        return _name(field, self.spelling)

    def execution(self, profile_watchdog: float | None = None) -> ExecutionOptions:
        """How realisations are executed; ``profile_watchdog``: the cluster profile's (checked when it was read)."""
        watchdog = self.watchdog if self.watchdog is not None else profile_watchdog
        return ExecutionOptions(batch_size=self.batch_size, flush_interval=self.flush_interval,
                                max_attempts=self.max_attempts, retries=self.retries,
                                max_in_flight=self.max_in_flight, time_limit=self.time_limit,
                                progress=self.progress,
                                watchdog=DEFAULT_WATCHDOG if watchdog is None else (float(watchdog) or None),
                                max_failure_rate=self.max_failure_rate, checked=True)
