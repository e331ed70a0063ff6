"""One driver per store: the store lock (docs/store-format.md, "The lock").

The lock is a small zarr group ``uqdrill_lock`` inside the store whose attribute
``uqdrill_lock`` says who holds it: ``owner`` (user), ``host``, ``pid`` (and the process
start time, against pid reuse), ``token``, ``started``, ``heartbeat_unix`` and the command.
It is taken by renaming a complete lock directory into place (atomic: a second driver's
rename fails), refreshed by a heartbeat thread every :data:`HEARTBEAT_SECONDS`, and removed
when the run ends. A lock is *stale*, and taken over with a message, when its process is
gone (same host: the pid no longer runs, or runs another program), or when its heartbeat
is older than :data:`STALE_SECONDS` (another host). A driver whose lock was taken over
stops at its next write of the store (:class:`StoreLockLost`); its heartbeat writes into its own
lock directory (held open: a late heartbeat never lands in the new holder's lock), and a take-over
or release puts back another driver's lock it finds it moved away.

Readers (``uqdrill status``, ``uqdrill report``) never take the lock.
"""

from __future__ import annotations

import contextlib
import getpass
import json
import os
import platform
import shutil
import sys
import threading
import time
import uuid
from pathlib import Path
from typing import Any, Callable

from . import faults
from .errors import StoreLocked, StoreLockLost
from .schema import LOCK_GROUP

__all__ = ["StoreLock", "LOCK_NAME", "HEARTBEAT_SECONDS", "HEARTBEAT_THREAD", "STALE_SECONDS", "read_lock", "describe_lock",
           "is_stale", "remove_stale_siblings", "broken_lock", "remove_broken_lock"]

#: the lock group inside the store
LOCK_NAME = LOCK_GROUP
_LOCK_ATTR = "uqdrill_lock"
#: seconds between heartbeats of a held lock
HEARTBEAT_SECONDS = 5.0
#: the name of the thread that renews a held lock every HEARTBEAT_SECONDS
HEARTBEAT_THREAD = "uqdrill-store-lock"
#: a lock of another host whose heartbeat is older than this is stale
STALE_SECONDS = 60.0
#: a lock directory without readable metadata older than this is stale (a driver killed while taking it)
_UNREADABLE_STALE_SECONDS = 10.0


def _proc_start(pid: int) -> str | None:
    """Start time of process ``pid`` (Linux: clock ticks since boot, field 22 of /proc/pid/stat)."""
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return None
    try:
        return stat.rsplit(")", 1)[1].split()[19]
    except IndexError:  # pragma: no cover
        return None


def _pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # another user's process
        return True
    except OSError:  # pragma: no cover
        return True
    return True


def _user() -> str:
    try:
        return getpass.getuser()
    except Exception:  # pragma: no cover - no user database in a container
        return str(os.getuid()) if hasattr(os, "getuid") else "?"


def _write_json(path: Path, data: dict) -> None:
    """Atomic: a temporary file in the same directory, then rename."""
    tmp = path.with_name(f"{path.name}.tmp-{uuid.uuid4().hex[:8]}")
    try:
        tmp.write_bytes(json.dumps(data, indent=1).encode())
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


def _write_json_at(fd: int, data: dict) -> None:
    """`_write_json` of ``zarr.json`` in the directory open as ``fd``: the write lands in that directory
    wherever it was renamed to (a lock another driver moved away and took over is left alone)."""
    tmp = f"zarr.json.tmp-{uuid.uuid4().hex[:8]}"
    try:
        with open(tmp, "wb", opener=lambda path, flags: os.open(path, flags, 0o644, dir_fd=fd)) as f:
            f.write(json.dumps(data, indent=1).encode())
        os.rename(tmp, "zarr.json", src_dir_fd=fd, dst_dir_fd=fd)  # POSIX rename: replaces it atomically
    except BaseException:
        with contextlib.suppress(OSError):
            os.unlink(tmp, dir_fd=fd)
        raise


def _open_dir(d: Path) -> int | None:
    """A descriptor of the directory ``d`` for `_write_json_at` (None where the platform has none)."""
    if not {os.open, os.rename, os.unlink} <= os.supports_dir_fd or os.name != "posix":
        return None
    try:
        return os.open(d, os.O_RDONLY | getattr(os, "O_DIRECTORY", 0))
    except OSError:
        return None


def _token_in(d: Path) -> str | None:
    """The token of the lock directory ``d`` (None: none, or unreadable)."""
    try:
        return json.loads((d / "zarr.json").read_text())["attributes"][_LOCK_ATTR].get("token")
    except (OSError, ValueError, KeyError, TypeError, AttributeError):
        return None


