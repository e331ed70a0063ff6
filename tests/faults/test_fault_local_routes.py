"""The local cluster's scheduler HTTP server (127.0.0.1) serves the documented health and metrics
routes only: not the info pages with worker logs and call stacks, nor the JSON API (issue 24)."""

from __future__ import annotations

import urllib.error
import urllib.request

from fault_helpers import make_client


def _get(url: str) -> int:
    try:
        with urllib.request.urlopen(url, timeout=10) as r:
            return r.status
    except urllib.error.HTTPError as exc:
        return exc.code


def test_the_local_scheduler_serves_health_and_metrics_only():
    with make_client(1) as c:
        port = c.cluster.scheduler.http_server.port
        base = f"http://127.0.0.1:{port}"
        assert _get(f"{base}/health") == 200
        assert _get(f"{base}/metrics") == 200
        addr = next(iter(c.nthreads()))
        for path in ("/info/main/workers.html", "/info/main/logs.html", f"/info/logs/{addr}.html",
                     f"/info/call-stacks/{addr}.html", "/json/identity.json", "/json/counts.json", "/proxy/1/x",
                     "/statics/"):
            assert _get(base + path) == 404, path
