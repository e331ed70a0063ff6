"""Run a study on Dask distributed and fill its store.

The driver (this process) generates the inputs, creates or reopens the store, submits
realisations in batches with a bounded number of tasks in flight (``as_completed``), and
is the only writer of the store. Workers build the model once (a per-process cache keyed
by the study hash) and return results as data: an exception in the model marks that
realisation failed with its message; a task lost with a dead worker is resubmitted
(bounded), then recorded as failed.
"""

from __future__ import annotations

import collections
import inspect
import json
import math
import os
import platform
import sys
import time
import traceback
import uuid
import warnings
from contextlib import contextmanager
from pathlib import Path
from typing import Any, Callable

import numpy as np

from .sampling import generate, realisation_rng
from .spec import Study
from .stopping import check, default_max_samples, next_total
from .store import _fmt_check
from .store import FAILED, OK, PENDING, StoreInfo, StoreWriter, create_store, extend_store, open_existing

__all__ = ["run", "run_batch", "ModelFactory"]

#: seconds a task should last (several realisations of a fast model are grouped)
TASK_TARGET_SECONDS = 0.25
MAX_BATCH = 1024
#: seconds without a scheduler connection before the run stops (results so far are kept)
SCHEDULER_LOST_SECONDS = 60.0
#: how long to try to reach a --scheduler address
CONNECT_TIMEOUT = "30s"
_BUILD_ERROR = "model build failed"


# ------------------------------------------------------------------ models on workers
class ModelFactory:
    """Picklable recipe for the model, built once per worker process.

    * drillstring (``Study.model is None``): ``DrillstringModel(Parameters.preset(preset,
      **base), **simulation)``, called as ``model(values, rng=rng)`` with the random inputs;
    * a class: ``cls(**simulation)`` once per worker, the instance called with
      ``{**base, **random_values}``;
    * a function: called with ``{**base, **random_values}``.
    ``rng`` is passed when the callable accepts a keyword ``rng``.
    """

    def __init__(self, study: Study):
        self.kind = "drillstring" if study.model is None else ("class" if inspect.isclass(study.model) else "function")
        self.model = study.model
        self.preset = study.preset
        self.base = dict(study.base)
        self.simulation = dict(study.simulation)

    def build(self):
        if self.kind == "drillstring":
            from uqdrill.model import DrillstringModel
            from uqdrill.params import Parameters

            return DrillstringModel(Parameters.preset(self.preset, **self.base), **self.simulation), {}
        if self.kind == "class":
            return self.model(**self.simulation), self.base
        return self.model, self.base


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


_MODELS: "collections.OrderedDict[str, tuple[Any, dict, bool]]" = collections.OrderedDict()
_MODEL_CACHE_SIZE = 4
BUILD_COUNT = collections.Counter()  # per study hash, in this process (tests, diagnostics)


def _get_model(key: str, blob: bytes):
    entry = _MODELS.get(key)
    if entry is None:
        import cloudpickle

        factory = cloudpickle.loads(blob)
        model, base = factory.build()
        entry = (model, base, _accepts_rng(model))
        _MODELS[key] = entry
        BUILD_COUNT[key] += 1
        while len(_MODELS) > _MODEL_CACHE_SIZE:
            _MODELS.popitem(last=False)
    else:
        _MODELS.move_to_end(key)
    return entry


def _worker_name() -> str:
    try:
        from distributed import get_worker

        return str(get_worker().address)
    except Exception:
        return f"local:{platform.node()}:{os.getpid()}"


def _short_traceback(exc: BaseException, limit: int = 2000) -> str:
    head = f"{type(exc).__name__}: {exc}"
    tb = "".join(traceback.format_exception(type(exc), exc, exc.__traceback__, limit=-4))
    text = head + "\n" + tb
    return text if len(text) <= limit else text[: limit - 20] + "\n... (truncated)"


