"""The report's glossary: every quantity and kept series with its display unit and its meaning, derived from
the model's declarations (the drillstring's QOI_UNITS and series meanings), nothing for a custom model."""

from __future__ import annotations

import numpy as np
import pytest

from uqdrill import stats as S
from uqdrill.physics.model import SERIES_UNITS
from uqdrill.physics.simulation import QOI_UNITS
from uqdrill.report import summarize
from uqdrill.report.glossary import glossary
from uqdrill.report.html import render_html
from uqdrill.store.synthetic import write_store
from uqdrill.units import DRILLSTRING_SERIES_MEANING

N = 40


def _summary(path, study, units):
    rng = np.random.default_rng(1)
    grid = np.linspace(0.0, 1.0, 5)
    write_store(path, inputs={"mu_fs": rng.uniform(0.1, 0.3, N)},
                qois={"rop": rng.uniform(1e-3, 2e-3, N), "energy_error": rng.uniform(0, 1, N),
                      "rop_se": rng.uniform(1e-5, 2e-5, N)},
                series={"bit_rotation_speed": ("time", grid, rng.uniform(4, 6, (N, grid.size)))},
                units=units, study=study)
    return summarize(S.load_columns(S.open_store(path)), store=path, n_resamples=99, bootstrap=False)


def test_drillstring_glossary_from_the_declarations(tmp_path):
    s = _summary(tmp_path / "d.zarr", {"model": "uqdrill.physics.model.DrillstringModel"},
                 {"rop": "m/s", "energy_error": "J", "bit_rotation_speed": "rad/s", "mu_fs": "1", "rop_se": "m/s"})
    rows = {r["name"]: r for r in glossary(s)}
    assert list(rows) == ["rop", "energy_error", "rop_se", "bit_rotation_speed"]
    assert rows["rop_se"]["units"] == "m/h" and rows["rop_se"]["meaning"] == QOI_UNITS["rop_se"][1]  # as its rop
    assert _shown(s, "rop_se")["mean"] == pytest.approx(s["quantities"]["rop_se"]["mean"] * 3600, rel=1e-12)
    assert rows["rop"]["units"] == "m/h" and rows["rop"]["stored"] == "m/s"
    assert rows["rop"]["meaning"] == QOI_UNITS["rop"][1]
    assert rows["energy_error"]["meaning"] == QOI_UNITS["energy_error"][1] and rows["energy_error"]["units"] == "J"
    assert rows["bit_rotation_speed"]["units"] == "rpm" and rows["bit_rotation_speed"]["kind"] == "series"
    assert rows["bit_rotation_speed"]["meaning"].startswith("rotation speed of the bit")
    page = render_html(s, {})
    sec = page[page.index('<section id="glossary">'):]
    sec = sec[:sec.index("</section>")]
    assert "<code>rop</code>" in sec and "m/h" in sec and "rate of penetration" in sec and "rpm" in sec
    assert page.index('id="series"') < page.index('id="glossary"') < page.index('id="reading"')


def _shown(s, name):
    from uqdrill.report.html import _display_quantities

    return _display_quantities(s)[0][name]


def test_custom_model_glossary_has_its_units_and_no_invented_meaning(tmp_path):
    s = _summary(tmp_path / "c.zarr", {"model": "mymodel.f"}, {"rop": "m/s", "bit_rotation_speed": "rad/s"})
    rows = {r["name"]: r for r in glossary(s)}
    assert rows["rop"]["units"] == "m/s" and rows["rop"]["meaning"] == ""  # not converted, not described by name
    assert rows["bit_rotation_speed"]["units"] == "rad/s"
    assert "no description declared by the model" in render_html(s, {})


def test_every_drillstring_series_has_a_meaning():
    assert set(DRILLSTRING_SERIES_MEANING) == set(SERIES_UNITS)


class _Described:
    """A custom model that declares its outputs' meanings (attribute ``descriptions``)."""

    qoi_names = ("y", "z")
    units = {"y": "kN", "z": "1"}
    descriptions = {"y": "peak load on the   hook", "z": "fraction of time in stick", "ignored": "not kept"}

    def __init__(self, **kw):
        pass

    def __call__(self, inputs, rng):
        return {"y": 2.0 * inputs["a"], "z": 0.5}


def test_a_custom_model_declares_its_meanings_and_the_glossary_shows_them(tmp_path):
    import chaospy

    from uqdrill.study import Study, run

    study = Study(name="described", model=_Described, random={"a": chaospy.Uniform(0, 1)}, n_samples=8, seed=1)
    ds = run(study, store=tmp_path / "c.zarr", scheduler="synchronous")
    assert ds["y"].attrs["description"] == "peak load on the hook" and "ignored" not in ds
    s = summarize(S.load_columns(S.open_store(tmp_path / "c.zarr")), store=tmp_path / "c.zarr", n_resamples=99,
                  bootstrap=False)
    rows = {r["name"]: r for r in glossary(s)}
    assert rows["y"]["meaning"] == "peak load on the hook" and rows["y"]["units"] == "kN"
    assert rows["z"]["meaning"] == "fraction of time in stick"
    assert "no description declared by the model" not in render_html(s, {})
    # the meanings are not part of the study's identity: a study file may gain them without a new store
    _Described.descriptions = {"y": "another text"}
    try:
        assert Study(name="described", model=_Described, random={"a": chaospy.Uniform(0, 1)}, n_samples=8,
                     seed=1).hash == study.hash
    finally:
        _Described.descriptions = {"y": "peak load on the   hook", "z": "fraction of time in stick",
                                   "ignored": "not kept"}
