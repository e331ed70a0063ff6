"""Starting a job-queue cluster (dask-jobqueue SLURM / PBS) with errors that name their cause.

:func:`start_jobs` runs between building the cluster and the first use of the store: it submits
the first worker jobs itself (so a batch system that refuses them raises here, not in a log of
dask-jobqueue's event loop), then waits for the first worker to connect while it watches the
jobs (SLURM: ``squeue``). A job that ends without its worker connecting (a worker or nanny that
fails to start) is submitted again, at most :data:`START_ATTEMPTS` times in all; a job that
SLURM keeps pending for a reason that will not go away (an account or partition it refuses)
stops at once. Every failure is a ``ValueError`` of one line naming the profile field or the
cause; the caller closes the cluster, and nothing of the store has been touched yet.

:func:`explain` turns the exceptions of the cluster's constructor and of job submission
(distributed's ``RuntimeError: Cluster failed to start``, dask-jobqueue's ``RuntimeError:
Command exited with non-zero exit code``, a missing ``sbatch``/``qsub``) into such a line.
"""

from __future__ import annotations

import re
import shutil
import subprocess
import time
from pathlib import Path
from typing import Any

__all__ = ["START_ATTEMPTS", "start_jobs", "explain", "need_package"]

#: worker jobs submitted in all before a worker that does not start is an error
START_ATTEMPTS = 3
#: seconds between two looks at the batch system while waiting for the first worker
POLL = 1.0
#: default wait for the first worker (jobs may queue): the profile's watchdog overrides it
FIRST_WORKER_TIMEOUT = 1800.0

_SUBMIT = {"slurm": "sbatch", "pbs": "qsub"}
_SYSTEM = {"slurm": "SLURM", "pbs": "PBS"}
# pending reasons of SLURM that no amount of waiting resolves: (pattern, profile field)
_SLURM_HOPELESS = [
    (re.compile(r"account", re.I), "account"),
    (re.compile(r"partition(config|_?down|_?inactive|nodelimit|timelimit)|partition", re.I), "queue"),
    (re.compile(r"qos", re.I), "job_extra_directives (QOS)"),
    (re.compile(r"ReqNodeNotAvail|BadConstraints|Licenses", re.I), "job_extra_directives"),
]
_SUBMIT_FIELDS = [  # words of a refused submission -> the profile field to look at
    (re.compile(r"account|allocation", re.I), "account"),
    (re.compile(r"partition|queue", re.I), "queue"),
    (re.compile(r"memory|mem\b|--mem", re.I), "memory"),
    (re.compile(r"time limit|walltime|wall time", re.I), "walltime"),
    (re.compile(r"cpu|core|ncpus|processor", re.I), "cores"),
]


def need_package(module: str, kind: str, extra: str = "cluster"):
    """The optional package ``module`` a profile of type ``kind`` needs, imported; a missing one is
    a line naming the extra that installs it."""
    import importlib
    import warnings

    try:
        with warnings.catch_warnings():  # asyncssh's import warns about DSA keys (cryptography)
            warnings.simplefilter("ignore")
            return importlib.import_module(module)
    except ImportError as exc:
        raise ValueError(f"the {kind} cluster profile needs the package {module.split('.')[0]!r} "
                         f"({exc}); install it with: pip install 'uqdrill[{extra}]'") from None


def _where(profile: dict[str, Any]) -> str:
    return f"cluster profile {profile['_path']!r}"


def _field(profile: dict[str, Any], name: str) -> str:
    v = (profile.get("cluster") or {}).get(name)
    return f"cluster.{name} = {v!r}" if name in (profile.get("cluster") or {}) else f"cluster.{name}"


def _stderr_of(msg: str) -> str:
    """The batch command's error from dask-jobqueue's "Command exited with non-zero exit code" text."""
    if "stderr:" in msg:
        msg = msg.split("stderr:", 1)[1]
    lines = [ln.strip() for ln in msg.splitlines() if ln.strip()]
    # sbatch prints "sbatch: error: <what>" then "Batch job submission failed: <why>": keep both
    errs = [ln for ln in lines if "error" in ln.lower()] or lines
    return "; ".join(errs[-2:]) if errs else msg.strip()