def run_batch(key: str, blob: bytes, seed: int, indices: np.ndarray, values: np.ndarray,
              input_names: tuple[str, ...], qoi_names: tuple[str, ...],
              series_lengths: dict[str, int], start_topic: str | None = None) -> dict[str, Any]:
    """Run realisations ``indices`` (inputs ``values``) on this worker; never raises for model errors.

    With ``start_topic`` the start of each model call is logged as a Dask event (index,
    worker address), which the driver uses to enforce a time limit."""
    k = len(indices)
    worker = _worker_name()
    t_build = time.perf_counter()
    try:
        model, base, use_rng = _get_model(key, blob)
    except Exception as exc:  # the model cannot be built: not a realisation failure
        return {"build_error": f"{_BUILD_ERROR} on {worker}: {_short_traceback(exc)}", "worker": worker}
    build_time = time.perf_counter() - t_build
    status = np.full(k, OK, dtype=np.int8)
    qoi = np.full((k, len(qoi_names)), np.nan)
    series = {name: np.full((k, m), np.nan) for name, m in series_lengths.items()}
    errors = [""] * k
    wall = np.full(k, np.nan)
    for r in range(k):
        i = int(indices[r])
        vals = dict(base)
        vals.update({name: float(values[r, j]) for j, name in enumerate(input_names)})
        if start_topic:
            _log_start(start_topic, i, worker)
        t0 = time.perf_counter()
        try:
            out = model(vals, rng=realisation_rng(seed, i)) if use_rng else model(vals)
            wall[r] = time.perf_counter() - t0
            if not hasattr(out, "get"):
                raise TypeError(f"the model returned {type(out).__name__}, expected a dict of quantities")
            for j, name in enumerate(qoi_names):
                if name not in out:
                    raise KeyError(f"the model output has no quantity {name!r} (it has: {', '.join(map(str, out))})")
                v = np.asarray(out[name], dtype=float)
                if v.size != 1:
                    raise ValueError(f"quantity {name!r} must be a scalar, got shape {v.shape}")
                qoi[r, j] = float(v.reshape(()))
            for name, m in series_lengths.items():
                if name not in out:
                    raise KeyError(f"the model output has no series {name!r} (it has: {', '.join(map(str, out))})")
                v = np.asarray(out[name], dtype=float)
                if v.shape != (m,):
                    raise ValueError(f"series {name!r} must be 1-d of length {m} (its grid), got shape {v.shape}")
                series[name][r] = v
        except Exception as exc:
            if not np.isfinite(wall[r]):
                wall[r] = time.perf_counter() - t0
            status[r] = FAILED
            qoi[r] = np.nan
            for name in series:
                series[name][r] = np.nan
            errors[r] = _short_traceback(exc)
    return {"index": np.asarray(indices, dtype=np.int64), "status": status, "qoi": qoi, "series": series,
            "error": errors, "wall_time": wall, "worker": worker, "build_time": build_time}


def _kill_worker_process(dask_worker) -> int:
    """Runs in the nanny: SIGKILL its worker process (the nanny then starts a new one)."""
    import signal

    pid = dask_worker.pid  # Nanny.pid: the worker process
    os.kill(pid, signal.SIGKILL)
    return pid


def _kill_worker(client, worker: str) -> None:
    """Stop a worker stuck in a realisation: kill its process through its nanny (fast), or
    ask the scheduler to restart it."""
    try:
        client.run(_kill_worker_process, workers=[worker], nanny=True)
    except Exception:
        client.restart_workers([worker], timeout=60, raise_for_error=True)


def _log_start(topic: str, index: int, worker: str) -> None:
    try:
        from distributed import get_worker

        get_worker().log_event(topic, [int(index), worker])
    except Exception:  # not on a worker (synchronous): no time limit
        pass


