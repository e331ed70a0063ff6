"""What runs on a Dask worker (or in the driver with ``scheduler="synchronous"``).

A task runs a batch of realisations: :func:`run_batch` builds the model once per worker
process from the study's pickled adapter (a small cache keyed by the study hash and the
code digest), calls it once per realisation and returns the results as data. Any exception
in the model, ``SystemExit``, ``KeyboardInterrupt`` and other ``BaseException`` included, marks
that realisation failed with its message (in the driver process, with
``scheduler="synchronous"``, a ``KeyboardInterrupt`` is the user's Ctrl-C and stops the run).
An output that is not a finite real number where one is declared (NaN, inf, None, a string,
a boolean) fails the realisation with the quantity named, unless the study allows non-finite
values for it (``Study(allow_nonfinite=[...])``). Nothing here writes the store.

A task of one realisation logs its start on the run's topic and waits for the scheduler to
acknowledge it before calling the model, so that the driver knows which realisation was
running when a worker died (:mod:`uqdrill.study.driver`).
"""

from __future__ import annotations

import collections
import inspect
import math
import numbers
import os
import platform
import sys
import time
import traceback
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from uqdrill.store import provenance
from uqdrill.store.schema import Status

__all__ = ["Job", "WorkPlan", "BatchResult", "run_batch", "kill_worker_process", "restart_worker", "BUILD_COUNT", "BUILD_ERROR",
           "realisation_rng", "row_rng", "sample_rng"]

BUILD_ERROR = "model build failed"
_MODEL_CACHE_SIZE = 4
_MODELS: "collections.OrderedDict[str, tuple[Any, dict, bool]]" = collections.OrderedDict()
BUILD_COUNT = collections.Counter()  # model builds per study hash, in this process (tests, diagnostics)


@dataclass(frozen=True)
class Job:
    """What every task of a run carries to its worker."""

    model_key: str  # the study hash: the worker's model cache key
    model_recipe: bytes  # cloudpickle of the study's model adapter (its `build()` makes the model)
    seed: int
    input_names: tuple[str, ...]
    qoi_names: tuple[str, ...]
    series_lengths: dict[str, int]  # the store's grid length of each kept series
    start_topic: str | None = None  # on Dask: log the start of each one-realisation task here
    allow_nonfinite: tuple[str, ...] = ()  # outputs that may be NaN or +-inf
    #: rows per common-random-numbers sample (design studies: D design points; 1 otherwise): the
    #: random stream of row r is that of sample r // stream_rows
    stream_rows: int = 1
    #: replicate trajectories per input sample (1: none): with R >= 2 the stream of row i * R + r is
    #: SeedSequence(seed, spawn_key=(i, r))
    replicates: int = 1
    #: the input sample of row 0 (``Study(first_sample=k)``): the stream of row r is that of sample k + r
    first_sample: int = 0


@dataclass(frozen=True)
class WorkPlan:
    """What the driver needs of a study, asked of it once in the driver (:meth:`of`): plain values,
    which with the store's layout make the :class:`Job` of the run's tasks (:meth:`job`)."""

    name: str
    model_key: str  # the workers' model cache key: the study hash and its code digest
    model_recipe: bytes  # cloudpickle of the study's model adapter
    seed: int
    input_names: tuple[str, ...]  # the random inputs (the store adds its design variables)
    allow_nonfinite: tuple[str, ...]
    stream_rows: int  # design points D: rows per common-random-numbers sample
    replicates: int
    first_sample: int

    @classmethod
    def of(cls, study, code_digest: str = "", study_hash: str | None = None) -> "WorkPlan":
        """The work of ``study`` with the code ``code_digest``; ``study_hash``: ``study.hash`` when it is at hand."""
        import cloudpickle

        return cls(name=study.name, model_key=(study_hash or study.hash)[:32] + code_digest[:32],
                   model_recipe=cloudpickle.dumps(study.adapter), seed=study.seed,
                   input_names=tuple(study.input_names), allow_nonfinite=tuple(study.allow_nonfinite),
                   stream_rows=study.n_design, replicates=study.replicates, first_sample=study.first_sample)

    def job(self, store, start_topic: str | None = None) -> Job:
        """The run's :class:`Job`: the store's layout is the reference (created by this study, maybe by an
        older model) for the design variables, quantities and series; the workers' model cache is keyed
        by the study and its code."""
        return Job(model_key=self.model_key, model_recipe=self.model_recipe, seed=self.seed,
                   input_names=(*self.input_names, *store.design_names), qoi_names=tuple(store.qoi_names),
                   series_lengths=store.series_lengths, start_topic=start_topic,
                   allow_nonfinite=self.allow_nonfinite, stream_rows=self.stream_rows, replicates=self.replicates,
                   first_sample=self.first_sample)


