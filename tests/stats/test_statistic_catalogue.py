"""The statistic catalogue (uqdrill.stats.catalogue) is the one declaration of a reported statistic.

* a statistic added to the catalogue alone (here at run time, by monkeypatch: no other file is
  touched) is in summary.json, summary.csv, the HTML statistics table and the display units;
* every catalogue entry is in both reports: its summary.csv columns in the CSV, its cells or its
  block in the HTML (the few CSV-only entries are named here, so that one more is a decision).
"""

import dataclasses
import html
import json

import chaospy
import numpy as np
import pandas as pd
import pytest
from scipy import stats as _st

from uqdrill.report import build_report
from uqdrill.report.units import convert_description
from uqdrill.stats import catalogue, ok_values, open_store
from uqdrill.stats.catalogue import Cell, Statistic, Unit
from uqdrill.study import Study, run

#: entries reported in summary.json and summary.csv but not in the HTML (kept so: reports byte-identical)
CSV_ONLY = {"cv_of_mean", "min", "max"}


def model(v):
    a, b = v["a"], v["b"]
    if a > 0.9:
        raise RuntimeError("a failure, so that the bounds with missing values have something to bound")
    return {"y": a + b * b, "k": float(int(4 * a * (b + 1)))}


@pytest.fixture(scope="module")
def store(tmp_path_factory):
    path = tmp_path_factory.mktemp("catalogue") / "c.zarr"
    s = Study(name="catalogue", model=model, random={"a": chaospy.Uniform(0, 1), "b": chaospy.Uniform(-1, 1)},
              qois=["y", "k"], n_samples=60, seed=3)
    with pytest.warns(RuntimeWarning, match="failed"):
        run(s, store=path, scheduler="synchronous")
    return path


@pytest.fixture(scope="module")
def baseline(store, tmp_path_factory):
    """The reports with the catalogue as shipped."""
    return report(store, tmp_path_factory.mktemp("baseline"))


def report(store, out):
    res = build_report(store, out, n_resamples=99, dpi=30)
    csv = pd.read_csv(res["csv"])
    text = res["html"].read_text(encoding="utf-8")
    return res["summary"], json.loads(res["json"].read_text()), csv, text


def _mad(sample, d):  # the estimator: scipy's, scaled to the std of a normal
    v = sample.v
    return {"mad": float(_st.median_abs_deviation(v, scale="normal")) if v.size else None}


MAD = Statistic("mad", "median absolute deviation (normal scale)", Unit.SAME, _mad, scaled=("mad",), csv=("mad",),
                html=(("statistics", Cell("MAD", lambda d, h: h.fmt(d["mad"]))),))


def test_a_statistic_added_to_the_catalogue_alone_is_in_every_report(store, baseline, tmp_path, monkeypatch):
    _, _, csv0, html0 = baseline
    assert "mad" not in csv0.columns and "<th class=\"\">MAD</th>" not in html0
    monkeypatch.setattr(catalogue, "STATISTICS", catalogue.STATISTICS + (MAD,))

    summary, js, csv, text = report(store, tmp_path / "after")
    for name in ("y", "k"):
        v = summary["quantities"][name]["mad"]
        want = _st.median_abs_deviation(ok_values(open_store(store), name), scale="normal")
        assert v == pytest.approx(want)
        assert js["quantities"][name]["mad"] == pytest.approx(want)  # summary.json
        assert csv.set_index("quantity").loc[name, "mad"] == pytest.approx(want)  # summary.csv
    # the HTML statistics table: a column at the end, the value in each quantity's row
    assert "<th class=\"\">MAD</th>" in text
    assert text.index("mean incl. missing*") < text.index("<th class=\"\">MAD</th>")
    for name in ("y", "k"):
        assert f"<td class=\"\">{summary['quantities'][name]['mad']:.4g}</td></tr>" in text
    # its unit rule: the display unit converts it as it converts the mean
    d = convert_description(summary["quantities"]["y"], "mm", 1000.0)
    assert d["mad"] == pytest.approx(1000.0 * summary["quantities"]["y"]["mad"])
    # the columns before it are unchanged (a new statistic only adds)
    assert list(csv.columns[: len(catalogue.CSV_LAYOUT)]) == list(catalogue.CSV_LAYOUT)
    assert csv.drop(columns="mad").equals(csv0)


