"""`uqdrill.open_results`: the store's statistics as DataFrames in display units, Sobol' indices with their
intervals, the optimum of a design store, the answer-first table as the notebook display (checked in a real
browser at an 800 px viewport) and a plain-text repr. The stores are those of the browser report tests."""

from __future__ import annotations

import sys
import warnings
from pathlib import Path

import numpy as np
import pytest
from scipy import stats as st

sys.path.insert(0, str(Path(__file__).parent))
from browser import check_page, problems, require_chromium  # noqa: E402
from test_browser_reports import STUDIES  # noqa: E402  (the same four studies)

import uqdrill  # noqa: E402
from uqdrill.store.synthetic import write_store  # noqa: E402
from uqdrill.study import run  # noqa: E402


@pytest.fixture(scope="module")
def stores(tmp_path_factory):
    out = {}
    for kind, make in STUDIES.items():
        store = tmp_path_factory.mktemp(kind) / f"{kind}.zarr"
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)
            run(make(), store=str(store), scheduler="synchronous", max_failure_rate=1.0, echo=lambda m: None)
        out[kind] = store
    return out


def _ok(path, name):
    import xarray as xr

    ds = xr.open_zarr(path, consolidated=False)
    return np.asarray(ds[name].values[ds.status.values == 1], dtype=float)


def test_statistics_are_the_store_s_mean_interval_and_quantiles(stores):
    res = uqdrill.open_results(stores["quick"])
    df = res.statistics()
    assert list(df.index) == ["rop", "n_shocks"]
    v = _ok(stores["quick"], "rop")
    lo, hi = st.t.interval(0.95, v.size - 1, loc=v.mean(), scale=v.std(ddof=1) / np.sqrt(v.size))
    row = df.loc["rop"]
    assert row["n"] == v.size and row["units"] == "m/h"  # declared by the study, shown as declared
    assert row["mean"] == pytest.approx(v.mean(), rel=1e-12)
    assert (row["ci_low"], row["ci_high"]) == pytest.approx((lo, hi), rel=1e-9)
    assert row["q50"] == pytest.approx(np.quantile(v, 0.5), rel=0.05) and row["q5"] < row["q50"] < row["q95"]
    assert res.accounting()["n_ok"] == 64


def test_statistics_in_display_units_of_the_drillstring(tmp_path):
    rng = np.random.default_rng(0)
    rop = rng.uniform(1e-3, 2e-3, 50)  # m/s
    p = write_store(tmp_path / "d.zarr", inputs={"mu_fs": rng.uniform(0.1, 0.3, 50)},
                    qois={"rop": rop, "mean_torque_on_bit": rng.uniform(3e3, 5e3, 50)},
                    units={"rop": "m/s", "mean_torque_on_bit": "N m", "mu_fs": "1"},
                    study={"model": "uqdrill.physics.model.DrillstringModel"})
    df = uqdrill.open_results(p).statistics()
    assert df.loc["rop", "units"] == "m/h" and df.loc["rop", "mean"] == pytest.approx(rop.mean() * 3600, rel=1e-12)
    assert df.loc["mean_torque_on_bit", "units"] == "kN m"
    assert df.loc["rop", "ci_high"] > df.loc["rop", "mean"] > df.loc["rop", "ci_low"] > 3.6  # all in m/h


def test_indices_like_salib_to_df(stores):
    res = uqdrill.open_results(stores["sensitivity"])
    df = res.indices()
    assert list(df.index) == [("y", "a"), ("y", "b")]
    s = res.summary["sensitivity"]["quantities"]["y"]["sampling"]
    for i in ("a", "b"):
        assert df.loc[("y", i), "S1"] == s["first"][i]["value"] and df.loc[("y", i), "ST_high"] == s["total"][i]["high"]
        assert df.loc[("y", i), "S1_low"] <= df.loc[("y", i), "S1"] <= df.loc[("y", i), "S1_high"]
    assert df.loc[("y", "b"), "ST"] > df.loc[("y", "a"), "ST"]  # y = a + 3 b^2: b carries 91 % of the variance
    assert uqdrill.open_results(stores["quick"]).indices().empty


def test_optimum_of_a_design_store(stores):
    res = uqdrill.open_results(stores["design"])
    df = res.optimum()
    r = res.summary["optimisation"]["result"]
    assert list(df.index[:2]) == ["x1", "x2"]
    assert list(df["kind"]) == ["design variable"] * 2 + ["objective", "constraint"]
    for k in ("x1", "x2"):
        assert df.loc[k, "value"] == pytest.approx(r["optimum"][k])
        assert df.loc[k, "ci_low"] <= df.loc[k, "value"] <= df.loc[k, "ci_high"]
    assert df.iloc[2]["value"] == pytest.approx(r["value"])
    assert uqdrill.open_results(stores["quick"]).optimum() is None


def test_repr_text_and_html(stores):
    res = uqdrill.open_results(stores["failing"])
    text = repr(res)
    assert "failed" in text and "realisations:" in text and "95 % interval" in text
    mean = res.statistics().loc["y", "mean"]
    assert f"{mean:.4g}" in text
    page = res._repr_html_()
    assert "id='accounting-line'" in page and "<table class='answer'>" in page and f"{mean:.4g}" in page
    g = uqdrill.open_results(stores["quick"]).glossary()
    assert g.loc["rop", "units"] == "m/h" and g.loc["curve", "kind"] == "series"


def test_notebook_display_in_a_real_browser(stores, tmp_path):
    require_chromium()
    for kind in ("quick", "failing", "design"):
        page = tmp_path / f"{kind}.html"
        page.write_text("<!DOCTYPE html><html><head><meta charset='utf-8'></head><body>"
                        + uqdrill.open_results(stores[kind])._repr_html_() + "</body></html>", encoding="utf-8")
        res = check_page(page)
        assert not problems(res), (kind, problems(res))
        assert "mean" in res["first_screen"]["text"]
