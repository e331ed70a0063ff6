"""A fork server for the fault suite: uqdrill is imported once, then every command runs in a
forked child that may SIGKILL itself at a chosen moment (so a kill costs milliseconds, not an
interpreter start).

Protocol: one JSON request per line on stdin, one JSON reply per line on stdout::

    {"argv": ["run", ...], "cwd": DIR, "stdout": FILE, "stderr": FILE,
     "kill": {"phase": "flush", "n": 7, "marker": FILE} | null, "record": FILE | null}
    -> {"exitcode": 0 | 2 | -9 ...}

In the child the hook of :mod:`uqdrill.store.faults` counts the events of each phase: every
zarr write (``zarr.set``, wrapped here), every named point of the writer, the lock and the
driver, and ``model.call`` (the study model calls it: phase ``run``). With ``kill`` the child
SIGKILLs itself at the n-th event of the phase (after writing ``marker``); with ``record``
every event is appended to a file. Flushes happen after every batch of results
(``flush_interval=0``) and chunks hold 16 realisations, so that a small study has many.
"""

from __future__ import annotations

import functools
import json
import os
import signal
import sys
import threading
import traceback


def install(kill: dict | None, record: str | None) -> None:
    import collections

    import zarr.storage._local as local

    import uqdrill.store.writer as writer
    import uqdrill.study.runner as runner
    from uqdrill.store import faults

    runner.run = functools.partial(runner.run, flush_interval=0.0)
    writer.default_chunk_size = lambda *a, **k: 16
    orig_set = local.LocalStore._set

    async def _set(self, key, value, exclusive=False):
        faults.point("zarr.set", key)
        return await orig_set(self, key, value, exclusive=exclusive)

    local.LocalStore._set = _set
    counts: collections.Counter = collections.Counter()
    log = open(record, "a") if record else None

    def hook(name: str, detail: str) -> None:
        ph = "run" if name == "model.call" else faults.current_phase()
        counts[ph] += 1
        if log is not None:
            log.write(json.dumps([ph, counts[ph], name, detail]) + "\n")
            log.flush()
        if kill and ph == kill["phase"] and counts[ph] == kill["n"]:
            with open(kill["marker"], "w") as f:
                json.dump([ph, counts[ph], name, detail], f)
            os.kill(os.getpid(), signal.SIGKILL)

    faults.set_hook(hook)


def _child(req: dict) -> None:
    try:
        os.chdir(req["cwd"])
        os.environ.update(req.get("env") or {})
        for fd, name in ((1, req["stdout"]), (2, req["stderr"])):
            f = os.open(name, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o644)
            os.dup2(f, fd)
            os.close(f)
        sys.stdout = open(1, "w", buffering=1, closefd=False)
        sys.stderr = open(2, "w", buffering=1, closefd=False)
        install(req.get("kill"), req.get("record"))
        from uqdrill.cli import main

        rc = main(req["argv"])
    except SystemExit as exc:
        rc = exc.code if isinstance(exc.code, int) else 1
    except BaseException:
        traceback.print_exc()
        rc = 99
    sys.stdout.flush()
    sys.stderr.flush()
    os._exit(int(rc or 0))


def serve() -> None:
    # everything a command needs, imported before any thread exists (fork copies no threads)
    import chaospy  # noqa: F401
    import dask  # noqa: F401
    import numpy  # noqa: F401
    import xarray  # noqa: F401
    import zarr  # noqa: F401

    import uqdrill.cli  # noqa: F401
    import uqdrill.cli.run_cmd  # noqa: F401
    import uqdrill.cli.status_cmd  # noqa: F401
    import uqdrill.store.status  # noqa: F401
    import uqdrill.study.runner  # noqa: F401

    print(json.dumps({"ready": True}), flush=True)
    for line in sys.stdin:
        req = json.loads(line)
        if threading.active_count() != 1:  # pragma: no cover - would make fork unsafe
            print(json.dumps({"error": "threads in the fork server"}), flush=True)
            continue
        pid = os.fork()
        if pid == 0:
            _child(req)
        _, status = os.waitpid(pid, 0)
        print(json.dumps({"exitcode": os.waitstatus_to_exitcode(status)}), flush=True)


if __name__ == "__main__":
    serve()
