"""Processes of the tests that start subprocesses (study runner, fault suite): each in its own
session, every one killed (whole group) at teardown; and waiting for a condition."""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import time


class Procs:
    """Start processes in their own session; kill every one of them (whole group) at the end."""

    def __init__(self):
        self.procs: list[subprocess.Popen] = []

    def start(self, args, **kw) -> subprocess.Popen:
        kw.setdefault("stdout", subprocess.PIPE)
        kw.setdefault("stderr", subprocess.PIPE)
        env = dict(os.environ)
        env.update(kw.pop("env", {}))
        env.setdefault("PYTHONUNBUFFERED", "1")
        p = subprocess.Popen(args, start_new_session=True, env=env, **kw)
        self.procs.append(p)
        return p

    def kill(self, p: subprocess.Popen, sig=signal.SIGKILL, group: bool = True) -> None:
        try:
            if group:
                os.killpg(p.pid, sig)
            else:
                p.send_signal(sig)
        except ProcessLookupError:
            pass

    def close(self) -> None:
        for p in self.procs:
            self.kill(p, signal.SIGKILL)
        for p in self.procs:
            try:
                p.wait(timeout=10)
            except subprocess.TimeoutExpired:  # pragma: no cover
                pass
            for f in (p.stdin, p.stdout, p.stderr):
                if f:
                    f.close()


def free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def ok_count(store) -> int:
    """Realisations recorded ok in a study store so far (0 while it does not exist yet)."""
    import zarr

    try:
        return int((zarr.open_group(store, mode="r")["status"][:] == 1).sum())
    except Exception:
        return 0


def wait_for(cond, timeout: float, interval: float = 0.05, what: str = "condition"):
    t0 = time.monotonic()
    while time.monotonic() - t0 < timeout:
        v = cond()
        if v:
            return v
        time.sleep(interval)
    raise AssertionError(f"timed out after {timeout} s waiting for {what}")
