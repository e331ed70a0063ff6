"""Dask clusters for the runner: the default LocalCluster, cluster profiles, the client.

:func:`connect` gives the runner its client: none (``scheduler="synchronous"``), a given
``distributed.Client``, a running scheduler's address, a cluster profile or, by default, a
LocalCluster sized to the machine; it closes what it started.

A profile is a YAML file (``environments/<name>.yaml``) with a ``type`` and the keyword
arguments of the cluster class::

    type: local | slurm | pbs | ssh | scheduler
    cluster: {...}      # kwargs of LocalCluster / SLURMCluster / PBSCluster / SSHCluster
    scale: {...}        # optional: kwargs of cluster.scale(...), e.g. {jobs: 4}
    adapt: {...}        # optional: kwargs of cluster.adapt(...), e.g. {minimum_jobs: 1, maximum_jobs: 20}
    address: tcp://...  # type scheduler only: connect to a running scheduler
    watchdog: 1800      # optional: seconds without progress before a run stops (job queues wait)

What each shipped profile exposes on the network, and how to lock it down (TLS with
``distributed.security.Security``, the cluster's interface, ssh host keys): docs/cluster.md.

dask-jobqueue (SLURM, PBS) and asyncssh (SSH) are imported only when a profile needs them.
"""

from __future__ import annotations

import contextlib
import logging
import os
import signal
import threading
from pathlib import Path
from typing import Any

from .options import check_option

__all__ = ["machine_workers", "local_cluster", "find_profile", "load_profile", "cluster_from_profile", "connect",
           "PROFILE_TYPES", "CONNECT_TIMEOUT", "LOCAL_HTTP_ROUTES", "PROBE_SECONDS", "probe_scheduler"]

PROFILE_TYPES = ("local", "slurm", "pbs", "ssh", "scheduler")
#: the HTTP routes of the local cluster's scheduler (docs/cluster.md, "What listens where")
LOCAL_HTTP_ROUTES = ("distributed.http.health", "distributed.http.scheduler.prometheus")
#: how long to try to reach a --scheduler address
CONNECT_TIMEOUT = "30s"
#: seconds a server reached at a --scheduler address has to answer like a Dask scheduler (its
#: handshake is sent at once, unasked)
PROBE_SECONDS = 10.0


def machine_workers() -> int:
    """Worker processes for the default LocalCluster: one per usable core."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except (AttributeError, OSError):  # pragma: no cover - non-Linux
        return max(1, os.cpu_count() or 1)


def local_cluster(n_workers: int | None = None, **overrides: Any):
    """A LocalCluster sized to the machine: processes, one thread each, bound to 127.0.0.1.

    Its scheduler has ``allowed_failures=0``: a task whose worker dies is handed back to the
    driver at once, which runs its realisations again alone and charges the death only to the
    realisation that was running (:mod:`uqdrill.study.driver`). A nanny whose worker died is
    kept (it restarts the worker), see :func:`_keeping_nannies`."""
    LocalCluster = _keeping_nannies()

    kwargs: dict[str, Any] = dict(
        n_workers=n_workers or machine_workers(),
        threads_per_worker=1,
        processes=True,
        host="127.0.0.1",
        dashboard_address="127.0.0.1:0",
        silence_logs=logging.ERROR,
    )
    scheduler_kwargs = {"allowed_failures": 0, **(overrides.pop("scheduler_kwargs", None) or {})}
    kwargs.update(overrides)
    kwargs["scheduler_kwargs"] = scheduler_kwargs
    if kwargs.get("memory_limit") is None:
        kwargs.pop("memory_limit", None)
    # Worker processes inherit an ignored SIGINT, so Ctrl-C in a terminal (sent to the whole
    # foreground process group) reaches only the driver, which stops them cleanly.
    import dask

    # the scheduler's HTTP server (127.0.0.1) serves the health check and the Prometheus metrics
    # only: not distributed's info pages (worker logs, call stacks), JSON API, proxy, statics
    with _sigint_ignored(), dask.config.set({"distributed.scheduler.http.routes": list(LOCAL_HTTP_ROUTES)}):
        return LocalCluster(**kwargs)


def _keeping_nannies():
    """LocalCluster, except that a nanny whose worker died is never closed.

    distributed's SpecCluster closes a worker's nanny for good when the worker is not back
    within ``distributed.deploy.lost-worker-timeout`` (15 s) of its death: with a model that
    crashes its worker often, a restarting worker is sometimes down at that moment, and the
    cluster ends up with no worker at all (the "all nannies gone" hang). On one machine the
    nanny restarts its worker itself, so uqdrill's local cluster keeps it."""
    from distributed import LocalCluster
    from distributed.deploy.cluster import Cluster

    class KeepingLocalCluster(LocalCluster):
        def _update_worker_status(self, op, msg):
            if op == "remove":
                Cluster._update_worker_status(self, op, msg)  # no timer that closes the nanny
                return
            super()._update_worker_status(op, msg)

    return KeepingLocalCluster


