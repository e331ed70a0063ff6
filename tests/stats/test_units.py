"""One units system: SI stores, display units declared once, unit-qualified input through pint.

Each test fails on a factor error of the path it names (declared, default, custom, threshold,
unit-qualified input)."""

import json
import math
import re
from html import unescape

import chaospy
import numpy as np
import pytest

from uqdrill.cli import main
from uqdrill.report import build_report
from uqdrill.store.synthetic import write_store
from uqdrill.study import Study, run

DRILLSTRING = "uqdrill.model.DrillstringModel"


def _rop_declared(values):
    return {"rop": 37.88 + values["a"]}


def _plain(values):
    return {"rop": 2.0 + values["a"]}


def _mean_cell(html, name):
    """The mean cell of ``name`` in the statistics table."""
    stats = html.split('id="statistics"', 1)[1]
    row = re.search(r"<tr><td class=\"l\">" + re.escape(name) + r"( \[[^]]*\])?</td>(.*?)</tr>", stats).group(0)
    cells = re.findall(r"<td[^>]*>(.*?)</td>", row)
    return cells[0], float(cells[3])


def test_declared_units_of_a_custom_model_are_shown_as_declared(tmp_path):
    """The issue's case: a custom model declaring rop in m/h shows what it returned, in m/h."""
    study = Study(name="declared", model=_rop_declared, random={"a": chaospy.Uniform(0, 1)}, units={"rop": "m/h"},
                  n_samples=24, seed=1, qois=["rop"])
    store = tmp_path / "d.zarr"
    run(study, store=str(store), scheduler="synchronous", progress=False)
    res = build_report(store, out=tmp_path / "rep", n_resamples=99)
    html = res["html"].read_text()
    label, mean = _mean_cell(html, "rop")
    assert label == "rop [m/h]"
    assert 37.88 < mean < 38.88  # not 3600 times it
    assert "stored in" not in html.split('id="statistics"', 1)[1].split("</section>")[0]
    assert res["summary"]["quantities"]["rop"]["units"] == "m/h"


def test_custom_model_without_units_is_not_converted_by_name(tmp_path):
    a = np.linspace(0, 1, 50)
    store = write_store(tmp_path / "c.zarr", inputs={"a": a}, qois={"rop": 2.0 + a},
                        study={"model": "tests.my_model"})
    html = build_report(store, out=tmp_path / "rep", n_resamples=99)["html"].read_text()
    label, mean = _mean_cell(html, "rop")
    assert label == "rop" and mean == pytest.approx(2.5, rel=1e-3)
    assert "stored in )" not in html and "stored in" not in html


def _drill_store(tmp_path, n=200):
    rng = np.random.default_rng(3)
    omega = rng.uniform(4.7, 6.3, n)  # rad/s
    rop = 1e-3 * (1 + 0.2 * rng.normal(size=n))  # m/s: about 3.6 m/h
    tob = 2500.0 + 100.0 * rng.normal(size=n)  # N m
    return write_store(tmp_path / "ds.zarr", inputs={"omega": omega}, qois={"rop": rop, "mean_torque_on_bit": tob},
                       units={"omega": "rad/s", "rop": "m/s", "mean_torque_on_bit": "N m"},
                       study={"model": DRILLSTRING}), rop, tob, omega