@dataclass
class BatchResult:
    """The outcome of one task: per-realisation results, or the error of building the model."""

    worker: str
    index: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int64))
    status: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int8))
    qoi: np.ndarray = field(default_factory=lambda: np.zeros((0, 0)))
    series: dict[str, np.ndarray] = field(default_factory=dict)
    error: list[str] = field(default_factory=list)
    warning: list[str] = field(default_factory=list)
    wall_time: np.ndarray = field(default_factory=lambda: np.zeros(0))
    build_time: float = 0.0
    build_error: str | None = None
    #: the kind of machine and library set that computed the batch (`uqdrill.store.provenance`)
    environment: str = ""
    environment_info: dict = field(default_factory=dict)
    #: code identity entries of the local modules loaded while building and running the model
    #: (``importlib.import_module``, ``__import__``): uqdrill.study.code.loaded_local_modules
    modules: dict = field(default_factory=dict)


def _accepts_rng(fn) -> bool:
    try:
        sig = inspect.signature(fn)
    except (TypeError, ValueError):
        return False
    for p in sig.parameters.values():
        if p.kind == p.VAR_KEYWORD:
            return True
        if p.name == "rng" and p.kind in (p.KEYWORD_ONLY, p.POSITIONAL_OR_KEYWORD):
            return True
    return False


#: per model key: the names in sys.modules before the model was first built in this process, and
#: the identity entries of the local modules loaded since (recorded after each task)
_BASELINE: dict[str, set[str]] = {}
_LOADED: dict[str, dict[str, dict]] = {}


def _loaded_modules(key: str) -> dict:
    """The local modules that appeared in ``sys.modules`` since the model ``key`` was first built here."""
    base = _BASELINE.get(key)
    if base is None:
        return {}
    seen = _LOADED.setdefault(key, {})
    new = [n for n in list(sys.modules) if n not in base and n not in seen]
    if new:
        from .code import loaded_local_modules

        try:
            seen.update(loaded_local_modules(new))
        except Exception:  # noqa: BLE001 - recording must never fail a task
            pass
        base.update(n for n in new if n not in seen)
    return dict(seen)


def _get_model(key: str, recipe: bytes):
    _BASELINE.setdefault(key, set(sys.modules))
    entry = _MODELS.get(key)
    if entry is None:
        import cloudpickle

        model, base = cloudpickle.loads(recipe).build()
        entry = (model, base, _accepts_rng(model))
        _MODELS[key] = entry
        BUILD_COUNT[key] += 1
        while len(_MODELS) > _MODEL_CACHE_SIZE:
            _MODELS.popitem(last=False)
    else:
        _MODELS.move_to_end(key)
    return entry


def realisation_rng(seed: int, index: int, trajectory: int | None = None) -> np.random.Generator:
    """The random stream of realisation ``index`` (independent of workers and order); in a design
    study the index is the row's common-random-numbers sample, the same at every design point.
    In a store with replicate trajectories, ``index`` is the row's input sample i and
    ``trajectory`` its trajectory r: ``SeedSequence(seed, spawn_key=(i, r))``."""
    key = (int(index),) if trajectory is None else (int(index), int(trajectory))
    return np.random.default_rng(np.random.SeedSequence(seed, spawn_key=key))