def _digest(info: dict) -> str:
    """SHA-256 of the record without ``digest`` (and without the reader's ``_`` keys): a record
    edited by hand (its pid, host or heartbeat) no longer matches it."""
    import hashlib

    body = {k: v for k, v in info.items() if k != "digest" and not k.startswith("_")}
    return hashlib.sha256(json.dumps(body, sort_keys=True, separators=(",", ":")).encode()).hexdigest()


def _group_json(info: dict) -> dict:
    record = {k: v for k, v in info.items() if k != "digest" and not k.startswith("_")}
    record["digest"] = _digest(record)
    return {"zarr_format": 3, "node_type": "group", "attributes": {_LOCK_ATTR: record}}


def edited(info: dict) -> bool:
    """True for a record whose digest does not match (edited since its driver wrote it); a record
    without a digest (written before it existed) is judged by its fields alone."""
    return bool(info.get("digest")) and info.get("digest") != _digest(info)


def read_lock(store: str | os.PathLike) -> dict | None:
    """The lock record of a store (None: not locked). ``{"unreadable": True, "age": s}`` for a
    lock directory whose metadata cannot be read."""
    d = Path(store) / LOCK_NAME
    try:
        raw = (d / "zarr.json").read_text()
        info = json.loads(raw)["attributes"][_LOCK_ATTR]
        if not isinstance(info, dict):
            raise ValueError
        try:  # when the record was last written (a live driver rewrites it every heartbeat)
            info["_age"] = time.time() - (d / "zarr.json").stat().st_mtime
        except OSError:
            pass
        return info
    except FileNotFoundError:
        if not d.exists():
            return None
    except (OSError, ValueError, KeyError, TypeError):
        pass
    try:
        age = time.time() - d.stat().st_mtime
    except OSError:
        return None
    return {"unreadable": True, "age": age}


def broken_lock(store: str | os.PathLike) -> str | None:
    """A message naming the remedy when the store's lock metadata (``uqdrill_lock/zarr.json``) is
    not valid JSON, which zarr cannot open the store with; None when it is absent or valid."""
    path = Path(store) / LOCK_NAME / "zarr.json"
    try:
        json.loads(path.read_bytes().decode())
        return None
    except OSError:
        return None
    except (ValueError, UnicodeDecodeError) as exc:
        why = f"{type(exc).__name__}: {exc}"
    return (f"store {str(store)!r}: its lock metadata {str(path)!r} is not valid JSON ({why}), so zarr cannot open "
            f"the store (its data is not affected); a live driver rewrites it every {HEARTBEAT_SECONDS:g} s, so once "
            f"it is older than {_UNREADABLE_STALE_SECONDS:g} s no driver holds it: `uqdrill run STUDY.py --resume` "
            f"removes it, or remove the directory {str(Path(store) / LOCK_NAME)!r} yourself")


def remove_broken_lock(store: str | os.PathLike, echo: Callable[[str], None] | None = None) -> bool:
    """Remove a lock whose metadata is not valid JSON once it is older than the heartbeat of a
    live driver would let it be (a driver rewrites its lock atomically every heartbeat)."""
    store = Path(store)
    if broken_lock(store) is None:
        return False
    d = store / LOCK_NAME
    try:
        age = time.time() - (d / "zarr.json").stat().st_mtime
    except OSError:
        return False
    if age <= _UNREADABLE_STALE_SECONDS:
        return False
    trash = store.parent / f".{store.name}.lock-stale-{uuid.uuid4().hex[:12]}"
    try:
        os.rename(d, trash)
    except OSError:
        return False
    shutil.rmtree(trash, ignore_errors=True)
    if echo is not None:
        echo(f"note: removed the lock of {store}: its metadata was not valid JSON and no driver had rewritten it "
             f"for {age:.0f} s")
    return True


def is_stale(info: dict, now: float | None = None) -> tuple[bool, str]:
    """(stale?, why) for a lock record."""
    now = time.time() if now is None else now
    if info.get("unreadable"):
        age = float(info.get("age", 0.0))
        return age > _UNREADABLE_STALE_SECONDS, f"its metadata is unreadable ({age:.0f} s old)"
    if edited(info):  # its pid / host / heartbeat say nothing true: only the file's age does
        age = info.get("_age")
        if age is not None and float(age) > STALE_SECONDS:
            return True, (f"its record was edited (its digest does not match) and no driver has rewritten it for "
                          f"{float(age):.0f} s")
        return False, ("its record was edited by hand (its digest does not match), so its pid, host and heartbeat "
                       f"are not trusted; a live driver restores it within {HEARTBEAT_SECONDS:g} s, a lock nobody "
                       f"rewrites for {STALE_SECONDS:g} s is taken over")
    beat = float(info.get("heartbeat_unix") or info.get("started_unix") or 0.0)
    if info.get("host") == platform.node():
        pid = int(info.get("pid", -1))
        if pid <= 0 or not _pid_alive(pid):
            return True, f"process {pid} is not running on this host"
        start = info.get("pid_start")
        if start is not None and _proc_start(pid) not in (None, start):
            return True, f"process {pid} is another program now (the driver is gone)"
        return False, "its process is running"
    age = now - beat
    if age > STALE_SECONDS:
        return True, f"its heartbeat is {age:.0f} s old (stale after {STALE_SECONDS:g} s)"
    return False, f"its heartbeat is {age:.0f} s old"