# ------------------------------------------------------------------ clients
@contextmanager
def _client(scheduler, cluster, workers, study_file):
    """Yield (client or None for synchronous, description, close_note)."""
    if scheduler is not None and (cluster is not None or workers is not None):
        raise ValueError("give either scheduler=ADDRESS, or cluster=PROFILE and/or workers=N, not both")
    if scheduler == "synchronous":
        yield None, "synchronous (in this process)"
        return
    from distributed import Client

    if scheduler is not None and not isinstance(scheduler, str):
        yield scheduler, f"client {getattr(scheduler, 'scheduler', None) and scheduler.scheduler.address}"
        return
    from .cluster import cluster_from_profile, find_profile, load_profile, local_cluster

    cl = None
    address = scheduler
    desc = f"scheduler {scheduler}" if scheduler else None
    if scheduler is None:
        if cluster is not None:
            profile = load_profile(find_profile(cluster, study_file))
            cl, address = cluster_from_profile(profile, workers)
            desc = f"cluster profile {profile['_path']} ({profile['type']})"
        else:
            cl = local_cluster(n_workers=workers)
            desc = f"LocalCluster ({len(cl.workers)} worker processes x 1 thread, 127.0.0.1)"
    try:
        client = Client(cl) if cl is not None else Client(address, timeout=CONNECT_TIMEOUT)
    except OSError as exc:
        if cl is not None:
            cl.close()
        raise ValueError(f"cannot connect to the Dask scheduler {address!r}: {exc}") from None
    try:
        yield client, desc
    finally:
        try:
            client.close(timeout=10)
        except Exception:
            pass
        if cl is not None:
            try:
                cl.close(timeout=20)
            except Exception:
                pass


# ------------------------------------------------------------------ the driver loop
class _Progress:
    def __init__(self, mode, total: int, name: str, echo: Callable[[str], None]):
        self.mode = mode
        self.echo = echo
        self.total = total
        self.bar = None
        self.t0 = time.monotonic()
        self.last_log = self.t0
        self.done = self.ok = self.failed = 0
        if mode is True and total:
            from tqdm.auto import tqdm

            self.bar = tqdm(total=total, desc=name, unit="real", file=sys.stderr, dynamic_ncols=True,
                            smoothing=0.05)

    def update(self, ok: int, failed: int, force: bool = False) -> None:
        k = ok + failed
        self.done += k
        self.ok += ok
        self.failed += failed
        if self.bar is not None:
            if k:
                self.bar.update(k)
                self.bar.set_postfix(ok=self.ok, failed=self.failed, refresh=False)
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