@contextlib.contextmanager
def _sigint_ignored():
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    old = signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, old)


def _search_dirs(study_file: str | None) -> list[Path]:
    dirs = [Path.cwd() / "environments"]
    if study_file:
        p = Path(study_file).resolve().parent
        dirs += [p / "environments", p.parent / "environments"]
    import uqdrill

    dirs.append(Path(uqdrill.__file__).resolve().parent.parent / "environments")
    out: list[Path] = []
    for d in dirs:
        if d not in out:
            out.append(d)
    return out


def find_profile(profile: str, study_file: str | None = None) -> Path:
    """A profile path: an existing file, or ``<name>.yaml`` in an environments/ folder
    (current directory, next to the study file or its parent, the uqdrill source tree)."""
    p = Path(profile)
    if p.suffix in (".yaml", ".yml") and p.is_file():
        return p
    if p.is_file():
        return p
    name = p.name if p.suffix in (".yaml", ".yml") else f"{profile}.yaml"
    tried = []
    for d in _search_dirs(study_file):
        cand = d / name
        tried.append(str(cand))
        if cand.is_file():
            return cand
    raise FileNotFoundError(f"cluster profile {profile!r} not found; looked for: {', '.join(tried)}")


#: the optional package of a profile type (the extra uqdrill[cluster])
_OPTIONAL_PACKAGE = {"slurm": "dask_jobqueue", "pbs": "dask_jobqueue", "ssh": "asyncssh"}


def load_profile(path: str | Path) -> dict[str, Any]:
    """The cluster profile at ``path``, checked before any work: its keys and types, a scheduler's
    address, a local profile's keywords (LocalCluster's and its workers'), an ssh profile's hosts, the
    optional package a job-queue or ssh profile needs."""
    import yaml

    path = Path(path)
    try:
        data = yaml.safe_load(path.read_text()) or {}
    except yaml.YAMLError as exc:
        raise ValueError(f"cluster profile {str(path)!r}: invalid YAML: {exc}") from None
    if not isinstance(data, dict):
        raise ValueError(f"cluster profile {str(path)!r}: expected a mapping at the top level")
    kind = data.get("type")
    if kind not in PROFILE_TYPES:
        raise ValueError(f"cluster profile {str(path)!r}: type {kind!r} is not one of {', '.join(PROFILE_TYPES)}")
    unknown = set(data) - {"type", "cluster", "scale", "adapt", "address", "description", "watchdog"}
    if unknown:
        raise ValueError(f"cluster profile {str(path)!r}: unknown key(s) {sorted(unknown)}; "
                         "use type, cluster, scale, adapt, address, description, watchdog")
    try:
        check_option("watchdog", data.get("watchdog"))
    except ValueError as exc:
        raise ValueError(f"cluster profile {str(path)!r}: {exc}") from None
    for key in ("cluster", "scale", "adapt"):
        if data.get(key) is not None and not isinstance(data[key], dict):
            raise ValueError(f"cluster profile {str(path)!r}: {key!r} must be a mapping")
    if kind == "scheduler" and not data.get("address"):
        raise ValueError(f"cluster profile {str(path)!r}: type scheduler needs an address (tcp://HOST:PORT)")
    # what the cluster's own constructor would refuse only once started (after the store plan)
    kwargs = data.get("cluster") or {}
    if kind == "local":
        _check_local_keywords(kwargs, str(path))
    if kind == "ssh" and not kwargs.get("hosts"):
        raise ValueError(f"cluster profile {str(path)!r}: an ssh profile needs cluster.hosts "
                         "(first host runs the scheduler)")
    if kind in _OPTIONAL_PACKAGE:  # the optional package the cluster needs, after the file's own mistakes
        from .jobqueue import need_package

        need_package(_OPTIONAL_PACKAGE[kind], kind)
    data["_path"] = str(path)
    return data