def describe_lock(info: dict, now: float | None = None) -> str:
    """``user on host, pid N (uqdrill run since ..., heartbeat 3 s ago)``."""
    if info.get("unreadable"):
        return f"an unreadable lock ({float(info.get('age', 0)):.0f} s old)"
    now = time.time() if now is None else now
    beat = info.get("heartbeat_unix")
    ago = f", heartbeat {now - float(beat):.0f} s ago" if beat is not None else ""
    what = info.get("command") or "uqdrill run"
    return (f"{info.get('owner', '?')} on {info.get('host', '?')}, pid {info.get('pid', '?')} "
            f"({what!s:.120}; since {info.get('started', '?')}{ago})")


def siblings(store: Path, kind: str):
    """(path, mtime) of the directories ``.<name>.<kind>-*`` next to ``store``: lock hand-overs
    (``lock``) and creations (``creating``) under way, or the remains of killed ones."""
    prefix = f".{store.name}.{kind}-"
    try:
        entries = [p for p in store.parent.iterdir() if p.name.startswith(prefix)]
    except OSError:
        return
    for p in entries:
        try:
            yield p, p.stat().st_mtime
        except OSError:
            continue


def remove_stale_siblings(store: Path, kind: str = "lock", echo: Callable[[str], None] | None = None) -> None:
    """Remove the leftovers of lock hand-overs killed half-way next to ``store`` (``.<name>.lock-*``)
    whose lock is stale (the remains of killed creations: :func:`uqdrill.store.creation.remove_stale_creations`)."""
    for p, mtime in siblings(store, kind):
        try:
            info = json.loads((p / "zarr.json").read_text())["attributes"][_LOCK_ATTR]
        except (OSError, ValueError, KeyError, TypeError):
            info = {"unreadable": True, "age": time.time() - mtime}
        if info.get("token") and is_stale(info)[0] or info.get("unreadable") and is_stale(info)[0]:
            shutil.rmtree(p, ignore_errors=True)