class _Driver:
    def __init__(self, study: Study, info: StoreInfo, client, *, batch_size, flush_interval, max_attempts,
                 retries, progress, echo, max_in_flight, time_limit=None):
        import cloudpickle

        self.study = study
        self.info = info
        self.client = client
        self.writer = StoreWriter(info)
        self.key = study.hash
        self.blob = cloudpickle.dumps(ModelFactory(study))
        self.seed = study.seed
        self.input_names = tuple(study.input_names)
        self.qoi_names = tuple(info.qoi_names)
        # the store's layout is the reference (created by this study, maybe by an older model)
        self.series_lengths = {k: int(info.group[k].shape[1]) for k in info.series_names}
        self.fixed_batch = batch_size
        self.flush_interval = flush_interval
        self.max_attempts = max_attempts
        self.retries = retries
        self.progress_mode = progress
        self.echo = echo
        self.max_in_flight = max_in_flight
        self.mean_wall: float | None = None
        self.n_ok = self.n_failed = 0
        self.lost = 0
        self.build_error: str | None = None
        self.token = uuid.uuid4().hex[:8]
        self.time_limit = time_limit
        self.start_topic = f"uqdrill-start-{self.token}" if (time_limit and client is not None) else None
        self._started: dict[int, tuple[float, str]] = {}
        self.timed_out = 0

    # -- batching
    def _nthreads(self) -> int:
        if self.client is None:
            return 1
        now = time.monotonic()
        if now - getattr(self, "_nt_time", -1e9) > 2.0 and self.client.status == "running":
            try:
                self._nt = max(1, sum(self.client.nthreads().values()))
            except Exception:
                self._nt = getattr(self, "_nt", 1)
            self._nt_time = now
        return getattr(self, "_nt", 1)

    def _batch_size(self, remaining: int) -> int:
        if self.start_topic:
            return 1  # a time limit is enforced per task
        if self.fixed_batch:
            return int(self.fixed_batch)
        if self.mean_wall is None:
            return 1
        b = int(TASK_TARGET_SECONDS / max(self.mean_wall, 1e-6))
        # keep every worker busy until the end
        b = min(b, MAX_BATCH, math.ceil(remaining / (2 * self._nthreads())))
        return max(1, b)

    def _inputs(self, idx: np.ndarray) -> np.ndarray:
        return self.values[idx]

    def _handle_result(self, res: dict) -> None:
        if "build_error" in res:
            self.build_error = res["build_error"]
            return
        now = time.time()
        st = res["status"]
        for r, i in enumerate(res["index"]):
            series = {k: v[r] for k, v in res["series"].items()}
            self.writer.record(int(i), int(st[r]), res["qoi"][r], series, res["error"][r],
                               float(res["wall_time"][r]), res["worker"], now)
        ok = int(np.sum(st == OK))
        failed = int(np.sum(st == FAILED))
        self.n_ok += ok
        self.n_failed += failed
        w = res["wall_time"][np.isfinite(res["wall_time"])]
        if w.size:
            m = float(np.mean(w))
            self.mean_wall = m if self.mean_wall is None else 0.7 * self.mean_wall + 0.3 * m
        self.progress.update(ok, failed)

    def _record_lost(self, indices, exc: BaseException, attempts: int) -> None:
        now = time.time()
        msg = (f"worker lost: {type(exc).__name__}: {exc} (the task was lost with its worker {attempts} "
               f"time(s); see distributed.scheduler.allowed-failures)")
        for i in indices:
            self.writer.record(int(i), FAILED, None, None, msg, math.nan, "", now)
        self.n_failed += len(indices)
        self.lost += len(indices)
        self.progress.update(0, len(indices))

    def _maybe_flush(self, force: bool = False) -> None:
        now = time.monotonic()
        if self.writer.dirty and (force or now - self._last_flush >= self.flush_interval):
            self.writer.flush()
            self._last_flush = now

    def execute(self, todo: np.ndarray, values: np.ndarray) -> None:
        """Run realisations ``todo`` (ascending indices; ``values`` are all the store's inputs)."""
        if self.writer.n != self.info.n:  # the store was extended
            self.writer.flush(final=True)
            self.writer = StoreWriter(self.info)
        self.values = values
        self._last_flush = time.monotonic()
        self.progress = _Progress(self.progress_mode, len(todo), self.study.name, self.echo)
        try:
            if self.client is None:
                self._execute_serial(todo)
            else:
                self._execute_dask(todo)
        finally:
            self.writer.flush(final=True)
            self.progress.close()
        if self.build_error:
            raise ValueError(f"study {self.study.name!r}: {self.build_error}")

    def _execute_serial(self, todo: np.ndarray) -> None:
        pos = 0
        while pos < len(todo) and not self.build_error:
            b = self._batch_size(len(todo) - pos)
            idx = todo[pos:pos + b]
            pos += b
            self.writer.add_attempt(idx)
            res = run_batch(self.key, self.blob, self.seed, idx, self._inputs(idx), self.input_names,
                            self.qoi_names, self.series_lengths)
            self._handle_result(res)
            self._maybe_flush()

    def _submit(self, idx: np.ndarray, attempt: int):
        self._n_submitted = getattr(self, "_n_submitted", 0) + 1
        key = f"uqdrill-{self.key[:10]}-{int(idx[0])}-{len(idx)}-a{attempt}-{self.token}-{self._n_submitted}"
        self.writer.add_attempt(idx)
        for i in idx:
            self._started.pop(int(i), None)
        return self.client.submit(run_batch, self.key, self.blob, self.seed, idx, self._inputs(idx),
                                  self.input_names, self.qoi_names, self.series_lengths, self.start_topic,
                                  key=key, pure=False, retries=self.retries)

    def _on_start(self, event) -> None:
        _, msg = event
        self._started[int(msg[0])] = (time.monotonic(), str(msg[1]))

    def _check_time_limits(self, inflight: dict) -> None:
        """Fail realisations running longer than the time limit and restart their workers
        (a running Python/numba call cannot be interrupted otherwise)."""
        now = time.monotonic()
        if now - getattr(self, "_tl_checked", -1e9) < 0.5:
            return
        self._tl_checked = now
        for f, (idx, attempt) in list(inflight.items()):
            st = self._started.get(int(idx[0]))
            if st is None or now - st[0] <= self.time_limit or f.done():
                continue
            i, worker = int(idx[0]), st[1]
            inflight.pop(f, None)
            self._started.pop(i, None)
            try:
                self.client.cancel([f], force=True)
            except Exception:
                pass
            msg = (f"TimeoutError: the realisation ran longer than the time limit of {self.time_limit:g} s "
                   f"on {worker}; the worker was restarted")
            self.writer.record(i, FAILED, None, None, msg, now - st[0], worker, time.time())
            self.n_failed += 1
            self.timed_out += 1
            self.progress.update(0, 1)
            try:
                _kill_worker(self.client, worker)
            except Exception as exc:
                self.echo(f"warning: realisation {i} timed out but its worker {worker} could not be restarted "
                          f"({type(exc).__name__}: {exc}); it may stay busy (time limits need nanny workers)")

    def _check_connection(self) -> None:
        """Raise when the scheduler has been unreachable for SCHEDULER_LOST_SECONDS."""
        now = time.monotonic()
        if now - getattr(self, "_conn_checked", -1e9) < 1.0:
            return
        self._conn_checked = now
        if self.client.status == "running":
            self._lost_since = None
            return
        since = getattr(self, "_lost_since", None)
        if since is None:
            self._lost_since = now
        elif now - since > SCHEDULER_LOST_SECONDS:
            raise ValueError(f"lost the Dask scheduler (client status {self.client.status!r} for "
                             f"{now - since:.0f} s); every finished realisation is in the store, "
                             "continue with --resume")

    def _execute_dask(self, todo: np.ndarray) -> None:
        from distributed import as_completed

        client = self.client
        pos = 0
        retry_queue: collections.deque = collections.deque()  # (idx array, attempt)
        inflight: dict[Any, tuple[np.ndarray, int]] = {}
        ac = as_completed()
        idle = 0.001
        if self.start_topic:
            client.subscribe_topic(self.start_topic, self._on_start)
        try:
            while True:
                limit = self.max_in_flight or max(4, 2 * self._nthreads())
                while not self.build_error and len(inflight) < limit and (retry_queue or pos < len(todo)):
                    if retry_queue:
                        idx, attempt = retry_queue.popleft()
                    else:
                        b = self._batch_size(len(todo) - pos)
                        idx, attempt = todo[pos:pos + b], 1
                        pos += b
                    fut = self._submit(idx, attempt)
                    inflight[fut] = (idx, attempt)
                    ac.add(fut)
                if not inflight:
                    break
                if ac.has_ready():
                    idle = 0.001
                    batch = ac.next_batch(block=False)
                    finished = [f for f in batch if f.status == "finished"]
                    others = [f for f in batch if f.status != "finished"]
                    if finished:
                        try:
                            results = client.gather(finished)
                        except Exception:
                            results = []
                            for f in finished:
                                try:
                                    results.append(f.result())
                                except Exception:
                                    others.append(f)
                        for res in results:
                            self._handle_result(res)
                        for f in finished:
                            if f not in others:
                                inflight.pop(f, None)
                                f.release()
                    for f in others:
                        if f not in inflight:  # already settled (time limit)
                            continue
                        if f.status not in ("error", "cancelled"):
                            # its result was lost with a worker after it finished: the scheduler
                            # recomputes it; wait for it again
                            ac.add(f)
                            continue
                        idx, attempt = inflight.pop(f)
                        try:
                            exc = f.exception(timeout=5)
                        except Exception as e:  # cancelled futures raise here
                            exc = e
                        f.release()
                        if attempt < self.max_attempts:
                            # resubmit one realisation per task: a realisation that kills its
                            # worker cannot take the others of its batch down again
                            for i in idx:
                                retry_queue.append((np.array([i], dtype=np.int64), attempt + 1))
                        else:
                            self._record_lost(idx, exc, attempt)
                    if self.build_error:
                        break
                    self._maybe_flush()
                    if self.start_topic:
                        self._check_time_limits(inflight)
                else:
                    self._maybe_flush()
                    self._check_connection()
                    if self.start_topic:
                        self._check_time_limits(inflight)
                    self.progress.update(0, 0)  # "log" mode: a line every 30 s even while waiting
                    # back off while nothing completes (the driver shares the cores with workers)
                    idle = min(0.05, idle * 1.5)
                    time.sleep(idle)
        finally:
            if self.start_topic and client.status == "running":
                try:
                    client.unsubscribe_topic(self.start_topic)
                except Exception:
                    pass
            if inflight and client.status == "running":
                try:
                    client.cancel(list(inflight), force=True)
                except Exception:
                    pass