def _check_local_keywords(kwargs: dict[str, Any], path: str) -> None:
    """Keywords of a local profile: LocalCluster's, or the worker/nanny options it passes on."""
    import inspect

    from distributed import LocalCluster, Nanny, Worker

    from .inputs import suggest

    known: set[str] = set()
    for fn in (LocalCluster.__init__, Nanny.__init__, Worker.__init__):
        known |= {p.name for p in inspect.signature(fn).parameters.values()
                  if p.kind in (p.POSITIONAL_OR_KEYWORD, p.KEYWORD_ONLY)}
    for k in kwargs:
        if k not in known:
            raise ValueError(f"cluster profile {path!r}: {k!r} is not a keyword of distributed.LocalCluster "
                             f"(nor of its workers){suggest(k, sorted(known))}")
    for k in ("n_workers", "threads_per_worker"):
        v = kwargs.get(k)
        if v is not None and not (k == "n_workers" and v == "auto") and (
                isinstance(v, bool) or not isinstance(v, int) or v < 1):
            raise ValueError(f"cluster profile {path!r}: cluster.{k} = {v!r} must be an integer >= 1"
                             + (" or auto (one per usable core)" if k == "n_workers" else " (or left out)"))
    mem = kwargs.get("memory_limit")
    if mem is not None and mem != "auto":
        from dask.utils import parse_bytes

        try:
            ok = not isinstance(mem, bool) and parse_bytes(mem) >= 0
        except (ValueError, TypeError):
            ok = False
        if not ok:
            raise ValueError(f"cluster profile {path!r}: cluster.memory_limit = {mem!r} must be a size per worker "
                             "(bytes, or '4GiB', '500MB'), 0 for no limit, or 'auto'")