class StoreLock:
    """The lock of one store, held by this process (see the module docstring)."""

    def __init__(self, store: str | os.PathLike, command: str | None = None):
        self.store = Path(store)
        self.token = uuid.uuid4().hex
        now = time.time()
        self.info: dict[str, Any] = {
            "token": self.token, "owner": _user(), "host": platform.node(), "pid": os.getpid(),
            "pid_start": _proc_start(os.getpid()), "started": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
            "started_unix": now, "heartbeat_unix": now,
            "command": command if command is not None else " ".join(os.path.basename(a) if i == 0 else a
                                                                 for i, a in enumerate(sys.argv))[:300],
        }
        self.held = False
        self.lost: dict | None = None
        self._dir: int | None = None  # the held lock's directory, open (`_write_json_at`)
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    # ------------------------------------------------------------ taking it
    def _staged(self) -> Path:
        """A complete lock directory next to the store, ready to be renamed into place."""
        d = self.store.parent / f".{self.store.name}.lock-{self.token[:12]}"
        d.mkdir()
        self.info["heartbeat_unix"] = time.time()
        _write_json(d / "zarr.json", _group_json(self.info))
        return d

    def write_into(self, directory: Path) -> None:
        """Put the lock into a store being created (not yet visible under its name), its heartbeat now
        (the plan made the lock before the cluster started)."""
        d = Path(directory) / LOCK_NAME
        d.mkdir()
        self.info["heartbeat_unix"] = time.time()
        _write_json(d / "zarr.json", _group_json(self.info))
        self._dir = _open_dir(d)
        self.held = True

    def acquire(self, echo: Callable[[str], None] | None = None) -> "StoreLock":
        """Take the lock of an existing store; a stale lock is taken over (with a message);
        a live one raises :class:`StoreLocked` naming its owner."""
        remove_stale_siblings(self.store, "lock")
        for _ in range(20):
            staged = self._staged()
            try:
                faults.point("lock.rename")
                os.rename(staged, self.store / LOCK_NAME)
            except OSError:
                shutil.rmtree(staged, ignore_errors=True)
            else:
                self._dir = _open_dir(self.store / LOCK_NAME)
                self.held = True
                return self
            info = read_lock(self.store)
            if info is None:  # released meanwhile
                continue
            stale, why = is_stale(info)
            if info.get("unreadable") and not stale:
                time.sleep(0.2)
                continue
            if not stale:
                raise StoreLocked(
                    f"store {str(self.store)!r} is locked by another driver: {describe_lock(info)}; "
                    f"{why}. One driver per store: wait for it to finish (`uqdrill status {self.store}`), "
                    "or stop it; a lock whose driver is gone is taken over automatically")
            self._take_over(info, why, echo)
        raise StoreLocked(f"store {str(self.store)!r}: could not take its lock (other drivers keep taking it)")

    def _take_over(self, info: dict, why: str, echo) -> None:
        if not self._move_away("stale", info.get("token")):
            return  # another driver took it over first: try again
        if echo is not None:
            who = describe_lock(info) if not info.get("unreadable") else "an unreadable lock"
            echo(f"note: took over the lock of {self.store}: its driver is gone ({who}; {why})")

    def _move_away(self, kind: str, token: str | None) -> bool:
        """Remove the store's lock if it is the lock of ``token`` (None: an unreadable one). The rename
        moves whatever lock is in place: one another driver put there meanwhile is put back (or, when
        a third one is in place already, removed: its driver stops at its next check). True: removed."""
        trash = self.store.parent / f".{self.store.name}.lock-{kind}-{self.token[:12]}"
        try:
            os.rename(self.store / LOCK_NAME, trash)
        except OSError:
            return False
        if _token_in(trash) == token:
            shutil.rmtree(trash, ignore_errors=True)
            return True
        try:
            os.rename(trash, self.store / LOCK_NAME)  # another driver's: back in place
        except OSError:  # a third lock is in place already: this one's driver stops at its next check
            shutil.rmtree(trash, ignore_errors=True)
        return False

    # ------------------------------------------------------------ holding it
    def start_heartbeat(self) -> None:
        if self._thread is not None or not self.held:
            return
        self._thread = threading.Thread(target=self._beat, name=HEARTBEAT_THREAD, daemon=True)
        self._thread.start()

    def _beat(self) -> None:
        while not self._stop.wait(HEARTBEAT_SECONDS):
            self.heartbeat()

    def heartbeat(self) -> None:
        """Refresh the heartbeat (or notice that the lock was taken over)."""
        info = read_lock(self.store)
        if info is None:
            self.lost = {"owner": "?", "host": "?", "pid": "?", "command": "the lock was removed"}
            return
        if info.get("unreadable"):
            # this lock's own directory gets its record back (if that directory is the one in place, the
            # lock is readable again; if it was moved away, nothing changes): only through its descriptor
            if self._dir is None:
                return
        elif info.get("token") != self.token:
            self.lost = info
            return
        self.info["heartbeat_unix"] = time.time()
        try:  # into this lock's own directory: if another driver took it over meanwhile, not into its lock
            if self._dir is not None:
                _write_json_at(self._dir, _group_json(self.info))
            else:
                _write_json(self.store / LOCK_NAME / "zarr.json", _group_json(self.info))
        except OSError:  # disk full (or the directory moved away and deleted): the next heartbeat tries again
            pass

    def check(self) -> None:
        """Raise :class:`StoreLockLost` if another driver took the lock over: noticed by the
        heartbeat, or now, by reading the lock on disk (a take-over between heartbeats)."""
        if self.lost is None and self.held:
            info = read_lock(self.store)
            if info is None:
                self.lost = {"owner": "?", "host": "?", "pid": "?", "command": "the lock was removed"}
            elif not info.get("unreadable") and info.get("token") != self.token:
                self.lost = info
        if self.lost is not None:
            raise StoreLockLost(
                f"store {str(self.store)!r}: this driver's lock was taken over by {describe_lock(self.lost)}; "
                "this driver stops (its finished realisations are in the store)")

    def release(self) -> None:
        """Stop the heartbeat and remove the lock if it is still ours."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=HEARTBEAT_SECONDS + 1)
            self._thread = None
        if self._dir is not None:
            os.close(self._dir)
            self._dir = None
        if not self.held:
            return
        self.held = False
        info = read_lock(self.store)
        if info is not None and info.get("token") == self.token:
            self._move_away("done", self.token)  # not another driver's lock that replaced it meanwhile

    def __enter__(self) -> "StoreLock":
        return self

    def __exit__(self, *exc) -> None:
        self.release()