# ------------------------------------------------------------------ public entry point
def _default_store(study: Study) -> Path:
    return Path("results") / f"{study.name}.zarr"


def _check_extension_consistent(study: Study, info: StoreInfo) -> None:
    """Regenerate the last stored rows and compare, before extending a stream."""
    n = info.n
    if study.rule == "latin_hypercube" or not study.input_names:
        return
    k = study.n_replicates if study.is_qmc else min(n, 4)
    block = int(info.read("sample_block", slice(n - 1, n))[0])
    again = generate(study, n - k, n, block=block).values
    stored = np.column_stack([info.read(name, slice(n - k, n)) for name in study.input_names])
    if not np.allclose(again, stored, rtol=1e-12, atol=0.0):
        raise ValueError(
            f"store {str(info.path)!r}: the inputs this installation generates for the last stored "
            "realisations differ from the stored ones (another numpy/scipy/chaospy version?); "
            "extending would not continue the same sampling sequence. Start a new store instead")


def _plan(study: Study, path: Path, resume: bool, n_samples: int | None):
    """Everything about the store that can be checked or computed without writing it:
    returns (existing StoreInfo or None, sample to write or None)."""
    if n_samples is not None and (isinstance(n_samples, bool) or not isinstance(n_samples, (int, np.integer))
                                  or n_samples <= 0):
        raise ValueError(f"n_samples = {n_samples!r} must be a positive integer")
    if path.exists():
        if not (path / "zarr.json").exists():
            raise ValueError(f"{str(path)!r} exists but is not a zarr store; choose another --store")
        info = open_existing(path, study)  # refuses a store of another study
        if not resume and n_samples is None:
            raise FileExistsError(
                f"store {str(path)!r} already exists ({info.n} realisations); use --resume to continue it "
                "(add --n-samples N to extend it), or choose another --store")
        target = int(n_samples) if n_samples is not None else max(info.n, study.n_samples)
        if n_samples is not None and target < info.n:
            raise ValueError(f"store {str(path)!r} already has {info.n} realisations; --n-samples can only "
                             f"extend it (got {target})")
        return info, (_extension_sample(study, info, target) if target > info.n else None)
    target = int(n_samples) if n_samples is not None else study.n_samples
    if study.is_qmc and target % study.n_replicates:
        raise ValueError(f"n_samples = {target} must be a multiple of n_replicates = {study.n_replicates}")
    return None, generate(study, 0, target, block=0)


