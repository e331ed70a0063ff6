"""``--scheduler`` at something that is not a Dask scheduler: one error line naming what answered,
exit status 2, within seconds (an HTTP server blocked the client for more than 10 minutes; an
endpoint sending other bytes gave a raw ArrayMemoryError of 3 EiB) (issue 24)."""

from __future__ import annotations

import http.server
import socket
import subprocess
import sys
import textwrap
import threading
import time

import pytest
from fault_helpers import make_client, write_file

STUDY = textwrap.dedent("""
    import chaospy
    from uqdrill.study import Study

    def model(v):
        return {"y": 2.0 * v["a"]}

    study = Study(name="probe", model=model, random={"a": chaospy.Uniform(0, 1)}, qois=["y"], n_samples=4, seed=2)
""")


def _run(tmp_path, address):
    study = write_file(tmp_path / "probe_study.py", STUDY)
    t0 = time.monotonic()
    p = subprocess.run([sys.executable, "-m", "uqdrill", "run", str(study), "--store", str(tmp_path / "p.zarr"),
                        "--scheduler", address, "--no-progress"], capture_output=True, text=True, timeout=120,
                       cwd=tmp_path)
    return p, time.monotonic() - t0


def _one_error(err: str) -> str:
    lines = [ln for ln in err.splitlines() if ln.startswith("uqdrill run: error: ")]
    assert len(lines) == 1 and "Traceback" not in err, err
    return lines[0]


@pytest.fixture
def http_server():
    srv = http.server.ThreadingHTTPServer(("127.0.0.1", 0), http.server.SimpleHTTPRequestHandler)
    threading.Thread(target=srv.serve_forever, daemon=True).start()
    try:
        yield srv.server_address[1]
    finally:
        srv.shutdown()
        srv.server_close()


def _raw_server(payload: bytes):
    ls = socket.socket()
    ls.bind(("127.0.0.1", 0))
    ls.listen(8)

    def serve():
        while True:
            try:
                c, _ = ls.accept()
            except OSError:
                return
            try:
                c.sendall(payload)
                time.sleep(30)  # keeps the connection open, sends nothing more
            except OSError:
                pass

    for _ in range(4):
        threading.Thread(target=serve, daemon=True).start()
    return ls


def test_an_http_server_is_named_in_one_line_within_seconds(tmp_path, http_server):
    p, took = _run(tmp_path, f"tcp://127.0.0.1:{http_server}")
    assert p.returncode == 2, (p.returncode, p.stderr[-2000:])
    line = _one_error(p.stderr)
    assert "is not a Dask scheduler" in line and "an HTTP server (HTTP/1.0 200 OK, Server: SimpleHTTP" in line, line
    assert took < 40
    assert not (tmp_path / "p.zarr").exists()


def test_other_bytes_are_named_not_a_memory_error(tmp_path):
    ls = _raw_server(b"\xff" * 7 + b"\x3f" + b"garbage from a non-Dask service\n")
    try:
        p, took = _run(tmp_path, f"127.0.0.1:{ls.getsockname()[1]}")
    finally:
        ls.close()
    assert p.returncode == 2, (p.returncode, p.stderr[-2000:])
    line = _one_error(p.stderr)
    assert "is not a Dask scheduler: it answered something that sent" in line and "MemoryError" not in p.stderr, line
    assert took < 40


def test_a_silent_server_is_named(tmp_path):
    ls = _raw_server(b"")
    try:
        p, took = _run(tmp_path, f"tcp://127.0.0.1:{ls.getsockname()[1]}")
    finally:
        ls.close()
    assert p.returncode == 2, (p.returncode, p.stderr[-2000:])
    assert "answered nothing" in _one_error(p.stderr)
    assert took < 40


def test_a_real_scheduler_passes_the_probe():
    from uqdrill.study.cluster import probe_scheduler

    with make_client(1) as c:
        probe_scheduler(c.scheduler.address)  # no error
        assert c.submit(lambda: 41 + 1).result(timeout=30) == 42
