"""The report: engineer units for display (SI kept in summary.json), the study table without inline
grids, the sensitivity section of a non-saltelli store."""

from __future__ import annotations

import json
from html import unescape

import numpy as np

from uqdrill.report import build_report
from uqdrill.report.units import convert_description
from uqdrill.store.synthetic import write_store


def test_display_units_are_the_drillstring_defaults_and_a_custom_model_as_declared():
    from uqdrill.units import display_unit

    assert display_unit("rop", "m/s", drillstring=True) == ("m/h", 3600.0)
    assert display_unit("mean_impact_speed", "m/s", drillstring=True) == ("m/s", 1.0)  # impact speeds stay in m/s
    assert display_unit("mean_weight_on_bit", "N", drillstring=True) == ("kN", 1e-3)
    assert display_unit("mean_torque_on_bit", "N m", drillstring=True) == ("kN m", 1e-3)
    assert display_unit("n_shocks", "1", drillstring=True) == ("1", 1.0)
    # a custom model's quantity is never converted by its name
    assert display_unit("rop", "m/s", drillstring=False) == ("m/s", 1.0)
    assert display_unit("rop", "m/h", drillstring=False) == ("m/h", 1.0)
    assert display_unit("rop", "", drillstring=False) == ("", 1.0)
    d = {"mean": 1e-3, "std": 2e-4, "cv": 0.2, "ci_low": 9e-4, "ci_high": 1.1e-3, "n": 10, "rel_half_width": 0.1,
         "quantiles": [{"p": 0.5, "value": 1e-3, "ci_low": 8e-4, "ci_high": 1.2e-3, "bound_low_missing": 7e-4,
                        "bound_high_missing": 1.3e-3}], "exceedance": [{"threshold": 2e-3}]}
    c = convert_description(d, "m/h", 3600.0)
    assert c["mean"] == 3.6 and c["ci_high"] == 1.1e-3 * 3600 and c["units"] == "m/h"
    assert c["cv"] == 0.2 and c["n"] == 10 and c["rel_half_width"] == 0.1 and c["quantiles"][0]["p"] == 0.5
    assert c["quantiles"][0]["value"] == 3.6 and c["exceedance"][0]["threshold"] == 7.2
    assert d["mean"] == 1e-3  # the input is not modified


def test_report_shows_engineer_units_and_keeps_si_in_summary_json(tmp_path):
    rng = np.random.default_rng(0)
    n = 300
    a = rng.uniform(0.0, 1.0, n)
    rop = 1e-3 + 2e-4 * a + 1e-5 * rng.normal(size=n)
    tob = 2000.0 + 300.0 * a
    grid = np.linspace(0.0, 2.0, 201)
    store = write_store(tmp_path / "u.zarr", inputs={"a": a}, qois={"rop": rop, "mean_torque_on_bit": tob},
                        series={"bit_velocity": ("time", grid, np.outer(rop, np.ones(grid.size)))},
                        units={"rop": "m/s", "mean_torque_on_bit": "N m"},
                        study={"model": "uqdrill.model.DrillstringModel",
                               "series": {"bit_velocity": {"dim": "time", "grid": grid.tolist()}}})
    res = build_report(store, out=tmp_path / "rep")
    html = res["html"].read_text()
    s = json.loads(res["json"].read_text())
    assert s["quantities"]["rop"]["units"] == "m/s"
    assert s["quantities"]["rop"]["mean"] == np.mean(rop)  # SI in summary.json
    assert "rop [m/h]" in html and "mean_torque_on_bit [kN m]" in html
    m_h = f"{np.mean(rop) * 3600:.4g}"
    assert f"<td class=\"\">{m_h}</td>" in html
    assert "rop shown in m/h (stored in m/s)" in html
    # the 201-point grid is summarised in the table and given in full only in the collapsed block
    table, details = html.split("<details>", 1)
    study_section = table.split('id="study"', 1)[1]
    assert "201 points 0 … 2" in study_section and "0.01, 0.02" not in study_section
    assert "0.01" in details.split("</details>")[0]
    # not a saltelli store: the sensitivity section says how to get indices
    assert "no Sobol' indices: the store's rule is 'random'" in unescape(html)
    assert s["sensitivity"]["sampling"] is False and s["sensitivity"]["quantities"] == {}


def test_report_surrogate_option_gives_pce_indices_for_any_store(tmp_path):
    rng = np.random.default_rng(1)
    a, b = rng.uniform(0, 1, 200), rng.uniform(0, 1, 200)
    store = write_store(tmp_path / "p.zarr", inputs={"a": a, "b": b}, qois={"y": a + 3 * b},
                        study={"random": [{"names": ["a"], "distribution": "Uniform()"},
                                          {"names": ["b"], "distribution": "Uniform()"}]})
    res = build_report(store, out=tmp_path / "rep", surrogate=True)
    p = res["summary"]["sensitivity"]["quantities"]["y"]["pce"]
    assert p["q2"] > 0.999999 and abs(p["first"]["a"] - 0.1) < 1e-9 and abs(p["total"]["b"] - 0.9) < 1e-9
    html = res["html"].read_text()
    assert "y variance (PCE degree 1, Q² = 1.000): 90 % from b alone (total 0.90)" in html


def test_a_saltelli_store_with_too_few_complete_tuples_still_gets_its_report(tmp_path):
    """4 base points of which failures leave no complete tuple: the report (figures included) is
    written and says that no index could be estimated (the convergence figure used to raise
    IndexError on the empty curve)."""
    import warnings

    import chaospy

    from uqdrill.study import Study, run

    def model(v):
        if v["a"] > 0.3:
            raise ValueError("fails above 0.3")
        return {"y": v["a"] + 2 * v["b"] ** 2}

    s = Study(name="sf", model=model, random={"a": chaospy.Uniform(0, 1), "b": chaospy.Uniform(0, 1)},
              qois=["y"], n_samples=16, rule="saltelli", seed=2)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        run(s, store=tmp_path / "sf.zarr", scheduler="synchronous", max_failure_rate=1.0)
        res = build_report(tmp_path / "sf.zarr", out=tmp_path / "rep")
    assert "no Sobol' index could be estimated (0 complete tuples)" in unescape(res["html"].read_text())
