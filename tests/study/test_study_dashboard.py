"""`uqdrill run` prints where Dask's dashboard is (bokeh installed: the extra uqdrill[dashboard]) and, without
bokeh, how to get it; a cluster whose profile turns the dashboard off says so."""

from __future__ import annotations

import sys
import urllib.request

import chaospy
import pytest
import study_models as m

from uqdrill.study import Study, run
from uqdrill.study.runner import dashboard_line


def test_the_printed_address_is_the_live_dashboard_of_the_run(tmp_path):
    pytest.importorskip("bokeh")
    seen = {}

    def echo(line):
        if line.startswith("dashboard:"):  # the cluster is up while the run speaks: open the page now
            seen["line"] = line
            url = line.split(" ", 1)[1]
            with urllib.request.urlopen(url, timeout=30) as r:  # 127.0.0.1 only (local cluster)
                seen["status"], seen["body"] = r.status, r.read(200_000).decode("utf-8", "replace")

    s = Study(name="dash", model=m.quadratic, random={"a": chaospy.Normal(1, 0.1), "b": chaospy.Uniform(0, 1)},
              qois=["y"], n_samples=4, seed=1)
    run(s, store=tmp_path / "d.zarr", workers=1, echo=echo)
    assert seen["line"].startswith("dashboard: http://127.0.0.1:") and seen["line"].endswith("/status")
    assert seen["status"] == 200 and "bokeh" in seen["body"].lower()


class _Client:
    def __init__(self, link):
        self.dashboard_link = link


def test_without_bokeh_the_line_says_how_to_get_it(monkeypatch):
    monkeypatch.setitem(sys.modules, "bokeh", None)  # `import bokeh` raises ImportError
    line = dashboard_line(_Client("http://127.0.0.1:8787/status"))
    assert line.startswith("dashboard: not available") and "pip install 'uqdrill[dashboard]'" in line


def test_a_cluster_without_dashboard_says_it_is_off():
    pytest.importorskip("bokeh")
    assert "off" in dashboard_line(_Client(""))
    assert dashboard_line(_Client("http://node17:8787/status")) == "dashboard: http://node17:8787/status"


def test_synchronous_runs_print_no_dashboard(tmp_path):
    lines = []
    s = Study(name="sync", model=m.quadratic, random={"a": chaospy.Normal(1, 0.1), "b": chaospy.Uniform(0, 1)},
              qois=["y"], n_samples=3, seed=1)
    run(s, store=tmp_path / "s.zarr", scheduler="synchronous", echo=lines.append)
    assert not any(x.startswith("dashboard") for x in lines)