def cluster_from_profile(profile: dict[str, Any], workers: int | None = None):
    """Build the cluster a profile describes; returns (cluster or None, scheduler address or None)."""
    kind = profile["type"]
    kwargs = dict(profile.get("cluster") or {})
    if kind == "scheduler":
        return None, profile["address"]
    if kind == "local":
        n = kwargs.pop("n_workers", None)  # its keywords checked by load_profile
        try:
            return local_cluster(n_workers=workers or (None if n == "auto" else n), **kwargs), None
        except (TypeError, RuntimeError) as exc:
            cause = exc.__cause__ or exc
            raise ValueError(f"cluster profile {profile['_path']!r}: the LocalCluster did not start: "
                             f"{type(cause).__name__}: {cause}") from None
    if kind in ("slurm", "pbs"):
        from .jobqueue import explain, need_package, start_jobs

        jq = need_package("dask_jobqueue", kind)
        cls = jq.SLURMCluster if kind == "slurm" else jq.PBSCluster
        shared = kwargs.get("shared_temp_directory")
        if shared:  # where the workers' temporary TLS credentials go: yours only
            Path(os.path.expandvars(os.path.expanduser(str(shared)))).mkdir(mode=0o700, parents=True, exist_ok=True)
        # as on the local cluster: a task whose worker died comes back to the driver at once
        kwargs["scheduler_options"] = {"allowed_failures": 0, **(kwargs.get("scheduler_options") or {})}
        try:
            cluster = cls(**kwargs)
        except Exception as exc:  # distributed wraps the cause in RuntimeError("Cluster failed to start")
            raise ValueError(explain(profile, exc)) from None
        # the first jobs are submitted and the first worker awaited here, before the store is used:
        # a refused job, a wrong account or partition, a worker that cannot start is one named error
        if workers:
            n_jobs = -(-workers // cluster._dummy_job.worker_processes)
        elif profile.get("adapt"):
            n_jobs = max(1, int(profile["adapt"].get("minimum_jobs") or 0))
        elif profile.get("scale"):
            sc = profile["scale"]
            n_jobs = max(1, int(sc.get("jobs") or 0), -(-int(sc.get("n") or 0) // cluster._dummy_job.worker_processes))
        else:
            n_jobs = 1
        try:
            start_jobs(cluster, profile, n_jobs, timeout=profile.get("watchdog"))
        except BaseException:
            _close_failed(cluster)
            raise
    elif kind == "ssh":
        from .jobqueue import explain, need_package

        need_package("asyncssh", kind)
        from distributed import SSHCluster

        try:
            cluster = SSHCluster(**kwargs)
        except Exception as exc:  # TypeError, OSError, RuntimeError("Cluster failed to start")
            raise ValueError(explain(profile, exc)) from None
    else:  # pragma: no cover
        raise ValueError(kind)
    if workers:
        cluster.scale(n=workers)
    elif profile.get("adapt"):
        cluster.adapt(**profile["adapt"])
    elif profile.get("scale"):
        cluster.scale(**profile["scale"])
    return cluster, None


def _recv(sock, n: int, deadline: float) -> bytes:
    import time

    data = b""
    while len(data) < n:
        left = deadline - time.monotonic()
        if left <= 0:
            break
        sock.settimeout(left)
        try:
            chunk = sock.recv(n - len(data))
        except (TimeoutError, OSError):
            break
        if not chunk:
            break
        data += chunk
    return data


def _what_answered(data: bytes) -> str:
    text = data.decode("latin-1")
    if text.startswith("HTTP/"):
        lines = text.split("\r\n")
        server = next((ln.split(":", 1)[1].strip() for ln in lines if ln.lower().startswith("server:")), "")
        return (f"an HTTP server ({lines[0].strip()[:60]}" + (f", Server: {server[:60]}" if server else "")
                + "), e.g. a dashboard: the scheduler's own port is usually 8786")
    shown = "".join(c if 32 <= ord(c) < 127 else "." for c in text[:40])
    return f"something that sent {len(data)} byte(s) {shown!r} (not the Dask protocol)"


def probe_scheduler(address: str, seconds: float = PROBE_SECONDS) -> None:
    """Check within ``seconds`` that a ``tcp://`` address is a Dask scheduler, before a Client
    waits on it: a Dask comm sends its handshake as soon as it accepts a connection, a frame
    count and lengths first. ValueError naming what answered otherwise (an HTTP server, other
    bytes, silence). Other protocols (tls://, ...) and an unreachable address are left to the Client."""
    import socket
    import struct
    import time

    from distributed.comm.addressing import parse_address, parse_host_port

    try:
        scheme, loc = parse_address(address)
        host, port = parse_host_port(loc)
    except Exception:
        return
    if scheme != "tcp" or not port:
        return
    deadline = time.monotonic() + seconds
    try:
        sock = socket.create_connection((host, int(port)), timeout=seconds)
    except OSError:
        return
    with sock:
        data = _recv(sock, 16, deadline)
        if len(data) == 16:
            total, nframes = struct.unpack("<QQ", data)
            if 1 <= nframes <= 64 and 8 + 8 * nframes <= total < 2**26:
                return
            raise ValueError(f"{address} is not a Dask scheduler: it answered {_what_answered(data)}")
        if data:
            raise ValueError(f"{address} is not a Dask scheduler: it answered {_what_answered(data)}")
        try:  # silent, as a web server is until asked: ask it
            sock.sendall(b"HEAD / HTTP/1.0\r\nHost: " + str(host).encode() + b"\r\n\r\n")
            reply = _recv(sock, 512, time.monotonic() + 3.0)
        except OSError:
            reply = b""
    what = (_what_answered(reply) if reply else
            "nothing (the connection was accepted, then silence or a close)")
    raise ValueError(f"{address} is not a Dask scheduler: within {seconds:g} s it answered {what}")


def _close_failed(cluster) -> None:
    """Close a job-queue cluster whose start failed, cancelling the jobs it submitted."""
    from distributed.core import Status

    for job in list(getattr(cluster, "_created", ())):  # a job whose submission failed never ran
        if job.status == Status.created:
            job.status = Status.failed
    try:
        cluster.close(timeout=20)
    except Exception:  # pragma: no cover - the error that brought us here is the one to show
        pass


@contextlib.contextmanager
def connect(scheduler=None, cluster: str | None = None, workers: int | None = None, study_file: str | None = None,
            profile: dict[str, Any] | None = None):
    """Yield (client or None for synchronous, description); close what was started here. ``profile``: the
    profile ``cluster`` names, when the caller has already loaded it (:func:`load_profile`)."""
    if scheduler is not None and (cluster is not None or workers is not None):
        raise ValueError("give either scheduler=ADDRESS, or cluster=PROFILE and/or workers=N, not both")
    if scheduler == "synchronous":
        yield None, "synchronous (in this process)"
        return
    from distributed import Client

    if scheduler is not None and not isinstance(scheduler, str):
        yield scheduler, f"client {getattr(scheduler, 'scheduler', None) and scheduler.scheduler.address}"
        return
    cl = None
    address = scheduler
    desc = f"scheduler {scheduler}" if scheduler else None
    if scheduler is None:
        if cluster is not None:
            if profile is None:
                profile = load_profile(find_profile(cluster, study_file))
            cl, address = cluster_from_profile(profile, workers)
            desc = f"cluster profile {profile['_path']} ({profile['type']})"
        else:
            cl = local_cluster(n_workers=workers)
            desc = f"LocalCluster ({len(cl.workers)} worker processes x 1 thread, 127.0.0.1)"
    import dask

    # a Client sets itself as dask's default scheduler; a client that cannot close cleanly (its
    # scheduler died) would leave it set, and later dask computations of this process would fail
    before = {k: dask.config.config[k] for k in ("scheduler", "shuffle") if k in dask.config.config}
    if cl is None:
        probe_scheduler(address)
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
        for k in ("scheduler", "shuffle"):
            if k in before:
                dask.config.config[k] = before[k]
            else:
                dask.config.config.pop(k, None)