def explain(profile: dict[str, Any], exc: BaseException) -> str:
    """One line naming the profile field or the cause of a cluster that did not start."""
    kind = profile["type"]
    where = _where(profile)
    chain = []
    e: BaseException | None = exc
    while e is not None and e not in chain:
        chain.append(e)
        e = e.__cause__ or e.__context__
    for e in chain:
        text = str(e)
        if "not a valid network interface" in text:
            valid = re.search(r"Valid network interfaces are: \[(.*)\]", text)
            return (f"{where}: {_field(profile, 'interface')} is not a network interface of this machine"
                    f"{' (it has: ' + valid.group(1).replace(chr(39), '') + ')' if valid else ''}; set it to the "
                    "network the compute nodes share with this machine (`ip -br addr` on a node)")
        if isinstance(e, FileNotFoundError) and kind in _SUBMIT and _SUBMIT[kind] in text + str(e.filename):
            return (f"{where}: the {_SYSTEM[kind]} command {_SUBMIT[kind]!r} was not found: no {_SYSTEM[kind]} "
                    f"on this machine (type: {kind}); run the driver where {_SUBMIT[kind]} works")
        if "Command exited with non-zero exit code" in text:
            err = _stderr_of(text)
            field = next((f for rx, f in _SUBMIT_FIELDS if rx.search(err)), None)
            look = f" (check {_field(profile, field)})" if field else ""
            return f"{where}: {_SYSTEM.get(kind, kind)} refused the worker job{look}: {err}"
        if kind == "ssh" and isinstance(e, OSError):  # socket.gaierror, ConnectionRefusedError, asyncssh errors
            return (f"{where}: cannot log in by SSH to {_field(profile, 'hosts')}: {type(e).__name__}: "
                    f"{' '.join(text.split())} (the hosts' names, `ssh HOST` without a password, "
                    "~/.ssh/known_hosts)")
        if isinstance(e, TypeError) and "unexpected keyword" in text:
            kw = re.search(r"'(\w+)'", text)
            return (f"{where}: {('cluster.' + kw.group(1)) if kw else 'a cluster keyword'} is not a keyword of "
                    f"the {kind} cluster: {text}")
    root = chain[-1]
    return f"{where}: the {kind} cluster did not start: {type(root).__name__}: {' '.join(str(root).split())}"


def _squeue(job_ids: list[str]) -> dict[str, tuple[str, str]]:
    """State and reason of the given SLURM jobs still known to squeue (finished ones drop out)."""
    if not job_ids:
        return {}
    try:
        out = subprocess.run(["squeue", "-h", "-o", "%i|%T|%r", "-j", ",".join(job_ids)], capture_output=True,
                             text=True, timeout=30)
    except (OSError, subprocess.TimeoutExpired):
        return {j: ("UNKNOWN", "") for j in job_ids}
    if out.returncode != 0:  # "Invalid job id specified" once every listed job is gone
        return {} if "Invalid job id" in out.stderr else {j: ("UNKNOWN", "") for j in job_ids}
    states = {}
    for line in out.stdout.splitlines():
        parts = line.strip().split("|", 2)
        if len(parts) == 3:
            states[parts[0]] = (parts[1], parts[2])
    return states


_ENDED = {"COMPLETED", "FAILED", "CANCELLED", "TIMEOUT", "NODE_FAIL", "OUT_OF_MEMORY", "BOOT_FAIL", "DEADLINE",
          "PREEMPTED", "SPECIAL_EXIT", "REVOKED"}