def test_drillstring_defaults_in_tables_verdicts_and_figures(tmp_path, monkeypatch):
    store, rop, tob, omega = _drill_store(tmp_path)
    from uqdrill.report import figures as F

    seen = {}
    real = F.scatter_figure

    def spy(ds, name, d, **kw):
        seen[name] = (float(np.nanmean(ds[name].values)), d["mean"], d["units"], float(np.nanmean(ds["omega"].values)),
                      ds["omega"].attrs.get("units"))
        return real(ds, name, d, **kw)

    monkeypatch.setattr(F, "scatter_figure", spy)
    res = build_report(store, out=tmp_path / "rep", n_resamples=99)
    html = res["html"].read_text()
    label, mean = _mean_cell(html, "rop")
    assert label == "rop [m/h]" and mean == pytest.approx(np.mean(rop) * 3600, rel=1e-3)
    label, mean = _mean_cell(html, "mean_torque_on_bit")
    assert label == "mean_torque_on_bit [kN m]" and mean == pytest.approx(np.mean(tob) / 1000, rel=1e-3)
    # figures get the display values (data and statistics alike), inputs in rpm
    m, dm, u, om, ou = seen["rop"]
    assert m == pytest.approx(np.mean(rop) * 3600) and dm == pytest.approx(m) and u == "m/h"
    assert om == pytest.approx(np.mean(omega) * 30 / math.pi) and ou == "rpm"
    # summary.json keeps SI
    s = json.loads(res["json"].read_text())
    assert s["quantities"]["rop"]["mean"] == pytest.approx(np.mean(rop)) and s["quantities"]["rop"]["units"] == "m/s"
    assert s["display_units"]["rop"] == {"units": "m/h", "stored": "m/s", "factor": pytest.approx(3600.0)}


def test_threshold_with_a_unit_and_a_bare_number(tmp_path, capsys):
    store, rop, _, _ = _drill_store(tmp_path)
    out = tmp_path / "rep"
    assert main(["report", str(store), "--out", str(out), "--n-resamples", "99", "--qoi", "rop",
                 "--threshold", "rop=3.6m/h", "--threshold", "rop=0.001"]) == 0
    s = json.loads((out / "summary.json").read_text())
    ex = s["quantities"]["rop"]["exceedance"]
    assert ex[0]["threshold"] == pytest.approx(1e-3)  # 3.6 m/h in SI
    assert ex[0]["p"] == pytest.approx(np.mean(rop > 1e-3))
    assert ex[1]["threshold"] == pytest.approx(1e-3)  # a bare number is SI
    html = unescape((out / "report.html").read_text())
    assert "&gt; 3.6" in (out / "report.html").read_text()  # shown in m/h
    assert "rop=0.001 is a bare number, read in the stored unit m/s (= 3.6 m/h)" in html
    # a unit of the wrong kind is refused with the stored unit named
    capsys.readouterr()
    assert main(["report", str(store), "--out", str(out), "--qoi", "rop", "--threshold", "rop=3kN"]) == 2
    assert "m/s" in capsys.readouterr().err


def test_unit_qualified_input_in_base_design_and_set():
    from uqdrill.cli.common import assignment as parse_assignment
    from uqdrill.units import si

    s = Study(name="u", base={"omega": "50 rpm", "v0": "5 m/h"}, n_samples=2)
    assert s.base["omega"] == pytest.approx(50 * 2 * math.pi / 60) and s.base["v0"] == pytest.approx(5 / 3600)
    assert Study(name="u2", base={"omega": 5.0}, n_samples=2).base["omega"] == 5.0  # a bare number is SI
    d = Study(name="d", random={"mu_fs": chaospy.Uniform(2.5e-4, 7.5e-4)},
              design={"omega": ("45 rpm", "60 rpm"), "v0": ("10 m/h", "30 m/h")}, design_grid=2,
              objective={"quantity": "rop", "statistic": "mean"}, n_samples=8)
    assert d.design["omega"] == pytest.approx([45 * math.pi / 30, 60 * math.pi / 30])
    assert d.design["v0"] == pytest.approx([10 / 3600, 30 / 3600])
    assert parse_assignment("v0=5m/h")[1] == pytest.approx(5 / 3600)
    assert parse_assignment("omega=50rpm")[1] == pytest.approx(50 * math.pi / 30)
    assert parse_assignment("omega=5")[1] == 5.0
    assert si("50 rpm") == pytest.approx(50 * math.pi / 30)
    with pytest.raises(ValueError, match="m/s"):
        parse_assignment("v0=5kg")
    with pytest.raises(ValueError, match="rad/s"):
        Study(name="bad", base={"omega": "50 kg"}, n_samples=2)
    # a custom model: converted to the declared unit
    c = Study(name="c", model=_plain, base={"a": "3600 m/h"}, units={"a": "m/s"}, qois=["rop"], n_samples=2)
    assert c.base["a"] == pytest.approx(1.0)