def row_rng(seed: int, row: int, stream_rows: int = 1, replicates: int = 1) -> np.random.Generator:
    """The stream of store row ``row``: that of its common-random-numbers sample ``row // stream_rows``
    (design studies), or of its (input sample, trajectory) ``divmod(row, replicates)`` when replicates > 1."""
    if replicates > 1:
        i, r = divmod(int(row), int(replicates))
        return realisation_rng(seed, i, r)
    return realisation_rng(seed, int(row) // int(stream_rows))


def sample_rng(seed: int, row: int, replicates: int) -> np.random.Generator:
    """The stream of row ``row``'s input sample ``row // replicates`` in a store with replicate
    trajectories: the stream realisation i has in the same study without replicates. What the R
    trajectories of sample i share (the drillstring's random reduced matrices are drawn from it)."""
    return realisation_rng(seed, int(row) // int(replicates))


def _call(model, vals: dict, job, i: int):
    """``model(vals, rng=row's stream)``; a model that shares a stream across the replicate
    trajectories of one input sample (``shares_sample_stream``: the perturbed drillstring, whose
    random matrices belong to the sample) also gets that sample's stream."""
    rng = row_rng(job.seed, i + job.first_sample, job.stream_rows, job.replicates)
    if job.replicates > 1 and getattr(model, "shares_sample_stream", False):
        return model(vals, rng=rng, sample_rng=sample_rng(job.seed, i, job.replicates))
    return model(vals, rng=rng)


def _worker_name() -> str:
    try:
        from distributed import get_worker

        return str(get_worker().address)
    except Exception:
        return f"local:{platform.node()}:{os.getpid()}"


def short_traceback(exc: BaseException, limit: int = 2000) -> str:
    """``Type: message`` then the last frames of the traceback, at most ``limit`` characters."""
    head = f"{type(exc).__name__}: {exc}"
    tb = "".join(traceback.format_exception(type(exc), exc, exc.__traceback__, limit=-4))
    text = head + "\n" + tb
    return text if len(text) <= limit else text[: limit - 20] + "\n... (truncated)"


def _on_worker():
    try:
        from distributed import get_worker

        return get_worker()
    except Exception:  # not on a worker (synchronous)
        return None


def _log_start(topic: str, index: int, worker: str) -> None:
    """Log the start of realisation ``index`` and wait until the scheduler has it (a worker
    killed by the model a moment later must not lose the message)."""
    w = _on_worker()
    if w is None:
        return
    msg = [int(index), worker, str(w.get_current_task())]
    try:
        from distributed.utils import sync

        sync(w.loop, w.scheduler.log_event, topic=topic, msg=msg, callback_timeout=30)
    except Exception:
        w.log_event(topic, msg)


def _log_batch_start(topic: str, index: int, worker: str, k: int) -> None:
    """Log the start of a task of ``k`` realisations (the first ``index``), not waited for: the
    driver's hang detection (a task running far longer than its realisations take)."""
    w = _on_worker()
    if w is None:
        return
    try:
        w.log_event(topic, [int(index), worker, str(w.get_current_task()), int(k)])
    except Exception:
        pass


def warning_text(out: Any) -> str:
    """The warnings of a model output (key ``"warnings"``: a list of {"name", "message"} dicts or
    strings), one ``name: message`` per line; "" when none."""
    items = out.get("warnings") if hasattr(out, "get") else None
    if not items:
        return ""
    lines = []
    for w in items:
        if isinstance(w, dict):
            lines.append(f"{w.get('name', 'warning')}: {w.get('message', '')}")
        else:
            lines.append(str(w))
    return "\n".join(lines)


_NONFINITE_HINT = "(an output that may legitimately be NaN or inf is listed in Study(allow_nonfinite=[...]))"


def _not_a_number(what: str, name: str, v: Any) -> TypeError | None:
    """The error for a value that is not a real number (None, str, bool, complex, objects)."""
    if v is None:
        return TypeError(f"{what} {name!r} is None, expected a number")
    if isinstance(v, (bool, np.bool_)):
        return TypeError(f"{what} {name!r} is a boolean ({v!r}), expected a number")
    if isinstance(v, (str, bytes, np.str_, np.bytes_)):
        return TypeError(f"{what} {name!r} is a string ({str(v)[:40]!r}), expected a number "
                         "(convert it in the model if it is one)")
    return None


def _scalar(name: str, v: Any, allow: bool) -> float:
    bad = _not_a_number("quantity", name, v)
    if bad is not None:
        raise bad
    if isinstance(v, numbers.Real):
        x = float(v)
    else:
        a = np.asarray(v)
        if a.dtype.kind == "b":
            raise TypeError(f"quantity {name!r} is a boolean ({a!r}), expected a number")
        if a.dtype.kind not in "iuf":
            raise TypeError(f"quantity {name!r} is a {type(v).__name__} of dtype {a.dtype}, expected a real number")
        if a.size != 1:
            raise ValueError(f"quantity {name!r} must be a scalar, got shape {a.shape}")
        x = float(a.reshape(()))
    if not allow and not math.isfinite(x):
        raise ValueError(f"quantity {name!r} is {x!r} (not finite) {_NONFINITE_HINT}")
    return x


def _series(name: str, v: Any, m: int, allow: bool) -> np.ndarray:
    bad = _not_a_number("series", name, v)
    if bad is not None:
        raise bad
    a = np.asarray(v)
    if a.dtype.kind == "b":
        raise TypeError(f"series {name!r} holds booleans, expected numbers")
    if a.dtype.kind not in "iuf":
        raise TypeError(f"series {name!r} has dtype {a.dtype} (None or strings in it?), expected real numbers")
    if a.shape != (m,):
        raise ValueError(f"series {name!r} must be 1-d of length {m} (its grid), got shape {a.shape}")
    a = a.astype(float)
    if not allow:
        nonfinite = ~np.isfinite(a)
        if nonfinite.any():
            i = int(np.argmax(nonfinite))
            raise ValueError(f"series {name!r} has {int(nonfinite.sum())} non-finite value(s), the first at index "
                             f"{i}: {float(a[i])!r} {_NONFINITE_HINT}")
    return a


def _outputs(out: Any, job: Job) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    """The kept quantities and series of one model output, checked."""
    if not hasattr(out, "get"):
        raise TypeError(f"the model returned {type(out).__name__}, expected a dict of quantities")
    qoi = np.empty(len(job.qoi_names))
    for j, name in enumerate(job.qoi_names):
        if name not in out:
            raise KeyError(f"the model output has no quantity {name!r} (it has: {', '.join(map(str, out))})")
        qoi[j] = _scalar(name, out[name], name in job.allow_nonfinite)
    series = {}
    for name, m in job.series_lengths.items():
        if name not in out:
            raise KeyError(f"the model output has no series {name!r} (it has: {', '.join(map(str, out))})")
        series[name] = _series(name, out[name], m, name in job.allow_nonfinite)
    return qoi, series


def run_batch(job: Job, indices: np.ndarray, values: np.ndarray) -> BatchResult:
    """Run realisations ``indices`` (inputs ``values``) on this worker; never raises for model errors.

    With ``job.start_topic`` the start of the model call of a one-realisation task is logged
    as a Dask event (index, worker address, task key), acknowledged by the scheduler, which the
    driver uses to enforce a time limit and to charge a worker's death to the realisation that
    was running."""
    k = len(indices)
    worker = _worker_name()
    in_driver = _on_worker() is None
    t_build = time.perf_counter()
    try:
        model, base, use_rng = _get_model(job.model_key, job.model_recipe)
    except BaseException as exc:  # the model cannot be built: not a realisation failure
        if in_driver and isinstance(exc, KeyboardInterrupt):
            raise
        return BatchResult(worker=worker, build_error=f"{BUILD_ERROR} on {worker}: {short_traceback(exc)}")
    res = BatchResult(
        worker=worker, index=np.asarray(indices, dtype=np.int64), status=np.full(k, Status.OK, dtype=np.int8),
        qoi=np.full((k, len(job.qoi_names)), np.nan),
        series={name: np.full((k, m), np.nan) for name, m in job.series_lengths.items()},
        error=[""] * k, warning=[""] * k, wall_time=np.full(k, np.nan), build_time=time.perf_counter() - t_build,
        environment=provenance.kind(), environment_info=provenance.environment())
    if job.start_topic and k > 1:
        _log_batch_start(job.start_topic, int(indices[0]), worker, k)
    for r in range(k):
        i = int(indices[r])
        vals = dict(base)
        vals.update({name: float(values[r, j]) for j, name in enumerate(job.input_names)})
        if job.start_topic and k == 1:
            _log_start(job.start_topic, i, worker)
        t0 = time.perf_counter()
        try:
            out = _call(model, vals, job, i) if use_rng else model(vals)
            res.wall_time[r] = time.perf_counter() - t0
            res.qoi[r], series = _outputs(out, job)
            for name, v in series.items():
                res.series[name][r] = v
            res.warning[r] = warning_text(out)
        except BaseException as exc:  # SystemExit, KeyboardInterrupt, ...: the model's failure
            if in_driver and isinstance(exc, KeyboardInterrupt):
                raise  # Ctrl-C (or SIGTERM) of `uqdrill run --scheduler synchronous`
            if not np.isfinite(res.wall_time[r]):
                res.wall_time[r] = time.perf_counter() - t0
            res.status[r] = Status.FAILED
            res.qoi[r] = np.nan
            for name in res.series:
                res.series[name][r] = np.nan
            res.error[r] = short_traceback(exc)
    res.modules = _loaded_modules(job.model_key)
    return res


def kill_worker_process(dask_worker) -> int:
    """Runs in the nanny: SIGKILL its worker process (the nanny then starts a new one)."""
    import signal

    pid = dask_worker.pid  # Nanny.pid: the worker process
    os.kill(pid, signal.SIGKILL)
    return pid


def restart_worker(client, worker: str) -> None:
    """Stop a worker stuck in a realisation: kill its process through its nanny (fast,
    :func:`kill_worker_process`), or ask the scheduler to restart it."""
    try:
        client.run(kill_worker_process, workers=[worker], nanny=True)
    except Exception:
        client.restart_workers([worker], timeout=60, raise_for_error=True)
