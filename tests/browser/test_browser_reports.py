"""The quick, sensitivity, design and failing-study reports in a real (headless) browser: no console
error, nothing wider than an 800 px viewport, every figure decoded and not blank, the accounting and
the means on the first screen. Without Chromium: skipped (under CI=true: failed)."""

from __future__ import annotations

import base64
import io
import sys
from pathlib import Path

import chaospy
import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).parent))
from browser import check_page, problems, require_chromium  # noqa: E402

from uqdrill.report import build_report  # noqa: E402
from uqdrill.study import Study, run  # noqa: E402

GRID = np.linspace(0.0, 1.0, 21)


def quick_model(v):
    return {"rop": 10.0 + 2.0 * v["a"] + v["b"], "n_shocks": float(int(3 * v["a"])),
            "curve": v["a"] * np.sin(np.pi * GRID) + v["b"] * GRID}


def sens_model(v):
    return {"y": v["a"] + 3.0 * v["b"] ** 2}


def design_model(v, rng):
    x1, x2, a = v["x1"], v["x2"], v["a"]
    return {"y": -(x1 - 0.8) ** 2 - (x2 - 0.4) ** 2 + 0.3 * a * (1.0 + x1) + 0.05 * rng.standard_normal(),
            "z": x1 + 0.2 * a}


def flaky_model(v):
    if v["a"] > 0.6:
        raise RuntimeError(f"solver diverged at a = {v['a']:.4f}")
    return {"y": 2.0 * v["a"]}


STUDIES = {
    "quick": lambda: Study(name="quick_b", model=quick_model, units={"rop": "m/h", "curve": "m"},
                           random={"a": chaospy.Uniform(0, 1), "b": chaospy.Normal(0, 0.1)},
                           qois=["rop", "n_shocks"], series={"curve": {"dim": "x", "grid": GRID}},
                           n_samples=64, seed=1),
    "sensitivity": lambda: Study(name="sens_b", model=sens_model, rule="sobol", sensitivity=True,
                                 random={"a": chaospy.Uniform(0, 1), "b": chaospy.Uniform(0, 1)}, qois=["y"],
                                 n_samples=4 * 32, seed=2),
    "design": lambda: Study(name="design_b", model=design_model, random={"a": chaospy.Normal(0, 1)},
                            design={"x1": (0.0, 1.0), "x2": (0.0, 1.0)}, design_grid=3,
                            objective={"quantity": "y", "statistic": "mean", "sense": "max"},
                            constraints=[{"quantity": "z", "statistic": "exceedance", "threshold": 1.0,
                                          "upper": 0.1}],
                            qois=["y", "z"], n_samples=9 * 16, seed=3),
    "failing": lambda: Study(name="failing_b", model=flaky_model, random={"a": chaospy.Uniform(0, 1)}, qois=["y"],
                             n_samples=60, seed=4),
}


@pytest.fixture(scope="module")
def reports(tmp_path_factory):
    require_chromium()
    out = {}
    for kind, make in STUDIES.items():
        d = tmp_path_factory.mktemp(kind)
        store = d / f"{kind}.zarr"
        import warnings

        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)
            run(make(), store=str(store), scheduler="synchronous", max_failure_rate=1.0)
        out[kind] = build_report(store, out=d / "rep", n_resamples=99)["html"]
    return out


@pytest.mark.parametrize("kind", list(STUDIES))
def test_report_in_a_real_browser(reports, kind):
    res = check_page(reports[kind])
    assert not problems(res), problems(res)
    assert res["images"], "no figure"
    first = res["first_screen"]["text"]
    assert "realisations:" in first and "mean" in first
    if kind == "failing":
        assert "failed" in first
    if kind == "design":
        assert "optimum of E[y]" in first
    if kind == "quick":
        assert "m/h" in first


def _png(blank: bool) -> str:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, a = plt.subplots(figsize=(3, 2))
    if not blank:
        a.plot([0, 1], [0, 1])
    else:
        a.set_axis_off()
    buf = io.BytesIO()
    fig.savefig(buf, format="png")
    plt.close(fig)
    return base64.b64encode(buf.getvalue()).decode()


def test_the_check_catches_a_blank_figure_a_console_error_a_wide_element_and_no_means(tmp_path):
    require_chromium()
    page = tmp_path / "bad.html"
    page.write_text(
        "<!DOCTYPE html><html><head><meta charset='utf-8'></head><body>"
        f"<img alt='blank one' src='data:image/png;base64,{_png(True)}'>"
        f"<img alt='good one' src='data:image/png;base64,{_png(False)}'>"
        "<div style='width:1200px'>wide</div>"
        "<script>console.error('boom');</script></body></html>")
    p = problems(check_page(page))
    text = "\n".join(p)
    assert "figure blank: blank one" in text and "good one" not in text
    assert "console:" in text and "boom" in text
    assert "wider than 800 px: DIV" in text
    assert "the means are not on the first screen" in text and "the accounting is not on the first screen" in text