def test_a_statistic_with_its_own_block_and_columns(store, tmp_path, monkeypatch):
    """A family of columns (csv_row) and a block of its own in the statistics section, like the quantiles."""
    def deciles(sample, d):
        return {"deciles": [float(np.quantile(sample.v, p)) for p in (0.1, 0.9)]}

    def scale(d, f):
        d["deciles"] = [x * f for x in d.get("deciles", [])]

    stat = Statistic("deciles", "first and last decile", Unit.SAME, deciles, to_display=scale,
                     csv_row=lambda d: {f"decile{i}": x for i, x in enumerate(d.get("deciles", []))},
                     block=lambda qs, s, h: "<h3>Deciles</h3>" + h.table(
                         ["quantity", "first", "last"], [[h.esc(n), *map(h.fmt, d["deciles"])] for n, d in qs.items()]))
    monkeypatch.setattr(catalogue, "STATISTICS", catalogue.STATISTICS + (stat,))
    summary, _, csv, text = report(store, tmp_path / "r")
    assert {"decile0", "decile1"} <= set(csv.columns)
    assert "<h3>Deciles</h3>" in text
    assert text.index("<h3>Deciles</h3>") < text.index("<h3>Convergence checks</h3>")
    assert csv.set_index("quantity").loc["y", "decile1"] == pytest.approx(summary["quantities"]["y"]["deciles"][1])


def test_every_catalogue_entry_is_in_both_reports(baseline):
    summary, js, csv, text = baseline
    names = [s.name for s in catalogue.statistics()]
    assert len(set(names)) == len(names), "two catalogue entries of one name"
    assert CSV_ONLY <= set(names)
    for stat in catalogue.statistics():
        for q, d in summary["quantities"].items():
            cols = stat.row(d)
            assert cols, f"{stat.name}: no summary.csv column for {q}"
            assert set(cols) <= set(csv.columns), f"{stat.name}: {set(cols) - set(csv.columns)} not in summary.csv"
        if stat.name in CSV_ONLY:
            assert not stat.in_html
            continue
        assert stat.in_html, f"{stat.name} is not in the HTML report (or name it in CSV_ONLY)"
        for table, cell in stat.html:
            assert table in catalogue.TABLES
            head = cell.header.format(lvl=f"{100 * summary['level']:g} %",
                                      target=f"{100 * summary['target_rel_error']:g}")
            assert f">{html.escape(head)}</th>" in text, f"{stat.name}: column {head!r} not in report.html"
        if stat.block is not None:
            from uqdrill.report import markup
            from uqdrill.report.html import _display_quantities

            block = stat.block(_display_quantities(summary)[0], summary, markup)
            assert block and block in text, f"{stat.name}: its block is not in report.html"
    # every key a statistic computes is in summary.json (count quantity k: the dispersion too)
    assert {"pmf", "dispersion_index", "quantiles", "exceedance", "failure_bounds_mean"} <= set(js["quantities"]["k"])
    # the layouts name catalogue entries and columns only
    fixed = {c for s in catalogue.statistics() for c in s.csv}
    rows = {c for s in catalogue.statistics() for c in s.row(summary["quantities"]["y"])}
    account = {"quantity", "kind", "units", "sampling_rule", "n", "n_ok", "n_failed", "n_pending", "n_nonfinite",
               "failure_rate", "level", "verdict"}
    assert set(catalogue.CSV_LAYOUT) <= fixed | rows | account
    for order in catalogue.HTML_LAYOUT.values():
        assert set(order) <= set(names)


def test_the_display_units_are_the_catalogue_unit_rules():
    same = {k for s in catalogue.statistics() if s.unit is Unit.SAME for k in s.scaled}
    assert set(catalogue.scaled_keys()) == same
    assert not any(s.scaled for s in catalogue.statistics() if s.unit is not Unit.SAME)
    d = {"mean": 2.0, "cv": 0.5, "rel_half_width": 0.1, "quantiles": [{"p": 0.5, "value": 3.0, "ci_low": 1.0,
         "ci_high": 4.0, "bound_low_missing": 1.0, "bound_high_missing": 4.0}], "exceedance": [{"threshold": 1.0}],
         "failure_bounds_mean": {"low": 1.0, "high": 3.0}, "units": "m"}
    out = convert_description(d, "mm", 1000.0)
    assert out["mean"] == 2000.0 and out["cv"] == 0.5 and out["rel_half_width"] == 0.1
    assert out["quantiles"][0]["value"] == 3000.0 and out["exceedance"][0]["threshold"] == 1000.0
    assert out["failure_bounds_mean"] == {"low": 1000.0, "high": 3000.0} and out["units"] == "mm"


def test_an_entry_is_frozen_and_a_table_unknown():
    with pytest.raises(dataclasses.FrozenInstanceError):
        catalogue.by_name("mean").label = "x"
    with pytest.raises(ValueError, match="unknown statistics table"):
        catalogue.html_cells("nope")
    with pytest.raises(KeyError, match="no statistic"):
        catalogue.by_name("nope")