def _extension_sample(study: Study, info: StoreInfo, target: int):
    if study.is_qmc and target % study.n_replicates:
        raise ValueError(f"--n-samples {target} must be a multiple of n_replicates = {study.n_replicates} "
                         f"for the {study.rule!r} rule")
    _check_extension_consistent(study, info)
    block = int(np.max(info.read("sample_block"))) + 1 if info.n else 0
    return generate(study, info.n, target, block=block)


def _write_plan(study: Study, path: Path, info: StoreInfo | None, sample, chunk_size, echo) -> StoreInfo:
    if info is None:
        create_store(path, study, sample, chunk=chunk_size)
        return StoreInfo(path)
    if sample is not None:
        _apply_extension(study, info, sample, echo)
    return info


def _apply_extension(study: Study, info: StoreInfo, sample, echo) -> None:
    n0 = info.n
    extend_store(info, sample)
    if echo:
        echo(f"extended {info.path} from {n0} to {info.n} realisations"
             + (f" (new Latin hypercube block {int(sample.block[0])})" if study.rule == "latin_hypercube" else ""))


def _extend(study: Study, info: StoreInfo, target: int, echo) -> None:
    _apply_extension(study, info, _extension_sample(study, info, target), echo)


def run(study: Study, store: str | os.PathLike | None = None, scheduler=None, cluster: str | None = None,
        workers: int | None = None, resume: bool = False, n_samples: int | None = None,
        progress: bool | str = False, target_rel_error: float | None = None, qoi: str | None = None,
        max_samples: int | None = None, *, batch_size: int | None = None, flush_interval: float = 0.5,
        max_attempts: int = 3, retries: int = 1, retry_failed: bool = False, chunk_size: int | None = None,
        max_in_flight: int | None = None, time_limit: float | None = None,
        echo: Callable[[str], None] | None = None):
    """Run ``study`` into the zarr store ``store`` and return the store as an xarray Dataset.

    Parameters
    ----------
    store
        Store path (default ``results/<study name>.zarr``). An existing store is refused
        unless ``resume`` (or ``n_samples``, to extend it) is given, and a store made by
        another study always is.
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
    batch_size
        Realisations per task (default: adaptive, tasks of ~0.25 s).
    flush_interval
        Seconds between store flushes while results arrive (bounds what a killed driver loses).
    max_attempts
        Submissions of a realisation whose task is lost with its worker before it is failed.
    retries
        Dask ``retries=`` of each task (errors outside the model, which are caught).
    retry_failed
        On resume, run failed realisations again.
    time_limit
        Seconds a realisation may run; a longer one is recorded as failed (TimeoutError) and
        its worker is restarted (needs nanny-managed workers: LocalCluster, `dask worker`
        without --no-nanny, dask-jobqueue). Tasks then hold one realisation each. Not
        enforced with ``scheduler="synchronous"``.
    """
    from uqdrill import __version__

    if not isinstance(study, Study):
        raise TypeError(f"run() needs a uqdrill.study.Study, got {type(study).__name__}")
    study.validate()
    say = echo or (lambda msg: None)
    stopping = target_rel_error is not None
    if stopping:
        if not (isinstance(target_rel_error, (int, float)) and target_rel_error > 0):
            raise ValueError(f"target_rel_error = {target_rel_error!r} must be a positive number")
        if qoi is None:
            raise ValueError("target_rel_error needs qoi=NAME (the quantity whose mean is controlled)")
        if qoi not in study.qoi_names():
            raise ValueError(f"qoi {qoi!r} is not a kept quantity of study {study.name!r}; "
                             f"kept: {', '.join(study.qoi_names())}")
    elif qoi is not None or max_samples is not None:
        raise ValueError("qoi= and max_samples= belong to the stopping rule: give target_rel_error= too")
    if time_limit is not None and not (isinstance(time_limit, (int, float)) and time_limit > 0):
        raise ValueError(f"time_limit = {time_limit!r} must be a positive number of seconds")
    if time_limit is not None and scheduler == "synchronous":
        say("note: time_limit is not enforced with scheduler='synchronous'")
    if workers is not None and (isinstance(workers, bool) or not isinstance(workers, int) or workers <= 0):
        raise ValueError(f"workers = {workers!r} must be a positive integer")
    path = Path(store) if store is not None else _default_store(study)
    # every check before any work: the store is written only once the cluster is up
    info, sample = _plan(study, path, resume, n_samples)
    n_first = sample.stop if sample is not None else info.n
    if stopping and info is not None and qoi not in info.qoi_names:
        raise ValueError(f"qoi {qoi!r} is not in the store {str(path)!r} (it keeps: {', '.join(info.qoi_names)})")
    if stopping:
        max_samples = int(max_samples) if max_samples is not None else default_max_samples(n_first)
        if max_samples < n_first:
            raise ValueError(f"max_samples = {max_samples} is below the {n_first} realisations of the first batch")

    runs = info.json_attr("runs", []) if info is not None else []
    record = {"started": time.strftime("%Y-%m-%dT%H:%M:%S%z"), "started_unix": time.time(),
              "host": platform.node(), "pid": os.getpid(), "uqdrill_version": __version__,
              "scheduler": None, "workers": None, "ended": None, "ended_unix": None, "outcome": None}
    if info is not None and __version__ != info.attrs.get("uqdrill_version"):
        say(f"note: store created by uqdrill {info.attrs.get('uqdrill_version')}, running {__version__}")
    study_file = getattr(study, "_source_file", None)
    outcome = "error"
    t_start = time.monotonic()
    try:
        with _client(scheduler, cluster, workers, study_file) as (client, desc):
            record["scheduler"] = desc
            if client is not None:
                try:
                    record["workers"] = sum(client.nthreads().values())
                except Exception:
                    pass
            else:
                record["workers"] = 1
            info = _write_plan(study, path, info, sample, chunk_size, say)
            runs.append(record)
            info.set_attrs(runs=json.dumps(runs))
            say(f"running {study.name!r} on {desc} into {path}")
            driver = _Driver(study, info, client, batch_size=batch_size, flush_interval=flush_interval,
                             max_attempts=max_attempts, retries=retries, progress=progress, echo=say,
                             max_in_flight=max_in_flight, time_limit=time_limit)
            checks = info.json_attr("stopping", [])
            batch_no = len(checks)
            while True:
                status = info.read("status")
                todo_mask = status == PENDING
                if retry_failed:
                    todo_mask |= status == FAILED
                    retry_failed = False
                todo = np.flatnonzero(todo_mask).astype(np.int64)
                kept = int(np.sum(~todo_mask))
                if todo.size:
                    values = np.column_stack([info.read(k) for k in study.input_names]) if study.input_names \
                        else np.zeros((info.n, 0))
                    if kept:
                        say(f"{kept} realisations already finished, {todo.size} to run")
                    driver.execute(todo, values)
                if not stopping:
                    break
                status = info.read("status")
                c = check(info.read(qoi), status, info.read("replicate"), study.rule, qoi,
                          float(target_rel_error), batch_no)
                batch_no += 1
                checks.append(c.as_dict())
                info.set_attrs(stopping=json.dumps(checks))
                say("stopping rule: " + _fmt_check(c.as_dict()))
                if c.met:
                    break
                nxt = next_total(info.n, n_first, c, study.rule, study.n_replicates, max_samples)
                if nxt <= info.n:
                    say(f"stopping rule: max_samples = {max_samples} reached without meeting the target")
                    break
                _extend(study, info, nxt, say)
        outcome = "complete"
    except KeyboardInterrupt:
        outcome = "interrupted"
        raise
    finally:
        record["ended"] = time.strftime("%Y-%m-%dT%H:%M:%S%z")
        record["ended_unix"] = time.time()
        record["outcome"] = outcome
        record["seconds"] = round(time.monotonic() - t_start, 3)
        try:
            if info is not None and record in runs:
                info.set_attrs(runs=json.dumps(runs))
        except Exception:
            pass
    import xarray as xr

    # lazily indexed numpy arrays (no dask): reading it never needs the closed cluster
    ds = xr.open_zarr(path, consolidated=False, chunks=None)
    n_failed = int((ds["status"] == FAILED).sum())
    if n_failed and not echo:
        warnings.warn(f"study {study.name!r}: {n_failed} of {ds.sizes['realization']} realisations failed "
                      "(status 2; messages in the 'error' variable)", RuntimeWarning, stacklevel=2)
    return ds