def _job_log_tail(job, job_id: str, cwd: Path) -> str:
    """The last meaningful line a worker job wrote (its .err file, else SLURM's slurm-ID.out)."""
    cands = []
    logdir = getattr(job, "log_directory", None)
    if logdir:
        base = Path(logdir) / f"{getattr(job, 'job_name', None) or 'worker'}-{job_id}"
        cands += [base.with_suffix(".err"), base.with_suffix(".out")]
    cands.append(cwd / f"slurm-{job_id}.out")
    for p in cands:
        try:
            lines = [ln.strip() for ln in p.read_text(errors="replace").splitlines() if ln.strip()]
        except OSError:
            continue
        errs = [ln for ln in lines if re.search(r"error|exception|no such|not found|failed|denied", ln, re.I)]
        pick = errs or lines
        if pick:
            return pick[-1][:300]
    return "(the job wrote no log)"


def _connected(cluster) -> set[str]:
    return {str(w.get("name")) for w in cluster.scheduler_info.get("workers", {}).values()}


def _has_worker(name: str, connected: set[str]) -> bool:
    return name in connected or any(c.startswith(f"{name}-") for c in connected)


def start_jobs(cluster, profile: dict[str, Any], n_jobs: int, timeout: float | None = None) -> None:
    """Submit ``n_jobs`` worker jobs and wait until one worker is connected; ValueError naming the cause."""
    kind = profile["type"]
    where = _where(profile)
    if kind in _SUBMIT and shutil.which(_SUBMIT[kind]) is None:
        raise ValueError(f"{where}: the {_SYSTEM[kind]} command {_SUBMIT[kind]!r} was not found: no "
                         f"{_SYSTEM[kind]} on this machine (type: {kind}); run the driver where {_SUBMIT[kind]} works")
    timeout = FIRST_WORKER_TIMEOUT if not timeout else float(timeout)
    # SpecCluster API: the specs to run, then one synchronous correction, so that a submission
    # error (sbatch/qsub) raises here instead of in the cluster's event loop
    while len(cluster.worker_spec) < n_jobs:
        cluster.worker_spec.update(cluster.new_worker_spec())
    try:
        cluster.sync(cluster._correct_state)
    except Exception as exc:
        raise ValueError(explain(profile, exc)) from None
    cwd = Path.cwd()
    failed: list[str] = []
    t0 = time.monotonic()
    while True:
        connected = _connected(cluster)
        if connected:
            return
        jobs = {name: job for name, job in list(cluster.workers.items()) if getattr(job, "job_id", None)}
        if kind == "slurm":
            states = _squeue([j.job_id for j in jobs.values()])
            for name, job in jobs.items():
                state, reason = states.get(job.job_id, ("ENDED", ""))
                if state == "PENDING":
                    for rx, field in _SLURM_HOPELESS:
                        if rx.search(reason) and not re.search(r"^(Resources|Priority|None)$", reason):
                            raise ValueError(f"{where}: SLURM keeps the worker job {job.job_id} pending: {reason} "
                                             f"(check {_field(profile, field.split()[0])})")
                if (state in _ENDED or state == "ENDED") and not _has_worker(str(name), _connected(cluster)):
                    failed.append(f"job {job.job_id}: {_job_log_tail(job, job.job_id, cwd)}")
                    if len(failed) >= START_ATTEMPTS:
                        raise ValueError(f"{where}: the worker did not start in {len(failed)} worker jobs (check "
                                         "cluster.python, job_script_prologue, worker_extra_args); last, "
                                         f"{failed[-1]}")
                    # submit it again: the spec is kept, the ended job is dropped
                    cluster.workers.pop(name, None)
                    try:
                        cluster.sync(cluster._correct_state)
                    except Exception as exc:
                        raise ValueError(explain(profile, exc)) from None
        if time.monotonic() - t0 > timeout:
            pending = ""
            if kind == "slurm":
                st = _squeue([j.job_id for j in jobs.values()])
                pending = "; ".join(f"job {j}: {s} ({r})" for j, (s, r) in st.items())
            raise ValueError(f"{where}: no worker connected within {timeout:.0f} s (the profile's watchdog)"
                             f"{': ' + pending if pending else ''}")
        time.sleep(POLL)
